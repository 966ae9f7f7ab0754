"""The frontal looming field's calibration, fitted on head-on drives (docs/results/closed_loop.md).

The closed-loop fit (``ttimpact calibrate --closed-loop``) cannot fit a field at the heading:
its drives never head at anything, so ``L / v`` along azimuth 0 never falls inside 1-10 s.
:func:`drives` makes the drives that do: worlds of ``ttimpact avoid`` (their straight line
always collides) on a seed of their own, the robot standing :data:`STILL_S` and then driving
straight at :data:`CRUISE_M_S` until its :data:`BODY_MM` body touches; per frame the looming
fields' energy (or DIS flow) and the truth ``L / v`` along azimuth 0. The fit is
:func:`ttimpact_ros.evaluate.closed_loop.calibration_fit.fit_closed_loop_calibration` (the
same bins, C = V = 1, A at the still median, the range cut at ``noise_margin`` x the still 99th
percentile); it is judged on drives of another seed (:func:`judge_held_out`) and merged into a
copy of a base calibration (:func:`looming_metadata`). ``ttimpact calibrate-looming`` is the command line.
"""
from __future__ import annotations

import math
import types
from typing import Any, Callable, Mapping

import numpy as np

from ttimpact_ros.core.calibration import load_calibration_file
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.receptive_field import parse_receptive_fields, ring_specs
from ttimpact_ros.evaluate.closed_loop.calibration_fit import fit_closed_loop_calibration
from ttimpact_ros.evaluate.closed_loop.episode import Renderer
from ttimpact_ros.evaluate.closed_loop.robot import Unicycle
from ttimpact_ros.evaluate.dis import DisFlow, DisSettings, dis_settings_of
from ttimpact_ros.evaluate.jsonio import json_safe
from ttimpact_ros.processing.estimation import (Estimator, differing_parameters,
                                                pipeline_provenance)
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.clearance import clearance_mm
from ttimpact_ros.sim.courses import make_world

FPS, STILL_S, CRUISE_M_S, BODY_MM, MAX_FRAMES = 100.0, 3.0, 0.25, 150.0, 4000


def field_names(specs: list[str]) -> list[str]:
    """The receptive field names of ``specs`` (``[group/]name:az:el:w:h``)."""
    return [s.split("/", 1)[-1].split(":")[0] for s in specs]


def drives(seed: int, n: int, specs: list[str], field_tau_s: float = 0.0,
           params: dict[str, Any] | None = None, dis_flow: DisSettings | None = None,
           log: Callable[[str], None] | None = None
           ) -> tuple[list[str], list[types.SimpleNamespace]]:
    """Head-on drives in ``n`` worlds of ``seed``: one run record per world, in the form
    ``fit_closed_loop_calibration`` takes. ``params``: processor parameters over the defaults
    (the pipeline the fit is for). ``dis_flow``: record DIS flow (``responses["dis"]``)
    instead of the motion energy. ``log`` gets one line per world."""
    names = field_names(specs)
    values = processor_values({**(params or {}), "receptive_fields": ring_specs() + specs,
                               "field_tau_s": field_tau_s})
    rfs = {rf.name: rf for rf in parse_receptive_fields(specs)}
    runs = []
    for i in range(n):
        runs.append(_head_on_drive(seed, i, names, values, rfs, dis_flow))
        if log is not None:
            log(f"{runs[-1].spec.name}: {len(runs[-1].t_s)} frames")
    return names, runs


def _head_on_drive(seed: int, i: int, names: list[str], values: Mapping[str, Any],
                   rfs: Mapping[str, Any], dis_flow: DisSettings | None
                   ) -> types.SimpleNamespace:
    """World ``i`` of ``seed`` driven head-on until the body touches (:func:`drives`)."""
    height = float(PanoramicCamera().height_mm)
    scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
    w = make_world(seed, i)
    proc = FrameProcessor(values) if dis_flow is None else None
    dis = DisFlow(dis_flow) if dis_flow is not None else None
    ren = Renderer(w)
    rob = Unicycle(w.start.x_mm, w.start.y_mm, w.start.heading_rad, max_accel_m_s2=1.0)
    t_s, truth, energy = [], [], []
    for k in range(MAX_FRAMES):
        t = k / FPS
        raw = ren.capture(rob.pose, t, k)
        if dis is not None:
            flow = dis.step(raw, scale=scale)
            by = {nm: float(rf.mean(flow)) for nm, rf in rfs.items()}
        else:
            res = proc.process(t, raw)
            by = {e["receptive_field"]: e["motion_energy"] for e in res.estimates}
        v = rob.v_m_s * 1000.0
        L = w.scene.range_at(rob.x_mm, rob.y_mm, math.degrees(rob.heading_rad), height)
        t_s.append(t)
        truth.append(L / v if v > 0 else math.inf)
        energy.append([by[nm] for nm in names])
        rob.step(CRUISE_M_S if t >= STILL_S else 0.0, 0.0, 1.0 / FPS)
        if float(clearance_mm(w.scene, rob.x_mm, rob.y_mm)) < BODY_MM:
            break
    ts = np.array(t_s)
    return types.SimpleNamespace(
        spec=types.SimpleNamespace(to_dict=lambda i=i: {"seed": seed, "world": i},
                                   name=w.name),
        receptive_fields=names, t_s=ts, truth_s=np.repeat(np.array(truth)[:, None],
                                                          len(names), 1),
        moving=ts >= STILL_S, stationary=(ts >= 2.0) & (ts < STILL_S),
        responses={"tti" if dis is None else "dis": np.array(energy)})


def base_calibration(base: str, params: Mapping[str, Any], field_tau_s: float, method: str
                     ) -> tuple[dict[str, Any], dict[str, Any], DisSettings | None, Any]:
    """The base calibration's curves and metadata, the DIS flow to record (``method`` dis:
    the base's ``metadata.dis_flow``) and the pipeline provenance of the fit; ``ValueError``
    when the base cannot take these fits (one file maps one pipeline's energies)."""
    ship, base_meta = load_calibration_file(base)   # keep the base's metadata beside ours
    dis_flow = None
    if method == "dis":
        if "dis_flow" not in base_meta:
            raise ValueError(f"{base} is not a DIS closed-loop fit (no metadata.dis_flow)")
        dis_flow = dis_settings_of(base_meta)
    pipeline = (pipeline_provenance(processor_values({**params, "field_tau_s": field_tau_s}))
                if dis_flow is None else base_meta.get("pipeline"))
    old = base_meta.get("pipeline")
    if isinstance(old, dict) and dis_flow is None:
        diff = differing_parameters(old, pipeline)
        if diff:
            raise ValueError(f"{base} was fitted with other pipeline parameters "
                             f"({', '.join(diff)}): give --base a fit of this pipeline")
    return ship, base_meta, dis_flow, pipeline


def judge_held_out(cal: Any, j: int, held: list[types.SimpleNamespace], method: str
                   ) -> dict[str, Any]:
    """Field ``j``'s curve ``cal`` on the held-out drives, from 1 s after the start: the
    frames whose truth is in the curve's range, their finite and within-25 % shares, and the
    false alarms (<= 2 s while the truth is over 3 s)."""
    est = Estimator(cal, max_tti_s=20.0, warmup_s=0.0)
    T, E = [], []
    for r in held:
        use = r.moving & (r.t_s >= r.t_s[np.argmax(r.moving)] + 1.0)
        T += list(r.truth_s[use, j])
        E += [est.tti(float(e)) for e in r.responses[method][use, j]]
    T, E = np.array(T), np.array(E)
    inside = (T >= cal.tti_range[0]) & (T <= cal.tti_range[1])
    within = np.abs(E[inside] - T[inside]) <= 0.25 * T[inside]
    return {"frames_in_range": int(inside.sum()),
            "finite": float(np.isfinite(E[inside]).mean()),
            "within_25pct": float(within.mean()),
            "false_alarms_2s_truth_over_3s": float(np.mean(E[T > 3.0] <= 2.0))}


def fit_looming(names: list[str], fit_runs: list[types.SimpleNamespace],
                held: list[types.SimpleNamespace], noise_margin: float, method: str,
                log: Callable[[str], None]
                ) -> tuple[dict[str, Any], dict[str, Any], dict[str, dict[str, Any]]]:
    """The fits of the looming fields on ``fit_runs`` and their judgement on ``held``:
    (curves, the fit's metadata, field -> held-out metrics); ``log`` gets the results."""
    cals, meta = fit_closed_loop_calibration(fit_runs, noise_margin=noise_margin,
                                             method=method)
    judged: dict[str, dict[str, Any]] = {}
    for j, nm in enumerate(names):
        if nm not in cals:
            log(f"{nm}: fit failed: {meta['fits'][nm].get('failed')}")
            continue
        c = cals[nm]
        log(f"{nm}: A={c.A:.5g} K={c.K:.5g} B={c.B:.5g} Q={c.Q:.5g} range {c.tti_range}")
        judged[nm] = judge_held_out(c, j, held, method)
        log(f"   held out: {judged[nm]['frames_in_range']} frames with truth in range, finite "
            f"{judged[nm]['finite']:.2f}, within 25 % {judged[nm]['within_25pct']:.2f}; "
            f"false alarms (<= 2 s while truth > 3 s) "
            f"{judged[nm]['false_alarms_2s_truth_over_3s']:.3f}")
    return cals, meta, judged


def looming_metadata(base_meta: Mapping[str, Any], meta: Mapping[str, Any], names: list[str],
                     specs: list[str], cals: Mapping[str, Any], judged: Mapping[str, Any], *,
                     fit: Mapping[str, int], held: Mapping[str, int], field_tau_s: float,
                     noise_margin: float, pipeline: Any) -> dict[str, Any]:
    """The merged file's metadata: the base's, with the looming fits, their drives and
    held-out judgement, the pipeline and the fitted fields' windows (JSON-safe).
    ``fit``/``held``: ``{"seed": S, "worlds": N}`` of the fitted and the held-out drives."""
    return json_safe(
        {**base_meta, "looming_fits": {n: meta["fits"][n] for n in names},
         "fit": dict(fit),
         "field_tau_s": field_tau_s, "noise_margin": noise_margin,
         "pipeline": pipeline,
         "receptive_fields": {**(base_meta.get("receptive_fields") or {}),
                              **{rf.name: rf.spec() for rf in parse_receptive_fields(specs)
                                 if rf.name in cals}},
         # the base's own held-out judgement (the ring's) stays under "held_out"
         "looming_held_out": {**held, "metrics": judged}})

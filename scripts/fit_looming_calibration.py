#!/usr/bin/env python3
"""Fit the frontal looming field's calibration on head-on drives (issue 12; docs/avoid.md).

The closed-loop fit (`ttimpact calibrate --closed-loop`) cannot fit a field at the heading:
its drives never head at anything, so L / v along azimuth 0 never falls inside 1-10 s. This
script makes the drives that do: worlds of `ttimpact avoid` (their straight line always
collides) on a seed of its own, the robot standing 3 s and then driving straight at
0.25 m/s until its 150 mm body touches; per frame the looming fields' energy and the truth
L / v along azimuth 0. The fit is
`evaluate.closed_loop.calibration_fit.fit_closed_loop_calibration` (the same bins, C = V = 1,
A at the still median, the range cut at `--noise-margin` x the still 99th percentile); it is
judged on drives of another seed and merged into a copy of `--base` (the
shipped calibration).

The shipped `ahead` entry of config/calibration_algorithm5.yaml came from
    scripts/fit_looming_calibration.py --fit-seed 200 --fit-worlds 40 \
        --held-seed 300 --held-worlds 20 --out /tmp/cal_front.yaml
(34 426 fitted driving frames; the field's width, 16 columns, was chosen on `ttimpact avoid
--seed 100` worlds; `ttimpact avoid` reports seed 0); the one of
config/calibration_algorithm5_tau02.yaml from the same with `--field-tau-s 0.2
--noise-margin 1.75 --base <its closed-loop ring fit>`.

`--method dis` fits the conventional baseline's looming field the same way: DIS optical flow
in the same windows of the same frames, computed as `--base` (a DIS ring fit of `ttimpact
calibrate --closed-loop --method dis`) records in its `metadata.dis_flow`. The shipped
config/calibration_dis_ring.yaml's `ahead` came from
    scripts/fit_looming_calibration.py --method dis --base <its DIS ring fit> --out OUT
with the other defaults above.
"""
from __future__ import annotations

import argparse
import math
import types
from typing import Any

import numpy as np

from ttimpact_ros.core.calibration import load_calibration_file, save_calibrations
from ttimpact_ros.core.config_files import find_config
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
from ttimpact_ros.processing.processor_schema import processor_values, read_parameter_file
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.clearance import clearance_mm
from ttimpact_ros.sim.courses import make_world

FPS, STILL_S, CRUISE_M_S, BODY_MM, MAX_FRAMES = 100.0, 3.0, 0.25, 150.0, 4000


def drives(seed: int, n: int, specs: list[str], field_tau_s: float = 0.0,
           params: dict[str, Any] | None = None, dis_flow: DisSettings | None = None
           ) -> tuple[list[str], list[types.SimpleNamespace]]:
    """Head-on drives in `n` worlds of `seed`: one run record per world, in the form
    `fit_closed_loop_calibration` takes. `params`: processor parameters over the defaults
    (the pipeline the fit is for). `dis_flow`: record DIS flow (responses["dis"]) instead of
    the motion energy."""
    names = [s.split("/", 1)[-1].split(":")[0] for s in specs]
    values = processor_values({**(params or {}), "receptive_fields": ring_specs() + specs,
                               "field_tau_s": field_tau_s})
    height = float(PanoramicCamera().height_mm)
    rfs = {rf.name: rf for rf in parse_receptive_fields(specs)}
    scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
    runs = []
    for i in range(n):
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
        t = np.array(t_s)
        runs.append(types.SimpleNamespace(
            spec=types.SimpleNamespace(to_dict=lambda i=i: {"seed": seed, "world": i},
                                       name=w.name),
            receptive_fields=names, t_s=t, truth_s=np.repeat(np.array(truth)[:, None],
                                                             len(names), 1),
            moving=t >= STILL_S, stationary=(t >= 2.0) & (t < STILL_S),
            responses={"tti" if dis is None else "dis": np.array(energy)}))
        print(f"{w.name}: {len(t)} frames", flush=True)
    return names, runs


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fields", nargs="+", default=["looming/ahead:0:0:16:8"])
    p.add_argument("--fit-seed", type=int, default=200)
    p.add_argument("--fit-worlds", type=int, default=40)
    p.add_argument("--held-seed", type=int, default=300)
    p.add_argument("--held-worlds", type=int, default=20)
    p.add_argument("--noise-margin", type=float, default=1.5,
                   help="the calibrated range ends where the curve falls to this many times "
                        "the still 99th percentile (with --field-tau-s 0.2, 1.5 left the "
                        "still-camera test's darkest, noisiest scene at 98.7 %% CLEAR: 1.75)")
    p.add_argument("--field-tau-s", type=float, default=0.0,
                   help="the processor's field_tau_s the energies are integrated with")
    p.add_argument("--params", metavar="YAML", default=None,
                   help="processor parameter file (flat or ROS) the energies are computed "
                   "with, as `ttimpact calibrate --params` (default: the processor's defaults)")
    p.add_argument("--base", default=None,
                   help="calibration to add the fits to (default: the shipped one)")
    p.add_argument("--out", required=True, help="--base plus these fits")
    p.add_argument("--method", choices=("tti", "dis"), default="tti",
                   help="fit the processor's motion energy (default) or DIS flow as --base "
                        "(a DIS ring fit) records it")
    a = p.parse_args()
    params = read_parameter_file(a.params) if a.params else {}
    params.pop("receptive_fields", None)      # the ring plus --fields, as always
    if a.method == "dis" and not a.base:
        raise SystemExit("--method dis needs --base: a DIS ring fit (`ttimpact calibrate "
                         "--closed-loop --method dis`), whose DIS settings are fitted here")
    base = a.base or str(find_config("calibration_algorithm5.yaml"))
    ship, base_meta = load_calibration_file(base)   # keep the base's metadata beside ours
    dis_flow = None
    if a.method == "dis":
        if "dis_flow" not in base_meta:
            raise SystemExit(f"{base} is not a DIS closed-loop fit (no metadata.dis_flow)")
        dis_flow = dis_settings_of(base_meta)
    # one file maps one pipeline's energies: the base must be a fit of the same pipeline
    pipeline = (pipeline_provenance(processor_values({**params, "field_tau_s": a.field_tau_s}))
                if dis_flow is None else base_meta.get("pipeline"))
    old = base_meta.get("pipeline")
    if isinstance(old, dict) and dis_flow is None:
        diff = differing_parameters(old, pipeline)
        if diff:
            raise SystemExit(f"{base} was fitted with other pipeline parameters "
                             f"({', '.join(diff)}): give --base a fit of this pipeline")
    names, fit_runs = drives(a.fit_seed, a.fit_worlds, a.fields, a.field_tau_s, params,
                             dis_flow)
    _, held = drives(a.held_seed, a.held_worlds, a.fields, a.field_tau_s, params, dis_flow)
    cals, meta = fit_closed_loop_calibration(fit_runs, noise_margin=a.noise_margin,
                                                 method=a.method)
    judged: dict[str, dict[str, Any]] = {}
    for j, nm in enumerate(names):
        if nm not in cals:
            print(f"{nm}: fit failed: {meta['fits'][nm].get('failed')}")
            continue
        c = cals[nm]
        print(f"{nm}: A={c.A:.5g} K={c.K:.5g} B={c.B:.5g} Q={c.Q:.5g} range {c.tti_range}")
        est = Estimator(cals[nm], max_tti_s=20.0, warmup_s=0.0)
        T, E = [], []
        for r in held:
            use = r.moving & (r.t_s >= r.t_s[np.argmax(r.moving)] + 1.0)
            T += list(r.truth_s[use, j])
            E += [est.tti(float(e)) for e in r.responses[a.method][use, j]]
        T, E = np.array(T), np.array(E)
        inside = (T >= c.tti_range[0]) & (T <= c.tti_range[1])
        within = np.abs(E[inside] - T[inside]) <= 0.25 * T[inside]
        judged[nm] = {"frames_in_range": int(inside.sum()),
                      "finite": float(np.isfinite(E[inside]).mean()),
                      "within_25pct": float(within.mean()),
                      "false_alarms_2s_truth_over_3s": float(np.mean(E[T > 3.0] <= 2.0))}
        print(f"   held out: {inside.sum()} frames with truth in range, finite "
              f"{judged[nm]['finite']:.2f}, within 25 % {judged[nm]['within_25pct']:.2f}; "
              f"false alarms (<= 2 s while truth > 3 s) "
              f"{judged[nm]['false_alarms_2s_truth_over_3s']:.3f}")
    ship.update(cals)
    save_calibrations(a.out, ship, metadata=json_safe(
        {**base_meta, "looming_fits": {n: meta["fits"][n] for n in names},
         "fit": {"seed": a.fit_seed, "worlds": a.fit_worlds},
         "field_tau_s": a.field_tau_s, "noise_margin": a.noise_margin,
         "pipeline": pipeline,
         "receptive_fields": {**(base_meta.get("receptive_fields") or {}),
                              **{rf.name: rf.spec() for rf in parse_receptive_fields(a.fields)
                                 if rf.name in cals}},
         # the base's own held-out judgement (the ring's) stays under "held_out"
         "looming_held_out": {"seed": a.held_seed, "worlds": a.held_worlds,
                              "metrics": judged}}))
    print("wrote", a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

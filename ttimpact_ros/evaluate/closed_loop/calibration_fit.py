"""The ring's closed-loop calibration (``ttimpact calibrate --closed-loop``): drives
(:func:`calibration_runs`), their (truth, response) pairs, robust bin medians, one eq. 18
logistic per receptive field (:func:`fit_closed_loop_calibration`), and judging candidate
calibrations on recorded drives without driving again (:func:`reestimate`,
:func:`compare_calibrations`). The same procedure fits the DIS reference (``method="dis"``).
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration, fit_logistic
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, LevelConfirmation,
                                                field_in_flow_gap)
from ttimpact_ros.processing.readouts import EnergyReadout, readout_class

from .metrics import summarise
from .runs import RunResult, RunSpec, dis_estimators, no_flow_fields

__all__ = ["B_BOUNDS", "CALIBRATION_SEEDS", "CLOSED_LOOP_BINS", "CLOSED_LOOP_FIT_S",
           "CLOSED_LOOP_MIN_FRAMES", "CLOSED_LOOP_SETTLE_S", "HELD_OUT_SEEDS", "NOISE_MARGIN",
           "binned_medians", "calibration_pairs", "calibration_runs", "compare_calibrations",
           "fit_closed_loop_calibration", "reestimate", "restrict", "yaw_rate_deg_s"]

#: Ground-truth range (s) the closed-loop calibration is fitted over, its log-spaced bins, the
#: fewest frames a bin needs, and the time after the drive starts that is left out (the LPTC
#: and the adaptation states still settle from standing still).
CLOSED_LOOP_FIT_S: tuple[float, float] = (1.0, 10.0)
CLOSED_LOOP_BINS: int = 12
CLOSED_LOOP_MIN_FRAMES: int = 25
CLOSED_LOOP_SETTLE_S: float = 1.0
#: The calibrated range of a closed-loop curve ends where the curve's energy falls to this
#: multiple of the field's no-motion energy (99th percentile of the still frames): longer
#: times cannot be told from no motion, and read +inf. The drives have the sensor model's
#: noise; at twice that noise (the still-camera test's doubled noise) the no-motion p99 rises by
#: about 1.2-1.3x, so 1.25 left the 45 deg fields at 98 % CLEAR there, and 1.5 keeps it.
NOISE_MARGIN: float = 1.5
#: ``|B|`` bounds of :func:`~ttimpact_ros.core.calibration.fit_logistic`: a fit that ends on
#: one is degenerate.
B_BOUNDS: tuple[float, float] = (1e-3, 30.0)
#: Posts layouts driven for the fit and the ones held out (with the hall) to judge it.
CALIBRATION_SEEDS: tuple[int, ...] = (0, 1, 2, 3)
HELD_OUT_SEEDS: tuple[int, ...] = (4, 5)


def calibration_runs(*, quick: bool = False, speed_mm_s: float = 250.0,
                     fit_seeds: Sequence[int] | None = None
                     ) -> tuple[list[RunSpec], list[RunSpec]]:
    """``(fit, held_out)`` runs of the ring's closed-loop calibration: the posts world with
    :data:`CALIBRATION_SEEDS` (or ``fit_seeds``: other posts layouts, never the held-out
    ones) and the corridor to fit; the posts world with :data:`HELD_OUT_SEEDS` and the hall,
    never seen by the fit, to judge it. Each as :func:`~.runs.default_runs` (5 s still, 30 s
    driving, 2 s still); ``quick``: two posts layouts and the corridor to fit, one layout and
    the hall held out, 2 s still and 8 s driving."""
    timing = ({"still_s": 2.5, "drive_s": 8.0, "end_still_s": 0.5} if quick else {})
    held_seeds = HELD_OUT_SEEDS[:1] if quick else HELD_OUT_SEEDS
    if fit_seeds is None:
        fit_seeds = CALIBRATION_SEEDS[:2] if quick else CALIBRATION_SEEDS
    else:
        fit_seeds = tuple(dict.fromkeys(int(x) for x in fit_seeds))
        if not fit_seeds:
            raise ValueError("fit_seeds is empty")
        if set(fit_seeds) & set(HELD_OUT_SEEDS):
            raise ValueError(f"fit_seeds {list(fit_seeds)} include held-out posts layouts "
                             f"{sorted(set(fit_seeds) & set(HELD_OUT_SEEDS))}")
    fit = [RunSpec("posts", s, speed_mm_s, **timing) for s in fit_seeds]
    fit.append(RunSpec("corridor", fit_seeds[0], speed_mm_s, **timing))
    held = [RunSpec("posts", s, speed_mm_s, **timing) for s in held_seeds]
    held.append(RunSpec("hall", held_seeds[0], speed_mm_s, **timing))
    return fit, held


def yaw_rate_deg_s(spec: RunSpec, t_s: np.ndarray) -> np.ndarray:
    """The trajectory's yaw rate (deg/s) at the frame times ``t_s`` (central differences of
    the heading over 10 ms)."""
    _, traj = spec.build()
    h = 0.005

    def heading(t: float) -> float:
        return traj.pose(min(max(t, 0.0), traj.duration_s)).heading_rad

    d = np.array([heading(t + h) - heading(t - h) for t in t_s])
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    return np.degrees(d / (2.0 * h))


def calibration_pairs(results: Sequence[RunResult], *,
                      settle_s: float = CLOSED_LOOP_SETTLE_S,
                      max_yaw_deg_s: float = math.inf, method: str = "tti"
                      ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Receptive field -> ``(truth_s, energy, run)`` of every driving frame (from ``settle_s``
    after the drive starts) with a finite truth and energy, over all ``results`` (``run``:
    the index of the frame's run in ``results``); with
    ``max_yaw_deg_s`` only the frames turning slower than that (the truth ``L / v`` is the
    translation's; a turn adds flow of its own, towards the tail on one side and against it
    on the other). ``method``: whose responses (``tti``: the motion energy; ``dis``: the DIS
    flow)."""
    out: dict[str, tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]] = {}
    for i, r in enumerate(results):
        start = float(r.t_s[np.argmax(r.moving)]) if r.moving.any() else math.inf
        use = r.moving & (r.t_s >= start + settle_s)
        if math.isfinite(max_yaw_deg_s):
            use &= np.abs(yaw_rate_deg_s(r.spec, r.t_s)) <= max_yaw_deg_s
        for j, name in enumerate(r.receptive_fields):
            tr, en = r.truth_s[use, j], r.responses[method][use, j]
            ok = np.isfinite(tr) & np.isfinite(en)
            t_list, e_list, i_list = out.setdefault(name, ([], [], []))
            t_list.append(tr[ok])
            e_list.append(en[ok])
            i_list.append(np.full(int(ok.sum()), i))
    return {n: (np.concatenate(t), np.concatenate(e), np.concatenate(i))
            for n, (t, e, i) in out.items()}


def binned_medians(truth_s: np.ndarray, energy: np.ndarray, runs: np.ndarray | None = None,
                   *, fit_s: tuple[float, float] = CLOSED_LOOP_FIT_S,
                   bins: int = CLOSED_LOOP_BINS, min_frames: int = CLOSED_LOOP_MIN_FRAMES
                   ) -> dict[str, np.ndarray]:
    """Robust per-bin statistics of (truth, energy) pairs: ``bins`` log-spaced truth bins over
    ``fit_s``; for each bin with at least ``min_frames`` frames the geometric-mean truth
    (``tti``), the median energy (``energy``), the robust spread ``1.4826 MAD`` (``sigma``,
    at least 1e-6) and the count (``n``). The median keeps the frames that a passing post or
    a turn throws far off from pulling the curve. With ``runs`` (a run index per pair) the
    bin's energy is the median of the runs' medians (runs with at least ``min_frames`` frames
    in the bin, else all of them): one vote per run, so a long stretch of one world at one
    range -- a corridor wall, whose texture one side may misread -- cannot outvote the
    others."""
    edges = np.geomspace(fit_s[0], fit_s[1], bins + 1)
    rows: list[tuple[float, float, float, int]] = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (truth_s >= lo) & (truth_s < hi)
        if int(m.sum()) < min_frames:
            continue
        e = energy[m]
        med = float(np.median(e))
        if runs is not None:
            rm = runs[m]
            meds = [float(np.median(e[rm == k])) for k in np.unique(rm)
                    if int((rm == k).sum()) >= min_frames]
            if meds:
                med = float(np.median(meds))
        mad = 1.4826 * float(np.median(np.abs(e - med)))
        rows.append((float(np.exp(np.mean(np.log(truth_s[m])))), med, max(mad, 1e-6),
                     int(m.sum())))
    arr = np.array(rows, dtype=float).reshape(-1, 4)
    return {"tti": arr[:, 0], "energy": arr[:, 1], "sigma": arr[:, 2],
            "n": arr[:, 3].astype(int)}


def fit_closed_loop_calibration(results: Sequence[RunResult], *,
                                skip: Iterable[str] = (),
                                fixed: Mapping[str, float] | None = None,
                                fit_s: tuple[float, float] = CLOSED_LOOP_FIT_S,
                                bins: int = CLOSED_LOOP_BINS,
                                min_frames: int = CLOSED_LOOP_MIN_FRAMES,
                                settle_s: float = CLOSED_LOOP_SETTLE_S,
                                max_yaw_deg_s: float = math.inf,
                                noise_margin: float = NOISE_MARGIN,
                                azimuths: Mapping[str, float] | None = None,
                                method: str = "tti"
                                ) -> tuple[dict[str, LogisticCalibration], dict[str, Any]]:
    """One eq. 18 logistic per receptive field from closed-loop drives (the ring's
    calibration; ``ttimpact calibrate --closed-loop``).

    The pairs of :func:`calibration_pairs` (per-frame energy against per-frame truth
    ``L / v`` along the field's azimuth) are reduced by :func:`binned_medians` and fitted
    with :func:`~ttimpact_ros.core.calibration.fit_logistic`, weighted by the bins' robust
    spread, with ``C = 1``, ``V = 1`` and the long-TTI asymptote ``A`` anchored at the field's
    no-motion energy (the median over the still frames: an infinitely distant surface is no
    motion) unless ``fixed`` says otherwise -- three free parameters, because a few noisy
    bin medians let the full curve collapse into a step. A field whose fit is degenerate
    (energies that do not fall with the truth, or ``|B|`` at its bound: a constant or a
    step) is left out and reported. ``skip``:
    fields not to fit (the heading and the tail). The fit pairs each frame's energy with the
    same frame's truth, so the curve absorbs the pipeline's lag, as the per-frame accuracy
    measures it.

    The calibrated range (``tti_max``) is cut where the curve's energy falls to
    ``noise_margin`` times the field's no-motion energy (the 99th percentile over the runs'
    still frames after warm-up): beyond it the field cannot tell an approach from no motion,
    so it reads +inf there. A field whose range would end below its shortest bin is left out
    (it cannot measure anything).

    With ``azimuths`` (field -> azimuth, deg), a field left out takes the curve of a field
    fitted on its own data with the same ``|sin|`` of the angle from the line of travel (so
    the same translational flow for the same ``L / v``, and the same optical scaling): its
    mirror about its side's perpendicular (``180 - az``), else about the line of travel
    (``-az``; the pipeline is left-right symmetric), else both (``az - 180``);
    ``metadata["mirrored"]`` lists them.

    ``method``: whose recorded responses are fitted -- ``tti`` (the motion energy), or
    ``dis`` (the DIS reference's flow, the same procedure for the conventional baseline).

    Returns
    -------
    (calibrations, metadata)
        Field -> curve, and per field the bins, the fit's residuals and what was skipped.
    """
    pairs = calibration_pairs(results, settle_s=settle_s, max_yaw_deg_s=max_yaw_deg_s,
                              method=method)
    still: dict[str, np.ndarray] = {}
    for j, name in enumerate(results[0].receptive_fields):
        e = np.concatenate([r.responses[method][r.stationary, j] for r in results])
        still[name] = e[np.isfinite(e)]
    skip = set(skip)
    cals: dict[str, LogisticCalibration] = {}
    fits: dict[str, Any] = {}
    for name, (tr, en, run) in pairs.items():
        if name in skip:
            fits[name] = {"skipped": "heading/tail (min_flow_angle_deg)"}
            continue
        b = binned_medians(tr, en, run, fit_s=fit_s, bins=bins, min_frames=min_frames)
        cal, fits[name] = _fit_field(name, b, still[name], frames=int(tr.size), fixed=fixed,
                                     noise_margin=noise_margin)
        if cal is not None:
            cals[name] = cal
    mirrored = _mirror(cals, fits, azimuths) if azimuths else {}
    meta = {"method": "closed_loop", "responses": method, "fit_s": list(fit_s), "bins": bins,
            "mirrored": mirrored,
            "min_frames": min_frames, "settle_s": settle_s, "max_yaw_deg_s": max_yaw_deg_s,
            "noise_margin": noise_margin,
            "runs": [r.spec.to_dict() for r in results], "fits": fits}
    return cals, meta


def _fit_field(name: str, b: Mapping[str, np.ndarray], still: np.ndarray, *, frames: int,
               fixed: Mapping[str, float] | None, noise_margin: float
               ) -> tuple[LogisticCalibration | None, dict[str, Any]]:
    """One field's curve from its bins (:func:`binned_medians`) and its no-motion energies
    ``still``, and its ``fits`` entry; no curve (the entry says why) for a degenerate fit."""
    p99 = float(np.percentile(still, 99)) if still.size else math.nan
    entry: dict[str, Any] = {"frames": frames, "no_motion_p99": p99, "bins": {
        k: v.tolist() for k, v in b.items()}}
    fx = dict({"C": 1.0} if fixed is None else fixed)
    fx.setdefault("V", 1.0)
    if still.size:
        fx.setdefault("A", float(np.median(still)))
    try:
        fit = fit_logistic(b["tti"], b["energy"], b["sigma"], fixed=fx, name=name)
    except ValueError as exc:
        entry["failed"] = str(exc)
        return None, entry
    if not fit.calibration.decreasing:
        entry["failed"] = "energy does not fall with the time to impact"
        return None, entry
    if "B" not in fx and not B_BOUNDS[0] * 1.001 < abs(fit.calibration.B) < B_BOUNDS[1] * 0.999:
        entry["failed"] = (f"degenerate fit: B = {fit.calibration.B:.4g} at its bound (a "
                           "constant or a step)")
        return None, entry
    cal: LogisticCalibration | None = fit.calibration
    entry.update(fixed=fx, rms_residual=fit.rms_residual, chi2=fit.chi2,
                 residuals=fit.residuals.tolist(),
                 fitted_tti_range=list(fit.calibration.tti_range))
    if math.isfinite(p99) and p99 > 0:
        cal = _cut_at_noise(fit.calibration, p99, noise_margin, name, entry)
    if cal is not None:
        entry["tti_range"] = list(cal.tti_range)
    return cal, entry


def _cut_at_noise(cal: LogisticCalibration, p99: float, noise_margin: float, name: str,
                  entry: dict[str, Any]) -> LogisticCalibration | None:
    """The curve with its range cut where its energy falls to ``noise_margin`` times the
    no-motion ``p99`` (``entry`` gets the ``margin``); None (``entry["failed"]``) when it
    never rises that far above it."""
    floor = noise_margin * p99
    if float(cal.tti_to_energy(cal.tti_max)) < floor:
        t_floor = float(cal.energy_to_tti(floor))
        if not (math.isfinite(t_floor) and t_floor > cal.tti_min):
            entry["failed"] = (f"the curve never rises {noise_margin:g}x above the "
                               f"no-motion energy {p99:.4g} in its range")
            return None
        cal = LogisticCalibration(**cal.params, tti_min=cal.tti_min, tti_max=t_floor,
                                  name=name)
    entry["margin"] = float(cal.tti_to_energy(cal.tti_max)) / p99
    return cal


def _mirror(cals: dict[str, LogisticCalibration], fits: Mapping[str, dict[str, Any]],
            azimuths: Mapping[str, float]) -> dict[str, str]:
    """Give each field left out a curve fitted on its own data with the same ``|sin|`` of the
    angle from the line of travel (:func:`fit_closed_loop_calibration`), in ``cals`` and its
    ``fits`` entry; returns field -> the field it took the curve from."""
    mirrored: dict[str, str] = {}
    by_az = {round(float(a) % 360.0, 6): n for n, a in azimuths.items()}
    for name, entry in fits.items():
        if name in cals or "skipped" in entry or name not in azimuths:
            continue
        az = float(azimuths[name])
        # the same |sin|: about the side's perpendicular, about the line of travel, both
        candidates = [by_az.get(round(a % 360.0, 6)) for a in (180.0 - az, -az, az - 180.0)]
        src = next((c for c in candidates if c is not None and c in cals
                    and c not in mirrored), None)
        if src is not None:
            c = cals[src]
            cals[name] = LogisticCalibration(**c.params, tti_min=c.tti_min,
                                             tti_max=c.tti_max, name=name)
            mirrored[name] = src
            p99 = entry.get("no_motion_p99", math.nan)
            entry.update(mirrored_from=src, tti_range=list(c.tti_range))
            if math.isfinite(p99) and p99 > 0:
                entry["margin"] = float(c.tti_to_energy(c.tti_max)) / p99
    return mirrored


def reestimate(results: Sequence[RunResult], values: Mapping[str, Any],
               calibrations: Mapping[str, LogisticCalibration | None], *,
               method: str = "tti") -> list[RunResult]:
    """The same runs with the ``tti`` estimates and levels recomputed from their recorded
    energies through other curves (a field without one: NaN / UNKNOWN), with the processor's
    rules (:class:`~ttimpact_ros.processing.estimation.Estimator` with ``values``' range,
    levels, warm-up and warning confirmation ``level_confirm_s``; NaN for fields in the
    heading/tail gap of ``values["min_flow_angle_deg"]``). The energies do not depend on the
    calibration, so one drive judges many calibrations. Confidence is not recorded, so the
    direction agreement is not needed. ``method``: whose responses and estimates (``tti`` or
    ``dis``). The ``tti`` responses are energies only under ``readout: energy``; anything
    else raises."""
    if method == "tti" and readout_class(values["readout"]).by_geometry:
        raise ValueError("reestimate maps recorded motion energies: drive with readout "
                         f"'{EnergyReadout.name}', not {values['readout']!r}")
    gap = float(values["min_flow_angle_deg"])
    out = []
    for r in results:
        specs = {rf.name: rf for rf in parse_receptive_fields(values["receptive_fields"])}
        ests = dis_estimators(values, r.receptive_fields, calibrations)
        est = np.full(r.truth_s.shape, np.nan)
        lev = np.full(r.truth_s.shape, LEVEL_UNKNOWN, np.int8)
        energy = r.responses[method]
        for j, name in enumerate(r.receptive_fields):
            rf = specs.get(name)
            if rf is not None and field_in_flow_gap(rf, gap):
                continue
            e_of = ests[name]
            for k in range(r.t_s.size):
                if math.isnan(energy[k, j]):
                    continue
                e = e_of(float(energy[k, j]), float(r.t_s[k]))
                est[k, j], lev[k, j] = e.time_to_impact_s, e.level
            confirm = LevelConfirmation(float(values["level_confirm_s"]))
            for k in range(r.t_s.size):      # the processor's last level rule, in stamp order
                lev[k, j] = confirm(j, float(r.t_s[k]), int(lev[k, j]))
        out.append(RunResult(r.spec, list(r.receptive_fields), r.t_s, r.truth_s, r.moving,
                             r.stationary, {**r.estimates, method: est},
                             {**r.levels, method: lev}, r.responses, r.rejected, r.seconds,
                             no_flow_fields(values, list(specs.values()))))
    return out


def restrict(results: Sequence[RunResult], names: Sequence[str]) -> list[RunResult]:
    """The runs with only the receptive fields ``names`` (in that order)."""
    out = []
    for r in results:
        idx = [r.receptive_fields.index(n) for n in names]
        out.append(RunResult(r.spec, list(names), r.t_s, r.truth_s[:, idx], r.moving,
                             r.stationary, {m: v[:, idx] for m, v in r.estimates.items()},
                             {m: v[:, idx] for m, v in r.levels.items()},
                             {m: v[:, idx] for m, v in r.responses.items()}, r.rejected,
                             r.seconds, tuple(n for n in r.no_flow if n in names)))
    return out


def compare_calibrations(results: Sequence[RunResult], values: Mapping[str, Any],
                         candidates: Mapping[str, Mapping[str, LogisticCalibration | None]],
                         *, subsets: Mapping[str, Sequence[str]] | None = None,
                         method: str = "tti") -> dict[str, Any]:
    """Per-frame accuracy of each candidate calibration (label -> field -> curve) on the
    same recorded runs (:func:`reestimate`): for each candidate and each subset of fields
    (``subsets``: label -> names; default ``{"all": every field}``) the metrics of
    :func:`~.metrics.summarise` without the per-run and event lists. ``method``: whose recorded
    responses the curves map (``tti`` or ``dis``)."""
    warning_s = float(values["level_warning_s"])
    names = list(results[0].receptive_fields)
    subsets = dict(subsets or {"all": names})
    out: dict[str, Any] = {}
    for label, cals in candidates.items():
        redone = reestimate(results, values, cals, method=method)
        out[label] = {}
        for sub, fields in subsets.items():
            block = summarise(restrict(redone, fields), method, warning_s=warning_s,
                              ceiling=False)
            out[label][sub] = {k: v for k, v in block.items() if k not in ("runs", "events")}
    return out

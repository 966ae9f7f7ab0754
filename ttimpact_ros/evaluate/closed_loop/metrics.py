"""Scoring closed-loop runs (:mod:`.runs`): events, tallies, each method's summary, the
issue's goals, and the report of ``ttimpact accuracy`` (:func:`measure`).

Metrics (per method; overall, per world, per receptive field and per run)
-------------------------------------------------------------------------
Frame counts are over (frame, receptive field) pairs. ``W`` is ``level_warning_s``. The
totals over fields (overall, per world, per run) leave out the fields within
``min_flow_angle_deg`` of the heading or the tail, which report no estimate by design; they
keep their own per-field block.

* ``within_25pct``: of the frames with truth in [1, 6] s, the share whose estimate is finite
  and within +/-25 % of the truth (NaN or +inf there is a miss).
* ``false_alarm_rate``: of the frames with truth > 2 W (still frames included: truth +inf),
  the share whose estimate is <= W (NaN is not an alarm).
* ``stationary_clear_rate``: of the still frames before the drive after the processor's
  warm-up (``warmup_s <= t < still_s``), the share where every receptive field's level is
  CLEAR ("all fields together"; per receptive field: that field's level). Each method's
  level follows its estimate with the processor's thresholds.
* ``detection_latency_s``: an *event* is a stretch of frames where a field's truth is <= W
  (entered from above W or at the drive's start). It is detected at the first frame from its
  start until ``grace_s`` (0.5 s) after its last frame whose estimate is <= W; the latency is
  that frame's time minus the event's first frame's (0 when the estimate already alarms
  there). ``detection_latency_s`` is the median over detected events; an event whose window
  outlasts the recording without a detection is *censored* (neither detected nor missed).
  ``detection_rate`` = detected / (detected + missed).
* diagnostics: ``median_relative_error`` (signed median of ``(estimate - truth) / truth``
  over the [1, 6] s frames with a finite estimate), ``band_no_estimate`` (share of those
  frames with NaN or +inf), ``counts``; ``within_25pct_ceiling`` (overall and per field:
  the largest share of the [1, 6] s frames that *any* decreasing curve of the field's
  recorded response, fitted with hindsight on these frames, puts within 25 % -- an upper
  bound on what a calibration of that response can reach, :mod:`.ceiling`) and
  ``within_25pct_constant`` (the same for one constant value per field: what an estimate
  that ignores the camera scores on these runs' truths).

The issue's goals (:data:`GOALS`) are checked for every method (``goals``: value, threshold,
``pass``); ``null`` in the JSON is a metric with no qualifying frames (or a NaN).
"""
from __future__ import annotations

import math
import os
import statistics as pystats
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing.estimation import LEVEL_CLEAR
from ttimpact_ros.processing.gyro import GYRO_PARAMETERS
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.processing.readouts import calibration_for, readout_class
from ttimpact_ros.sim.imu import GyroSpec

from ..dis import DisSettings
from .ceiling import ceiling_counts
from .dis_reference import default_dis_calibration_path, load_dis_calibration
from .runs import RUN_METHODS, RunResult, RunSpec, run_closed_loop

__all__ = ["BAND_S", "GOALS", "GRACE_S", "METRIC_KEYS", "TOLERANCE", "Event", "Tally",
           "detection_events", "goal_checks", "measure", "series_tally", "summarise"]

#: Ground-truth band (s) of ``within_25pct`` and its tolerance (relative).
BAND_S: tuple[float, float] = (1.0, 6.0)
TOLERANCE: float = 0.25
#: Seconds after an event's last frame within which a detection still counts.
GRACE_S: float = 0.5
#: The issue's goals: metric -> (comparison, threshold).
GOALS: dict[str, tuple[str, float]] = {
    "within_25pct": (">=", 0.8),
    "false_alarm_rate": ("<=", 0.01),
    "stationary_clear_rate": (">=", 0.99),
}
#: The metrics every method reports (also the top-level keys of the report).
METRIC_KEYS: tuple[str, ...] = ("within_25pct", "false_alarm_rate", "stationary_clear_rate",
                                "detection_latency_s")


@dataclass
class Event:
    """One approach: a stretch where a field's truth is <= the warning level."""

    start_s: float
    end_s: float
    min_truth_s: float
    status: str                     # "detected", "missed" or "censored"
    latency_s: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"start_s": self.start_s, "end_s": self.end_s, "min_truth_s": self.min_truth_s,
                "status": self.status, "latency_s": self.latency_s}


def detection_events(t_s: np.ndarray, truth_s: np.ndarray, estimate_s: np.ndarray, *,
                     warning_s: float, grace_s: float = GRACE_S) -> list[Event]:
    """The approach events of one field's series and their detection (module docstring).

    Parameters
    ----------
    t_s, truth_s, estimate_s : array_like, shape (N,)
        Frame times (increasing), ground truth and estimates (s).
    warning_s : float
        The warning level ``W``: an event is truth <= W, a detection estimate <= W.
    grace_s : float
        How long after an event's last frame a detection still counts.
    """
    t = np.asarray(t_s, float)
    tr = np.asarray(truth_s, float)
    es = np.asarray(estimate_s, float)
    low = tr <= warning_s
    with np.errstate(invalid="ignore"):
        alarm = es <= warning_s               # NaN compares False: no alarm
    events: list[Event] = []
    k, n = 0, t.size
    while k < n:
        if not low[k]:
            k += 1
            continue
        a = k
        while k < n and low[k]:
            k += 1
        b = k - 1                                   # last frame of the event
        close = t[b] + grace_s
        window = np.flatnonzero(alarm[a:] & (t[a:] <= close + 1e-9))
        if window.size:
            j = a + int(window[0])
            events.append(Event(float(t[a]), float(t[b]), float(tr[a:b + 1].min()),
                                "detected", float(t[j] - t[a])))
        else:
            status = "censored" if t[-1] < close - 1e-9 else "missed"
            events.append(Event(float(t[a]), float(t[b]), float(tr[a:b + 1].min()), status))
    return events


@dataclass
class Tally:
    """Counts behind the metrics; tallies add up (runs, worlds, receptive fields)."""

    frames: int = 0
    band: int = 0
    band_within: int = 0
    band_no_estimate: int = 0
    far: int = 0
    far_alarm: int = 0
    stationary: int = 0
    stationary_clear: int = 0
    detected: int = 0
    missed: int = 0
    censored: int = 0
    latencies_s: list[float] = field(default_factory=list)
    relative_errors: list[float] = field(default_factory=list)

    def __add__(self, other: "Tally") -> "Tally":
        out = Tally()
        for f in ("frames", "band", "band_within", "band_no_estimate", "far", "far_alarm",
                  "stationary", "stationary_clear", "detected", "missed", "censored"):
            setattr(out, f, getattr(self, f) + getattr(other, f))
        out.latencies_s = self.latencies_s + other.latencies_s
        out.relative_errors = self.relative_errors + other.relative_errors
        return out

    @property
    def events(self) -> int:
        return self.detected + self.missed + self.censored

    def metrics(self) -> dict[str, Any]:
        """The metric block (rates NaN where nothing qualifies)."""
        def rate(num: int, den: int) -> float:
            return num / den if den else math.nan

        return {
            "within_25pct": rate(self.band_within, self.band),
            "false_alarm_rate": rate(self.far_alarm, self.far),
            "stationary_clear_rate": rate(self.stationary_clear, self.stationary),
            "detection_latency_s": (float(pystats.median(self.latencies_s))
                                    if self.latencies_s else math.nan),
            "detection_rate": rate(self.detected, self.detected + self.missed),
            "median_relative_error": (float(np.median(self.relative_errors))
                                      if self.relative_errors else math.nan),
            "band_no_estimate": rate(self.band_no_estimate, self.band),
            "counts": {
                "frames": self.frames, "frames_truth_1_6": self.band,
                "frames_within_25pct": self.band_within,
                "frames_truth_above_2w": self.far, "false_alarms": self.far_alarm,
                "stationary_frames": self.stationary,
                "stationary_clear": self.stationary_clear, "events": self.events,
                "detected": self.detected, "missed": self.missed, "censored": self.censored,
            },
        }


def series_tally(t_s: np.ndarray, truth_s: np.ndarray, estimate_s: np.ndarray,
                 level: np.ndarray, stationary: np.ndarray, *, warning_s: float,
                 band_s: tuple[float, float] = BAND_S, tolerance: float = TOLERANCE,
                 grace_s: float = GRACE_S, events_out: list[Event] | None = None) -> Tally:
    """The tally of one receptive field's series, all ``(N,)`` arrays: frame times, truth,
    estimates (s), levels and the stationary mask (module docstring for the definitions);
    ``events_out`` receives the series' approach events."""
    tr = np.asarray(truth_s, float)
    es = np.asarray(estimate_s, float)
    st = np.asarray(stationary, bool)
    lv = np.asarray(level)
    out = Tally(frames=int(tr.size))
    band = (tr >= band_s[0]) & (tr <= band_s[1])
    finite = np.isfinite(es)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = (es - tr) / tr
    ok = band & finite & (np.abs(rel) <= tolerance)
    out.band, out.band_within = int(band.sum()), int(ok.sum())
    out.band_no_estimate = int((band & ~finite).sum())
    out.relative_errors = rel[band & finite].tolist()
    far = tr > 2.0 * warning_s
    with np.errstate(invalid="ignore"):
        alarm = es <= warning_s
    out.far, out.far_alarm = int(far.sum()), int((far & alarm).sum())
    clear = lv == LEVEL_CLEAR
    out.stationary, out.stationary_clear = int(st.sum()), int((st & clear).sum())
    events = detection_events(t_s, tr, es, warning_s=warning_s, grace_s=grace_s)
    for ev in events:
        setattr(out, ev.status, getattr(out, ev.status) + 1)
        if ev.latency_s is not None:
            out.latencies_s.append(ev.latency_s)
    if events_out is not None:
        events_out.extend(events)
    return out


def _run_tallies(r: RunResult, method: str, warning_s: float, grace_s: float
                 ) -> tuple[list[Tally], Tally, list[dict[str, Any]]]:
    """Per-field tallies, the run's all-fields tally and its events, for one method."""
    per_rf, events = [], []
    for j, name in enumerate(r.receptive_fields):
        found: list[Event] = []
        per_rf.append(series_tally(r.t_s, r.truth_s[:, j], r.estimates[method][:, j],
                                   r.levels[method][:, j], r.stationary,
                                   warning_s=warning_s, grace_s=grace_s, events_out=found))
        events += [{"run": r.spec.name, "receptive_field": name, **ev.to_dict()}
                   for ev in found]
    # the totals leave out the heading/tail fields, which report nothing by design
    counted = [j for j, n in enumerate(r.receptive_fields) if n not in r.no_flow] or \
        list(range(len(r.receptive_fields)))
    total = sum((per_rf[j] for j in counted[1:]), per_rf[counted[0]])
    # all fields together: a still frame counts as clear only when every field is CLEAR
    clear_all = (r.levels[method][:, counted] == LEVEL_CLEAR).all(axis=1)
    total.stationary = int(r.stationary.sum())
    total.stationary_clear = int((r.stationary & clear_all).sum())
    return per_rf, total, events


def goal_checks(metrics: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each goal of :data:`GOALS`: ``value``, ``goal`` (e.g. ``">= 0.8"``), ``pass``
    (False when the value is NaN: nothing measured is not a pass)."""
    out = {}
    for key, (op, thr) in GOALS.items():
        v = float(metrics[key])
        ok = (v >= thr) if op == ">=" else (v <= thr)
        out[key] = {"value": v, "goal": f"{op} {thr:g}", "threshold": thr,
                    "pass": bool(ok and not math.isnan(v))}
    return out


def _ceilings(results: Sequence[RunResult], method: str) -> dict[str, tuple[int, int, int]]:
    """Receptive field -> ``(ceiling, constant, band)`` frame counts over all ``results``
    (:mod:`.ceiling`): the most [1, 6] s frames one decreasing curve of the field's recorded
    response puts within 25 % of the truth, the most one constant value does, and the band's
    frames."""
    out = {}
    for j, name in enumerate(results[0].receptive_fields):
        tr = np.concatenate([r.truth_s[:, j] for r in results])
        rs = np.concatenate([r.responses[method][:, j] for r in results])
        best, band = ceiling_counts(tr, rs, band_s=BAND_S, tolerance=TOLERANCE)
        const, _ = ceiling_counts(tr, np.zeros_like(rs), band_s=BAND_S, tolerance=TOLERANCE)
        out[name] = (best, const, band)
    return out


def summarise(results: Sequence[RunResult], method: str, *, warning_s: float,
              grace_s: float = GRACE_S, ceiling: bool = True) -> dict[str, Any]:
    """One method's block: the metrics overall, ``goals``, ``worlds``, ``receptive_fields``,
    ``runs`` and ``events``; with ``ceiling`` also ``within_25pct_ceiling`` and
    ``within_25pct_constant`` overall and per field (:func:`_ceilings`; the overall ones
    over the fields the totals count)."""
    overall: Tally | None = None
    worlds: dict[str, Tally] = {}
    fields: dict[str, Tally] = {}
    runs: dict[str, dict[str, Any]] = {}
    events: list[dict[str, Any]] = []
    for r in results:
        per_rf, total, ev = _run_tallies(r, method, warning_s, grace_s)
        events += ev
        overall = total if overall is None else overall + total
        worlds[r.spec.world] = worlds[r.spec.world] + total if r.spec.world in worlds \
            else total
        for name, t in zip(r.receptive_fields, per_rf):
            fields[name] = fields[name] + t if name in fields else t
        runs[r.spec.name] = total.metrics()
    if overall is None:
        raise ValueError("no runs to summarise")
    out = overall.metrics()
    out["goals"] = goal_checks(out)
    out["worlds"] = {w: t.metrics() for w, t in worlds.items()}
    out["receptive_fields"] = {n: t.metrics() for n, t in fields.items()}
    if ceiling:
        counts = _ceilings(results, method)
        counted = [n for n in counts if n not in results[0].no_flow] or list(counts)
        for key, i in (("within_25pct_ceiling", 0), ("within_25pct_constant", 1)):
            band = sum(counts[n][2] for n in counted)
            out[key] = sum(counts[n][i] for n in counted) / band if band else math.nan
            for n, c in counts.items():
                out["receptive_fields"][n][key] = c[i] / c[2] if c[2] else math.nan
    out["runs"] = runs
    out["events"] = events
    return out


def measure(runs: Sequence[RunSpec], *, overrides: Mapping[str, Any] | None = None,
            algorithm: int | None = None, methods: Sequence[str] = RUN_METHODS,
            dis_calibration: str | os.PathLike[str] | None = None,
            dis_preset: str = "medium", fps: float = 100.0, grace_s: float = GRACE_S,
            progress: Callable[[int], Any] | None = None,
            log: Callable[[str], Any] | None = None,
            keep: list[RunResult] | None = None, derotate: bool = False,
            gyro: GyroSpec | None = None) -> dict[str, Any]:
    """Run every run through every method and report (the JSON of ``ttimpact accuracy``).

    Parameters
    ----------
    runs : sequence of RunSpec
    overrides : mapping, optional
        Processor parameters over its defaults (as ``--params-file`` / ``-p``).
    algorithm : int, optional
        The paper's algorithm (default: the overrides', else 4).
    methods : sequence of {"tti", "dis"}
    dis_calibration : path, optional
        DIS calibration file (default
        :func:`~.dis_reference.default_dis_calibration_path`).
    dis_preset, fps, grace_s :
        See :func:`~.runs.run_closed_loop` and :func:`detection_events`.
    progress, log : callable, optional
        Frames done; one line per finished run.
    keep : list, optional
        Receives the :class:`~.runs.RunResult` of every run (per-frame series, e.g. for a CSV).
    derotate, gyro :
        Rotation compensation for both methods, with the exact heading or (``gyro``) this
        simulated gyro's (:func:`~.runs.run_closed_loop`).

    Returns
    -------
    dict
        Layout in docs/accuracy.md: the four metrics of the primary method (``tti`` when
        measured) and its ``goals`` at the top level, ``primary_method``, ``methods``
        (``{"tti": {...}, "dis": {...}}``, each with the same keys), ``settings``, ``runs``,
        ``seconds``, ``frames``.
    """
    t0 = time.perf_counter()
    methods = list(dict.fromkeys(methods))
    if not methods or set(methods) - set(RUN_METHODS):
        raise ValueError(f"methods must be a non-empty subset of {', '.join(RUN_METHODS)}, "
                         f"got {methods}")
    dis_flow = DisSettings(dis_preset)          # checks the preset; the file's, if measured
    if not runs:
        raise ValueError("no runs")
    values = processor_values(overrides, algorithm=algorithm)
    warning_s = float(values["level_warning_s"])
    dis_cals: dict[str, LogisticCalibration] | None = None
    dis_path = None
    if "dis" in methods:
        dis_path = Path(dis_calibration) if dis_calibration else default_dis_calibration_path()
        dis_cals, dis_flow = load_dis_calibration(dis_path, dis_preset)
    results = _drive(runs, values, log, methods=methods, dis_calibrations=dis_cals,
                     dis_preset=dis_preset, fps=fps, progress=progress, dis_flow=dis_flow,
                     derotate=derotate, gyro=gyro)
    if keep is not None:
        keep.extend(results)
    blocks = {m: summarise(results, m, warning_s=warning_s, grace_s=grace_s) for m in methods}
    primary = "tti" if "tti" in blocks else methods[0]
    settings = _settings(values, overrides, runs, results, methods=methods, fps=fps,
                         grace_s=grace_s, derotate=derotate, gyro=gyro)
    if dis_cals is not None:
        settings["dis"] = {"preset": dis_preset, "calibration_file": str(dis_path),
                           "flow": dis_flow.to_dict(),
                           "uncalibrated": [n for n in results[0].receptive_fields
                                            if n not in dis_cals]}
    report: dict[str, Any] = {k: blocks[primary][k] for k in METRIC_KEYS}
    report.update(primary_method=primary, goals=blocks[primary]["goals"], methods=blocks,
                  settings=settings,
                  runs=[_run_entry(r) for r in results],
                  frames=int(sum(r.t_s.size for r in results)),
                  seconds=time.perf_counter() - t0)
    return report


def _run_entry(r: RunResult) -> dict[str, Any]:
    """A run's entry in the report's ``runs``."""
    return {**r.spec.to_dict(), "frames": int(r.t_s.size), "rejected": r.rejected,
            "seconds": r.seconds, **({"gyro": r.gyro} if r.gyro is not None else {})}


def _drive(runs: Sequence[RunSpec], values: Mapping[str, Any],
           log: Callable[[str], Any] | None, **kw: Any) -> list[RunResult]:
    """Every run through :func:`~.runs.run_closed_loop` (``kw``), one ``log`` line each."""
    results: list[RunResult] = []
    for spec in runs:
        r = run_closed_loop(spec, values, **kw)
        results.append(r)
        if log is not None:
            log(f"{spec.name}: {r.t_s.size} frames in {r.seconds:.1f} s"
                + (f" ({r.rejected} rejected)" if r.rejected else ""))
    return results


def _settings(values: Mapping[str, Any], overrides: Mapping[str, Any] | None,
              runs: Sequence[RunSpec], results: Sequence[RunResult], *,
              methods: Sequence[str], fps: float, grace_s: float, derotate: bool,
              gyro: GyroSpec | None = None) -> dict[str, Any]:
    """The report's ``settings`` (but the DIS block): what the processor ran with, the
    calibration it resolved, and the runs' and metrics' settings."""
    no_flow = list(results[0].no_flow)
    # the processor's own statement: the fields it reads from the geometry need no curve
    choice = calibration_for(values, parse_receptive_fields(values["receptive_fields"]))
    return {
        "algorithm": int(values["algorithm"]),
        "receptive_fields": list(values["receptive_fields"]),
        "readout": values["readout"],
        # the readout's own parameters (none: null, as the JSONs written before)
        "interpolation": {k: values[k] for k in readout_class(values["readout"]).keys} or None,
        "calibration_file": values["calibration_file"],
        "calibration": {"source": choice.source, "path": choice.path or None,
                        "uncalibrated": choice.uncalibrated, "describe": choice.describe()},
        "min_flow_angle_deg": values["min_flow_angle_deg"], "no_flow_receptive_fields": no_flow,
        "calibration_parameters": None if choice.source != "parameters" else {
            k: values[f"calibration.{k}"] for k in ("A", "K", "B", "C", "Q", "V")},
        "calibration_max_tti_s": values["calibration.max_tti_s"],
        "level_alert_s": values["level_alert_s"],
        "level_warning_s": float(values["level_warning_s"]),
        "level_monitor_s": values["level_monitor_s"], "warmup_s": values["warmup_s"],
        "overrides": dict(overrides or {}),
        "fps": fps, "sensor_noise": True, "derotate": bool(derotate),
        "rotation": "none" if not derotate else "gyro" if gyro is not None else "heading",
        **({"gyro": {**gyro.to_dict(), **{k: values[k] for k in GYRO_PARAMETERS}}}
           if derotate and gyro is not None else {}),
        "speed_mm_s": sorted({r.speed_mm_s for r in runs}),
        "seeds": sorted({r.seed for r in runs}),
        "worlds": list(dict.fromkeys(r.world for r in runs)),
        "band_s": list(BAND_S), "tolerance": TOLERANCE, "grace_s": grace_s,
        "methods": list(methods),
        "truth": "L / v: horizontal range at the camera's height along each receptive "
                 "field's azimuth over the speed (eq. 15); +inf while still",
    }

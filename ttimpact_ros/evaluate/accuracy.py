"""Per-frame accuracy in closed loop: the processor's seconds against ground truth, frame by
frame, while a simulated robot drives (issue 11, item 4; ``ttimpact accuracy``).

::

    from ttimpact_ros.evaluate import accuracy
    runs = accuracy.default_runs(quick=True)
    report = accuracy.measure(runs, overrides={"calibration_file": "config/..."})
    report["within_25pct"], report["methods"]["dis"]["worlds"]["corridor"]

What runs
---------
Each run (:class:`RunSpec`) is a world and a trajectory that stands still for ``still_s``,
drives for ``drive_s`` and stands still for ``end_still_s``
(:class:`ttimpact_ros.sim.motion.StartStop`): the posts world of the live demo
(:func:`~ttimpact_ros.sim.worlds.posts_world`, one layout per seed, its loop), the corridor
(:func:`~ttimpact_ros.sim.worlds.corridor_world`) and the hall
(:func:`~ttimpact_ros.sim.worlds.hall_world`). Frame ``k`` is captured at ``t = k / fps`` by
:class:`ttimpact_ros.sim.SimCamera` (36 x 180 mono16 with 12 significant bits, shot and read
noise on, noise seed = the run's seed) and fed with stamp ``t`` to a
:class:`ttimpact_ros.processing.FrameProcessor` built from
:func:`~ttimpact_ros.processing.processor_values` ``(overrides, algorithm=...)``: the
processor's own defaults (calibration, levels, receptive fields, warm-up) apply unless
overridden -- exactly what the live node would report for these frames.

Methods
-------
* ``tti``: the processor's ``time_to_impact_s`` and ``level`` per receptive field.
* ``dis``: the conventional-vision reference (:mod:`.dis`): OpenCV DIS optical flow in
  each receptive field's window of the same native frames (:class:`.DisFlow`), turned into
  seconds by a DIS calibration file through the same
  :class:`ttimpact_ros.processing.estimation.Estimator` rules (NaN / +inf, ``max_tti_s``,
  levels) with the processor's ``calibration.max_tti_s``, level thresholds and warm-up. The
  file says how the flow is computed (``metadata.dis_flow``, :class:`.DisSettings`). The
  default, ``config/calibration_dis_ring.yaml``, is fitted by the procedure the processor's
  own calibration comes from (``ttimpact calibrate --closed-loop --method dis`` on the same
  drives, the looming field by ``scripts/fit_looming_calibration.py --method dis``): the
  signed flow along forward translation's direction over 10 frames, the panorama wrapped.
  ``config/calibration_dis.yaml`` is the original reference, the per-frame flow magnitude
  fitted on the paper grid's target peaks (:func:`fit_dis_calibration`), noise-bound in
  closed loop. A receptive field the DIS file does not name is uncalibrated (NaN, UNKNOWN),
  as the processor treats a field its calibration file does not name.

Ground truth
------------
``truth = L / v`` (eq. 15) per receptive field and frame: ``L`` the horizontal range from the
optical centre, at the camera's height, to the first surface in the field's azimuth (its
elevation is ignored: the paper's L is taken at the horizon), ``v`` the trajectory's speed
(:func:`ttimpact_ros.sim.simulation.perpendicular_tti` with ``side_deg`` = the field's
azimuth). For a field at the perpendicular (the paper's LEFT) this is the paper's "time to
impact": the time to travel the target's perpendicular distance at the current speed, not a
time to collision; for a field straight ahead it is the time to collision. ``+inf`` while
the robot stands still.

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
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import cv2
import numpy as np

from ttimpact_ros.core.calibration import (LogisticCalibration, fit_logistic,
                                           load_calibration_file)
from ttimpact_ros.core.config_files import REPO_CONFIG_DIR, find_config
from ttimpact_ros.core.derotation import YawSteps
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.receptive_field import (BaseReceptiveField, paper_receptive_field,
                                              parse_receptive_fields)
from ttimpact_ros.processing.estimation import (LEVEL_CLEAR, LEVEL_UNKNOWN, Estimator,
                                                field_in_flow_gap, resolve_calibration)
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.processing.readouts import EnergyReadout, readout_class
from ttimpact_ros.sim.motion import StartStop, Trajectory
from ttimpact_ros.sim.scene import Scene
from ttimpact_ros.sim.simulation import SimCamera, perpendicular_tti
from ttimpact_ros.sim.worlds import (CORRIDOR, corridor_trajectory, corridor_world,
                                     hall_trajectory, hall_world, posts_trajectory, posts_world)

from .ceiling import ceiling_counts
from .dis import DisFlow, DisSettings, dis_settings_of

__all__ = [
    "BAND_S", "DEFAULT_SEEDS", "DIS_CALIBRATION_NAME", "GOALS", "GRACE_S", "METHODS",
    "METRIC_KEYS", "TOLERANCE", "WORLDS", "Event", "RunResult", "RunSpec", "Tally",
    "default_dis_calibration_path", "default_runs", "detection_events", "fit_dis_calibration",
    "frame_rows", "goal_checks", "json_safe", "load_dis_calibration", "measure",
    "run_closed_loop", "series_tally",
    "summarise",
]

#: Methods measured: the processor itself and the DIS optical-flow reference.
METHODS: tuple[str, ...] = ("tti", "dis")
#: Ground-truth band (s) of ``within_25pct`` and its tolerance (relative).
BAND_S: tuple[float, float] = (1.0, 6.0)
TOLERANCE: float = 0.25
#: Seconds after an event's last frame within which a detection still counts.
GRACE_S: float = 0.5
#: Posts layouts (and noise seeds) of the default run.
DEFAULT_SEEDS: tuple[int, ...] = (0, 1, 2)
#: The issue's goals: metric -> (comparison, threshold).
GOALS: dict[str, tuple[str, float]] = {
    "within_25pct": (">=", 0.8),
    "false_alarm_rate": ("<=", 0.01),
    "stationary_clear_rate": (">=", 0.99),
}
#: The metrics every method reports (also the top-level keys of the report).
METRIC_KEYS: tuple[str, ...] = ("within_25pct", "false_alarm_rate", "stationary_clear_rate",
                                "detection_latency_s")

#: File name of the shipped DIS calibration (``config/``): the closed-loop fit of the ring
#: and the looming field, the procedure the processor's own calibration was made with
#: (``ttimpact calibrate --closed-loop --method dis``; ``config/calibration_dis.yaml`` is the
#: paper-grid fit of the per-frame flow magnitude, ``--fit-dis-calibration``).
DIS_CALIBRATION_NAME = "calibration_dis_ring.yaml"


def default_dis_calibration_path() -> Path:
    """The shipped ``calibration_dis_ring.yaml``
    (:func:`~ttimpact_ros.core.config_files.find_config`: the source tree's ``config/``
    first, then the ament share directories); the source tree's path when none is found (so
    the error names it)."""
    return find_config(DIS_CALIBRATION_NAME) or REPO_CONFIG_DIR / DIS_CALIBRATION_NAME


def load_dis_calibration(path: str | os.PathLike[str], preset: str = "medium"
                         ) -> tuple[dict[str, LogisticCalibration], DisSettings]:
    """A DIS calibration file's curves and the DIS settings it was fitted for
    (:func:`~.dis.dis_settings_of`). ``preset`` is the caller's: a file fitted with another
    preset is an error (its curves map another flow)."""
    cals, meta = load_calibration_file(path)
    flow = dis_settings_of(meta)
    if flow.preset != preset:
        raise ValueError(f"{path} was fitted for DIS preset {flow.preset!r}, not {preset!r}")
    return cals, flow


# ============================================================================ the runs
def _posts(spec: "RunSpec") -> tuple[Scene, Trajectory]:
    return posts_world(spec.seed), StartStop(posts_trajectory(spec.speed_mm_s), spec.still_s,
                                             spec.drive_s, spec.end_still_s)


def _corridor(spec: "RunSpec") -> tuple[Scene, Trajectory]:
    # The corridor's line is finite: a faster or longer drive is cut to the line.
    line_s = math.hypot(CORRIDOR["sweep_mm"], CORRIDOR["drift_mm"]) / spec.speed_mm_s
    return corridor_world(), corridor_trajectory(
        spec.speed_mm_s, still_s=spec.still_s, drive_s=min(spec.drive_s, line_s),
        end_still_s=spec.end_still_s)


def _hall(spec: "RunSpec") -> tuple[Scene, Trajectory]:
    return hall_world(), hall_trajectory(spec.speed_mm_s, still_s=spec.still_s,
                                         drive_s=spec.drive_s, end_still_s=spec.end_still_s)


#: World name -> (scene, trajectory) of a run (a new world is one function and one entry).
WORLDS: dict[str, Callable[["RunSpec"], tuple[Scene, Trajectory]]] = {
    "posts": _posts, "corridor": _corridor, "hall": _hall,
}


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: a world, its trajectory's timing and speed, a seed.

    ``seed`` is the posts world's layout and every run's sensor-noise seed.
    """

    world: str
    seed: int = 0
    speed_mm_s: float = 250.0
    still_s: float = 5.0
    drive_s: float = 30.0
    end_still_s: float = 2.0

    def __post_init__(self) -> None:
        if self.world not in WORLDS:
            raise ValueError(f"unknown world {self.world!r} (known: {', '.join(WORLDS)})")
        if not (self.speed_mm_s > 0 and math.isfinite(self.speed_mm_s)):
            raise ValueError(f"speed must be > 0 mm/s, got {self.speed_mm_s}")

    @property
    def name(self) -> str:
        return f"posts-s{self.seed}" if self.world == "posts" else self.world

    def build(self) -> tuple[Scene, Trajectory]:
        """The scene and the (still, drive, still) trajectory."""
        return WORLDS[self.world](self)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "world": self.world, "seed": self.seed,
                "speed_mm_s": self.speed_mm_s, "still_s": self.still_s,
                "drive_s": self.drive_s, "end_still_s": self.end_still_s}


def default_runs(*, quick: bool = False, seeds: Sequence[int] = DEFAULT_SEEDS,
                 speed_mm_s: float = 250.0, worlds: Sequence[str] | None = None
                 ) -> list[RunSpec]:
    """The runs of ``ttimpact accuracy``.

    Default: the posts world for each seed, the corridor and the hall (noise seed: the first
    seed), each 5 s still, 30 s driving, 2 s still. ``quick``: one posts run (the first seed)
    and one corridor run, 3 s still, 4 s driving, 1 s still. ``worlds`` keeps only those.
    """
    seeds = [int(s) for s in seeds] or [0]
    if quick:
        timing = {"still_s": 3.0, "drive_s": 4.0, "end_still_s": 1.0}
        runs = [RunSpec("posts", seeds[0], speed_mm_s, **timing),
                RunSpec("corridor", seeds[0], speed_mm_s, **timing)]
    else:
        runs = [RunSpec("posts", s, speed_mm_s) for s in seeds]
        runs += [RunSpec("corridor", seeds[0], speed_mm_s), RunSpec("hall", seeds[0],
                                                                    speed_mm_s)]
    if worlds is not None:
        unknown = sorted(set(worlds) - set(WORLDS))
        if unknown:
            raise ValueError(f"unknown world(s) {unknown} (known: {', '.join(WORLDS)})")
        runs = [r for r in runs if r.world in worlds]
    return runs


# ============================================================================ one run
@dataclass
class RunResult:
    """Per-frame series of one run: ``(N,)`` time and masks, ``(N, n_rf)`` per field.

    ``estimates[method]`` seconds (NaN / +inf as reported), ``levels[method]`` the level,
    ``responses[method]`` the motion energy (``tti``) or DIS flow (``dis``); ``stationary``
    the still frames after warm-up before the drive; ``moving`` the driving frames.
    """

    spec: RunSpec
    receptive_fields: list[str]
    t_s: np.ndarray
    truth_s: np.ndarray
    moving: np.ndarray
    stationary: np.ndarray
    estimates: dict[str, np.ndarray]
    levels: dict[str, np.ndarray]
    responses: dict[str, np.ndarray]
    rejected: int = 0
    seconds: float = 0.0
    #: fields at the heading or the tail (processor parameter ``min_flow_angle_deg``): they
    #: never report an estimate, by design, so the totals over fields leave them out
    no_flow: tuple[str, ...] = ()


def _dis_estimators(values: Mapping[str, Any], names: Sequence[str],
                    calibrations: Mapping[str, LogisticCalibration]) -> dict[str, Estimator]:
    """One estimator per receptive field from the DIS calibrations, with the processor's
    range limit, levels and warm-up; a field the file does not name is uncalibrated (its
    estimates NaN), the processor's rule for its own calibration file."""
    return {n: Estimator(calibrations.get(n), max_tti_s=values["calibration.max_tti_s"],
                         level_alert_s=values["level_alert_s"],
                         level_warning_s=values["level_warning_s"],
                         level_monitor_s=values["level_monitor_s"],
                         warmup_s=values["warmup_s"])
            for n in names}


def run_closed_loop(spec: RunSpec, values: Mapping[str, Any], *,
                    methods: Sequence[str] = METHODS,
                    dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                    dis_preset: str = "medium", fps: float = 100.0,
                    progress: Callable[[int], Any] | None = None,
                    dis_flow: DisSettings | None = None, derotate: bool = False) -> RunResult:
    """Drive one run frame by frame through the processor (and DIS); module docstring.

    Parameters
    ----------
    spec : RunSpec
    values : mapping
        Complete processor parameters (:func:`~ttimpact_ros.processing.processor_values`).
    methods : sequence of {"tti", "dis"}
    dis_calibrations : mapping, optional
        Receptive-field name -> DIS calibration (needed for ``"dis"``).
    dis_preset : str
        DIS preset (:data:`~.dis.DIS_PRESETS`).
    dis_flow : DisSettings, optional
        The DIS reference's settings (gap, readout, wrap; :class:`~.dis.DisSettings`);
        default the original per-frame magnitude with ``dis_preset``.
    fps : float
        Frame rate: frame ``k`` is captured and stamped at ``k / fps``.
    progress : callable, optional
        Called with the number of frames done since the last call.
    derotate : bool
        Give both methods the camera's heading with every frame, as a gyro or the odometry
        would (here exact): ``tti`` through the processor's yaw input (what its
        ``yaw_compensation`` does with ``/odom``; :mod:`ttimpact_ros.core.derotation`), ``dis``
        by subtracting the heading change's image shift from its horizontal flow (as
        ``ttimpact avoid --derotate``). Without it a turn's own flow is read as (or against)
        an approach.
    """
    t0 = time.perf_counter()
    methods = list(methods)
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise ValueError(f"methods must be a non-empty subset of {METHODS}, got {methods}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be > 0, got {fps}")
    scene, traj = spec.build()
    cam = SimCamera(scene, seed=spec.seed)      # the default sensor: shot and read noise on
    proc = FrameProcessor(values)
    rfs: list[BaseReceptiveField] = list(proc.receptive_fields)
    names = [rf.name for rf in rfs]
    n = int(round(traj.duration_s * fps))
    shape = (n, len(rfs))
    t = np.arange(n) / fps
    truth = np.empty(shape)
    est = {m: np.full(shape, np.nan) for m in methods}
    lev = {m: np.full(shape, LEVEL_UNKNOWN, np.int8) for m in methods}
    resp = {m: np.full(shape, np.nan) for m in methods}
    dis = dis_est = None
    if "dis" in methods:
        if dis_calibrations is None:
            raise ValueError("the 'dis' method needs dis_calibrations")
        dis = DisFlow(dis_flow if dis_flow is not None else DisSettings(dis_preset))
        dis_est = _dis_estimators(values, names, dis_calibrations)
        scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
    height = float(getattr(cam.camera, "height_mm", 350.0))
    rejected = 0
    old_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)        # DIS on one thread: deterministic, and lean on shared CPUs
    try:
        yaw_steps = YawSteps()
        for k in range(n):
            tk = float(t[k])
            pose = traj.pose(tk)
            raw = cam.capture(pose, tk, k)
            yaw = float(pose.heading_rad) if derotate else None
            for j, rf in enumerate(rfs):
                truth[k, j] = perpendicular_tti(scene, traj, tk, side_deg=rf.azimuth_deg,
                                                height_mm=height)
            if "tti" in est:
                try:
                    res = proc.process(tk, raw, yaw_rad=yaw)
                except FrameRejected:      # counted; the frame's estimates stay NaN/UNKNOWN
                    rejected += 1
                else:
                    for j, e in enumerate(res.estimates):
                        est["tti"][k, j] = e["time_to_impact_s"]
                        lev["tti"][k, j] = e["level"]
                        resp["tti"][k, j] = e["motion_energy"]
            if dis is not None and dis_est is not None:
                shift = 0.0 if yaw is None else yaw_steps.step(yaw, raw.shape[-1])
                mag = dis.step(raw, scale=scale, shift_cols=shift)
                for j, rf in enumerate(rfs):
                    flow = float(rf.mean(mag))
                    e = dis_est[rf.name](flow, tk)
                    est["dis"][k, j], lev["dis"][k, j], resp["dis"][k, j] = (
                        e.time_to_impact_s, e.level, flow)
            if progress is not None and (k % 100 == 99 or k == n - 1):
                progress(k % 100 + 1)
    finally:
        cv2.setNumThreads(old_threads)
    assert isinstance(traj, StartStop)
    moving = np.array([traj.moving(x) for x in t], bool)
    stationary = (t >= float(values["warmup_s"])) & (t < traj.still_s)
    return RunResult(spec, names, t, truth, moving, stationary, est, lev, resp, rejected,
                     time.perf_counter() - t0, _no_flow(values, rfs))


def _no_flow(values: Mapping[str, Any], rfs: Sequence[BaseReceptiveField]) -> tuple[str, ...]:
    gap = float(values.get("min_flow_angle_deg", 0.0))
    return tuple(rf.name for rf in rfs if field_in_flow_gap(rf, gap))


# ============================================================================ the metrics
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


# ============================================================================ the report
def measure(runs: Sequence[RunSpec], *, overrides: Mapping[str, Any] | None = None,
            algorithm: int | None = None, methods: Sequence[str] = METHODS,
            dis_calibration: str | os.PathLike[str] | None = None,
            dis_preset: str = "medium", fps: float = 100.0, grace_s: float = GRACE_S,
            progress: Callable[[int], Any] | None = None,
            log: Callable[[str], Any] | None = None,
            keep: list[RunResult] | None = None, derotate: bool = False) -> dict[str, Any]:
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
        DIS calibration file (default :func:`default_dis_calibration_path`).
    dis_preset, fps, grace_s :
        See :func:`run_closed_loop` and :func:`detection_events`.
    progress, log : callable, optional
        Frames done; one line per finished run.
    keep : list, optional
        Receives the :class:`RunResult` of every run (per-frame series, e.g. for a CSV).
    derotate : bool
        Rotation compensation with the exact heading for both methods (:func:`run_closed_loop`).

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
    if not methods or set(methods) - set(METHODS):
        raise ValueError(f"methods must be a non-empty subset of {', '.join(METHODS)}, "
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
    results: list[RunResult] = []
    for spec in runs:
        r = run_closed_loop(spec, values, methods=methods, dis_calibrations=dis_cals,
                            dis_preset=dis_preset, fps=fps, progress=progress,
                            dis_flow=dis_flow, derotate=derotate)
        results.append(r)
        if log is not None:
            log(f"{spec.name}: {r.t_s.size} frames in {r.seconds:.1f} s"
                + (f" ({r.rejected} rejected)" if r.rejected else ""))
    if keep is not None:
        keep.extend(results)
    blocks = {m: summarise(results, m, warning_s=warning_s, grace_s=grace_s) for m in methods}
    primary = "tti" if "tti" in blocks else methods[0]
    names = results[0].receptive_fields
    no_flow = list(results[0].no_flow)
    choice = resolve_calibration(values, [n for n in names if n not in no_flow])
    settings: dict[str, Any] = {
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
        "level_alert_s": values["level_alert_s"], "level_warning_s": warning_s,
        "level_monitor_s": values["level_monitor_s"], "warmup_s": values["warmup_s"],
        "overrides": dict(overrides or {}),
        "fps": fps, "sensor_noise": True, "derotate": bool(derotate),
        "speed_mm_s": sorted({r.speed_mm_s for r in runs}),
        "seeds": sorted({r.seed for r in runs}),
        "worlds": list(dict.fromkeys(r.world for r in runs)),
        "band_s": list(BAND_S), "tolerance": TOLERANCE, "grace_s": grace_s,
        "methods": methods,
        "truth": "L / v: horizontal range at the camera's height along each receptive "
                 "field's azimuth over the speed (eq. 15); +inf while still",
    }
    if dis_cals is not None:
        settings["dis"] = {"preset": dis_preset, "calibration_file": str(dis_path),
                           "flow": dis_flow.to_dict(),
                           "uncalibrated": [n for n in names if n not in dis_cals]}
    report: dict[str, Any] = {k: blocks[primary][k] for k in METRIC_KEYS}
    report.update(primary_method=primary, goals=blocks[primary]["goals"], methods=blocks,
                  settings=settings,
                  runs=[{**r.spec.to_dict(), "frames": int(r.t_s.size),
                         "rejected": r.rejected, "seconds": r.seconds} for r in results],
                  frames=int(sum(r.t_s.size for r in results)),
                  seconds=time.perf_counter() - t0)
    return report


def frame_rows(results: Iterable[RunResult]) -> Iterator[dict[str, Any]]:
    """One row per frame, receptive field and method (for a CSV): run, world, t_s, field,
    method, truth_s, estimate_s, level, response, moving, stationary."""
    for r in results:
        for m in r.estimates:
            for j, name in enumerate(r.receptive_fields):
                for k in range(r.t_s.size):
                    yield {"run": r.spec.name, "world": r.spec.world,
                           "t_s": round(float(r.t_s[k]), 6), "receptive_field": name,
                           "method": m, "truth_s": float(r.truth_s[k, j]),
                           "estimate_s": float(r.estimates[m][k, j]),
                           "level": int(r.levels[m][k, j]),
                           "response": float(r.responses[m][k, j]),
                           "moving": bool(r.moving[k]), "stationary": bool(r.stationary[k])}


def json_safe(x: Any) -> Any:
    """Plain JSON: NaN and +/-inf become ``null`` (no qualifying frames / no estimate)."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# ============================================================================ DIS calibration
def fit_dis_calibration(grid: str | os.PathLike[str] = "paper", *, preset: str = "medium",
                        cache_dir: str | os.PathLike[str] | None = None,
                        jobs: int | None = None, seed: int = 0,
                        fixed: Mapping[str, float] | None = None,
                        mirror: Sequence[str] = ("right",), progress: bool = False
                        ) -> tuple[dict[str, LogisticCalibration], dict[str, Any]]:
    """Fit eq. 18 to DIS responses the way the pipeline's shipped calibration was fitted.

    ``config/calibration_algorithm4.yaml`` came from ``ttimpact reproduce --grid paper``
    followed by ``ttimpact calibrate --responses report.json``: the target peak per recording
    of the paper's receptive field (:class:`~.fitness.GridEvaluation`, section 4.2) against
    ground-truth TTI, sigma-weighted least squares on the group means with ``C = 1``
    (:func:`~ttimpact_ros.core.calibration.fit_logistic`). This does the same with
    ``GridEvaluation.responses("dis")`` (:mod:`.dis`) on ``grid`` (``"quick"``, ``"paper"``
    or a ``ttimpact simulate`` manifest directory); the fields in ``mirror`` get the left
    field's curve, as the shipped file's ``right`` does. ``fixed`` defaults to ``C = 1``
    (``ttimpact calibrate``'s default).

    Returns
    -------
    (calibrations, metadata)
        Receptive-field name -> curve, and the metadata for the file (fit residuals and the
        Table 4 rows per field).
    """
    from .fitness import GridEvaluation   # lazy: start-up time (the frame cache and grid)

    fixed = dict({"C": 1.0} if fixed is None else fixed)
    ev = GridEvaluation(grid, cache_dir=cache_dir, jobs=jobs, grid_kw={"seed": seed},
                        receptive_fields=(paper_receptive_field(),), progress=progress)
    t0 = time.perf_counter()
    resp = ev.responses("dis", {"preset": preset})
    tti = [p.tti_s for p in ev.plans]
    cals: dict[str, LogisticCalibration] = {}
    fits: dict[str, Any] = {}
    for name, r in resp.items():
        fit = fit_logistic(tti, r.target, fixed=fixed, name=name)
        cals[name] = fit.calibration
        fits[name] = {"rms_residual": fit.rms_residual, "chi2": fit.chi2,
                      "residuals": fit.residuals.tolist(),
                      "table4": [row.to_dict() for row in fit.table4]}
    left = next(iter(cals.values()))
    for m in mirror:
        if m not in cals:
            cals[m] = LogisticCalibration(**left.params, tti_min=left.tti_min,
                                          tti_max=left.tti_max, name=m)
    meta = {"method": "dis", "preset": preset, "fixed": fixed, "grid": str(grid), "seed": seed,
            "recordings": len(ev.plans), "frames": ev.n_frames,
            "warmup_s": ev.warmup_s, "lag_s": ev.lag_s,
            "response": "mean DIS flow magnitude (pixels per frame) in the receptive field's "
                        "window; target peak per recording (section 4.2)",
            "mirrored": [m for m in mirror], "seconds": time.perf_counter() - t0,
            "fits": fits}
    return cals, meta


# ============================================================================ ring calibration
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
#: noise; at twice that noise (issue 11's still-camera test) the no-motion p99 rises by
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
    never seen by the fit, to judge it. Each as :func:`default_runs` (5 s still, 30 s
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
        p99 = float(np.percentile(still[name], 99)) if still[name].size else math.nan
        entry: dict[str, Any] = {"frames": int(tr.size), "no_motion_p99": p99, "bins": {
            k: v.tolist() for k, v in b.items()}}
        fx = dict({"C": 1.0} if fixed is None else fixed)
        fx.setdefault("V", 1.0)
        if still[name].size:
            fx.setdefault("A", float(np.median(still[name])))
        try:
            fit = fit_logistic(b["tti"], b["energy"], b["sigma"], fixed=fx, name=name)
        except ValueError as exc:
            entry["failed"] = str(exc)
            fits[name] = entry
            continue
        if not fit.calibration.decreasing:
            entry["failed"] = "energy does not fall with the time to impact"
            fits[name] = entry
            continue
        if "B" not in fx and not B_BOUNDS[0] * 1.001 < abs(fit.calibration.B) < B_BOUNDS[1] * 0.999:
            entry["failed"] = (f"degenerate fit: B = {fit.calibration.B:.4g} at its bound (a "
                               "constant or a step)")
            fits[name] = entry
            continue
        cal = fit.calibration
        entry.update(fixed=fx, rms_residual=fit.rms_residual, chi2=fit.chi2,
                     residuals=fit.residuals.tolist(), fitted_tti_range=list(cal.tti_range))
        if math.isfinite(p99) and p99 > 0:
            floor = noise_margin * p99
            if float(cal.tti_to_energy(cal.tti_max)) < floor:
                t_floor = float(cal.energy_to_tti(floor))
                if not (math.isfinite(t_floor) and t_floor > cal.tti_min):
                    entry["failed"] = (f"the curve never rises {noise_margin:g}x above the "
                                       f"no-motion energy {p99:.4g} in its range")
                    fits[name] = entry
                    continue
                cal = LogisticCalibration(**cal.params, tti_min=cal.tti_min,
                                          tti_max=t_floor, name=name)
            entry["margin"] = float(cal.tti_to_energy(cal.tti_max)) / p99
        cals[name] = cal
        entry["tti_range"] = list(cal.tti_range)
        fits[name] = entry
    mirrored: dict[str, str] = {}
    if azimuths:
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
    meta = {"method": "closed_loop", "responses": method, "fit_s": list(fit_s), "bins": bins,
            "mirrored": mirrored,
            "min_frames": min_frames, "settle_s": settle_s, "max_yaw_deg_s": max_yaw_deg_s,
            "noise_margin": noise_margin,
            "runs": [r.spec.to_dict() for r in results], "fits": fits}
    return cals, meta


def reestimate(results: Sequence[RunResult], values: Mapping[str, Any],
               calibrations: Mapping[str, LogisticCalibration | None], *,
               method: str = "tti") -> list[RunResult]:
    """The same runs with the ``tti`` estimates and levels recomputed from their recorded
    energies through other curves (a field without one: NaN / UNKNOWN), with the processor's
    rules (:class:`~ttimpact_ros.processing.estimation.Estimator` with ``values``' range,
    levels and warm-up; NaN for fields in the heading/tail gap of
    ``values["min_flow_angle_deg"]``). The energies do not depend on the calibration, so one
    drive judges many calibrations. Confidence is not recorded, so the direction agreement is
    not needed. ``method``: whose responses and estimates (``tti`` or ``dis``). The ``tti``
    responses are energies only under ``readout: energy``; anything else raises."""
    if method == "tti" and readout_class(values["readout"]).by_geometry:
        raise ValueError("reestimate maps recorded motion energies: drive with readout "
                         f"'{EnergyReadout.name}', not {values['readout']!r}")
    gap = float(values["min_flow_angle_deg"])
    out = []
    for r in results:
        specs = {rf.name: rf for rf in parse_receptive_fields(values["receptive_fields"])}
        ests = _dis_estimators(values, r.receptive_fields, calibrations)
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
        out.append(RunResult(r.spec, list(r.receptive_fields), r.t_s, r.truth_s, r.moving,
                             r.stationary, {**r.estimates, method: est},
                             {**r.levels, method: lev}, r.responses, r.rejected, r.seconds,
                             _no_flow(values, list(specs.values()))))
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
    :func:`summarise` without the per-run and event lists. ``method``: whose recorded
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

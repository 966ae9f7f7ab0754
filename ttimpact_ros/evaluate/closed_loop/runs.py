"""Closed-loop runs: the processor's seconds (and the DIS reference's) frame by frame while a
simulated robot drives a scripted path (``ttimpact accuracy``, scored by
:mod:`.metrics`).

::

    from ttimpact_ros.evaluate.closed_loop import metrics, runs
    specs = runs.default_runs(quick=True)
    report = metrics.measure(specs, overrides={"calibration_file": "config/..."})
    report["within_25pct"], report["methods"]["dis"]["worlds"]["corridor"]

What runs
---------
Each run (:class:`RunSpec`) is a drive world of the world table
(:data:`ttimpact_ros.sim.world_table.WORLDS`) and a trajectory that stands still for
``still_s``, drives its path for ``drive_s`` and stands still for ``end_still_s``
(:meth:`~ttimpact_ros.sim.world_table.DriveWorld.drive`): the posts world of the live demo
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
* ``dis``: the conventional-vision reference (:mod:`ttimpact_ros.evaluate.dis`): OpenCV DIS
  optical flow in each receptive field's window of the same native frames (``DisFlow``),
  turned into
  seconds by a DIS calibration file through the same
  :class:`ttimpact_ros.processing.estimation.Estimator` rules (NaN / +inf, ``max_tti_s``,
  levels) with the processor's ``calibration.max_tti_s``, level thresholds and warm-up. The
  file says how the flow is computed (``metadata.dis_flow``, ``DisSettings``). The
  default, ``config/calibration_dis_ring.yaml``, is fitted by the procedure the processor's
  own calibration comes from (``ttimpact calibrate --closed-loop --method dis`` on the same
  drives, the looming field by ``scripts/fit_looming_calibration.py --method dis``): the
  signed flow along forward translation's direction over 10 frames, the panorama wrapped.
  ``config/calibration_dis.yaml`` is the original reference, the per-frame flow magnitude
  fitted on the paper grid's target peaks (:func:`.dis_reference.fit_dis_calibration`),
  noise-bound in closed loop. A receptive field the DIS file does not name is uncalibrated
  (NaN, UNKNOWN), as the processor treats a field its calibration file does not name.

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
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.derotation import YawSteps
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.receptive_field import BaseReceptiveField
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, Estimator, LevelConfirmation,
                                                estimator_for, field_in_flow_gap)
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected
from ttimpact_ros.processing.gyro import GyroYaw
from ttimpact_ros.processing.yaw import FrameYaw
from ttimpact_ros.sim.imu import GyroSpec, SimGyro, gyro_samples
from ttimpact_ros.sim.motion import StartStop, Trajectory
from ttimpact_ros.sim.scene import Scene
from ttimpact_ros.sim.simulation import SimCamera, perpendicular_tti
from ttimpact_ros.sim.world_table import drive_world, world_kinds

from ..dis import DisFlow, DisSettings, single_cv2_thread

__all__ = ["DEFAULT_SEEDS", "RUN_METHODS", "RunResult", "RunSpec", "default_runs",
           "dis_estimators", "frame_rows", "no_flow_fields", "run_closed_loop"]

#: Methods measured: the processor itself and the DIS optical-flow reference.
RUN_METHODS: tuple[str, ...] = ("tti", "dis")
#: Posts layouts (and noise seeds) of the default run.
DEFAULT_SEEDS: tuple[int, ...] = (0, 1, 2)


# ============================================================================ the runs
@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: a drive world of :data:`~ttimpact_ros.sim.world_table.WORLDS`,
    its trajectory's timing and speed, a seed.

    ``seed`` is a seeded world's layout (the posts world's) and every run's sensor-noise seed.
    """

    world: str
    seed: int = 0
    speed_mm_s: float = 250.0
    still_s: float = 5.0
    drive_s: float = 30.0
    end_still_s: float = 2.0

    def __post_init__(self) -> None:
        drive_world(self.world)              # an unknown world is an error now, not later
        if not (self.speed_mm_s > 0 and math.isfinite(self.speed_mm_s)):
            raise ValueError(f"speed must be > 0 mm/s, got {self.speed_mm_s}")

    @property
    def name(self) -> str:
        return f"{self.world}-s{self.seed}" if drive_world(self.world).seeded else self.world

    def build(self) -> tuple[Scene, Trajectory]:
        """The scene and the (still, drive, still) trajectory."""
        world = drive_world(self.world)
        return world.scene(self.seed), world.drive(self.speed_mm_s, still_s=self.still_s,
                                                   drive_s=self.drive_s,
                                                   end_still_s=self.end_still_s)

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
        known = world_kinds("drive")
        unknown = sorted(set(worlds) - set(known))
        if unknown:
            raise ValueError(f"unknown world(s) {unknown} (known: {', '.join(known)})")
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
    #: with a simulated gyro: its yaw bias, the bias learnt, the still time it was learnt
    #: from and the frames it did not cover (:class:`_GyroHeading`)
    gyro: dict[str, float] | None = None


def dis_estimators(values: Mapping[str, Any], names: Sequence[str],
                   calibrations: Mapping[str, LogisticCalibration | None]
                   ) -> dict[str, Estimator]:
    """One estimator per receptive field from the DIS calibrations
    (:func:`~ttimpact_ros.processing.estimation.estimator_for`); a field the file does not name is uncalibrated
    (its estimates NaN), the processor's rule for its own calibration file."""
    return {n: estimator_for(values, calibrations.get(n)) for n in names}


def run_closed_loop(spec: RunSpec, values: Mapping[str, Any], *,
                    methods: Sequence[str] = RUN_METHODS,
                    dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                    dis_preset: str = "medium", fps: float = 100.0,
                    progress: Callable[[int], Any] | None = None,
                    dis_flow: DisSettings | None = None, derotate: bool = False,
                    gyro: GyroSpec | None = None) -> RunResult:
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
        DIS preset (:data:`~ttimpact_ros.evaluate.dis.DIS_PRESETS`).
    dis_flow : DisSettings, optional
        The DIS reference's settings (gap, flow projection, wrap;
        :class:`~ttimpact_ros.evaluate.dis.DisSettings`); default the original per-frame
        magnitude with ``dis_preset``.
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
    gyro : GyroSpec, optional
        With ``derotate``: the heading a simulated gyro on the robot measures (noise seed =
        the run's seed) through the processor's own gyro path instead of the exact one
        (:class:`_GyroHeading`).
    """
    t0 = time.perf_counter()
    methods = _checked_methods(methods, fps)
    scene, traj = spec.build()
    cam = SimCamera(scene, seed=spec.seed)      # the default sensor: shot and read noise on
    proc = FrameProcessor(values)
    rfs: list[BaseReceptiveField] = list(proc.receptive_fields)
    n = int(round(traj.duration_s * fps))
    t = np.arange(n) / fps
    series = _Series.empty(methods, (n, len(rfs)))
    dis = None
    if "dis" in methods:
        if dis_calibrations is None:
            raise ValueError("the 'dis' method needs dis_calibrations")
        dis = _DisReader(values, rfs, dis_calibrations,
                         dis_flow if dis_flow is not None else DisSettings(dis_preset))
    height = float(getattr(cam.camera, "height_mm", 350.0))
    rejected = 0
    heading = _GyroHeading(traj, values, gyro, spec.seed) if derotate and gyro else None
    with single_cv2_thread():
        for k in range(n):
            tk = float(t[k])
            pose = traj.pose(tk)
            raw = cam.capture(pose, tk, k)
            yaw = heading.at(tk) if heading is not None else \
                float(pose.heading_rad) if derotate else None
            for j, rf in enumerate(rfs):
                series.truth[k, j] = perpendicular_tti(scene, traj, tk, side_deg=rf.azimuth_deg,
                                                       height_mm=height)
            if "tti" in series.estimates and not _tti_frame(proc, series, k, tk, raw, yaw):
                rejected += 1
            if dis is not None:
                dis.frame(series, k, tk, raw, yaw)
            if progress is not None and (k % 100 == 99 or k == n - 1):
                progress(k % 100 + 1)
    assert isinstance(traj, StartStop)
    moving = np.array([traj.moving(x) for x in t], bool)
    stationary = (t >= float(values["warmup_s"])) & (t < traj.still_s)
    return RunResult(spec, [rf.name for rf in rfs], t, series.truth, moving, stationary,
                     series.estimates, series.levels, series.responses, rejected,
                     time.perf_counter() - t0, no_flow_fields(values, rfs),
                     heading.summary() if heading is not None else None)


class _GyroHeading:
    """The camera's yaw at each frame as the processor would have it from a gyro riding on
    the trajectory: every sample stamped up to the frame, then the frame's yaw
    (:class:`~ttimpact_ros.processing.yaw.FrameYaw` over the gyro path), as the node does
    when the IMU arrives no later than the image."""

    def __init__(self, traj: Trajectory, values: Mapping[str, Any], spec: GyroSpec,
                 seed: int) -> None:
        self.traj, self.gyro = traj, SimGyro(spec, seed)
        self.path = GyroYaw.from_values(values)
        self.frames = FrameYaw({"imu": self.path})
        self._t = -1.0 / spec.rate_hz            # the first sample at t = 0
        self.uncompensated = 0

    def at(self, t_s: float) -> float:
        for stamp, omega in gyro_samples(self.traj, self.gyro, t_s, t_start_s=self._t):
            self.path.add(stamp, omega)
        self._t = max(self._t, t_s)
        reading = self.frames.at(t_s)
        self.uncompensated += reading.source is None
        return reading.yaw_rad

    def summary(self) -> dict[str, float]:
        return {"bias_rad_s": float(self.gyro.spec.bias_rad_s[2]),
                "bias_estimate_rad_s": self.path.bias.bias_rad_s,
                "still_s": self.path.bias.still_s, "uncompensated": self.uncompensated}


def _checked_methods(methods: Sequence[str], fps: float) -> list[str]:
    """``methods`` as a list, and ``fps``, checked."""
    out = list(methods)
    unknown = sorted(set(out) - set(RUN_METHODS))
    if unknown or not out:
        raise ValueError(f"methods must be a non-empty subset of {RUN_METHODS}, got {out}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be > 0, got {fps}")
    return out


@dataclass
class _Series:
    """The per-frame arrays a run fills, ``(N, n_rf)``: truth and, per method, estimates
    (NaN until set), levels (UNKNOWN) and responses (NaN)."""

    truth: np.ndarray
    estimates: dict[str, np.ndarray]
    levels: dict[str, np.ndarray]
    responses: dict[str, np.ndarray]

    @classmethod
    def empty(cls, methods: Sequence[str], shape: tuple[int, int]) -> "_Series":
        return cls(np.empty(shape), {m: np.full(shape, np.nan) for m in methods},
                   {m: np.full(shape, LEVEL_UNKNOWN, np.int8) for m in methods},
                   {m: np.full(shape, np.nan) for m in methods})


def _tti_frame(proc: FrameProcessor, series: _Series, k: int, t_s: float, raw: np.ndarray,
               yaw: float | None) -> bool:
    """Frame ``k`` through the processor into ``series``; False if it was rejected (its
    estimates stay NaN / UNKNOWN)."""
    try:
        res = proc.process(t_s, raw, yaw_rad=yaw)
    except FrameRejected:
        return False
    for j, e in enumerate(res.estimates):
        series.estimates["tti"][k, j] = e["time_to_impact_s"]
        series.levels["tti"][k, j] = e["level"]
        series.responses["tti"][k, j] = e["motion_energy"]
    return True


class _DisReader:
    """The DIS reference of one run: its flow (compensated by the heading change when given
    one), each field's mean, and that through the DIS calibration's estimators."""

    def __init__(self, values: Mapping[str, Any], rfs: Sequence[BaseReceptiveField],
                 calibrations: Mapping[str, LogisticCalibration], flow: DisSettings) -> None:
        self.rfs = list(rfs)
        self.dis = DisFlow(flow)
        self.estimators = dis_estimators(values, [rf.name for rf in rfs], calibrations)
        self.scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
        self.yaw_steps = YawSteps()
        # the processor's last level rule, so that the levels compare front ends
        self.confirmation = LevelConfirmation(float(values["level_confirm_s"]))

    def frame(self, series: _Series, k: int, t_s: float, raw: np.ndarray,
              yaw: float | None) -> None:
        shift = 0.0 if yaw is None else self.yaw_steps.step(yaw, raw.shape[-1])
        mag = self.dis.step(raw, scale=self.scale, shift_cols=shift)
        for j, rf in enumerate(self.rfs):
            flow = float(rf.mean(mag))
            e = self.estimators[rf.name](flow, t_s)
            series.estimates["dis"][k, j], series.levels["dis"][k, j], \
                series.responses["dis"][k, j] = (e.time_to_impact_s,
                                                 self.confirmation(j, t_s, e.level), flow)


def no_flow_fields(values: Mapping[str, Any], rfs: Sequence[BaseReceptiveField]
                   ) -> tuple[str, ...]:
    """The fields at the heading or the tail (``min_flow_angle_deg``): no estimate by design."""
    gap = float(values["min_flow_angle_deg"])
    return tuple(rf.name for rf in rfs if field_in_flow_gap(rf, gap))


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

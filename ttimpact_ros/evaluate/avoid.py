"""Closed-loop obstacle avoidance benchmark (issue 12, item 5; ``ttimpact avoid``).

::

    from ttimpact_ros.evaluate import avoid
    report = avoid.benchmark(avoid.quick_config())          # 2 small worlds
    report["methods"]["tti"]["collision_rate"]

A unicycle robot drives from a start pose towards a goal in randomly generated worlds
(:mod:`.avoid_worlds`: posts, a partition across the way, a corridor; bark, photograph,
fabric and uniform textures; different lighting), whose straight line from start to goal
always collides. At every step the camera is rendered at the robot's current pose, with the
sensor's shot and read noise, and one method turns what it sees into per-direction
estimates for the example controller (:class:`ttimpact_ros.processing.avoidance.
AvoidanceController`, the ``avoidance_node``'s logic). Nothing here uses ROS: it runs the
node's per-frame logic directly.

The episode
-----------
* Steps at ``fps`` (100 Hz: the rate the shipped calibrations were fitted at, the paper's
  camera). Step ``k`` at ``t = k / fps``: capture at the current pose (stamp ``t``), the
  method's estimates -> ``controller.update(t, ...)`` -> ``controller.command(t)`` -> the
  command is applied over ``[t, t + 1/fps]``.
* The first ``settle_s`` (default: the processor's ``warmup_s``) the robot stands still with
  the brakes on while the frames are processed (the pipeline's adaptation settles, as the
  processor's confidence ramp assumes); then the controller drives.
* Goal seeking: while the controller says ``cruise`` or ``slow`` (it does not steer then),
  the yaw rate is ``goal_gain x`` the heading error to the goal, limited to
  ``goal_turn_rad_s``; the controller's ``turn`` and ``stop`` yaw rates override it, its
  ``failsafe`` stops the robot. A ``turn`` or ``stop`` is held for at least ``hold_s``
  (unless a more severe one arrives), and goal seeking resumes ``commit_s`` after the last.
* Turning masks the estimates (every method): while ``|yaw rate| > gate_yaw_rad_s`` and for
  ``gate_settle_s`` after, every field goes to the controller as UNKNOWN (``gate_mode``
  ``"all"``; ``"side"``: only the side whose translational flow the rotation imitates;
  ``"off"``). Rotational flow reads as an approach on one side -- an EMD or a flow
  magnitude cannot tell them apart -- and without the mask the controller's in-place turn
  away from it sustains itself.
* Rotation compensation (``derotate``, ``--derotate``): ``tti`` gets the robot's heading with
  every frame, as a gyro or the odometry would give it (here exact), and the pipeline removes
  the robot's own rotation from the flow (:mod:`ttimpact_ros.core.derotation`); the mask can
  then be switched off (``--gate off``). ``dis`` gets the same heading: the image shift of
  the yaw since the previous frame is subtracted from its horizontal flow
  (:meth:`~.dis.DisFlow.step`).
* Controller: :data:`BENCHMARK_CONTROLLER` (the example controller's defaults but for the
  speed factors and the field of regard; chosen with the oracle on another seed), the same
  for every method.
* Robot (:class:`Unicycle`): pose (x, y, heading), forward speed and yaw rate, exact arc
  integration, the commands reached through acceleration limits (``max_accel_m_s2``,
  ``max_yaw_accel_rad_s2``; ``inf`` = none); it never reverses.
* The episode ends on a collision (the body's clearance ``< 0``: distance from the camera's
  axis to the nearest surface, :func:`~.avoid_worlds.clearance_mm`, minus
  ``body_radius_mm``), on reaching the goal (within ``goal_radius_mm``), or after
  ``time_limit_s`` of driving (a timeout: neither).

Methods (same worlds, same controller, same goal seeking)
---------------------------------------------------------
* ``tti``: this package -- each frame through a :class:`~ttimpact_ros.processing.
  FrameProcessor` built from :func:`~ttimpact_ros.processing.processor_values` (the
  processor's defaults: algorithm, receptive fields, calibration, levels, warm-up);
  each receptive field's ``time_to_impact_s``, ``level`` and ``confidence``.
* ``dis``: the conventional-vision reference of ``ttimpact accuracy`` (:mod:`.accuracy`):
  OpenCV DIS optical flow in each receptive field's window of the same frames
  (:class:`~.dis.DisFlow`, computed as the DIS calibration file's ``metadata.dis_flow``
  says), turned into seconds by that file's eq. 18 curves with the processor's estimator
  rules (range limit, levels, warm-up). The default file,
  ``config/calibration_dis_ring.yaml``, has a closed-loop fit for every ring field a flow
  method measures and for the looming field (the processor's own procedure). A field a file
  does not name (the paper-grid ``config/calibration_dis.yaml`` names only ``left`` and
  ``right``) gets the ``left`` curve through the geometry of forward translation -- the flow
  at azimuth ``phi`` for the same time ``d / v`` is ``|sin phi|`` times the perpendicular's --
  applied above DIS's no-motion floor (the curve's long-TTI asymptote ``E_0``, the flow
  that noise alone gives): ``E_90 = E_0 + (E - E_0) / |sin phi|`` (:func:`dis_transfer`).
  This is what the pipeline's optical scaling (eq. 6-9) does for its own energy. Fields
  within ``min_flow_angle_deg`` of the heading or the tail report NaN (UNKNOWN), the
  processor's rule: there is no translational flow to read.
* ``oracle``: the same controller on the true ``tau = L / v`` of *every* field of the ring
  (eq. 15, as :mod:`.accuracy` computes truth: ``L`` the horizontal range at the camera's
  height along the field's azimuth, ``v`` the robot's current forward speed; ``+inf`` while
  it does not move), levels by the processor's thresholds, confidence 1. It includes the
  fields at the heading and the tail, which no flow method can measure: the upper bound.
* ``oracle_lateral``: the oracle with the heading and tail fields blanked (NaN) like ``tti``
  and ``dis``: what perfect estimates would do in the fields a flow method can measure.
* ``none``: no avoidance: cruise speed and goal seeking only.

Metrics (per method over the worlds)
------------------------------------
``collision_rate`` (share of episodes ending in a collision), ``goal_rate``,
``timeout_rate``, ``mean_speed_mm_s`` (mean over episodes of the path length over the
driving time), ``min_clearance_mm`` (the smallest body clearance of any episode; negative:
the collision's depth at the step it was detected), ``median_min_clearance_mm``,
``time_s`` (mean driving time of the episodes that reached the goal; ``null`` if none did),
``mean_episode_s``, ``mean_progress`` (share of the start-goal distance covered),
``state_share`` (share of driving steps per controller state) and ``seconds`` (wall time).
``goals`` checks the issue's targets: ``tti`` collision rate <= 5 % and below ``dis``'s,
``tti`` mean speed within 20 % of ``oracle``'s.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import cv2
import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.derotation import YawSteps
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.receptive_field import BaseReceptiveField, parse_receptive_fields
from ttimpact_ros.core.statistics import mcnemar_exact, wilson_interval
from ttimpact_ros.processing.avoidance import (AvoidanceConfig, AvoidanceController, Command,
                                               DirectionEstimate, level_of, wrap_deg)
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, Estimator, field_in_flow_gap,
                                               level_thresholds, resolve_calibration)
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng

from .accuracy import default_dis_calibration_path, json_safe, load_dis_calibration
from .avoid_worlds import (GOAL_MM, QUICK_GOAL_MM, TEXTURE_FAMILIES, AvoidWorld, clearance_mm,
                           make_world, nearest_surface)
from .dis import DIS_PRESETS, DisFlow, DisSettings

__all__ = [
    "ALL_METHODS", "BENCHMARK_CONTROLLER", "FALLBACK_RING", "GOALS", "METHODS", "METHOD_COLOURS",
    "PAIRED_OUTCOMES", "QUICK_TIME_LIMIT_S", "RENDERED_METHODS", "STATES", "TIME_LIMIT_S",
    "BenchmarkConfig", "Episode", "EpisodeConfig", "Unicycle", "benchmark", "benchmark_values",
    "dis_transfer", "goal_checks", "json_safe", "paired_comparison", "plot_trajectories",
    "quick_config", "ring_fields", "run_episode", "summarise_method",
]

#: The issue's methods (the JSON's ``methods`` keys) and the diagnostic extra.
METHODS: tuple[str, ...] = ("tti", "dis", "oracle", "none")
ALL_METHODS: tuple[str, ...] = ("tti", "dis", "oracle", "oracle_lateral", "none")
#: Methods that need the camera rendered (the others read the scene's geometry).
RENDERED_METHODS: frozenset[str] = frozenset({"tti", "dis"})
#: Controller states (``Command.state``) counted in ``state_share``.
STATES: tuple[str, ...] = ("cruise", "slow", "turn", "stop", "failsafe")
#: The issue's goals (checked in the report's ``goals``).
GOALS: dict[str, str] = {
    "tti_collision_rate": "<= 0.05",
    "tti_collision_below_dis": "tti collision_rate < dis collision_rate",
    "tti_speed_within_20pct_of_oracle": "|tti - oracle| / oracle <= 0.2 (mean_speed_mm_s)",
}
#: Used only while the processor's default receptive fields are not a ring (fewer than 8):
#: 16 windows every 22.5 deg, 2 x 8 px, ``left`` / ``right`` at +/-90 (interfaces.md).
FALLBACK_RING: tuple[str, ...] = tuple(
    "{}:{:g}:0:2:8".format(
        "left" if a == 90 else "right" if a == -90
        else ("azm" if a < 0 else "az") + f"{abs(a):g}".replace(".", "_"), a)
    for a in (i * 22.5 if i <= 8 else i * 22.5 - 360.0 for i in range(16)))
#: The controller's settings in the benchmark (the same for every method): the example
#: controller's defaults except that it keeps its speed on MONITOR and WARNING and considers
#: the fields within 45 deg of the heading. A time to impact ``L / v`` grows as the robot slows
#: down, so slowing on a level makes the level go away and the robot speed up again (measured
#: with the oracle on seed 100, 18 worlds: the defaults reached the goal in 6-33 % of the
#: episodes, mostly timing out while dithering; these settings in 94 %, without a collision);
#: fields abeam (up to 112.5 deg) answer to walls beside the path, not ahead.
BENCHMARK_CONTROLLER = AvoidanceConfig(warning_speed_factor=1.0, monitor_speed_factor=1.0,
                                       field_of_regard_deg=45.0)
#: Driving time limit of an episode (s): the benchmark's and ``--quick``'s.
TIME_LIMIT_S: float = 40.0
QUICK_TIME_LIMIT_S: float = 14.0
#: How turning masks the estimates (EpisodeConfig.gate_mode).
GATE_MODES: tuple[str, ...] = ("all", "side", "off")
#: Heading/tail exclusion used when the processor has no ``min_flow_angle_deg`` parameter.
DEFAULT_MIN_FLOW_ANGLE_DEG: float = 15.0


# ============================================================================ settings
@dataclass(frozen=True)
class EpisodeConfig:
    """One episode's physics and goal seeking (module docstring)."""

    fps: float = 100.0
    settle_s: float | None = None          # None: the processor's warmup_s
    time_limit_s: float = TIME_LIMIT_S
    body_radius_mm: float = 150.0
    goal_radius_mm: float = 300.0
    goal_gain: float = 1.0                 # yaw rate per radian of heading error (1/s)
    goal_turn_rad_s: float = 0.5           # < gate_yaw_rad_s: goal seeking never masks
    commit_s: float = 1.0                  # no goal seeking this long after a turn / stop
    hold_s: float = 0.5                    # a turn / stop manoeuvre lasts at least this long
    gate_yaw_rad_s: float = 0.6            # estimates masked while |yaw rate| exceeds this
    gate_settle_s: float = 0.15            # ... and this long after
    gate_mode: str = "all"                 # "all" fields, the "side" the turn adds flow to, "off"
    derotate: bool = False                 # tti, dis: the heading with each frame (a perfect gyro)
    max_accel_m_s2: float = 1.0
    max_yaw_accel_rad_s2: float = 4.0

    def __post_init__(self) -> None:
        for name in ("fps", "time_limit_s", "goal_turn_rad_s", "max_accel_m_s2",
                     "max_yaw_accel_rad_s2"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"EpisodeConfig.{name} must be > 0, got {v!r}")
        for name in ("body_radius_mm", "goal_radius_mm", "goal_gain", "commit_s",
                     "hold_s", "gate_yaw_rad_s", "gate_settle_s"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"EpisodeConfig.{name} must be finite and >= 0, got {v!r}")
        if self.gate_mode not in GATE_MODES:
            raise ValueError(f"EpisodeConfig.gate_mode must be one of {', '.join(GATE_MODES)}, "
                             f"got {self.gate_mode!r}")
        if self.settle_s is not None and not self.settle_s >= 0:
            raise ValueError(f"EpisodeConfig.settle_s must be >= 0, got {self.settle_s!r}")
        if not math.isfinite(self.fps):
            raise ValueError("EpisodeConfig.fps must be finite")


@dataclass(frozen=True)
class BenchmarkConfig:
    """What ``ttimpact avoid`` runs. ``quick`` worlds are :data:`~.avoid_worlds.QUICK_GOAL_MM`
    long (:func:`quick_config`: 2 of them, a :data:`QUICK_TIME_LIMIT_S` limit; the test's
    run)."""

    n_worlds: int = 50
    seed: int = 0
    quick: bool = False
    methods: tuple[str, ...] = ALL_METHODS
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    controller: AvoidanceConfig = BENCHMARK_CONTROLLER
    overrides: Mapping[str, Any] = field(default_factory=dict)
    algorithm: int | None = None
    dis_calibration: str | None = None
    dis_preset: str = "medium"
    goal_mm: float | None = None           # None: GOAL_MM (QUICK_GOAL_MM when quick)
    keep_trajectories: bool = False        # per-world trajectories (0.2 s steps) in the JSON

    def __post_init__(self) -> None:
        if self.n_worlds < 1:
            raise ValueError(f"need at least one world, got {self.n_worlds}")
        unknown = sorted(set(self.methods) - set(ALL_METHODS))
        if unknown or not self.methods:
            raise ValueError(f"methods must be a non-empty subset of {', '.join(ALL_METHODS)}, "
                             f"got {list(self.methods)}")
        if self.dis_preset not in DIS_PRESETS:
            raise ValueError(f"DIS preset {self.dis_preset!r} is not one of "
                             f"{', '.join(DIS_PRESETS)}")

    @property
    def world_goal_mm(self) -> float:
        if self.goal_mm is not None:
            return float(self.goal_mm)
        return QUICK_GOAL_MM if self.quick else GOAL_MM


def quick_config(**kw: Any) -> BenchmarkConfig:
    """The ``--quick`` settings: 2 worlds, a 3 m goal, a :data:`QUICK_TIME_LIMIT_S` limit."""
    ep = kw.pop("episode", EpisodeConfig())
    return BenchmarkConfig(**{"n_worlds": 2, "quick": True, **kw},
                           episode=replace(ep, time_limit_s=min(ep.time_limit_s,
                                                                QUICK_TIME_LIMIT_S)))


def benchmark_values(overrides: Mapping[str, Any] | None = None,
                     algorithm: int | None = None) -> dict[str, Any]:
    """The processor's parameters for the benchmark: its defaults under ``overrides``; when
    the default receptive fields are not a ring (fewer than 8 fields, i.e. before the ring
    became the default) and ``overrides`` sets none, :data:`FALLBACK_RING`."""
    ov = dict(overrides or {})
    values = processor_values(ov, algorithm=algorithm)
    if "receptive_fields" not in ov and len(values["receptive_fields"]) < 8:
        values = processor_values({**ov, "receptive_fields": list(FALLBACK_RING)},
                                  algorithm=algorithm)
    return values


def ring_fields(values: Mapping[str, Any]) -> list[BaseReceptiveField]:
    return parse_receptive_fields(values["receptive_fields"])


def _min_flow_angle(values: Mapping[str, Any]) -> float:
    return float(values.get("min_flow_angle_deg", DEFAULT_MIN_FLOW_ANGLE_DEG))


def _blind(azimuth_deg: float, min_angle_deg: float) -> bool:
    """Within ``min_angle_deg`` of the heading or the tail: no translational flow."""
    a = abs(wrap_deg(azimuth_deg))
    return a <= min_angle_deg or a >= 180.0 - min_angle_deg


# ============================================================================ robot
@dataclass
class Unicycle:
    """Planar unicycle: pose (mm, rad), forward speed (m/s) and yaw rate (rad/s).

    :meth:`step` moves the commands towards the requested ones within the acceleration
    limits, then integrates the arc exactly over ``dt`` with the new speed and yaw rate.
    Negative speed commands are clamped to 0 (the benchmark's robot does not reverse).
    """

    x_mm: float = 0.0
    y_mm: float = 0.0
    heading_rad: float = 0.0
    v_m_s: float = 0.0
    w_rad_s: float = 0.0
    max_accel_m_s2: float = math.inf
    max_yaw_accel_rad_s2: float = math.inf

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_mm, self.y_mm, self.heading_rad)

    def step(self, v_cmd_m_s: float, w_cmd_rad_s: float, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt must be > 0, got {dt_s}")
        if not (math.isfinite(v_cmd_m_s) and math.isfinite(w_cmd_rad_s)):
            raise ValueError(f"commands must be finite, got {v_cmd_m_s}, {w_cmd_rad_s}")
        dv = max(0.0, v_cmd_m_s) - self.v_m_s
        lim = self.max_accel_m_s2 * dt_s
        self.v_m_s += max(-lim, min(lim, dv))
        dw = w_cmd_rad_s - self.w_rad_s
        lim = self.max_yaw_accel_rad_s2 * dt_s
        self.w_rad_s += max(-lim, min(lim, dw))
        v_mm = self.v_m_s * 1000.0
        h0, w = self.heading_rad, self.w_rad_s
        h1 = h0 + w * dt_s
        if abs(w) < 1e-9:
            self.x_mm += v_mm * dt_s * math.cos(h0)
            self.y_mm += v_mm * dt_s * math.sin(h0)
        else:
            self.x_mm += v_mm / w * (math.sin(h1) - math.sin(h0))
            self.y_mm -= v_mm / w * (math.cos(h1) - math.cos(h0))
        self.heading_rad = math.atan2(math.sin(h1), math.cos(h1))


# ============================================================================ estimate sources
def dis_transfer(flow: float, azimuth_deg: float, floor: float) -> float:
    """A DIS response at ``azimuth_deg`` as the perpendicular's for the same time to impact:
    ``floor + (flow - floor) / |sin phi|`` (module docstring)."""
    s = abs(math.sin(math.radians(azimuth_deg)))
    if s >= 1.0 - 1e-12:
        return float(flow)
    return float(floor + (flow - floor) / s)


class _Renderer:
    """The camera of one episode: radiance at a pose (the last pose's reused while standing
    still), exposed with the sensor model's noise of frame ``k``, as
    :meth:`ttimpact_ros.sim.SimCamera.capture` does."""

    def __init__(self, world: AvoidWorld) -> None:
        self.scene = world.scene
        self.camera = PanoramicCamera()
        self.sensor = SensorModel()
        self.seed = world.noise_seed
        self._pose: Pose2D | None = None
        self._radiance: np.ndarray | None = None
        self.seconds = 0.0

    def capture(self, pose: Pose2D, t_s: float, k: int) -> np.ndarray:
        t0 = time.perf_counter()
        if self._pose != pose or self._radiance is None:
            self._radiance = self.camera.render(self.scene, pose)
            self._pose = pose
        raw = self.sensor.expose(self._radiance, frame_rng(self.seed, k), t_s=t_s)
        self.seconds += time.perf_counter() - t0
        return raw


class _TtiSource:
    def __init__(self, values: Mapping[str, Any]) -> None:
        self.proc = FrameProcessor(values)
        self.proc.warm_up()
        self.rejected = 0
        self.seconds = 0.0

    def __call__(self, raw: np.ndarray, t_s: float,
                 yaw_rad: float | None = None) -> list[DirectionEstimate] | None:
        t0 = time.perf_counter()
        try:
            res = self.proc.process(t_s, raw, yaw_rad=yaw_rad)
        except FrameRejected:         # counted; the controller keeps (then fails safe on)
            self.rejected += 1        # the last estimates
            return None
        finally:
            self.seconds += time.perf_counter() - t0
        return [DirectionEstimate(e["azimuth_deg"], e["time_to_impact_s"], e["level"],
                                  e["confidence"]) for e in res.estimates]


class _DisSource:
    def __init__(self, values: Mapping[str, Any], calibrations: Mapping[str, LogisticCalibration],
                 flow: DisSettings) -> None:
        self.fields = ring_fields(values)
        self.dis = DisFlow(flow)
        self.scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
        base = calibrations.get("left") or next(iter(calibrations.values()))
        min_angle = _min_flow_angle(values)
        self.plan: list[tuple[BaseReceptiveField, Estimator | None, float | None]] = []
        for rf in self.fields:
            cal = calibrations.get(rf.name)
            floor: float | None = None
            # the processor's rule: a looming field measures at the heading (expansion)
            if field_in_flow_gap(rf, min_angle):
                cal = None
            elif cal is None and getattr(rf, "needs_translational_flow", True):
                # a looming field the file does not name stays UNKNOWN: the sine transfer of a
                # translation's flow means nothing for an expansion at the heading
                cal, floor = base, float(base.energy_asymptotes[0])
            est = None if cal is None else Estimator(
                cal, max_tti_s=values["calibration.max_tti_s"],
                level_alert_s=values["level_alert_s"], level_warning_s=values["level_warning_s"],
                level_monitor_s=values["level_monitor_s"], warmup_s=values["warmup_s"])
            self.plan.append((rf, est, floor))
        self.seconds = 0.0
        self.rejected = 0
        self._yaw_steps = YawSteps()

    def __call__(self, raw: np.ndarray, t_s: float,
                 yaw_rad: float | None = None) -> list[DirectionEstimate]:
        t0 = time.perf_counter()
        # compensated: the image shift of the yaw since the last frame
        shift = 0.0 if yaw_rad is None else self._yaw_steps.step(yaw_rad, raw.shape[-1])
        mag = self.dis.step(raw, scale=self.scale, shift_cols=shift)
        out = []
        for rf, est, floor in self.plan:
            if est is None:
                out.append(DirectionEstimate(rf.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0))
                continue
            flow = float(rf.mean(mag))
            if floor is not None:
                flow = dis_transfer(flow, rf.azimuth_deg, floor)
            e = est(flow, t_s)
            out.append(DirectionEstimate(rf.azimuth_deg, e.time_to_impact_s, e.level,
                                         e.confidence))
        self.seconds += time.perf_counter() - t0
        return out


class _OracleSource:
    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, *, lateral: bool) -> None:
        self.scene = world.scene
        self.fields = ring_fields(values)
        self.levels = level_thresholds(values)
        angle = _min_flow_angle(values)
        self.blind = [lateral and _blind(rf.azimuth_deg, angle) for rf in self.fields]
        self.height_mm = float(PanoramicCamera().height_mm)
        self.seconds = 0.0
        self.rejected = 0

    def __call__(self, robot: Unicycle) -> list[DirectionEstimate]:
        t0 = time.perf_counter()
        v = robot.v_m_s * 1000.0
        head = math.degrees(robot.heading_rad)
        out = []
        for rf, blind in zip(self.fields, self.blind):
            if blind:
                out.append(DirectionEstimate(rf.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0))
                continue
            if v > 0:
                tau = self.scene.range_at(robot.x_mm, robot.y_mm, head + rf.azimuth_deg,
                                          self.height_mm) / v
            else:
                tau = math.inf
            out.append(DirectionEstimate(rf.azimuth_deg, tau, level_of(tau, *self.levels), 1.0))
        self.seconds += time.perf_counter() - t0
        return out


# ============================================================================ one episode
@dataclass
class Episode:
    """One method in one world: the per-step series and the outcome."""

    world: str
    method: str
    t_s: np.ndarray            # (N,) step times, driving steps only
    x_mm: np.ndarray
    y_mm: np.ndarray
    heading_rad: np.ndarray
    v_m_s: np.ndarray
    clearance_mm: np.ndarray   # body clearance (surface distance minus body radius)
    state: np.ndarray          # index into STATES
    collided: bool
    reached: bool
    goal_distance_mm: float    # at the end
    start_distance_mm: float
    rejected: int = 0
    masked: int = 0            # steps whose estimates were masked while turning
    seconds: float = 0.0
    seconds_by_part: dict[str, float] = field(default_factory=dict)
    fps: float = 100.0
    #: what a collision hit: (surface name, texture family); None without a collision
    hit: tuple[str, str] | None = None

    @property
    def time_s(self) -> float:
        """Driving time until the end (s)."""
        return float(self.t_s.size) / self.fps

    @property
    def path_mm(self) -> float:
        if self.x_mm.size < 2:
            return 0.0
        return float(np.hypot(np.diff(self.x_mm), np.diff(self.y_mm)).sum())

    @property
    def mean_speed_mm_s(self) -> float:
        return self.path_mm / self.time_s if self.time_s > 0 else 0.0

    @property
    def min_clearance_mm(self) -> float:
        return float(self.clearance_mm.min()) if self.clearance_mm.size else math.nan

    @property
    def outcome(self) -> str:
        return "collision" if self.collided else "goal" if self.reached else "timeout"

    def record(self, *, trajectory: bool = False) -> dict[str, Any]:
        counts = np.bincount(self.state, minlength=len(STATES)) if self.state.size else \
            np.zeros(len(STATES), int)
        out: dict[str, Any] = {
            "outcome": self.outcome, "collided": self.collided, "reached_goal": self.reached,
            "time_s": round(self.time_s, 3), "mean_speed_mm_s": round(self.mean_speed_mm_s, 2),
            "min_clearance_mm": round(self.min_clearance_mm, 1),
            "path_mm": round(self.path_mm, 1),
            "progress": round(1.0 - self.goal_distance_mm / self.start_distance_mm, 4),
            "end_mm": [round(float(self.x_mm[-1]), 1), round(float(self.y_mm[-1]), 1)]
            if self.x_mm.size else None,
            "state_steps": {s: int(c) for s, c in zip(STATES, counts)},
            "rejected_frames": self.rejected, "masked_steps": self.masked,
            "seconds": round(self.seconds, 2),
            "hit": None if self.hit is None else {"surface": self.hit[0],
                                                  "texture": self.hit[1]},
        }
        if trajectory:
            stride = max(1, int(round(0.2 * self.fps)))
            out["trajectory_mm"] = [[round(float(x)), round(float(y))] for x, y in
                                    zip(self.x_mm[::stride], self.y_mm[::stride])]
        return out


def run_episode(world: AvoidWorld, method: str, values: Mapping[str, Any], *,
                episode: EpisodeConfig = EpisodeConfig(),
                controller: AvoidanceController | None = None,
                controller_config: AvoidanceConfig | None = None,
                dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                dis_preset: str = "medium", dis_flow: DisSettings | None = None) -> Episode:
    """Drive one episode of ``method`` in ``world`` (module docstring).

    Parameters
    ----------
    world : AvoidWorld
    method : one of :data:`ALL_METHODS`
    values : mapping
        Complete processor parameters (:func:`benchmark_values`): receptive fields, levels,
        warm-up for every method; the processor itself for ``tti``.
    episode : EpisodeConfig
    controller : AvoidanceController, optional
        The controller to drive with (default: a new one with ``controller_config``); it is
        reset first.
    dis_calibrations : mapping
        Receptive-field name -> DIS calibration (needed for ``dis``).
    dis_flow : DisSettings, optional
        How the DIS flow is computed (what the calibration maps; default the per-frame
        magnitude with ``dis_preset``).
    """
    if method not in ALL_METHODS:
        raise ValueError(f"unknown method {method!r} (known: {', '.join(ALL_METHODS)})")
    t_wall = time.perf_counter()
    ep = episode
    dt = 1.0 / ep.fps
    settle = float(values["warmup_s"]) if ep.settle_s is None else float(ep.settle_s)
    n_settle = int(round(settle * ep.fps))
    n_drive = int(round(ep.time_limit_s * ep.fps))
    ctrl = controller if controller is not None else AvoidanceController(
        controller_config if controller_config is not None else BENCHMARK_CONTROLLER)
    ctrl.reset()
    cruise = ctrl.config.cruise_speed_m_s
    robot = Unicycle(world.start.x_mm, world.start.y_mm, world.start.heading_rad,
                     max_accel_m_s2=ep.max_accel_m_s2,
                     max_yaw_accel_rad_s2=ep.max_yaw_accel_rad_s2)
    gx, gy = world.goal_xy_mm
    start_dist = math.hypot(gx - robot.x_mm, gy - robot.y_mm)
    renderer = _Renderer(world) if method in RENDERED_METHODS else None
    source: Any = None
    if method == "tti":
        source = _TtiSource(values)
    elif method == "dis":
        if dis_calibrations is None:
            raise ValueError("the 'dis' method needs dis_calibrations")
        source = _DisSource(values, dis_calibrations,
                            dis_flow if dis_flow is not None else DisSettings(dis_preset))
    elif method in ("oracle", "oracle_lateral"):
        source = _OracleSource(values, world, lateral=method == "oracle_lateral")
    state_index = {s: i for i, s in enumerate(STATES)}
    rec: dict[str, list[float]] = {k: [] for k in ("t", "x", "y", "h", "v", "c", "s")}
    collided = reached = False
    masked = 0
    last_avoid_t = -math.inf                 # last step the controller turned or stopped
    held: Command | None = None              # the manoeuvre being held, and since when
    held_t = -math.inf
    fast_yaw_t = -math.inf                   # last step the robot turned faster than the gate
    yaw_sign = 0.0                           # and which way (+1 left)
    old_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)        # DIS on one thread: deterministic, and lean on shared CPUs
    try:
        for k in range(n_settle + n_drive):
            t = k * dt
            driving = k >= n_settle
            cmd: Command | None = None
            if source is not None:
                if method == "tti":
                    ests = source(renderer.capture(robot.pose, t, k), t,
                                  robot.heading_rad if ep.derotate else None)
                elif renderer is not None:                   # dis
                    ests = source(renderer.capture(robot.pose, t, k), t,
                                  robot.heading_rad if ep.derotate else None)
                else:
                    ests = source(robot)
                if abs(robot.w_rad_s) > ep.gate_yaw_rad_s:
                    fast_yaw_t, yaw_sign = t, math.copysign(1.0, robot.w_rad_s)
                if ests is not None and ep.gate_mode != "off" and \
                        t - fast_yaw_t < ep.gate_settle_s:
                    # turning: rotational flow reads as an approach (an EMD or a flow
                    # magnitude cannot tell them apart), so nothing is known until the turn
                    # is over and the pipeline has settled ("saccadic suppression"). A left
                    # turn moves the whole image towards decreasing azimuth, as forward
                    # motion moves the right side's: "side" masks only that side.
                    ests = [DirectionEstimate(e.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0)
                            if ep.gate_mode == "all" or wrap_deg(e.azimuth_deg) * yaw_sign < 0
                            else e for e in ests]
                    masked += 1
                if ests is not None:
                    ctrl.update(t, ests)
                cmd = ctrl.command(t)
            if not driving:
                robot.step(0.0, 0.0, dt)
                continue
            if cmd is None:                              # "none": no avoidance
                cmd = Command(cruise, 0.0, "cruise", "no avoidance")
            severity = {"turn": 1, "stop": 2}
            if held is not None and t - held_t < ep.hold_s and \
                    severity.get(cmd.state, 0) <= severity[held.state] and \
                    cmd.state != "failsafe":
                cmd = held                               # finish the manoeuvre
            elif cmd.state in severity:
                held, held_t = cmd, t
            w = cmd.angular_rad_s
            if cmd.state in severity:
                last_avoid_t = t
            elif cmd.state in ("cruise", "slow") and t - last_avoid_t >= ep.commit_s:
                # the controller does not steer: seek the goal, once the last avoiding
                # manoeuvre is commit_s old (else it turns straight back into the obstacle)
                err = wrap_deg(math.degrees(math.atan2(gy - robot.y_mm, gx - robot.x_mm)
                                            - robot.heading_rad))
                w = max(-ep.goal_turn_rad_s, min(ep.goal_turn_rad_s,
                                                 ep.goal_gain * math.radians(err)))
            robot.step(cmd.linear_m_s, w, dt)
            clear = float(clearance_mm(world.scene, robot.x_mm, robot.y_mm)) - ep.body_radius_mm
            for key, val in (("t", t + dt), ("x", robot.x_mm), ("y", robot.y_mm),
                             ("h", robot.heading_rad), ("v", robot.v_m_s), ("c", clear),
                             ("s", state_index.get(cmd.state, 0))):
                rec[key].append(val)
            if clear < 0.0:
                collided = True
                break
            if math.hypot(gx - robot.x_mm, gy - robot.y_mm) <= ep.goal_radius_mm:
                reached = True
                break
    finally:
        cv2.setNumThreads(old_threads)
    parts = {}
    if renderer is not None:
        parts["render"] = renderer.seconds
    if source is not None:
        parts[method] = source.seconds
    out = Episode(world.name, method, np.array(rec["t"]), np.array(rec["x"]),
                  np.array(rec["y"]), np.array(rec["h"]), np.array(rec["v"]),
                  np.array(rec["c"]), np.array(rec["s"], dtype=int), collided, reached,
                  math.hypot(gx - robot.x_mm, gy - robot.y_mm), start_dist,
                  rejected=int(getattr(source, "rejected", 0)), masked=masked,
                  seconds=time.perf_counter() - t_wall, seconds_by_part=parts, fps=ep.fps,
                  hit=nearest_surface(world, robot.x_mm, robot.y_mm) if collided else None)
    return out


# ============================================================================ the benchmark
def _mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if len(xs) else math.nan


def _by_texture(episodes: Sequence[Episode]) -> dict[str, int]:
    """Collisions per texture family of the surface hit (the room's walls: ``photo``)."""
    out = {f: 0 for f in TEXTURE_FAMILIES}
    for e in episodes:
        if e.hit is not None:
            out[e.hit[1]] = out.get(e.hit[1], 0) + 1
    return out


def summarise_method(episodes: Sequence[Episode]) -> dict[str, Any]:
    """One method's metrics over its episodes (module docstring)."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    n = len(episodes)
    reached = [e for e in episodes if e.reached]
    steps = np.zeros(len(STATES))
    for e in episodes:
        if e.state.size:
            steps += np.bincount(e.state, minlength=len(STATES))
    mins = [e.min_clearance_mm for e in episodes]
    collided = sum(e.collided for e in episodes)
    return {
        "episodes": n,
        "collision_rate": collided / n,
        # 50 worlds leave a rate near 0.4 uncertain by about +/-0.13: say so beside it
        "collision_rate_ci95": list(wilson_interval(collided, n)),
        "goal_rate": len(reached) / n,
        "goal_rate_ci95": list(wilson_interval(len(reached), n)),
        "timeout_rate": sum(not e.collided and not e.reached for e in episodes) / n,
        "mean_speed_mm_s": _mean([e.mean_speed_mm_s for e in episodes]),
        "min_clearance_mm": float(np.min(mins)),
        "median_min_clearance_mm": float(np.median(mins)),
        "time_s": _mean([e.time_s for e in reached]),
        "mean_episode_s": _mean([e.time_s for e in episodes]),
        "mean_progress": _mean([1.0 - e.goal_distance_mm / e.start_distance_mm
                                for e in episodes]),
        "state_share": {s: float(c / steps.sum()) if steps.sum() else math.nan
                        for s, c in zip(STATES, steps)},
        "collisions": [e.world for e in episodes if e.collided],
        # what was hit: a flow method cannot see a surface without texture at its resolution
        # (fabric's 2 % ripples, uniform), so the rate is split by the family hit
        "collisions_by_texture": _by_texture(episodes),
        "rejected_frames": sum(e.rejected for e in episodes),
        "masked_share": sum(e.masked for e in episodes)
        / max(1, sum(e.t_s.size for e in episodes)),
        "seconds": sum(e.seconds for e in episodes),
        "ms_per_step": 1e3 * sum(e.seconds for e in episodes)
        / max(1, sum(e.t_s.size for e in episodes)),
    }


#: The per-world outcomes :func:`paired_comparison` compares (keys of a ``per_world`` record's
#: ``methods.<method>``).
PAIRED_OUTCOMES: tuple[str, ...] = ("collided", "reached_goal")


def paired_comparison(per_world_a: Sequence[Mapping[str, Any]], method_a: str,
                      per_world_b: Sequence[Mapping[str, Any]], method_b: str
                      ) -> dict[str, Any]:
    """Two methods on the same worlds, world by world (``per_world`` records of one report or
    of two, joined by world name; worlds only one of them has are left out).

    For each of :data:`PAIRED_OUTCOMES`: how many worlds had it under both methods, under
    ``method_a`` only, under ``method_b`` only, under neither, and the two-sided exact McNemar
    p-value of the difference (:func:`~ttimpact_ros.core.statistics.mcnemar_exact`). The
    same worlds make the comparison far sharper than two independent rates: only the worlds
    where the methods differ count.
    """
    def outcomes(records: Sequence[Mapping[str, Any]], m: str) -> dict[str, Mapping[str, Any]]:
        return {r["name"]: r["methods"][m] for r in records if m in r.get("methods", {})}

    a, b = outcomes(per_world_a, method_a), outcomes(per_world_b, method_b)
    common = [w for w in a if w in b]
    out: dict[str, Any] = {"a": method_a, "b": method_b, "worlds": len(common)}
    for key in PAIRED_OUTCOMES:
        both = sum(bool(a[w][key]) and bool(b[w][key]) for w in common)
        only_a = sum(bool(a[w][key]) and not b[w][key] for w in common)
        only_b = sum(bool(b[w][key]) and not a[w][key] for w in common)
        out[key] = {"both": both, "only_a": only_a, "only_b": only_b,
                    "neither": len(common) - both - only_a - only_b,
                    "p_value": mcnemar_exact(only_a, only_b)}
    return out


def goal_checks(methods: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """The issue's goals (:data:`GOALS`) for the measured methods; ``pass`` is None where a
    method it needs was not run."""
    def get(m: str, k: str) -> float | None:
        return float(methods[m][k]) if m in methods else None

    tti_c, dis_c = get("tti", "collision_rate"), get("dis", "collision_rate")
    tti_v, ora_v = get("tti", "mean_speed_mm_s"), get("oracle", "mean_speed_mm_s")
    out: dict[str, dict[str, Any]] = {
        "tti_collision_rate": {"goal": GOALS["tti_collision_rate"], "value": tti_c,
                               "pass": None if tti_c is None else tti_c <= 0.05},
        "tti_collision_below_dis": {
            "goal": GOALS["tti_collision_below_dis"], "value": [tti_c, dis_c],
            "pass": None if tti_c is None or dis_c is None else tti_c < dis_c},
    }
    ratio = None if tti_v is None or not ora_v else tti_v / ora_v
    out["tti_speed_within_20pct_of_oracle"] = {
        "goal": GOALS["tti_speed_within_20pct_of_oracle"], "value": ratio,
        "pass": None if ratio is None else abs(ratio - 1.0) <= 0.2}
    return out


def benchmark(cfg: BenchmarkConfig, *, log: Callable[[str], Any] | None = None,
              keep: list[tuple[AvoidWorld, dict[str, Episode]]] | None = None,
              partial: Callable[[dict[str, Any]], Any] | None = None) -> dict[str, Any]:
    """Run every method in every world; the report of ``ttimpact avoid``.

    Returns
    -------
    dict
        ``worlds`` (the number of worlds run), ``complete`` (all ``n_worlds`` done),
        ``methods`` (method -> :func:`summarise_method` block), ``goals``, ``settings``,
        ``per_world`` (the world's draw and each method's episode record) and ``seconds``.
        ``keep`` receives ``(world, {method: Episode})`` per world (for plots); ``partial``
        gets the report of the worlds done so far after each one (``complete`` false until
        the last), so a long run that is stopped leaves its largest completed part.
    """
    t0 = time.perf_counter()
    values = benchmark_values(cfg.overrides, cfg.algorithm)
    dis_cals = None
    dis_path = None
    dis_flow = DisSettings(cfg.dis_preset)
    if "dis" in cfg.methods:
        dis_path = Path(cfg.dis_calibration) if cfg.dis_calibration else \
            default_dis_calibration_path()
        dis_cals, dis_flow = load_dis_calibration(dis_path, cfg.dis_preset)
    ctrl = AvoidanceController(cfg.controller)
    episodes: dict[str, list[Episode]] = {m: [] for m in cfg.methods}
    per_world: list[dict[str, Any]] = []
    for i in range(cfg.n_worlds):
        world = make_world(cfg.seed, i, goal_mm=cfg.world_goal_mm)
        got: dict[str, Episode] = {}
        for m in cfg.methods:
            e = run_episode(world, m, values, episode=cfg.episode, controller=ctrl,
                            dis_calibrations=dis_cals, dis_preset=cfg.dis_preset,
                            dis_flow=dis_flow)
            got[m] = e
            episodes[m].append(e)
        per_world.append({**world.to_dict(),
                          "methods": {m: e.record(trajectory=cfg.keep_trajectories)
                                      for m, e in got.items()}})
        if keep is not None:
            keep.append((world, got))
        if log is not None:
            log(f"world {i + 1}/{cfg.n_worlds} {world.name}: " + ", ".join(
                f"{m} {e.outcome} {e.time_s:.1f} s {e.mean_speed_mm_s:.0f} mm/s "
                f"clr {e.min_clearance_mm:.0f}" for m, e in got.items())
                + f" ({sum(e.seconds for e in got.values()):.0f} s)")
        if partial is not None and i + 1 < cfg.n_worlds:
            partial(_report(cfg, values, episodes, per_world, dis_cals, dis_path, t0, dis_flow))
    return _report(cfg, values, episodes, per_world, dis_cals, dis_path, t0, dis_flow)


def _report(cfg: BenchmarkConfig, values: Mapping[str, Any],
            episodes: Mapping[str, Sequence[Episode]], per_world: Sequence[dict[str, Any]],
            dis_cals: Mapping[str, LogisticCalibration] | None, dis_path: Path | None,
            t0: float, dis_flow: DisSettings) -> dict[str, Any]:
    blocks = {m: summarise_method(eps) for m, eps in episodes.items()}
    rfs = ring_fields(values)
    choice = resolve_calibration(values, [rf.name for rf in rfs])
    settle = float(values["warmup_s"]) if cfg.episode.settle_s is None else cfg.episode.settle_s
    settings: dict[str, Any] = {
        "seed": cfg.seed, "quick": cfg.quick, "n_worlds": cfg.n_worlds,
        "goal_mm": cfg.world_goal_mm,
        "methods": list(cfg.methods), "episode": {**asdict(cfg.episode), "settle_s": settle},
        "controller": asdict(cfg.controller),
        "algorithm": int(values["algorithm"]),
        "receptive_fields": list(values["receptive_fields"]),
        "receptive_fields_fallback": list(values["receptive_fields"]) == list(FALLBACK_RING),
        "calibration_file": values["calibration_file"],
        "calibration": {"path": choice.path or None, "source": choice.source,
                        "uncalibrated": choice.uncalibrated},
        "min_flow_angle_deg": _min_flow_angle(values),
        "level_alert_s": values["level_alert_s"], "level_warning_s": values["level_warning_s"],
        "level_monitor_s": values["level_monitor_s"], "warmup_s": values["warmup_s"],
        "overrides": dict(cfg.overrides), "sensor_noise": True,
        "fields": [{"name": rf.name, "azimuth_deg": rf.azimuth_deg} for rf in rfs],
        "truth": "tau = L / v per field: horizontal range at the camera's height along the "
                 "field's azimuth over the robot's forward speed (eq. 15); +inf when still",
    }
    if dis_cals is not None:
        settings["dis"] = {
            "preset": cfg.dis_preset, "calibration_file": str(dis_path),
            "flow": dis_flow.to_dict(),
            "named_fields": [rf.name for rf in rfs if rf.name in dis_cals],
            "transfer": "fields the file does not name: the 'left' curve on "
                        "E0 + (E - E0) / |sin(azimuth)|, E0 its long-TTI asymptote"}
    # tti against every other method measured, on the same worlds
    paired = {f"tti_vs_{m}": paired_comparison(per_world, "tti", per_world, m)
              for m in blocks if m != "tti" and "tti" in blocks}
    return {"worlds": len(per_world), "complete": len(per_world) == cfg.n_worlds,
            "methods": blocks, "goals": goal_checks(blocks), "paired": paired,
            "settings": settings, "per_world": list(per_world),
            "seconds": time.perf_counter() - t0}


# ============================================================================ figures
#: Line colours of the methods in the trajectory figures.
METHOD_COLOURS: dict[str, str] = {"tti": "tab:blue", "dis": "tab:orange", "oracle": "tab:green",
                                  "oracle_lateral": "tab:olive", "none": "tab:red"}


def _draw_world(ax: Any, world: AvoidWorld, episodes: Mapping[str, Episode]) -> None:
    import matplotlib.patches as mpatches  # lazy: start-up time (figures only)

    s = world.scene
    r = s.room
    ax.add_patch(mpatches.Rectangle((r.x0_mm / 1e3, r.y0_mm / 1e3), (r.x1_mm - r.x0_mm) / 1e3,
                                    (r.y1_mm - r.y0_mm) / 1e3, fill=False, lw=1.0, ec="k"))
    for c in s.cylinders:
        ax.add_patch(mpatches.Circle((c.x_mm / 1e3, c.y_mm / 1e3), c.radius_mm / 1e3,
                                     fc="0.55", ec="k", lw=0.5))
    for p in s.panels:
        ax.plot([p.x0_mm / 1e3, p.x1_mm / 1e3], [p.y0_mm / 1e3, p.y1_mm / 1e3], "k-", lw=2.5)
    gx, gy = world.goal_xy_mm
    ax.plot([world.start.x_mm / 1e3], [world.start.y_mm / 1e3], "k^", ms=6)
    ax.plot([gx / 1e3], [gy / 1e3], "k*", ms=10)
    # drawn from "none" (dashed, below) to "tti" (on top): coinciding paths stay visible
    order = [m for m in reversed(ALL_METHODS) if m in episodes] + \
        [m for m in episodes if m not in ALL_METHODS]
    for m in order:
        e = episodes[m]
        col = METHOD_COLOURS.get(m, "k")
        ax.plot(e.x_mm / 1e3, e.y_mm / 1e3, "--" if m == "none" else "-", color=col,
                lw=2.0 if m == "tti" else 1.2, label=f"{m} ({e.outcome})")
        if e.collided and e.x_mm.size:
            ax.plot([e.x_mm[-1] / 1e3], [e.y_mm[-1] / 1e3], "x", color=col, ms=9, mew=2)
    ax.set_aspect("equal")
    ax.set_xlim(r.x0_mm / 1e3 - 0.2, r.x1_mm / 1e3 + 0.2)
    ax.set_ylim(r.y0_mm / 1e3 - 0.2, r.y1_mm / 1e3 + 0.2)
    ax.set_title(f"{world.name} ({', '.join(sorted(set(world.textures)))}; "
                 f"{world.lighting.get('pattern', '')} light)", fontsize=7)
    ax.tick_params(labelsize=6)


def plot_trajectories(kept: Sequence[tuple[AvoidWorld, Mapping[str, Episode]]],
                      out_dir: str | Path, *, per_world: bool = True,
                      overview_max: int = 12) -> list[Path]:
    """Trajectories of each method over the world maps (PNG): ``trajectories.png`` (the
    first ``overview_max`` worlds on one page) and, with ``per_world``, one
    ``world_<index>.png`` each. Returns the paths written."""
    import matplotlib  # lazy: start-up time (matplotlib is only needed for figures)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: start-up time (figures only)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    show = list(kept)[:overview_max]
    if show:
        cols = min(3, len(show))
        rows = math.ceil(len(show) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
        for ax, (world, eps) in zip(axes.ravel(), show):
            _draw_world(ax, world, eps)
        for ax in axes.ravel()[len(show):]:
            ax.axis("off")
        handles, labels = [], []
        for m, col in METHOD_COLOURS.items():
            if any(m in eps for _, eps in show):
                handles.append(plt.Line2D([], [], color=col, lw=1.5))
                labels.append(m)
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
        fig.suptitle("ttimpact avoid: trajectories (x = collision, * = goal; metres)",
                     fontsize=9)
        fig.tight_layout(rect=(0, 0.04, 1, 0.97))
        path = out / "trajectories.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    if per_world:
        for world, eps in kept:
            fig, ax = plt.subplots(figsize=(7, 4))
            _draw_world(ax, world, eps)
            ax.legend(fontsize=7, loc="upper left")
            fig.tight_layout()
            path = out / f"world_{world.index:03d}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
    return written



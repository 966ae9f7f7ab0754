"""One episode of the avoidance benchmark: a method drives the robot from the start to the
goal of one world (docs/results/closed_loop.md, "Episode"). Step ``k`` at ``t = k / fps``: capture at the
current pose, the method's estimates (masked while turning) -> ``controller.update`` ->
``controller.command``, held and goal-seeking, applied over ``[t, t + 1/fps]``; the episode
ends on a collision (the body's clearance below 0,
:func:`~ttimpact_ros.sim.clearance.clearance_mm`), at the goal, or at the time limit.
"""
from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.geometry import N_COLS, N_ROWS, azimuth_of_column
from ttimpact_ros.core.receptive_field import BaseReceptiveField
from ttimpact_ros.processing.avoidance import (AvoidanceConfig, AvoidanceController, Command,
                                               DirectionEstimate, wrap_deg)
from ttimpact_ros.processing.estimation import LEVEL_UNKNOWN, LEVEL_WARNING, level_thresholds
from ttimpact_ros.processing.local_planner import CONTROLLERS, LocalPlanner, PlannerConfig
from ttimpact_ros.processing.obstacle_memory import ObstacleMemory, SpeedLag
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.clearance import clearance_mm
from ttimpact_ros.sim.courses import AvoidWorld, nearest_surface
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng

from ..dis import DisSettings, single_cv2_thread
from .explain import WINDOW_S, StepWindow
from .methods import ALL_METHODS, METHODS, Method, ring_fields
from .robot import Unicycle

__all__ = ["BENCHMARK_CONTROLLER", "CONTROLLERS", "GATE_MODES", "QUICK_TIME_LIMIT_S", "STATES",
           "TIME_LIMIT_S", "Episode", "EpisodeConfig", "Renderer", "run_episode"]

#: Controller states (``Command.state``) counted in ``state_share``.
STATES: tuple[str, ...] = ("cruise", "slow", "turn", "stop", "failsafe")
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
#: Index of each controller state in :data:`STATES` (an episode's ``state`` series).
_STATE_INDEX: dict[str, int] = {s: i for i, s in enumerate(STATES)}
#: Severity of the manoeuvres a held one yields only to (``failsafe`` overrides both).
_SEVERITY: dict[str, int] = {"turn": 1, "stop": 2}
#: Directions the obstacle memory is read in (``EpisodeConfig.memory``): the benchmark
#: controller's field of regard, every 11.25 deg (each reads a sector as wide).
MEMORY_AZIMUTHS_DEG: tuple[float, ...] = tuple(-45.0 + 11.25 * k for k in range(9))


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode's physics and goal seeking (docs/results/closed_loop.md, "Episode")."""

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
    memory: bool = False                   # an obstacle memory on the robot's (perfect) odometry
    controller: str = "reactive"           # CONTROLLERS; "planner" plans on the memory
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
        if self.controller not in CONTROLLERS:
            raise ValueError(f"EpisodeConfig.controller must be one of "
                             f"{', '.join(CONTROLLERS)}, got {self.controller!r}")
        if self.settle_s is not None and not self.settle_s >= 0:
            raise ValueError(f"EpisodeConfig.settle_s must be >= 0, got {self.settle_s!r}")
        if not math.isfinite(self.fps):
            raise ValueError("EpisodeConfig.fps must be finite")


class Renderer:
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


class FalseWarnings:
    """Per frame, the warnings (level WARNING or ALERT) whose truth is more than twice the
    warning level away -- a robot braking or turning for nothing -- counted per texture of
    the surface the field looks at, for the frontal looming field and per frame.

    A field's truth is the nearest surface in its window: the time to impact ``d / v`` of
    each of the window's columns at the camera's height, the shortest of them. That is what a
    field claims (the interpolation readout reports the fastest approach among its window's
    parts, so that a post beside the far background is seen): a field at 45 deg warning of a
    post 0.4 m away in its window's outer columns, while its centre ray meets a wall at 2.8 m,
    is right. Each field's column azimuths come as offsets from its centre
    (``window_offsets_deg``, the columns' centres: +-5 deg for a 6-column ring field; the
    centre ray alone when not given; ``--explain``'s rows sample the window to its edges, every
    1 deg, for the truth they print). Counted beside it, under
    ``"centre:" + key``, is the older measure on the centre ray alone, which calls such a
    warning false; under ``"blank:" + key`` the false warnings that came with NaN seconds
    (the processor's blank-view rule) rather than from a measured time.

    ``counts[key] = [false warnings, field-frames]`` with ``key`` a texture family (of the
    surface on the field's centre ray), or ``"looming"`` for the looming fields; ``frames =
    [frames with a false warning, frames]`` (``centre_frames`` the same on the centre ray).
    Every observed frame counts, the ones standing still after the start included (the truth
    is then +inf, so any warning is false).
    """

    def __init__(self, world: AvoidWorld, warning_s: float, looming: list[bool],
                 window_offsets_deg: list[tuple[float, ...]] | None = None) -> None:
        self.world, self.limit_s, self.looming = world, 2.0 * float(warning_s), looming
        if window_offsets_deg is None:
            window_offsets_deg = [(0.0,)] * len(looming)
        if len(window_offsets_deg) != len(looming):
            raise ValueError(f"window_offsets_deg: one entry per field ({len(looming)}), got "
                             f"{len(window_offsets_deg)}")
        self.offsets = [tuple(float(o) for o in offs) for offs in window_offsets_deg]
        self.height_mm = float(PanoramicCamera().height_mm)
        self.counts: dict[str, list[int]] = {}
        self.frames = [0, 0]
        self.centre_frames = [0, 0]

    def observe(self, robot: Unicycle, ests: list[DirectionEstimate]) -> None:
        """One frame's estimates (what the controller got) at the robot's pose."""
        v = robot.v_m_s * 1000.0
        head = math.degrees(robot.heading_rad)
        textures = self.world.textures
        hit_at = self.world.scene.hit_at
        any_false = any_centre = False
        for e, loom, offs in zip(ests, self.looming, self.offsets):
            az = head + e.azimuth_deg
            dist, which = hit_at(robot.x_mm, robot.y_mm, az, self.height_mm)
            warned = e.level >= LEVEL_WARNING
            centre = warned and (v <= 0 or dist / v > self.limit_s)
            false = centre
            if centre and v > 0:   # the window's other columns, only where it matters
                false = all(hit_at(robot.x_mm, robot.y_mm, az + o, self.height_mm)[0] / v
                            > self.limit_s for o in offs if o != 0.0)
            blank = false and math.isnan(e.time_to_impact_s)
            for key in ("looming" if loom else None,
                        "photo" if which < 0 else textures[which]):
                if key is not None:
                    for k, bad in ((key, false), ("centre:" + key, centre),
                                   ("blank:" + key, blank)):
                        c = self.counts.setdefault(k, [0, 0])
                        c[0] += int(bad)
                        c[1] += 1
            any_false |= false
            any_centre |= centre
        self.frames[0] += int(any_false)
        self.frames[1] += 1
        self.centre_frames[0] += int(any_centre)
        self.centre_frames[1] += 1


def window_offsets_deg(rfs: list[BaseReceptiveField], n_rows: int = N_ROWS,
                       n_cols: int = N_COLS) -> list[tuple[float, ...]]:
    """Each field's window columns as azimuth offsets (deg) from its centre: what
    :class:`FalseWarnings` takes the nearest surface over."""
    out = []
    for rf in rfs:
        cols = rf.flat_indices(n_rows, n_cols)
        if cols is None:
            out.append((0.0,))
            continue
        az = azimuth_of_column(np.unique(cols % n_cols), n_cols)
        out.append(tuple(float(wrap_deg(a - rf.azimuth_deg)) for a in np.atleast_1d(az)))
    return out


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
    #: the last WINDOW_S s before a collision, with the estimates the controller got (for
    #: :func:`~.explain.explain_collision`); None without a collision or estimates
    window: StepWindow | None = None
    #: :class:`FalseWarnings`' counts (``counts``, ``frames`` under the key "frames" and
    #: ``centre_frames`` under "centre:frames");
    #: empty for a method that gives no estimates
    false_warnings: dict[str, list[int]] = field(default_factory=dict)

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
    """Drive one episode of ``method`` in ``world`` (module docstring; docs/results/closed_loop.md).

    Parameters
    ----------
    world : AvoidWorld
    method : one of :data:`~.methods.METHODS`
    values : mapping
        Complete processor parameters (:func:`~.benchmark.benchmark_values`): receptive
        fields, levels, warm-up for every method; the processor itself for ``tti``.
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
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (known: {', '.join(ALL_METHODS)})")
    t_wall = time.perf_counter()
    ep = episode
    settle = float(values["warmup_s"]) if ep.settle_s is None else float(ep.settle_s)
    n_settle = int(round(settle * ep.fps))
    n_drive = int(round(ep.time_limit_s * ep.fps))
    ctrl = controller if controller is not None else AvoidanceController(
        controller_config if controller_config is not None else BENCHMARK_CONTROLLER)
    ctrl.reset()
    kind = METHODS[method]
    run = _Drive(world, ep, ctrl, level_thresholds(values),
                 speed_lag_s=kind.speed_lag_s(values, ep.fps))
    start_dist = run.goal_distance_mm()
    renderer = Renderer(world) if kind.rendered else None
    source = kind(values, world, dis_calibrations=dis_calibrations, dis_flow=dis_flow,
                  dis_preset=dis_preset)
    if source.avoids:
        rfs = ring_fields(values)
        run.false_warnings = FalseWarnings(
            world, run.levels[1], [not rf.needs_translational_flow for rf in rfs],
            window_offsets_deg(rfs))
    dt = 1.0 / ep.fps
    with single_cv2_thread():
        for k in range(n_settle + n_drive):
            t = k * dt
            cmd = run.observe(source, renderer, t, k) if source.avoids else None
            if k < n_settle:                  # brakes on while the pipeline settles
                run.robot.step(0.0, 0.0, dt)
                continue
            if run.drive(t, dt, cmd):
                break
    parts = {}
    if renderer is not None:
        parts["render"] = renderer.seconds
    if source.avoids:
        parts[method] = source.seconds
    return run.episode(method, start_dist, rejected=source.rejected,
                       seconds=time.perf_counter() - t_wall, parts=parts)


class _Drive:
    """The state of one episode's loop: the robot, the turning mask, the manoeuvre being
    held, the last avoiding manoeuvre, and the per-step record."""

    def __init__(self, world: AvoidWorld, ep: EpisodeConfig, ctrl: AvoidanceController,
                 levels: tuple[float, float, float], speed_lag_s: float = 0.0) -> None:
        self.world, self.ep, self.ctrl, self.levels = world, ep, ctrl, levels
        self.speed_lag = SpeedLag(speed_lag_s)
        self.planner = LocalPlanner(PlannerConfig(
            cruise_speed_m_s=ctrl.config.cruise_speed_m_s,
            body_radius_m=ep.body_radius_mm / 1000.0)) if ep.controller == "planner" else None
        self.memory = ObstacleMemory() if ep.memory or self.planner is not None else None
        self.robot = Unicycle(world.start.x_mm, world.start.y_mm, world.start.heading_rad,
                              max_accel_m_s2=ep.max_accel_m_s2,
                              max_yaw_accel_rad_s2=ep.max_yaw_accel_rad_s2)
        self.rec: dict[str, list[float]] = {k: [] for k in ("t", "x", "y", "h", "v", "c", "s")}
        self.collided = self.reached = False
        self.masked = 0
        self.last_avoid_t = -math.inf        # last step the controller turned or stopped
        self.held: Command | None = None     # the manoeuvre being held, and since when
        self.held_t = -math.inf
        self.fast_yaw_t = -math.inf          # last step the robot turned faster than the gate
        self.yaw_sign = 0.0                  # and which way (+1 left)
        # the estimates the controller holds (the last it got) and whether the gate masked
        # this step's, kept over the last WINDOW_S s of driving steps to explain a collision
        # (the poses of those steps are the record's last ones)
        self.seen: list[DirectionEstimate] | None = None
        self.seen_masked = False
        self.recent: deque[tuple[list[DirectionEstimate], bool]] = deque(
            maxlen=max(1, int(round(WINDOW_S * ep.fps))))
        self.false_warnings: FalseWarnings | None = None

    def goal_distance_mm(self) -> float:
        gx, gy = self.world.goal_xy_mm
        return math.hypot(gx - self.robot.x_mm, gy - self.robot.y_mm)

    def goal_bearing_rad(self) -> float:
        """The goal's bearing from the robot's heading (rad, not wrapped)."""
        gx, gy = self.world.goal_xy_mm
        robot = self.robot
        return math.atan2(gy - robot.y_mm, gx - robot.x_mm) - robot.heading_rad

    def observe(self, source: Method, renderer: Renderer | None, t: float, k: int
                ) -> Command:
        """The method's estimates of step ``k`` (masked while turning) into the controller;
        its command."""
        robot, ep = self.robot, self.ep
        raw = renderer.capture(robot.pose, t, k) if renderer is not None else None
        ests = source.estimates(t, raw, robot.heading_rad if ep.derotate else None, robot)
        if abs(robot.w_rad_s) > ep.gate_yaw_rad_s:
            self.fast_yaw_t, self.yaw_sign = t, math.copysign(1.0, robot.w_rad_s)
        if ests is not None and ep.gate_mode != "off" and t - self.fast_yaw_t < ep.gate_settle_s:
            # turning: rotational flow reads as an approach (an EMD or a flow magnitude
            # cannot tell them apart), so nothing is known until the turn is over and the
            # pipeline has settled ("saccadic suppression"). A left turn moves the whole
            # image towards decreasing azimuth, as forward motion moves the right side's:
            # "side" masks only that side.
            ests = [DirectionEstimate(e.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0)
                    if ep.gate_mode == "all" or wrap_deg(e.azimuth_deg) * self.yaw_sign < 0
                    else e for e in ests]
            self.masked += 1
            self.seen_masked = True
        else:
            self.seen_masked = False
        if ests is not None:
            if self.false_warnings is not None:
                self.false_warnings.observe(robot, ests)
            if self.planner is not None:
                self.seen = ests
                return self._plan(t, ests)
            if self.memory is not None:
                ests = self._with_memory(t, ests)
            self.ctrl.update(t, ests)
            self.seen = ests
        elif self.planner is not None:
            return self._plan(t, None)
        return self.ctrl.command(t)

    def _plan(self, t: float, ests: list[DirectionEstimate] | None) -> Command:
        """The planner's command: the memory moved by the odometry of step ``t`` and given
        this frame's estimates (None: a rejected frame, nothing new), steering towards the
        goal."""
        mem, robot, planner = self.memory, self.robot, self.planner
        assert mem is not None and planner is not None
        mem.move(t, robot.x_mm / 1000.0, robot.y_mm / 1000.0, robot.heading_rad)
        self.speed_lag.update(t, robot.v_m_s)
        speed = self.speed_lag.range_speed()     # None while the speed changes
        if ests is not None:
            if speed is not None:
                mem.add(t, ests, speed)
            planner.mark_update(t)
        return planner.command(t, *mem.points(t), preferred_rad=self.goal_bearing_rad())

    def _with_memory(self, t: float, ests: list[DirectionEstimate]
                     ) -> list[DirectionEstimate]:
        """The live estimates and, after them, the memory's in :data:`MEMORY_AZIMUTHS_DEG`
        (the memory moved by the odometry of step ``t``, then given the live ones), its times
        at the current speed like the live ones' (docs/results/closed_loop.md, "The obstacle memory": not
        the default, and why)."""
        mem, robot = self.memory, self.robot
        assert mem is not None
        mem.move(t, robot.x_mm / 1000.0, robot.y_mm / 1000.0, robot.heading_rad)
        mem.add(t, ests, robot.v_m_s)
        return list(ests) + mem.estimates(t, robot.v_m_s, MEMORY_AZIMUTHS_DEG, self.levels)

    def steer(self, t: float, cmd: Command | None) -> tuple[Command, float]:
        """The command to apply at ``t`` (a manoeuvre held for ``hold_s``) and its yaw rate
        (goal seeking while the controller does not steer, ``commit_s`` after the last
        manoeuvre)."""
        ep, robot = self.ep, self.robot
        if cmd is None:                              # "none": no avoidance
            cmd = Command(self.ctrl.config.cruise_speed_m_s, 0.0, "cruise", "no avoidance")
        elif self.planner is not None:               # the planner steers, goal included
            return cmd, cmd.angular_rad_s
        if self.held is not None and t - self.held_t < ep.hold_s and \
                _SEVERITY.get(cmd.state, 0) <= _SEVERITY[self.held.state] and \
                cmd.state != "failsafe":
            cmd = self.held                          # finish the manoeuvre
        elif cmd.state in _SEVERITY:
            self.held, self.held_t = cmd, t
        w = cmd.angular_rad_s
        if cmd.state in _SEVERITY:
            self.last_avoid_t = t
        elif cmd.state in ("cruise", "slow") and t - self.last_avoid_t >= ep.commit_s:
            # the controller does not steer: seek the goal, once the last avoiding
            # manoeuvre is commit_s old (else it turns straight back into the obstacle)
            err = wrap_deg(math.degrees(self.goal_bearing_rad()))
            w = max(-ep.goal_turn_rad_s, min(ep.goal_turn_rad_s,
                                             ep.goal_gain * math.radians(err)))
        return cmd, w

    def drive(self, t: float, dt: float, cmd: Command | None) -> bool:
        """One driving step from ``t``; True when the episode ends (collision or goal)."""
        cmd, w = self.steer(t, cmd)
        robot = self.robot
        robot.step(cmd.linear_m_s, w, dt)
        clear = float(clearance_mm(self.world.scene, robot.x_mm, robot.y_mm)) - \
            self.ep.body_radius_mm
        for key, val in (("t", t + dt), ("x", robot.x_mm), ("y", robot.y_mm),
                         ("h", robot.heading_rad), ("v", robot.v_m_s), ("c", clear),
                         ("s", _STATE_INDEX.get(cmd.state, 0))):
            self.rec[key].append(val)
        if self.seen is not None:
            self.recent.append((self.seen, self.seen_masked))
        if clear < 0.0:
            self.collided = True
        elif self.goal_distance_mm() <= self.ep.goal_radius_mm:
            self.reached = True
        return self.collided or self.reached

    def episode(self, method: str, start_dist: float, *, rejected: int, seconds: float,
                parts: dict[str, float]) -> Episode:
        rec, robot = self.rec, self.robot
        return Episode(self.world.name, method, np.array(rec["t"]), np.array(rec["x"]),
                       np.array(rec["y"]), np.array(rec["h"]), np.array(rec["v"]),
                       np.array(rec["c"]), np.array(rec["s"], dtype=int), self.collided,
                       self.reached, self.goal_distance_mm(), start_dist,
                       rejected=int(rejected), masked=self.masked, seconds=seconds,
                       seconds_by_part=parts, fps=self.ep.fps,
                       hit=nearest_surface(self.world, robot.x_mm, robot.y_mm)
                       if self.collided else None,
                       window=self._window() if self.collided and self.recent else None,
                       false_warnings={} if self.false_warnings is None else
                       {**self.false_warnings.counts, "frames": self.false_warnings.frames,
                        "centre:frames": self.false_warnings.centre_frames})

    def _window(self) -> StepWindow:
        """The kept estimates beside the record's poses of the same (last) steps: once the
        controller had estimates, every driving step appended to both."""
        n = len(self.recent)
        tail = {k: np.asarray(v[-n:]) for k, v in self.rec.items()}
        est = np.asarray([[(e.time_to_impact_s, e.level, e.confidence) for e in ests]
                          for ests, _ in self.recent], float)      # (steps, fields, 3)
        return StepWindow(tail["t"], tail["x"], tail["y"], tail["h"], tail["v"],
                          [STATES[int(s)] for s in tail["s"]], est[:, :, 0],
                          est[:, :, 1].astype(int), est[:, :, 2],
                          np.asarray([m for _, m in self.recent], bool))

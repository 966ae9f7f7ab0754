"""``ttimpact demo``: the main job of ``make demo``.

Runs the simulated camera (a robot driving its loop past textured posts) through the
processor -- ``ttimpact_composed`` in a child process, or ``camera_node`` and
``processor_node`` as two processes with ``--processes`` -- and prints the live estimates
(receptive field, seconds to impact, alert level) in the terminal until interrupted or for
``--duration`` seconds. DDS stays on loopback: the environment must come from
``config/loopback.env`` (``make demo`` does that).

``--closed-loop`` (what ``make demo`` runs): the simulated robot is driven by ``/cmd_vel``
as a unicycle (``camera_node`` with ``sim_motion: cmd_vel``), and ``avoidance_node`` closes
the loop: camera -> processor (the default ring of 16 receptive fields and the frontal
looming field ``ahead``) -> avoidance_node -> cmd_vel -> robot. The controller is the
planner on the obstacle memory (``--controller planner``, the default here; ``reactive`` is
the node's own default, which keeps no memory). Each line shows the controller's state and
command; the robot's *clearance* (the true distance from the camera to the nearest surface,
from the simulator's geometry); the frontal field's seconds and level; the memory (points
remembered, the nearest one ahead as ``range@bearing``, + left) and the planner's free room
straight ahead (m, capped at its 1.5 m horizon), from ``avoidance_node``'s diagnostics; and
the ring's levels, estimated (``est``) and true (``true``: the level of ``L / v`` with ``L``
the simulator's range along each field's azimuth and ``v`` the robot's speed, the
processor's thresholds), one character per field from the rear on the left (+180 deg)
through the heading to the rear on the right: ``.`` CLEAR, ``m`` MONITOR, ``W`` WARNING,
``A`` ALERT, ``?`` UNKNOWN, ``-`` no ground truth (robot standing). A summary (distance,
mean speed, minimum clearance, contacts, time per state, the times ``avoidance_node`` found
the robot blocked, the frontal field's levels, the memory's last state) ends the run.
The processor removes the robot's own rotation with the yaw rate of the simulated robot's
gyro on ``/imu/data``, and of its ``/odom`` where the gyro is stale (``rotation_source:
auto``; ``--no-yaw-compensation`` turns it off); the summary's last line gives the odometry
and IMU samples received and the frames that went uncompensated.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ttimpact_ros.core.config_files import REPO_CONFIG_DIR
from ttimpact_ros.core.receptive_field import parse_receptive_fields, ring_field_name
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import ALGORITHMS
from ttimpact_ros.io.topics import IMU_TOPIC
from ttimpact_ros.processing.avoidance import level_of
from ttimpact_ros.processing.local_planner import CONTROLLERS
from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_MONITOR,
                                                LEVEL_NAMES, LEVEL_UNKNOWN, LEVEL_WARNING,
                                                CalibrationChoice)
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.processing.readouts import calibration_for

COMMAND = "demo"
HELP = "run the simulated camera through the processor and print live time-to-impact estimates"

CONFIG_DIR = REPO_CONFIG_DIR
RECEPTIVE_FIELDS = ["left:90:0:2:8", "right:-90:0:2:8", "front:0:0:4:8", "rear:180:0:4:8"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=20.0,
                        help="seconds to run (0: until interrupted)")
    parser.add_argument("--algorithm", type=int, default=DEFAULT_ALGORITHM, choices=ALGORITHMS,
                        help="processor parameters from config/algorithmN.yaml (default "
                             f"{DEFAULT_ALGORITHM}, the processor's)")
    parser.add_argument("--rate", type=float, default=100.0, help="camera frame rate (Hz)")
    parser.add_argument("--print-hz", type=float, default=2.0, help="lines printed per second")
    parser.add_argument("--processes", action="store_true",
                        help="camera and processor as two processes (default: composed)")
    parser.add_argument("--calibration", type=Path,
                        help="calibration YAML for the processor (default: the processor's "
                             "'auto', config/calibration_algorithmN.yaml)")
    parser.add_argument("--closed-loop", action="store_true",
                        help="drive the simulated robot by avoidance_node's cmd_vel and print "
                             "the ring's levels and the robot's clearance beside ground truth")
    parser.add_argument("--no-yaw-compensation", action="store_true",
                        help="closed loop: do not remove the robot's own rotation (by default "
                             "the processor runs with rotation_source auto on the simulated "
                             "robot's gyro, /imu/data, and its /odom)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="planner",
                        help="closed loop: avoidance_node's controller (default planner: it "
                             "steers on the obstacle memory, which the live print shows)")
    parser.add_argument("--robot-radius", type=float, default=0.1,
                        help="closed loop: the simulated robot's radius (m); a clearance "
                             "below it is a contact, where the robot's bumper stops it")


def processor_calibration(values: dict[str, Any]) -> CalibrationChoice:
    """What the processor with ``values`` uses for each receptive field: its readout's curves,
    the fields it reads from the geometry and those in the flow gap (the processor's own
    :attr:`~ttimpact_ros.processing.frame_processor.FrameProcessor.calibration`)."""
    return calibration_for(values, parse_receptive_fields(values["receptive_fields"]))


def _fmt_tti(t: float) -> str:
    if math.isnan(t):
        return "   n/a"
    if math.isinf(t):
        return "   inf"
    return f"{t:6.2f}"


#: One character per level in the closed-loop ring display.
LEVEL_CHARS = {LEVEL_UNKNOWN: "?", LEVEL_CLEAR: ".", LEVEL_MONITOR: "m", LEVEL_WARNING: "W",
               LEVEL_ALERT: "A"}
#: Camera height of the simulator (mm): ground-truth ranges are taken at the horizon.
CAMERA_HEIGHT_MM = 350.0


def true_levels(scene: Any, x_mm: float, y_mm: float, heading_rad: float, speed_m_s: float,
                azimuths_deg: list[float], thresholds: tuple[float, float, float]
                ) -> list[int | None]:
    """Ground-truth level per field: ``L / v`` (interfaces: tau = L / v) through the
    processor's thresholds; ``None`` while the robot stands (no time to impact defined)."""
    if not speed_m_s > 0.01:
        return [None] * len(azimuths_deg)
    out: list[int | None] = []
    for az in azimuths_deg:
        L = scene.range_at(x_mm, y_mm, math.degrees(heading_rad) + az, CAMERA_HEIGHT_MM)
        out.append(level_of(L / 1000.0 / speed_m_s, *thresholds))
    return out


def ring_text(levels: list[int | None]) -> str:
    return "".join("-" if lv is None else LEVEL_CHARS.get(lv, "?") for lv in levels)


@dataclass
class _DriveLog:
    """What the closed loop's summary says, gathered from every odometry message (one per
    frame) and the diagnostics."""

    n_odom: int = 0
    last_xy: tuple[float, float] | None = None
    distance_m: float = 0.0
    speeds: list[float] = field(default_factory=list)
    min_clear: float = math.inf
    contacts: int = 0          # the camera's bumper: frames whose step was blocked
    state: str = "-"
    state_time: dict[str, int] = field(default_factory=dict)
    yaw_figures: dict[str, str] = field(default_factory=dict)
    avoidance: dict[str, str] = field(default_factory=dict)   # avoidance_node's diagnostics
    ahead_levels: dict[str, int] = field(default_factory=dict)  # the frontal field's lines

    def add_odometry(self, odom: Any, scene: Any, poses: dict[tuple[int, int], Any]) -> None:
        """The new odometry messages: distance, speed, clearance, time in the current state;
        each pose kept by its stamp for the estimate of the same frame."""
        # lazy: the simulator and the node harness, only once the loopback check passed
        from ttimpact_ros.sim.clearance import clearance_mm
        from ttimpact_ros.nodes.harness import stamp_key

        for m in odom.messages[self.n_odom:]:
            pos, tw = m.pose.pose.position, m.twist.twist
            xy = (pos.x * 1000.0, pos.y * 1000.0)
            if self.last_xy is not None:
                self.distance_m += math.hypot(xy[0] - self.last_xy[0],
                                              xy[1] - self.last_xy[1]) / 1000.0
            self.last_xy = xy
            self.speeds.append(tw.linear.x)
            self.min_clear = min(self.min_clear, clearance_mm(scene, *xy) / 1000.0)
            self.state_time[self.state] = self.state_time.get(self.state, 0) + 1
            poses[stamp_key(m.header.stamp)] = m
        self.n_odom = len(odom.messages)
        if len(odom) > 2000:
            odom.trim(200)
            self.n_odom = len(odom)
        if len(poses) > 2000:
            for k in sorted(poses)[:-500]:
                del poses[k]

    def add_diagnostics(self, diag: Any) -> None:
        """The controller's state, the processor's rotation figures, the bumper's contacts."""
        for m in diag.messages[-5:]:
            for st in m.status:
                kv = {k.key: k.value for k in st.values}
                if "avoidance" in st.name:
                    self.state = kv.get("state", self.state)
                    self.avoidance = kv
                elif "odometry_received" in kv:
                    self.yaw_figures = kv
                elif "sim_contacts" in kv:
                    self.contacts = max(self.contacts, int(kv["sim_contacts"]))
        if len(diag) > 500:
            diag.trim(10)

    def print_summary(self, robot_radius: float) -> None:
        """The run's summary lines (module doc)."""
        mean_v = sum(self.speeds) / len(self.speeds) if self.speeds else math.nan
        frames = max(1, sum(self.state_time.values()))
        shares = ", ".join(f"{k} {100.0 * v / frames:.0f} %"
                           for k, v in sorted(self.state_time.items()))
        print(f"summary: {self.distance_m:.2f} m driven, mean speed {mean_v:.3f} m/s, minimum "
              f"clearance {self.min_clear:.3f} m, {self.contacts} frame(s) in contact (bumper: "
              f"clearance < {robot_radius:g} m); time per state: {shares}; blocked "
              f"{self.avoidance.get('stalls', '?')} time(s) (commanded forward, the odometry "
              "still: turned in place)", flush=True)
        lines = max(1, sum(self.ahead_levels.values()))
        levels = ", ".join(f"{k} {100.0 * v / lines:.0f} %"
                           for k, v in sorted(self.ahead_levels.items()))
        print(f"frontal field '{FRONTAL_FIELD}': {levels or 'not in the estimates'} of the "
              "printed lines", flush=True)
        a = self.avoidance
        if "memory.points" in a:
            cleared = ", ".join(f"{k.split('.', 2)[2]} {v}" for k, v in sorted(a.items())
                                if k.startswith("memory.cleared.")) or "never"
            print(f"obstacle memory: {a['memory.points']} points at the end, the nearest ahead "
                  f"{memory_text(a)[1]}; estimate sets not placed (speed changing) "
                  f"{a.get('memory.unsteady_sets', '?')}; emptied: {cleared}", flush=True)
        y = self.yaw_figures
        if y:
            print(f"rotation compensation: {y.get('yaw_compensation', '?')}, odometry "
                  f"received {y.get('odometry_received', '?')}, rejected "
                  f"{y.get('odometry_rejected', '?')}, IMU received "
                  f"{y.get('imu_received', '?')}, rejected {y.get('imu_rejected', '?')}, "
                  f"gyro bias {y.get('gyro_bias_rad_s', '?')} rad/s, frames uncompensated "
                  f"{y.get('frames_uncompensated', '?')} of "
                  f"{y.get('frames_processed', '?')}", flush=True)


#: The frontal looming field of the processor's default ``receptive_fields``.
FRONTAL_FIELD = "ahead"


def memory_text(avoidance: dict[str, str]) -> tuple[str, str, str]:
    """The memory's and the planner's columns from ``avoidance_node``'s diagnostics: the
    points remembered, the nearest one ahead (``range@bearing``, m and degrees, + left;
    ``none``) and the planner's free distance straight ahead (m); ``-`` for a controller
    without a memory."""
    if "memory.points" not in avoidance:
        return "-", "-", "-"
    near = avoidance.get("memory.nearest_ahead_m", "inf")
    if near == "inf":
        near = "none"
    else:
        near = f"{near}@{avoidance.get('memory.nearest_ahead_bearing_deg')}"
    return avoidance["memory.points"], near, avoidance.get("planner.free_ahead_m", "-")


def _ring_lines(now: float, estimate: Any, pose: Any, cmd: Any, scene: Any,
                log: _DriveLog, thresholds: tuple[float, float, float]) -> tuple[str, str]:
    """The closed loop's column header and its line for one estimate and the pose of its
    frame (module doc)."""
    # lazy: the simulator, only once the loopback check passed
    from ttimpact_ros.sim.clearance import clearance_mm

    # from the rear (+180; -180 is the same direction) over the left to the right
    ordered = sorted(estimate.estimates,
                     key=lambda x: -(x.azimuth_deg if x.azimuth_deg > -180 else 180.0))
    pos, tw = pose.pose.pose.position, pose.twist.twist
    heading = 2.0 * math.atan2(pose.pose.pose.orientation.z, pose.pose.pose.orientation.w)
    truth = true_levels(scene, pos.x * 1000.0, pos.y * 1000.0, heading, tw.linear.x,
                        [x.azimuth_deg for x in ordered], thresholds)
    names = [ring_field_name(x.azimuth_deg) for x in ordered]
    marks = "".join("L" if n == "left" else "F" if n == "front" else
                    "R" if n == "right" else " " for n in names)
    ahead = next((x for x in estimate.estimates if x.receptive_field == FRONTAL_FIELD), None)
    if ahead is None:
        ahead_s, ahead_lv = "     -", "-"
    else:
        ahead_s, ahead_lv = _fmt_tti(ahead.time_to_impact_s), LEVEL_CHARS.get(ahead.level, "?")
        name = LEVEL_NAMES.get(ahead.level, "?")
        log.ahead_levels[name] = log.ahead_levels.get(name, 0) + 1
    points, near, room = memory_text(log.avoidance)
    header = (f"{'t [s]':>6}  {'state':<8} {'v [m/s]':>7} {'w [rad/s]':>9} "
              f"{'clear [m]':>9}  {'ahead [s]':>11}  {'mem':>4} {'near@deg':>9} "
              f"{'room [m]':>8}  {'est ' + marks:<{len(marks) + 4}}  {'true ' + marks}")
    line = (f"{now:6.1f}  {log.state:<8} {cmd.linear.x:7.3f} {cmd.angular.z:9.3f} "
            f"{clearance_mm(scene, pos.x * 1000.0, pos.y * 1000.0) / 1000.0:9.3f}  "
            f"{ahead_s:>9} {ahead_lv}  {points:>4} {near:>9} {room:>8}  "
            f"est {ring_text([x.level for x in ordered])}  "
            f"true {ring_text(truth)}")
    return header, line


def _avoidance_loop_nodes(args: argparse.Namespace, odom_topic: str
                          ) -> tuple[list[Any], tuple[float, float, float]]:
    """The closed loop's node processes (not started) and the processor's level thresholds;
    prints what runs."""
    # lazy: the node harness, only once the loopback check passed
    from ttimpact_ros.nodes.harness import NodeProcess

    pvalues: dict[str, Any] = {}
    if args.calibration:
        pvalues["calibration_file"] = str(args.calibration.resolve())
    values = processor_values(pvalues, algorithm=args.algorithm)
    thresholds = (values["level_alert_s"], values["level_warning_s"], values["level_monitor_s"])
    fields = list(values["receptive_fields"])
    calibration = processor_calibration(values)
    # the robot's own turns read as approaches unless removed (docs/results/closed_loop.md: compensated, the
    # benchmark's collisions fell from 0.44 to 0.38 and its goals rose from 0.12 to 0.48)
    yaw_comp = not args.no_yaw_compensation
    pvalues.update(rotation_source="auto" if yaw_comp else "none", odom_topic=odom_topic)
    camera = {"rate_hz": float(args.rate), "sim_motion": "cmd_vel",
              "sim_odom_topic": odom_topic, "cmd_vel_timeout_s": 0.5,
              "sim_robot_radius_m": float(args.robot_radius)}
    pfile = CONFIG_DIR / f"algorithm{args.algorithm}.yaml"
    if args.processes:
        procs = [NodeProcess("processor", pvalues, params_file=pfile),
                 NodeProcess("camera", camera)]
    else:
        procs = [NodeProcess("composed", {**pvalues, **camera}, params_file=pfile)]
    # diagnostics twice per printed line: the memory's columns stay current
    procs.append(NodeProcess("avoidance", {
        "odom_topic": odom_topic, "controller": args.controller,
        "diagnostics_period_s": max(0.1, min(1.0, 0.5 / args.print_hz))}))
    print(f"ttimpact demo --closed-loop: simulated robot among textured posts at {args.rate:g} "
          f"fps -> processor (algorithm #{args.algorithm}, {len(fields)} receptive fields) -> "
          f"avoidance_node (controller: {args.controller}) -> cmd_vel -> robot; Ctrl-C to "
          "stop", flush=True)
    print(f"calibration: {calibration.describe()}", flush=True)
    source = f"on (yaw rate of the gyro on {IMU_TOPIC}, else of {odom_topic})"
    print(f"rotation compensation: {source if yaw_comp else 'off'}", flush=True)
    return procs, thresholds


def _exited(procs: list[Any]) -> bool:
    """Whether a node process has exited (its output's tail then printed on stderr)."""
    dead = next((p for p in procs if not p.alive()), None)
    if dead is not None:
        print(f"ttimpact demo: {dead.kind} exited:\n{dead.output()[-2000:]}", file=sys.stderr)
    return dead is not None


def run_avoidance_loop(args: argparse.Namespace) -> int:
    """camera (cmd_vel robot) -> processor -> avoidance_node -> cmd_vel (module doc)."""
    # lazy: start-up time (rclpy and the node harness), and ROS only after the loopback check
    from ttimpact_ros.nodes.node_bench import require_loopback

    require_loopback()
    from diagnostic_msgs.msg import DiagnosticArray  # lazy: see above
    from geometry_msgs.msg import Twist  # lazy: see above
    from nav_msgs.msg import Odometry  # lazy: see above
    from ttimpact_msgs.msg import TimeToImpactArray  # lazy: see above

    from ttimpact_ros.nodes import qos  # lazy: see above
    from ttimpact_ros.nodes.harness import Probe, stamp_key  # lazy: see above
    from ttimpact_ros.sim.worlds import posts_world  # lazy: the simulator, see above

    odom_topic = "/odom"
    procs, thresholds = _avoidance_loop_nodes(args, odom_topic)
    scene = posts_world(0)
    probe = Probe("ttimpact_demo")
    est = probe.subscribe(TimeToImpactArray, qos.ESTIMATE_TOPIC, qos.reliable_qos(10))
    odom = probe.subscribe(Odometry, odom_topic, qos.reliable_qos(50))
    cmds = probe.subscribe(Twist, "cmd_vel", qos.reliable_qos(50))
    diag = probe.subscribe(DiagnosticArray, qos.DIAGNOSTICS_TOPIC, qos.reliable_qos(50))
    for p in procs:
        p.start()
    start = time.monotonic()
    next_print = 0.0
    poses: dict[tuple[int, int], Any] = {}
    log = _DriveLog()
    header_done = False
    try:
        while args.duration <= 0 or time.monotonic() - start < args.duration:
            time.sleep(0.02)
            if _exited(procs):
                return 1
            log.add_odometry(odom, scene, poses)
            log.add_diagnostics(diag)
            now = time.monotonic() - start
            if now < next_print or not est.messages:
                continue
            next_print = now + 1.0 / args.print_hz
            e = est.messages[-1]
            o = poses.get(stamp_key(e.header.stamp))
            if o is None:
                continue          # the pose of that frame is not in yet: next time
            c = cmds.messages[-1] if cmds.messages else Twist()
            header, line = _ring_lines(now, e, o, c, scene, log, thresholds)
            if not header_done:
                print(header)
                header_done = True
            print(line, flush=True)
            if len(est) > 1000:
                est.trim(10)
            if len(cmds) > 1000:
                cmds.trim(10)
    except KeyboardInterrupt:
        print("ttimpact demo: interrupted", file=sys.stderr)
    finally:
        for p in procs:
            p.close()
        probe.close()
    if not header_done:
        print("ttimpact demo: no estimates received", file=sys.stderr)
        return 1
    log.print_summary(args.robot_radius)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.rate <= 0 or args.print_hz <= 0 or args.duration < 0:
        raise ValueError("--rate and --print-hz must be positive, --duration >= 0")
    if args.closed_loop:
        return run_avoidance_loop(args)
    # lazy: start-up time (rclpy and the node harness), and ROS only after the loopback check
    from ttimpact_ros.nodes.node_bench import require_loopback

    require_loopback()
    from ttimpact_msgs.msg import TimeToImpactArray  # lazy: see above
    from ttimpact_ros.nodes import qos  # lazy: see above
    from ttimpact_ros.nodes.harness import NodeProcess, Probe  # lazy: see above

    params: dict[str, Any] = {"receptive_fields": RECEPTIVE_FIELDS, "rate_hz": float(args.rate)}
    if args.calibration:
        params["calibration_file"] = str(args.calibration.resolve())
    # what the processor will use (the shipped fit of the algorithm unless --calibration)
    calibration = processor_calibration(
        processor_values({k: v for k, v in params.items() if k != "rate_hz"},
                         algorithm=args.algorithm))
    pfile = CONFIG_DIR / f"algorithm{args.algorithm}.yaml"
    if args.processes:
        procs = [NodeProcess("processor", {k: v for k, v in params.items() if k != "rate_hz"},
                             params_file=pfile),
                 NodeProcess("camera", {"rate_hz": float(args.rate)})]
    else:
        procs = [NodeProcess("composed", params, params_file=pfile)]
    print(f"ttimpact demo: simulated robot passing textured posts at {args.rate:g} fps -> "
          f"processor (algorithm #{args.algorithm}, "
          f"{'two processes' if args.processes else 'composed'}); Ctrl-C to stop", flush=True)
    print(f"calibration: {calibration.describe()}", flush=True)
    probe = Probe("ttimpact_demo")
    est = probe.subscribe(TimeToImpactArray, qos.ESTIMATE_TOPIC, qos.reliable_qos(10))
    for p in procs:
        p.start()
    start = time.monotonic()
    next_print = 0.0
    shown = 0
    header_done = False
    try:
        while args.duration <= 0 or time.monotonic() - start < args.duration:
            time.sleep(0.02)
            if _exited(procs):
                return 1
            now = time.monotonic() - start
            if now < next_print or len(est) == shown:
                continue
            next_print = now + 1.0 / args.print_hz
            shown = len(est)
            m = est.messages[-1]
            if not header_done:
                print(f"{'t [s]':>6}  " + "  ".join(
                    f"{e.receptive_field + ' [s]':>10} {'level':<7}" for e in m.estimates))
                header_done = True
            cells = "  ".join(f"{_fmt_tti(e.time_to_impact_s):>10} "
                              f"{LEVEL_NAMES.get(e.level, str(e.level)):<7}"
                              for e in m.estimates)
            print(f"{now:6.1f}  {cells}", flush=True)
            if len(est) > 1000:
                est.trim(10)
                shown = len(est)
    except KeyboardInterrupt:
        print("ttimpact demo: interrupted", file=sys.stderr)
    finally:
        for p in procs:
            p.close()
        probe.close()
    if not header_done:
        print("ttimpact demo: no estimates received", file=sys.stderr)
        return 1
    return 0

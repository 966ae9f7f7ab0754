"""``avoidance_node``: an example controller, ``tti/estimate`` -> ``geometry_msgs/Twist`` on
``cmd_vel`` through :class:`ttimpact_ros.processing.avoidance.AvoidanceController`; with
``enable_stamped_cmd_vel`` (Nav2's name for the same choice) ``geometry_msgs/TwistStamped``
instead, stamped with the node's clock at publication and ``cmd_vel_frame_id`` in the header,
as Jazzy's diff_drive_controller takes on ``~/cmd_vel``.

``controller: reactive`` (the default) slows on MONITOR, turns away from the side with the
shortest time on WARNING, stops (and turns in place) on ALERT. ``controller: planner``
(:mod:`ttimpact_ros.processing.local_planner`) keeps every confident estimate as a point at
``speed x seconds`` in an obstacle memory moved by the odometry of ``odom_topic`` (required
then; ranges only while the speed is steady over ``memory_speed_lag_s``, the estimates'
lag), and steers straight ahead where its corridor is free, else towards the nearest free
heading; bad odometry empties the memory (counted in the diagnostics, logged). Both run on
the node's steady clock: the memory places an estimate set at the odometry pose it arrives
after (a latency of one odometry period, a few mm at walking speed). A command is published
at ``rate_hz`` whatever arrives -- a zero one (``failsafe``) when no estimates were received
for ``stale_timeout_s`` or none ever, so a base without its own command timeout stops too. Staleness is judged by arrival time on the
steady clock, not by the image stamps (a bag replayed with old stamps, or ``use_sim_time``,
must not read as stale or fresh by accident). Optional odometry (``odom_topic``): its speed
goes to the diagnostics; with ``require_odometry`` odometry older than ``max_odom_age_s``
also stops the robot. With odometry, a robot commanded forward that does not move for
``stall_timeout_s`` (a bumper, a wall it never saw: a stopped camera sees nothing
approaching) turns in place for ``stall_turn_s`` instead of pushing on (state ``stop``,
reason ``blocked``; counted as ``stalls``).

State: ``/diagnostics`` (``<node>: avoidance``: state, reason, command, counts) every
``diagnostics_period_s`` and at once on every change of state.
"""
from __future__ import annotations

import math
import sys
import time
from collections import Counter
from typing import Any, Mapping, Sequence

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from ttimpact_msgs.msg import TimeToImpactArray

from ttimpact_ros.io.topics import CMD_VEL_TOPIC
from ttimpact_ros.processing.avoidance import (AvoidanceConfig, AvoidanceController, Command,
                                               DirectionEstimate, StallWatch)
from ttimpact_ros.processing.local_planner import LocalPlanner, PlannerConfig
from ttimpact_ros.processing.obstacle_memory import MemoryConfig, ObstacleMemory, SpeedLag

from . import qos
from .node_params import AVOIDANCE_PARAMS
from .param_bridge import ParamBridge
from .spin import run_node

_CONFIG_KEYS = tuple(AvoidanceConfig.__dataclass_fields__)
_MEMORY_KEYS = ("decay_s", "max_age_s", "max_range_m")


def avoidance_config(values: Mapping[str, Any]) -> AvoidanceConfig:
    """The :class:`AvoidanceConfig` of the node's parameter values (``ValueError``)."""
    return AvoidanceConfig(**{k: float(values[k]) for k in _CONFIG_KEYS})


def planner_config(values: Mapping[str, Any]) -> PlannerConfig:
    """The :class:`PlannerConfig` of the node's ``planner_*`` values, its cruise speed and
    stale timeout the controller's (``ValueError``)."""
    kw = {k: float(values[f"planner_{k}"]) for k in PlannerConfig.__dataclass_fields__
          if f"planner_{k}" in values}
    return PlannerConfig(cruise_speed_m_s=float(values["cruise_speed_m_s"]),
                         stale_timeout_s=float(values["stale_timeout_s"]), **kw)


def memory_config(values: Mapping[str, Any]) -> MemoryConfig:
    """The :class:`MemoryConfig` of the node's ``memory_*`` values (``ValueError``)."""
    return MemoryConfig(**{k: float(values[f"memory_{k}"]) for k in _MEMORY_KEYS})


def check_values(values: Mapping[str, Any]) -> None:
    """Every rule of the node's settings (a refused parameter change names the one broken)."""
    avoidance_config(values)
    planner_config(values)
    memory_config(values)


def direction_estimates(msg: Any) -> list[DirectionEstimate]:
    """The controller's view of a ``TimeToImpactArray``; entries it cannot take (a level out
    of range, a negative time) raise ``ValueError``."""
    return [DirectionEstimate(float(e.azimuth_deg), float(e.time_to_impact_s), int(e.level),
                              float(e.confidence)) for e in msg.estimates]


def nearest_ahead(x_m: np.ndarray, y_m: np.ndarray, body_radius_m: float) -> dict[str, str]:
    """The diagnostics' ``memory.nearest_ahead_m`` and ``memory.nearest_ahead_bearing_deg``
    (robot frame, + left): the nearest remembered point within +-90 deg of the heading, the
    half the planner steers in, and outside the body (the planner ignores a point inside
    it); ``inf`` and ``nan`` where there is none."""
    r = np.hypot(x_m, y_m)
    ahead = np.flatnonzero((x_m >= 0.0) & (r >= body_radius_m))
    if ahead.size == 0:
        return {"memory.nearest_ahead_m": "inf", "memory.nearest_ahead_bearing_deg": "nan"}
    k = ahead[np.argmin(r[ahead])]
    bearing = round(math.degrees(math.atan2(y_m[k], x_m[k]))) + 0   # + 0: no "-0"
    return {"memory.nearest_ahead_m": f"{r[k]:.2f}",
            "memory.nearest_ahead_bearing_deg": f"{bearing:+d}"}


class AvoidanceNode(Node):
    """Estimates -> cmd_vel at a fixed rate, fail safe."""

    def __init__(self, node_name: str = "avoidance_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.params = ParamBridge(self, AVOIDANCE_PARAMS, check=check_values)
        v = self.params.values
        self.controller = AvoidanceController(avoidance_config(v))
        self.planner: LocalPlanner | None = None
        self.memory: ObstacleMemory | None = None
        self.speed_lag: SpeedLag | None = None
        if v["controller"] == "planner":
            if not v["odom_topic"]:
                raise ValueError("controller: planner needs an odom_topic (the memory is moved "
                                 "by odometry)")
            self.planner = LocalPlanner(planner_config(v))
            self.memory = ObstacleMemory(memory_config(v))
            self.speed_lag = SpeedLag(float(v["memory_speed_lag_s"]))
        self._memory_events = 0
        self.unsteady = 0      # estimate sets not remembered: the speed was changing
        self.counts: Counter[str] = Counter()
        self.last_command = Command(0.0, 0.0, "failsafe", "starting")
        self.received = 0
        self.rejected = 0
        self._odom_t: float | None = None
        self._odom_speed = math.nan
        self._stamped = bool(v["enable_stamped_cmd_vel"])
        self._last_frame_id = ""
        self._pub = self.create_publisher(TwistStamped if self._stamped else Twist,
                                          CMD_VEL_TOPIC, qos.reliable_qos(10),
                                          qos_overriding_options=qos.overridable())
        self._diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                           qos.reliable_qos(10))
        self._sub = self.create_subscription(TimeToImpactArray, qos.ESTIMATE_TOPIC,
                                             self._on_estimates, qos.reliable_qos(10))
        self._odom_sub = None
        if v["odom_topic"]:
            self._odom_sub = self.create_subscription(Odometry, v["odom_topic"], self._on_odom,
                                                      qos.sensor_qos(20))
        elif v["require_odometry"]:
            raise ValueError("require_odometry needs an odom_topic")
        # without odometry nothing tells a blocked robot from a free one
        self.stall = StallWatch(float(v["stall_timeout_s"]), float(v["stall_turn_s"])) \
            if v["odom_topic"] else None
        self._turn_sign = 1.0     # the last turn's direction: a blocked robot turns that way
        # steady clock: the fail safe must run whatever /clock does
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / v["rate_hz"], self._tick, clock=steady)
        self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics, clock=steady)
        self.get_logger().info(f"{self._sub.topic_name} -> {self._pub.topic_name} at "
                               f"{v['rate_hz']:g} Hz; {self.controller.config}")

    def _on_estimates(self, msg: TimeToImpactArray) -> None:
        try:
            ests = direction_estimates(msg)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().warning(f"estimates rejected: {exc}", throttle_duration_sec=5.0)
            return
        stamp = float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9
        now = time.monotonic()
        self.controller.update(stamp, ests, received_s=now)
        if self.planner is not None and self.memory is not None and self.speed_lag is not None:
            # speed and pose: the latest odometry's (none yet: nothing can be placed)
            speed = self.speed_lag.range_speed() if self._odom_t is not None else None
            if speed is not None:
                self.memory.add(now, ests, speed)
                self._log_memory_events()
            else:
                self.unsteady += 1
            self.planner.mark_update(now)
        self.received += 1
        self._last_frame_id = msg.header.frame_id

    def _on_odom(self, msg: Odometry) -> None:
        self._odom_t = time.monotonic()
        self._odom_speed = float(msg.twist.twist.linear.x)
        if self.memory is not None and self.speed_lag is not None:
            self.speed_lag.update(self._odom_t, self._odom_speed)
            q = msg.pose.pose.orientation
            yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
            self.memory.move(self._odom_t, float(msg.pose.pose.position.x),
                             float(msg.pose.pose.position.y), yaw)
            self._log_memory_events()

    def _log_memory_events(self) -> None:
        """Log what the memory refused or cleared since the last call (counted in
        ``memory.cleared``)."""
        assert self.memory is not None
        while self.memory.events:
            reason, detail = self.memory.events.popleft()
            self._memory_events += 1
            self.get_logger().warning(f"obstacle memory: {reason}: {detail}",
                                      throttle_duration_sec=2.0)

    def _tick(self) -> None:
        if not self.context.ok():   # SIGINT/SIGTERM shut the context down under a due timer
            return
        if self.params.has_pending:
            self.params.take_pending()
            self.controller.reconfigure(avoidance_config(self.params.values))
            if self.planner is not None and self.memory is not None:
                self.planner.reconfigure(planner_config(self.params.values))
                self.memory.config = memory_config(self.params.values)
            if self.stall is not None:
                self.stall.timeout_s = float(self.params["stall_timeout_s"])
                self.stall.turn_s = float(self.params["stall_turn_s"])
        now = time.monotonic()
        if self.planner is not None and self.memory is not None:
            cmd = self.planner.command(now, *self.memory.points(now))
        else:
            cmd = self.controller.command(now)
        odom_age = math.inf if self._odom_t is None else now - self._odom_t
        if self.params["require_odometry"] and cmd.state != "failsafe" and \
                odom_age > self.params["max_odom_age_s"]:
            cmd = Command(0.0, 0.0, "failsafe", f"odometry stale ({odom_age:.2f} s)")
        if self.stall is not None and cmd.state != "failsafe":
            cmd = self._unless_blocked(now, cmd, odom_age)
        if cmd.angular_rad_s != 0.0:
            self._turn_sign = math.copysign(1.0, cmd.angular_rad_s)
        self._pub.publish(self.command_msg(cmd.linear_m_s, cmd.angular_rad_s))
        self.counts[cmd.state] += 1
        changed = cmd.state != self.last_command.state
        self.last_command = cmd
        if changed:
            if cmd.state in ("failsafe", "stop"):   # rclpy: one severity per call site
                self.get_logger().warning(f"{cmd.state}: {cmd.reason}")
            else:
                self.get_logger().info(f"{cmd.state}: {cmd.reason}")
            self._publish_diagnostics()

    def _unless_blocked(self, now: float, cmd: Command, odom_age: float) -> Command:
        """``cmd``, or an in-place turn while the stall watch says the robot is blocked
        (stale odometry, ``odom_age`` s old, judges nothing)."""
        assert self.stall is not None
        measured = abs(self._odom_speed) if odom_age <= self.params["max_odom_age_s"] \
            else math.nan
        self.stall.update(now, cmd.linear_m_s, measured)
        if not self.stall.blocked(now):
            return cmd
        return Command(0.0, self._turn_sign * float(self.params["alert_turn_rate_rad_s"]),
                       "stop", f"blocked: commanded forward, odometry {measured:.3f} m/s for "
                       f"{self.stall.timeout_s:g} s; turning in place")

    def command_msg(self, linear_m_s: float, angular_rad_s: float) -> Twist | TwistStamped:
        """The command as the configured type: ``Twist``, or ``TwistStamped`` stamped now (the
        node's clock: ROS time, or ``/clock`` under ``use_sim_time``, as the base's)."""
        tw = Twist()
        tw.linear.x, tw.angular.z = float(linear_m_s), float(angular_rad_s)
        if not self._stamped:
            return tw
        out = TwistStamped(twist=tw)
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self.params["cmd_vel_frame_id"]
        return out

    def diagnostics(self) -> DiagnosticStatus:
        cmd = self.last_command
        # the sensor the commands rest on: the estimates' frame (the node's name before any)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: avoidance",
                              hardware_id=self._last_frame_id or self.get_fully_qualified_name())
        st.level = {"failsafe": DiagnosticStatus.ERROR, "stop": DiagnosticStatus.WARN}.get(
            cmd.state, DiagnosticStatus.OK)
        st.message = f"{cmd.state}: {cmd.reason}"
        values = {"state": cmd.state, "reason": cmd.reason,
                  "linear_m_s": f"{cmd.linear_m_s:.3f}",
                  "angular_rad_s": f"{cmd.angular_rad_s:.3f}",
                  "estimates_received": str(self.received),
                  "estimates_rejected": str(self.rejected),
                  "odometry_speed_m_s": f"{self._odom_speed:.3f}",
                  "controller": self.params["controller"]}
        if self.stall is not None:
            values["stalls"] = str(self.stall.stalls)
        if self.memory is not None and self.planner is not None:   # controller: planner
            x, y, _ = self.memory.points(time.monotonic())
            values["memory.points"] = str(x.size)
            values.update(nearest_ahead(x, y, self.planner.config.body_radius_m))
            values["memory.unsteady_sets"] = str(self.unsteady)
            for reason, n in sorted(self.memory.cleared.items()):
                values[f"memory.cleared.{reason}"] = str(n)
            values["planner.heading_deg"] = f"{round(self.planner.heading_deg) + 0:+d}"
            values["planner.free_ahead_m"] = f"{self.planner.free_ahead_m:.2f}"
        for k in ("cruise", "slow", "turn", "stop", "failsafe"):
            values[f"commands.{k}"] = str(self.counts[k])
        st.values = [KeyValue(key=k, value=val) for k, val in values.items()]
        return st

    def _publish_diagnostics(self) -> None:
        if not self.context.ok():
            return
        arr = DiagnosticArray(status=[self.diagnostics()])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(arr)

    def destroy_node(self) -> None:
        try:   # a last zero command: a node that goes away must not leave the robot moving
            self._pub.publish(self.command_msg(0.0, 0.0))
        except Exception:  # noqa: BLE001 - the context may be shutting down
            pass
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(AvoidanceNode, "avoidance_node", args)


if __name__ == "__main__":
    sys.exit(main())

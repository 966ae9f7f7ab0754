"""``scan_node``: ``tti/estimate`` + ``nav_msgs/Odometry`` -> ``sensor_msgs/LaserScan`` on
``tti/scan`` (range = forward speed x time to impact, clipped to the constant ``range_max_m``;
:mod:`ttimpact_ros.processing.ranges` has the geometry and the REP-117 rules,
docs/integration.md the Nav2 and PX4 paths).

One scan per estimate message, stamped with the estimates' stamp (the image's) and, unless
``frame_id`` is set, their ``frame_id`` (the camera's). The odometry sample nearest the image
stamp gives the speed (odometry and camera must stamp on one clock); none within
``max_odom_age_s``, a speed below ``min_speed_m_s`` (a robot standing still), sideslip or
strong rotation give NaN beams -- never a stale number. ``range_min`` is 0 and ``range_max``
is ``range_max_m`` in every scan. ``time_increment`` is 0 (every beam is from the same
image), ``scan_time`` the interval between the last two estimate stamps. ``intensities``
carry the confidences. ``convention: mavros`` publishes the layout MAVROS's
``obstacle_distance`` plugin needs for PX4 (:func:`ttimpact_ros.processing.ranges.to_mavros`)
instead of REP-103/117.
"""
from __future__ import annotations

import sys
from collections import Counter
from typing import Any, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import LaserScan
from ttimpact_msgs.msg import TimeToImpactArray

from ttimpact_ros.io.topics import SCAN_TOPIC
from ttimpact_ros.processing.ranges import (MAVLINK_OBSTACLE_BINS, Motion, MotionBuffer,
                                            ScanConfig, estimates_to_scan, to_mavros)

from . import qos
from .node_params import SCAN_PARAMS
from .param_bridge import ParamBridge
from .spin import run_node

_CONFIG_KEYS = tuple(ScanConfig.__dataclass_fields__)


def scan_config(values: Mapping[str, Any]) -> ScanConfig:
    """The :class:`ScanConfig` of the node's parameter values (``ValueError`` if invalid,
    also when the MAVROS layout would not fit one ``OBSTACLE_DISTANCE`` message)."""
    config = ScanConfig(**{k: float(values[k]) for k in _CONFIG_KEYS})
    if values.get("convention") == "mavros" and config.n_beams + 1 > MAVLINK_OBSTACLE_BINS:
        raise ValueError(f"convention 'mavros' takes at most {MAVLINK_OBSTACLE_BINS - 1} beams "
                         f"(angle_increment_deg {config.angle_increment_deg:g} gives "
                         f"{config.n_beams})")
    return config


def stamp_seconds(stamp: Any) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


class ScanNode(Node):
    """Estimates (+ odometry) -> LaserScan."""

    def __init__(self, node_name: str = "scan_node", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.params = ParamBridge(self, SCAN_PARAMS, check=scan_config)
        v = self.params.values
        self.config = scan_config(v)
        self.motion = MotionBuffer(horizon_s=max(2.0, 2.0 * v["max_odom_age_s"]))
        self.status_counts: Counter[str] = Counter()
        self.published = 0
        self.odometry_received = 0
        self.rejected_odometry = 0
        self._last_stamp: float | None = None
        self._last_status = ""
        self._last_frame_id = ""
        self._pub = self.create_publisher(LaserScan, SCAN_TOPIC, qos.reliable_qos(10),
                                          qos_overriding_options=qos.overridable())
        self._diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                           qos.reliable_qos(10))
        self._sub = self.create_subscription(TimeToImpactArray, qos.ESTIMATE_TOPIC,
                                             self._on_estimates, qos.reliable_qos(10))
        self._odom_sub = None
        if v["odom_topic"]:
            self._odom_sub = self.create_subscription(Odometry, v["odom_topic"], self._on_odom,
                                                      qos.sensor_qos(20))
        self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics)
        self.get_logger().info(
            f"{self._sub.topic_name} + "
            f"{self._odom_sub.topic_name if self._odom_sub else '(no odometry)'} -> "
            f"{self._pub.topic_name}: {self.config.n_beams} beams of "
            f"{self.config.angle_increment_deg:g} deg")

    def _on_odom(self, msg: Odometry) -> None:
        t = msg.twist.twist
        try:
            self.motion.add(Motion(stamp_seconds(msg.header.stamp), t.linear.x, t.linear.y,
                                   t.angular.z))
        except ValueError as exc:
            self.rejected_odometry += 1
            self.get_logger().warning(f"odometry rejected: {exc}", throttle_duration_sec=5.0)
            return
        self.odometry_received += 1

    def _on_estimates(self, msg: TimeToImpactArray) -> None:
        if not self.context.ok():   # SIGINT/SIGTERM shut the context down under a due callback
            return
        if self.params.has_pending:
            self.params.take_pending()
            self.config = scan_config(self.params.values)
            self.motion.horizon_s = max(2.0, 2.0 * self.config.max_odom_age_s)
        stamp = stamp_seconds(msg.header.stamp)
        e = msg.estimates
        try:
            scan = estimates_to_scan(
                stamp, np.array([x.azimuth_deg for x in e], dtype=np.float64),
                np.array([x.elevation_deg for x in e], dtype=np.float64),
                np.array([x.time_to_impact_s for x in e], dtype=np.float64),
                np.array([x.confidence for x in e], dtype=np.float64),
                self.motion.at(stamp), self.config)
        except ValueError as exc:
            self.status_counts["rejected_estimates"] += 1
            self.get_logger().warning(f"estimates rejected: {exc}", throttle_duration_sec=5.0)
            return
        if self.params["convention"] == "mavros":
            scan = to_mavros(scan)
        out = LaserScan()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self.params["frame_id"] or msg.header.frame_id
        self._last_frame_id = out.header.frame_id
        out.angle_min, out.angle_max = scan.angle_min, scan.angle_max
        out.angle_increment = scan.angle_increment
        out.time_increment = 0.0
        dt = stamp - self._last_stamp if self._last_stamp is not None else 0.0
        out.scan_time = float(dt) if 0.0 < dt < 10.0 else 0.0
        self._last_stamp = stamp
        out.range_min, out.range_max = scan.range_min, scan.range_max
        out.ranges = scan.ranges.tolist()
        out.intensities = scan.intensities.tolist()
        self._pub.publish(out)
        self.published += 1
        self.status_counts[scan.status] += 1
        if scan.status != self._last_status:
            if scan.status == "ok":   # rclpy: one severity per call site
                self.get_logger().info("scan: ok")
            else:
                self.get_logger().warning(f"scan: {scan.status} -> NaN ranges")
            self._last_status = scan.status

    def _publish_diagnostics(self) -> None:
        if not self.context.ok():
            return
        # the sensor the scan stands for: its frame (the node's name before the first scan)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: tti scan",
                              hardware_id=self._last_frame_id or self.params["frame_id"]
                              or self.get_fully_qualified_name())
        status = self._last_status or "no estimates"
        st.level = DiagnosticStatus.OK if status == "ok" else DiagnosticStatus.WARN
        st.message = status
        values = {"scans_published": str(self.published),
                  "odometry_received": str(self.odometry_received),
                  "odometry_rejected": str(self.rejected_odometry),
                  "beams": str(self.config.n_beams),
                  "range_max_m": f"{self.config.range_max_m:g}"}
        for k, n in sorted(self.status_counts.items()):
            values[f"status.{k}"] = str(n)
        st.values = [KeyValue(key=k, value=val) for k, val in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(arr)


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ScanNode, "scan_node", args)


if __name__ == "__main__":
    sys.exit(main())

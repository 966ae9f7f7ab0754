"""scan_node, avoidance_node and the simulated robot of camera_node, each in its own process,
through real rclpy publishers and subscribers: LaserScan fields and the REP-117 NaN / inf
rules, stale odometry, the controller's commands and its fail safe, cmd_vel driving the
simulator."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import LaserScan  # noqa: E402
from ttimpact_msgs.msg import TimeToImpact, TimeToImpactArray  # noqa: E402

from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import NodeProcess, Probe, stamp_msg, stamp_s  # noqa: E402
from ttimpact_ros.processing.avoidance import level_of  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_avoidance_probe")
    yield p
    p.close()


def estimates(t: float, fields: dict[float, float], frame_id: str = "cam") -> TimeToImpactArray:
    """A TimeToImpactArray stamped ``t``: ``{azimuth_deg: seconds}``."""
    msg = TimeToImpactArray()
    msg.header.stamp = stamp_msg(t)
    msg.header.frame_id = frame_id
    for az, tau in fields.items():
        lvl = level_of(tau)
        msg.estimates.append(TimeToImpact(
            receptive_field=f"f{az:g}", azimuth_deg=float(az), elevation_deg=0.0,
            time_to_impact_s=float(tau), motion_energy=0.1,
            confidence=0.0 if math.isnan(tau) else 0.9, level=lvl))
    return msg


def odometry(t: float, vx: float, wz: float = 0.0) -> Odometry:
    o = Odometry()
    o.header.stamp = stamp_msg(t)
    o.header.frame_id, o.child_frame_id = "odom", "base_link"
    o.twist.twist.linear.x, o.twist.twist.angular.z = float(vx), float(wz)
    return o


def _beam(scan: LaserScan, az_deg: float) -> float:
    k = int(round((math.radians(az_deg) - scan.angle_min) / scan.angle_increment))
    return float(scan.ranges[k % len(scan.ranges)])


def test_scan_node_refuses_a_mavros_layout_that_does_not_fit():
    """The MAVROS layout repeats one beam: OBSTACLE_DISTANCE's 72 elements hold 71 beams."""
    from ttimpact_ros.nodes.node_params import SCAN_PARAMS
    from ttimpact_ros.nodes.scan_node import scan_config

    values = {p.name: p.default for p in SCAN_PARAMS}
    assert scan_config({**values, "convention": "mavros"}).n_beams == 16
    assert scan_config({**values, "angle_increment_deg": 5.0}).n_beams == 72   # rep103
    with pytest.raises(ValueError, match="at most 71 beams"):
        scan_config({**values, "convention": "mavros", "angle_increment_deg": 5.0})


def _hardware_id(diag, name: str) -> str | None:
    for m in reversed(diag.messages):
        for st in m.status:
            if name in st.name:
                return st.hardware_id
    return None


def test_scan_node_ranges_nan_inf_and_stale_odometry(probe):
    scans = probe.subscribe(LaserScan, "tti/scan", qos.reliable_qos(50))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    est_pub = probe.publisher(TimeToImpactArray, "tti/estimate", qos.reliable_qos(10))
    odom_pub = probe.publisher(Odometry, "/odom", qos.reliable_qos(10))
    with NodeProcess("scan") as node:
        assert probe.wait_for_subscribers(est_pub, timeout=20), node.output()
        assert probe.wait_for_subscribers(odom_pub, timeout=20), node.output()
        assert probe.wait_matched(scans), node.output()
        ring = {90.0: 2.0, -90.0: math.inf, 0.0: math.nan, 45.0: 12.0, -45.0: 1.5}
        t0 = time.time()

        # no odometry yet: every beam NaN, never a number
        est_pub.publish(estimates(t0, ring))
        assert scans.wait_for(1, 10), node.output()
        s = scans.messages[-1]
        assert len(s.ranges) == 16 and np.isnan(np.array(s.ranges)).all()
        assert (s.range_min, s.range_max) == (0.0, 2.5)     # range_max_m, whatever the speed

        # odometry at the image's time: range = 0.5 m/s x seconds
        odom_pub.publish(odometry(t0 + 0.98, 0.5))
        time.sleep(0.3)
        est_pub.publish(estimates(t0 + 1.0, ring))
        assert scans.wait_for(2, 10), node.output()
        s = scans.messages[-1]
        assert stamp_s(s.header.stamp) == pytest.approx(t0 + 1.0, abs=1e-6)
        assert s.header.frame_id == "cam"
        assert s.angle_min == pytest.approx(-math.pi)
        assert s.angle_increment == pytest.approx(math.radians(22.5), rel=1e-6)
        assert s.angle_max == pytest.approx(math.pi - math.radians(22.5), rel=1e-6)
        assert s.time_increment == 0.0 and s.scan_time == pytest.approx(1.0, abs=1e-6)
        assert (s.range_min, s.range_max) == (0.0, 2.5)     # not 0.5 m/s x 10 s
        assert _beam(s, 90.0) == pytest.approx(1.0)       # left, 2 s
        assert _beam(s, -45.0) == pytest.approx(0.75)     # 1.5 s
        assert _beam(s, -90.0) == math.inf                # nothing approaching
        assert _beam(s, 45.0) == math.inf                 # beyond the calibrated 10 s
        assert math.isnan(_beam(s, 0.0))                  # unknown estimate
        assert math.isnan(_beam(s, 135.0))                # no receptive field there
        assert s.intensities[12] == pytest.approx(0.9)    # the confidence at +90 deg

        # the same odometry for an image 1.5 s later: stale -> NaN, not the old speed
        est_pub.publish(estimates(t0 + 2.5, ring))
        assert scans.wait_for(3, 10), node.output()
        s = scans.messages[-1]
        assert np.isnan(np.array(s.ranges)).all() and s.range_max == 2.5

        # fresh odometry below the speed threshold -> NaN
        odom_pub.publish(odometry(t0 + 3.0, 0.01))
        time.sleep(0.3)
        est_pub.publish(estimates(t0 + 3.0, ring))
        assert scans.wait_for(4, 10), node.output()
        assert np.isnan(np.array(scans.messages[-1].ranges)).all()
        assert scans.messages[-1].range_max == 2.5
        # the diagnostics name the sensor: the scans' frame
        assert diag.wait_for(lambda ms: _hardware_id(diag, "tti scan") == "cam", 5), \
            node.output()
        assert node.alive()


def _state(diag, name="avoidance_node"):
    for m in reversed(diag.messages):
        for st in m.status:
            if name in st.name:
                return {kv.key: kv.value for kv in st.values}
    return None


@pytest.mark.slow
def test_avoidance_node_commands_and_fail_safe(probe):
    cmds = probe.subscribe(Twist, "cmd_vel", qos.reliable_qos(200))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    est_pub = probe.publisher(TimeToImpactArray, "tti/estimate", qos.reliable_qos(10))
    params = {"rate_hz": 20.0, "stale_timeout_s": 0.3, "cruise_speed_m_s": 0.4}
    with NodeProcess("avoidance", params) as node:
        assert probe.wait_for_subscribers(est_pub, timeout=20), node.output()
        assert probe.wait_matched(cmds), node.output()
        # nothing received yet: zero commands (fail safe)
        assert cmds.wait_for(3, 10), node.output()
        assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in cmds.messages)

        def drive(fields: dict[float, float], seconds: float) -> float:
            """Publish estimates at 20 Hz; returns the wall time of the last one."""
            end = time.monotonic() + seconds
            while True:
                est_pub.publish(estimates(time.time(), fields))
                sent = time.time()
                if time.monotonic() >= end:
                    return sent
                time.sleep(0.05)

        drive({90.0: math.inf, -90.0: math.inf}, 1.0)
        c = cmds.messages[-1]
        assert (c.linear.x, c.angular.z) == (pytest.approx(0.4), 0.0)           # cruise
        drive({90.0: 1.5, -90.0: 4.0}, 0.8)
        c = cmds.messages[-1]
        assert c.linear.x == pytest.approx(0.4 * 0.3) and c.angular.z == pytest.approx(-1.0)
        drive({90.0: 3.0, -90.0: 0.7}, 0.8)
        c = cmds.messages[-1]
        assert c.linear.x == 0.0 and c.angular.z == pytest.approx(1.0)          # ALERT right
        assert diag.wait_for(lambda ms: (_state(diag) or {}).get("state") == "stop", 5)

        # the estimates stop: a zero command within the timeout (0.3 s) plus one period
        n = len(cmds)
        last = drive({90.0: math.inf, -90.0: math.inf}, 0.5)
        assert cmds.wait_for(lambda ms: any(m.linear.x == 0.0 and m.angular.z == 0.0
                                            for m in ms[n + 5:]), 5), node.output()
        i = next(k for k in range(n + 5, len(cmds))
                 if cmds.messages[k].linear.x == 0.0 and cmds.messages[k].angular.z == 0.0)
        lag = cmds.times[i] - last
        assert 0.25 < lag < 0.3 + 0.05 + 0.25, lag    # timeout + a period + delivery slack
        assert all(m.linear.x == pytest.approx(0.4) for m in cmds.messages[n + 5:i])
        assert diag.wait_for(lambda ms: (_state(diag) or {}).get("state") == "failsafe", 5)
        time.sleep(0.3)
        assert all(m.linear.x == 0.0 and m.angular.z == 0.0 for m in cmds.messages[i:])
        # live parameter change is validated by the controller's own rule
        res = probe.set_parameters("avoidance_node", {"warning_speed_factor": 0.9})
        assert not res[0].successful and "monitor_speed_factor" in res[0].reason
        assert node.alive()


@pytest.mark.slow
def test_avoidance_node_publishes_twist_stamped_with_stamp_and_frame(probe):
    """enable_stamped_cmd_vel: TwistStamped (Jazzy's diff_drive_controller), stamped with the
    node's clock and cmd_vel_frame_id; the diagnostics name the estimates' frame."""
    cmds = probe.subscribe(TwistStamped, "/test_stamped/cmd_vel", qos.reliable_qos(200))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    est_pub = probe.publisher(TimeToImpactArray, "/test_stamped/tti/estimate",
                              qos.reliable_qos(10))
    params = {"enable_stamped_cmd_vel": True, "cmd_vel_frame_id": "base_footprint",
              "cruise_speed_m_s": 0.4}
    with NodeProcess("avoidance", params, extra_ros_args=["-r", "__ns:=/test_stamped"]) as node:
        assert probe.wait_for_subscribers(est_pub, timeout=20), node.output()
        assert probe.wait_matched(cmds), node.output()
        assert cmds.wait_for(3, 10), node.output()
        first = cmds.messages[-1]
        assert (first.twist.linear.x, first.twist.angular.z) == (0.0, 0.0)   # fail safe
        assert diag.wait_for(lambda ms: _hardware_id(diag, "test_stamped/avoidance_node")
                             == "/test_stamped/avoidance_node", 5), node.output()
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            est_pub.publish(estimates(time.time(), {90.0: math.inf, -90.0: math.inf}))
            time.sleep(0.05)
        c = cmds.messages[-1]
        received = cmds.times[-1]
        assert c.header.frame_id == "base_footprint"
        assert c.twist.linear.x == pytest.approx(0.4) and c.twist.angular.z == 0.0
        assert abs(stamp_s(c.header.stamp) - received) < 0.5     # stamped at publication
        stamps = [stamp_s(m.header.stamp) for m in cmds.messages]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))
        assert diag.wait_for(lambda ms: _hardware_id(diag, "test_stamped/avoidance_node")
                             == "cam", 5), node.output()
        assert node.alive()


@pytest.mark.slow
def test_camera_sim_robot_follows_cmd_vel_and_stops_on_timeout(probe):
    odom = probe.subscribe(Odometry, "/test_sim_odom", qos.reliable_qos(500))
    cmd_pub = probe.publisher(Twist, "cmd_vel", qos.reliable_qos(10))
    params = {"sim_motion": "cmd_vel", "cmd_vel_timeout_s": 0.3,
              "sim_odom_topic": "/test_sim_odom", "rate_hz": 50.0}
    with NodeProcess("camera", params) as cam:
        assert probe.wait_for_subscribers(cmd_pub, timeout=20), cam.output()
        assert odom.wait_for(5, 30), cam.output()
        assert all(m.twist.twist.linear.x == 0.0 for m in odom.messages)   # no command: still
        end = time.monotonic() + 1.5
        tw = Twist()
        tw.linear.x, tw.angular.z = 0.3, 0.5
        while time.monotonic() < end:
            cmd_pub.publish(tw)
            time.sleep(0.05)
        moving = [m for m in odom.messages if m.twist.twist.linear.x > 0]
        assert len(moving) > 20, cam.output()
        assert all(m.twist.twist.linear.x == pytest.approx(0.3) and
                   m.twist.twist.angular.z == pytest.approx(0.5) for m in moving)
        n = len(odom)
        time.sleep(1.0)
        later = odom.messages[n:]
        assert later and later[-1].twist.twist.linear.x == 0.0           # timed out: stopped
        # the pose integrates the commands (an arc turning left from the loop's start)
        p = later[-1].pose.pose
        assert p.position.x > 0.1 and p.position.y > 0.0 and p.orientation.z > 0.0
        a, b = moving[0], moving[-1]
        dt = stamp_s(b.header.stamp) - stamp_s(a.header.stamp)
        yaw = [2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w)
               for m in (a, b)]
        assert yaw[1] - yaw[0] == pytest.approx(0.5 * dt, rel=0.1)


def _odometry_at(x: float, y: float, yaw: float, vx: float) -> Odometry:
    o = odometry(time.time(), vx)
    o.pose.pose.position.x, o.pose.pose.position.y = float(x), float(y)
    o.pose.pose.orientation.z, o.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return o


@pytest.mark.slow
def test_avoidance_node_planner_steers_around_remembered_points_and_empties_on_a_jump(probe):
    """controller: planner -- a wall seen ahead (0.7 m at 0.25 m/s) turns the robot and
    slows it; the wall stays remembered after the estimates go clear; an odometry jump
    empties the memory (counted, logged), and the robot cruises again."""
    ns = "/test_planner"
    cmds = probe.subscribe(Twist, f"{ns}/cmd_vel", qos.reliable_qos(200))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    est_pub = probe.publisher(TimeToImpactArray, f"{ns}/tti/estimate", qos.reliable_qos(10))
    odom_pub = probe.publisher(Odometry, f"{ns}/odom", qos.sensor_qos(10))
    params = {"controller": "planner", "odom_topic": "odom", "rate_hz": 20.0,
              "memory_max_age_s": 20.0, "memory_decay_s": 20.0}
    with NodeProcess("avoidance", params, extra_ros_args=["-r", f"__ns:={ns}"]) as node:
        assert probe.wait_for_subscribers(est_pub, timeout=20), node.output()
        assert probe.wait_for_subscribers(odom_pub, timeout=20), node.output()
        assert probe.wait_matched(cmds), node.output()

        def drive(fields: dict[float, float], seconds: float, x: float = 0.0) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                odom_pub.publish(_odometry_at(x, 0.0, 0.0, 0.25))
                est_pub.publish(estimates(time.time(), fields))
                time.sleep(0.05)

        drive({90.0: math.inf, -90.0: math.inf, 0.0: math.inf}, 1.0)
        c = cmds.messages[-1]
        assert (c.linear.x, c.angular.z) == (pytest.approx(0.25), 0.0), node.output()
        drive({0.0: 2.8, 11.0: 2.8, -11.0: 2.8}, 1.0)           # a wall 0.7 m ahead
        c = cmds.messages[-1]
        assert c.angular.z != 0.0 and 0.0 < c.linear.x < 0.25, (c, node.output())
        drive({0.0: math.inf, 90.0: math.inf}, 0.5)             # live fields clear: remembered
        assert cmds.messages[-1].angular.z != 0.0
        assert diag.wait_for(lambda ms: int((_state(diag, f"{ns[1:]}/avoidance_node") or {})
                                            .get("memory.points", "0")) > 10, 5)
        kv = _state(diag, f"{ns[1:]}/avoidance_node") or {}
        # the wall's points: 2.8 s x 0.25 m/s ahead, within the fields' +-11 deg
        assert float(kv["memory.nearest_ahead_m"]) == pytest.approx(0.7, abs=0.05), kv
        assert abs(int(kv["memory.nearest_ahead_bearing_deg"])) <= 11, kv
        assert float(kv["planner.free_ahead_m"]) < 0.7 and kv["planner.heading_deg"] != "+0", kv
        drive({0.0: math.inf, 90.0: math.inf}, 0.5, x=3.0)      # odometry jumps 3 m
        c = cmds.messages[-1]
        assert (c.linear.x, c.angular.z) == (pytest.approx(0.25), 0.0), node.output()
        assert diag.wait_for(lambda ms: (_state(diag, f"{ns[1:]}/avoidance_node") or {})
                             .get("memory.cleared.odometry_jump") == "1", 5), node.output()
        assert "obstacle memory: odometry_jump" in node.output()
        assert node.alive()


def test_avoidance_node_planner_needs_odometry():
    with NodeProcess("avoidance", {"controller": "planner"}) as node:
        assert node.wait(30) not in (None, 0), node.output()
        assert "controller: planner needs an odom_topic" in node.output()


@pytest.mark.slow
def test_avoidance_node_turns_in_place_when_blocked_and_drives_on_once_free(probe):
    """Estimates all clear (a stopped camera sees nothing approaching) while the odometry
    says the commanded robot stands: after stall_timeout_s a turn in place, counted; moving
    again after stall_turn_s, it cruises."""
    ns = "/test_stall"
    cmds = probe.subscribe(Twist, f"{ns}/cmd_vel", qos.reliable_qos(200))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    est_pub = probe.publisher(TimeToImpactArray, f"{ns}/tti/estimate", qos.reliable_qos(10))
    odom_pub = probe.publisher(Odometry, f"{ns}/odom", qos.sensor_qos(10))
    params = {"odom_topic": "odom", "rate_hz": 20.0, "stall_timeout_s": 0.8,
              "stall_turn_s": 1.0}
    with NodeProcess("avoidance", params, extra_ros_args=["-r", f"__ns:={ns}"]) as node:
        assert probe.wait_for_subscribers(est_pub, timeout=20), node.output()
        assert probe.wait_for_subscribers(odom_pub, timeout=20), node.output()
        assert probe.wait_matched(cmds), node.output()

        def drive(speed: float, seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                odom_pub.publish(odometry(time.time(), speed))
                est_pub.publish(estimates(time.time(), {90.0: math.inf, -90.0: math.inf}))
                time.sleep(0.05)

        drive(0.25, 0.5)                                  # moving as commanded: cruise
        c = cmds.messages[-1]
        assert (c.linear.x, c.angular.z) == (pytest.approx(0.25), 0.0), node.output()
        drive(0.0, 0.3)                                   # stuck, not yet stall_timeout_s
        assert cmds.messages[-1].linear.x == pytest.approx(0.25)
        drive(0.0, 0.8)                                   # stuck for longer: blocked
        c = cmds.messages[-1]
        assert c.linear.x == 0.0 and abs(c.angular.z) == pytest.approx(1.0), node.output()
        assert diag.wait_for(lambda ms: (_state(diag, f"{ns[1:]}/avoidance_node") or {})
                             .get("stalls") == "1", 5), node.output()
        assert "blocked: commanded forward" in node.output()
        drive(0.25, 1.2)                                  # free again: the turn ends, cruise
        c = cmds.messages[-1]
        assert (c.linear.x, c.angular.z) == (pytest.approx(0.25), 0.0), node.output()
        assert node.alive()

"""Rotation from a gyro in ``processor_node`` (``rotation_source: imu``): ``sensor_msgs/Imu``
angular velocities on ``/imu/data`` -> the mount -> the bias learnt while still -> the
camera's yaw at each image stamp -> the pipeline removes the camera's own rotation. Through
real rclpy publishers, in another process.

A camera standing still for 2 s, then turning on the spot at 1 rad/s in a still world; its
IMU is mounted upside down (``imu_mount_roll_deg: 180``: the IMU's z axis points down, so it
reads the left turn as negative) and reads a bias of 0.5 deg/s plus white noise; the images carry a sensor's noise. With the
mount given, the turn is compensated (nothing approaches) and the bias is learnt; with the
mount left out, the compensation turns the wrong way and a side reads an approach. The IMU
then stops while the camera goes on turning: the frames it no longer covers are processed
uncompensated, counted and logged, and estimates keep coming.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("ttimpact_msgs.msg", reason="ttimpact_msgs not built")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import Image, Imu  # noqa: E402

from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.core.geometry import N_COLS, N_ROWS, azimuth_of_column  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (NodeProcess, Probe, image, latched_outputs,  # noqa: E402
                                        stamp_msg, stamp_s)

pytestmark = pytest.mark.ros

N_STILL, N_TURN, N_STALE = 200, 250, 60     # 2 s still, 2.5 s turning, 0.6 s without IMU
T0 = 300.0
RATE = 1.0
BIAS = math.radians(0.5)                    # in the camera's yaw, rad/s
NOISE = 0.01                                # rad/s per sample
#: the images' noise (of 1): a sensor's. On noise-free images the interpolation readout's t
#: statistic finds "evidence" in the 1e-4 rad per frame the gyro's noise leaves in the yaw
IMAGE_NOISE = 0.005
PARAMS = {"qos_overrides./camera/image_raw.subscription.reliability": "reliable",
          "qos_overrides./camera/image_raw.subscription.depth": 1000,
          "qos_overrides./imu/data.subscription.reliability": "reliable",
          "qos_overrides./imu/data.subscription.depth": 1000,
          "rotation_source": "imu", "max_imu_age_s": 0.1,
          "publish_lptc": False, "warmup_s": 0.5,
          **latched_outputs("tti/estimate")}


def _world(azimuth_deg: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(7)
    k = rng.integers(2, 40, 24)
    amp = rng.uniform(0.05, 0.15, 24)
    ph = rng.uniform(0, 2 * np.pi, 24)
    a = np.radians(azimuth_deg)[:, None]
    s = (amp * np.cos(k * a + ph)).sum(axis=-1) / amp.sum()
    rows = 1.0 + 0.3 * np.sin(np.arange(N_ROWS) / 5.0)[:, None]
    return (0.5 + 0.3 * rows * s[None, :]).astype(np.float32)


def _yaw(k: int) -> float:
    return 0.0 if k < N_STILL else RATE * (k - N_STILL) * 0.01


def _imu(t: float, yaw_rate: float, rng: np.random.Generator) -> Imu:
    """The upside-down IMU's reading: x along the camera's x, z down (roll 180 deg)."""
    msg = Imu()
    msg.header.stamp = stamp_msg(t)
    msg.angular_velocity.x = 0.3 + NOISE * rng.standard_normal()   # (a roll rate: ignored)
    msg.angular_velocity.y = NOISE * rng.standard_normal()
    msg.angular_velocity.z = -(yaw_rate + BIAS + NOISE * rng.standard_normal())
    return msg


def _run(probe: Probe, mount_roll_deg: float) -> tuple[list, dict, str]:
    params = {**PARAMS, "imu_mount_roll_deg": mount_roll_deg}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    img_pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(1000))
    imu_pub = probe.publisher(Imu, "/imu/data", qos.reliable_qos(1000))
    cols = azimuth_of_column(np.arange(N_COLS))
    rng = np.random.default_rng(11)
    try:
        with NodeProcess("processor", params) as proc:
            assert probe.wait_for_subscribers(img_pub, 1, 60), proc.output()
            assert probe.wait_for_subscribers(imu_pub, 1, 30), proc.output()
            assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
            n = N_STILL + N_TURN + N_STALE
            imu_pub.publish(_imu(T0 - 0.01, 0.0, rng))     # one sample ahead of the images
            time.sleep(0.3)
            for k in range(n):
                t = T0 + k * 0.01
                if k < N_STILL + N_TURN:
                    imu_pub.publish(_imu(t, RATE if k >= N_STILL else 0.0, rng))
                frame = _world(cols + math.degrees(_yaw(k))) + IMAGE_NOISE * rng.standard_normal(
                    (N_ROWS, N_COLS)).astype(np.float32)
                img_pub.publish(image(frame, "32FC1", t))
                time.sleep(0.01)
            assert est.wait_for(lambda ms: len(ms) >= n, 30), (len(est.messages),
                                                                proc.output())
            time.sleep(1.2)                       # a diagnostics period after the stream
            assert proc.alive(), proc.output()
            figures = {kv.key: kv.value for kv in diag.messages[-1].status[0].values}
            return list(est.messages), figures, proc.output()
    finally:
        for c in (est, diag):
            probe.node.destroy_subscription(c.subscription)
        for p in (img_pub, imu_pub):
            probe.node.destroy_publisher(p)


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_gyro_probe")
    yield p
    p.close()


def _finite_share(msgs: list, side: str) -> float:
    """Share of the turning frames covered by the IMU (after 0.5 s of turn) in which some
    field of ``side`` (azimuth sign) reports a finite time to impact."""
    sign = 1.0 if side == "left" else -1.0
    lo, hi = T0 + (N_STILL + 50) * 0.01, T0 + (N_STILL + N_TURN - 1) * 0.01
    turning = [m for m in msgs if lo <= stamp_s(m.header.stamp) <= hi]
    hits = [any(math.isfinite(e.time_to_impact_s) for e in m.estimates
                if e.azimuth_deg * sign > 0 and e.receptive_field != "ahead")
            for m in turning]
    return sum(hits) / len(hits)


def test_a_rotated_gyro_compensates_a_turn_learns_its_bias_and_reports_going_stale(probe):
    msgs, fig, log = _run(probe, mount_roll_deg=180.0)
    # the turn is compensated: nothing approaches on either side
    assert _finite_share(msgs, "right") < 0.02, _finite_share(msgs, "right")
    assert _finite_share(msgs, "left") < 0.02, _finite_share(msgs, "left")
    assert fig["yaw_compensation"] == "on (/imu/data)" and fig["rotation_source"] == "imu"
    assert fig["imu_received"] == str(N_STILL + N_TURN + 1) and fig["imu_rejected"] == "0"
    # the bias, learnt over ~1.1 s of the still stretch (after the 1 s window filled; the
    # noise leaves 0.01 / sqrt(110) = 0.001 rad/s), and not from the turn
    assert float(fig["gyro_bias_rad_s"]) == pytest.approx(BIAS, abs=0.004)
    assert 0.8 < float(fig["gyro_still_s"]) < 1.2
    # the IMU stopped 0.6 s before the images: the frames after max_imu_age_s (0.1 s) are
    # processed without compensation, counted and logged; none is dropped
    n = N_STILL + N_TURN + N_STALE
    assert len(msgs) == n and fig["frames_processed"] == str(n)
    uncompensated = int(fig["frames_uncompensated"])
    assert N_STALE - 12 <= uncompensated <= N_STALE, uncompensated
    assert int(fig["frames_rotation_imu"]) == n - uncompensated
    assert "no fresh rotation data (/imu/data)" in log, log[-2000:]


def test_without_its_mount_the_upside_down_gyro_turns_the_compensation_the_wrong_way(probe):
    msgs, fig, _ = _run(probe, mount_roll_deg=0.0)
    # the yaw runs backwards: the images turn twice as fast, and a side reads an approach
    assert max(_finite_share(msgs, "right"), _finite_share(msgs, "left")) > 0.8
    # and the bias is read with the wrong sign, as the mount says
    assert float(fig["gyro_bias_rad_s"]) == pytest.approx(-BIAS, abs=0.004)

"""Rotation compensation in ``processor_node`` (``rotation_source``): odometry yaw rates on
``/odom``, or a gyro's angular velocity on ``/imu/data`` -> the camera's yaw at each image
stamp -> the pipeline removes the camera's own rotation (core/derotation.py). Through real
rclpy publishers, in another process.

A camera turning on the spot at 1 rad/s in a still world: uncompensated, the side the turn
moves front-to-back reads an approach (rotational flow looks like translational flow to an
EMD); compensated, every field reads nothing approaching. A NaN odometry sample is rejected
and counted, and the node goes on.

The gyro (``rotation_source: imu``): the camera stands still for 2 s, then turns; its IMU
is mounted upside down (``imu_mount_roll_deg: 180``: its z axis points down, so it reads the
left turn as negative) and reads a bias of 0.5 deg/s plus white noise; the images carry a
sensor's noise. With the mount given, the turn is compensated and the bias learnt; with the
mount left out, the compensation turns the wrong way and a side reads an approach. The IMU
then stops while the camera goes on turning: the frames it no longer covers are processed
uncompensated, counted and logged, and estimates keep coming.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import Image, Imu  # noqa: E402

from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.core.geometry import N_COLS, N_ROWS, azimuth_of_column  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (NodeProcess, Probe, image, latched_outputs,  # noqa: E402
                                        stamp_msg, stamp_s)

pytestmark = pytest.mark.ros

N_STILL, N_TURN = 100, 250          # 1 s still, 2.5 s turning left at 1 rad/s
T0 = 200.0
RATE = 1.0
PARAMS = {"qos_overrides./camera/image_raw.subscription.reliability": "reliable",
          "qos_overrides./camera/image_raw.subscription.depth": 1000,
          "qos_overrides./odom.subscription.reliability": "reliable",
          "qos_overrides./odom.subscription.depth": 1000,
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


def _odometry(k: int, t: float) -> list:
    """The odometry of frame ``k``: its yaw rate, and once a NaN sample to be rejected."""
    odom = Odometry()
    odom.header.stamp = stamp_msg(t)
    odom.twist.twist.angular.z = RATE if k >= N_STILL else 0.0
    if k != N_STILL // 2:
        return [odom]
    bad = Odometry()
    bad.header.stamp = stamp_msg(t - 0.005)
    bad.twist.twist.angular.z = math.nan
    return [bad, odom]


def _stream(probe: Probe, params: dict, rates: list, n: int, t0: float, yaw_of: Any, *,
            image_noise: float = 0.0) -> tuple[list, dict, str]:
    """``n`` images of the still world seen at ``yaw_of(k)``, stamped ``t0 + k / 100``, each
    after the yaw-rate messages ``make(k, t)`` of every ``(type, topic, make)`` in ``rates``
    (one ``make(-1, t0 - 0.01)`` ahead of the stream; ``make`` None: the topic is not
    subscribed) through a processor with ``params``: its estimates, last diagnostics and
    output."""
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    img_pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(1000))
    pubs = [(probe.publisher(kind, topic, qos.reliable_qos(1000)), make)
            for kind, topic, make in rates]
    cols = azimuth_of_column(np.arange(N_COLS))
    rng = np.random.default_rng(11)
    try:
        with NodeProcess("processor", params) as proc:
            assert probe.wait_for_subscribers(img_pub, 1, 60), proc.output()
            for pub, make in pubs:
                assert make is None or probe.wait_for_subscribers(pub, 1, 30), proc.output()
            assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
            # the rates and images are separate topics, delivered in no guaranteed order: one
            # sample ahead of the stream, so the first image cannot outrun every sample
            _publish_rates(pubs, -1, t0 - 0.01)
            time.sleep(0.3)
            for k in range(n):
                t = t0 + k * 0.01
                _publish_rates(pubs, k, t)
                # column c looks along world azimuth azimuth_of_column(c) + yaw
                frame = _world(cols + math.degrees(yaw_of(k)))
                if image_noise:
                    frame = frame + image_noise * rng.standard_normal(frame.shape).astype(
                        np.float32)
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
        for p in [img_pub, *(pub for pub, _ in pubs)]:
            probe.node.destroy_publisher(p)


def _publish_rates(pubs: list, k: int, t: float) -> None:
    for pub, make in pubs:
        for msg in make(k, t) if make is not None else ():
            pub.publish(msg)


def _run(probe: Probe, compensate: bool) -> tuple[list, dict]:
    params = {**PARAMS, "yaw_compensation": compensate}
    make = _odometry if compensate else None
    msgs, figures, _ = _stream(probe, params, [(Odometry, "/odom", make)], N_STILL + N_TURN,
                               T0, _yaw)
    return msgs, figures


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_yaw_probe")
    yield p
    p.close()


def _finite_share(msgs: list, side: str, start_s: float = T0 + (N_STILL + 50) * 0.01,
                  end_s: float = math.inf) -> float:
    """Share of the turning frames (default: after 0.5 s of turn) in which some calibrated
    field of ``side`` (azimuth sign) reports a finite time to impact."""
    sign = 1.0 if side == "left" else -1.0
    turning = [m for m in msgs if start_s <= stamp_s(m.header.stamp) <= end_s]
    hits = [any(math.isfinite(e.time_to_impact_s) for e in m.estimates
                if e.azimuth_deg * sign > 0 and e.receptive_field != "ahead")
            for m in turning]
    return sum(hits) / len(hits)


@pytest.mark.slow
def test_a_turn_on_the_spot_reads_as_an_approach_unless_compensated(probe):
    raw, raw_fig = _run(probe, compensate=False)
    comp, comp_fig = _run(probe, compensate=True)
    # uncompensated: a left turn moves the right side's image front-to-back, as forward
    # motion does: the right side reads an approach
    assert _finite_share(raw, "right") > 0.8, _finite_share(raw, "right")
    assert raw_fig["yaw_compensation"] == "off" and raw_fig["odometry_received"] == "0"
    # compensated: nothing approaches on either side
    assert _finite_share(comp, "right") < 0.02, _finite_share(comp, "right")
    assert _finite_share(comp, "left") < 0.02, _finite_share(comp, "left")
    assert comp_fig["yaw_compensation"] == "on (/odom)"
    n = N_STILL + N_TURN
    assert comp_fig["odometry_rejected"] == "1"                 # the NaN sample
    assert int(comp_fig["odometry_received"]) == n + 1           # with the priming sample
    # every image stamp lies within the odometry (same stamps): none went uncompensated
    assert comp_fig["frames_uncompensated"] == "0"
    assert len(comp) == n and comp_fig["frames_processed"] == str(n)


G_STILL, G_TURN, G_STALE = 200, 250, 60     # 2 s still, 2.5 s turning, 0.6 s without IMU
G_T0 = 300.0
BIAS = math.radians(0.5)                    # in the camera's yaw, rad/s
NOISE = 0.01                                # rad/s per sample
#: the images' noise (of 1): a sensor's. On noise-free images the interpolation readout's t
#: statistic finds "evidence" in the 1e-4 rad per frame the gyro's noise leaves in the yaw
IMAGE_NOISE = 0.005
G_PARAMS = {**PARAMS, "qos_overrides./imu/data.subscription.reliability": "reliable",
            "qos_overrides./imu/data.subscription.depth": 1000,
            "rotation_source": "imu", "max_imu_age_s": 0.1}


def _gyro_yaw(k: int) -> float:
    return 0.0 if k < G_STILL else RATE * (k - G_STILL) * 0.01


def _upside_down_imu(rng: np.random.Generator) -> Any:
    """The upside-down IMU's readings of frame ``k``: x along the camera's x, z down (roll
    180 deg); none once the IMU stopped."""
    def make(k: int, t: float) -> list:
        if k >= G_STILL + G_TURN:
            return []
        msg = Imu()
        msg.header.stamp = stamp_msg(t)
        msg.angular_velocity.x = 0.3 + NOISE * rng.standard_normal()  # (a roll rate: ignored)
        msg.angular_velocity.y = NOISE * rng.standard_normal()
        rate = RATE if k >= G_STILL else 0.0
        msg.angular_velocity.z = -(rate + BIAS + NOISE * rng.standard_normal())
        return [msg]
    return make


def _gyro_run(probe: Probe, mount_roll_deg: float) -> tuple[list, dict, str]:
    params = {**G_PARAMS, "imu_mount_roll_deg": mount_roll_deg}
    make = _upside_down_imu(np.random.default_rng(5))
    return _stream(probe, params, [(Imu, "/imu/data", make)], G_STILL + G_TURN + G_STALE,
                   G_T0, _gyro_yaw, image_noise=IMAGE_NOISE)


#: the turning frames the IMU covers, after 0.5 s of turn
G_TURNING = (G_T0 + (G_STILL + 50) * 0.01, G_T0 + (G_STILL + G_TURN - 1) * 0.01)


def test_a_rotated_gyro_compensates_a_turn_learns_its_bias_and_reports_going_stale(probe):
    msgs, fig, log = _gyro_run(probe, mount_roll_deg=180.0)
    # the turn is compensated: nothing approaches on either side
    for side in ("right", "left"):
        assert _finite_share(msgs, side, *G_TURNING) < 0.02, _finite_share(msgs, side,
                                                                           *G_TURNING)
    assert fig["yaw_compensation"] == "on (/imu/data)" and fig["rotation_source"] == "imu"
    assert fig["imu_received"] == str(G_STILL + G_TURN + 1) and fig["imu_rejected"] == "0"
    # the bias, learnt over ~1 s of the still stretch (after the 1 s window filled; the
    # noise leaves 0.01 / sqrt(100) = 0.001 rad/s), and not from the turn
    assert float(fig["gyro_bias_rad_s"]) == pytest.approx(BIAS, abs=0.004)
    assert 0.8 < float(fig["gyro_still_s"]) < 1.7
    # the IMU stopped 0.6 s before the images: the frames after max_imu_age_s (0.1 s) are
    # processed without compensation, counted and logged; none is dropped
    n = G_STILL + G_TURN + G_STALE
    assert len(msgs) == n and fig["frames_processed"] == str(n)
    uncompensated = int(fig["frames_uncompensated"])
    assert G_STALE - 12 <= uncompensated <= G_STALE, uncompensated
    assert int(fig["frames_rotation_imu"]) == n - uncompensated
    assert "no fresh rotation data (/imu/data)" in log, log[-2000:]


def test_without_its_mount_the_upside_down_gyro_turns_the_compensation_the_wrong_way(probe):
    msgs, fig, _ = _gyro_run(probe, mount_roll_deg=0.0)
    # the yaw runs backwards: the images turn twice as fast, and a side reads an approach
    assert max(_finite_share(msgs, s, *G_TURNING) for s in ("right", "left")) > 0.8
    # and the bias is read with the wrong sign, as the mount says
    assert float(fig["gyro_bias_rad_s"]) == pytest.approx(-BIAS, abs=0.004)


def test_auto_takes_the_gyro_first_and_the_odometry_when_it_stops_without_a_jump(probe):
    """``rotation_source: auto`` with both: the gyro (upside down, biased) while it streams,
    then the odometry, whose integral has another zero; the turn stays compensated across
    the change and no frame goes uncompensated."""
    params = {**G_PARAMS, "rotation_source": "auto", "imu_mount_roll_deg": 180.0,
              "qos_overrides./odom.subscription.reliability": "reliable",
              "qos_overrides./odom.subscription.depth": 1000}

    def odometry(k: int, t: float) -> list:
        odom = Odometry()
        odom.header.stamp = stamp_msg(t)
        odom.twist.twist.angular.z = RATE if k >= G_STILL else 0.0
        return [odom]

    rates = [(Imu, "/imu/data", _upside_down_imu(np.random.default_rng(5))),
             (Odometry, "/odom", odometry)]
    n = G_STILL + G_TURN + G_STALE
    msgs, fig, _ = _stream(probe, params, rates, n, G_T0, _gyro_yaw, image_noise=IMAGE_NOISE)
    whole_turn = (G_TURNING[0], math.inf)
    for side in ("right", "left"):
        assert _finite_share(msgs, side, *whole_turn) < 0.02, _finite_share(msgs, side,
                                                                            *whole_turn)
    assert fig["yaw_compensation"] == "on (/imu/data, /odom)"
    assert fig["frames_uncompensated"] == "0"
    # the gyro covers its frames and max_imu_age_s (0.1 s) beyond; the odometry the rest
    used_odom = int(fig["frames_rotation_odom"])
    assert G_STALE - 12 <= used_odom <= G_STALE, used_odom
    assert int(fig["frames_rotation_imu"]) == n - used_odom

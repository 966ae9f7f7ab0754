"""Rotation compensation in ``processor_node`` (``yaw_compensation``): odometry yaw rates on
``/odom`` -> the camera's yaw at each image stamp -> the pipeline removes the camera's own
rotation (core/derotation.py). Through real rclpy publishers, in another process.

A camera turning on the spot at 1 rad/s in a still world: uncompensated, the side the turn
moves front-to-back reads an approach (rotational flow looks like translational flow to an
EMD); compensated, every field reads nothing approaching. A NaN odometry sample is rejected
and counted, and the node goes on.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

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


def _run(probe: Probe, compensate: bool) -> tuple[list, dict]:
    params = {**PARAMS, "yaw_compensation": compensate}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    img_pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(1000))
    odom_pub = probe.publisher(Odometry, "/odom", qos.reliable_qos(1000))
    cols = azimuth_of_column(np.arange(N_COLS))
    try:
        with NodeProcess("processor", params) as proc:
            assert probe.wait_for_subscribers(img_pub, 1, 60), proc.output()
            if compensate:
                assert probe.wait_for_subscribers(odom_pub, 1, 30), proc.output()
            assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
            n = N_STILL + N_TURN
            # odometry and images are separate topics, delivered in no guaranteed order: one
            # sample ahead of the stream, so the first image cannot outrun every sample
            prime = Odometry()
            prime.header.stamp = stamp_msg(T0 - 0.01)
            odom_pub.publish(prime)
            time.sleep(0.3)
            for k in range(n):
                t = T0 + k * 0.01
                odom = Odometry()
                odom.header.stamp = stamp_msg(t)
                odom.twist.twist.angular.z = RATE if k >= N_STILL else 0.0
                if k == N_STILL // 2:
                    bad = Odometry()
                    bad.header.stamp = stamp_msg(t - 0.005)
                    bad.twist.twist.angular.z = math.nan
                    odom_pub.publish(bad)
                odom_pub.publish(odom)
                # column c looks along world azimuth azimuth_of_column(c) + yaw
                img_pub.publish(image(_world(cols + math.degrees(_yaw(k))), "32FC1", t))
                time.sleep(0.01)
            assert est.wait_for(lambda ms: len(ms) >= n, 30), (len(est.messages),
                                                                proc.output())
            time.sleep(1.2)                       # a diagnostics period after the stream
            assert proc.alive(), proc.output()
            figures = {kv.key: kv.value for kv in diag.messages[-1].status[0].values}
            return list(est.messages), figures
    finally:
        for c in (est, diag):
            probe.node.destroy_subscription(c.subscription)
        for p in (img_pub, odom_pub):
            probe.node.destroy_publisher(p)


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_yaw_probe")
    yield p
    p.close()


def _finite_share(msgs: list, side: str) -> float:
    """Share of the turning frames (after 0.5 s of turn) in which some calibrated field of
    ``side`` (azimuth sign) reports a finite time to impact."""
    sign = 1.0 if side == "left" else -1.0
    turning = [m for m in msgs if stamp_s(m.header.stamp) >= T0 + (N_STILL + 50) * 0.01]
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

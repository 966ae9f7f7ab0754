"""The gyro path (processing/gyro.py, yaw.FrameYaw, sim/imu.py): a gyro's angular velocity in
its own frame -> the camera's yaw rate through the mount -> the bias learnt while still ->
the yaw at image stamps; stale data; sources in turn."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.processing.gyro import GyroBias, GyroMount, GyroYaw
from ttimpact_ros.processing.yaw import FrameYaw, YawIntegrator
from ttimpact_ros.sim.imu import GyroSpec, SimGyro, gyro_samples, rpy_matrix
from ttimpact_ros.sim.motion import StartStop, WaypointTrajectory


def test_rpy_is_the_fixed_axis_convention_of_urdf():
    # yaw 90 deg: the rotated frame's x axis is the reference's y
    assert rpy_matrix(0, 0, math.pi / 2) @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    # roll 90 deg: its y axis is the reference's z
    assert rpy_matrix(math.pi / 2, 0, 0) @ [0, 1, 0] == pytest.approx([0, 0, 1], abs=1e-12)
    # fixed axes: roll first, then pitch, then yaw (Rz Ry Rx)
    r, p, y = 0.3, -0.7, 1.1
    rx = rpy_matrix(r, 0, 0)
    ry = rpy_matrix(0, p, 0)
    rz = rpy_matrix(0, 0, y)
    assert rpy_matrix(r, p, y) == pytest.approx(rz @ ry @ rx, abs=1e-12)
    m = rpy_matrix(r, p, y)
    assert m @ m.T == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(m) == \
        pytest.approx(1.0)


@pytest.mark.parametrize("rpy, omega_imu, expected", [
    ((0.0, 0.0, 0.0), (0.1, 0.2, 0.5), 0.5),
    ((math.pi, 0.0, 0.0), (0.0, 0.0, -0.5), 0.5),              # upside down: z flips
    ((0.0, 0.0, 1.3), (0.0, 0.0, 0.5), 0.5),                   # a yaw alone changes nothing
    ((math.pi / 2, 0.0, 0.0), (0.0, 0.5, 0.0), 0.5),           # on its side: IMU y is up
    ((0.0, -math.pi / 2, 0.0), (0.5, 0.0, 0.0), 0.5),          # pitched up: IMU x is up
])
def test_the_mount_turns_the_imu_rate_into_the_camera_yaw_rate(rpy, omega_imu, expected):
    assert GyroMount(*rpy).yaw_rate(omega_imu) == pytest.approx(expected, abs=1e-12)


def test_the_mount_undoes_what_the_simulated_gyro_mounted():
    rpy = (0.4, -0.25, 2.0)
    spec = GyroSpec(bias_rad_s=(0.0, 0.0, 0.0), noise_density=0.0, mount_rpy_rad=rpy)
    reading = SimGyro(spec).measure((0.0, 0.0, 0.8), 0.01)
    assert abs(reading[2]) < 0.8 - 0.05                         # tilted: z reads less
    assert GyroMount(*rpy).yaw_rate(reading) == pytest.approx(0.8, abs=1e-12)
    with pytest.raises(ValueError, match="finite"):
        GyroMount(math.nan, 0.0, 0.0)


def test_a_known_rate_integrates_to_its_yaw():
    g = GyroYaw(max_age_s=0.1, bias=GyroBias(max_bias_rad_s=0.01))
    for k in range(201):                       # 200 Hz at 0.7 rad/s for 1 s
        g.add(3.0 + k * 0.005, (0.0, 0.0, 0.7))
    assert g.bias.bias_rad_s == 0.0 and not g.bias.still    # 0.7 rad/s is a turn
    for t in (3.0, 3.4021, 4.0):
        r = g.at(t)
        assert r.fresh and r.yaw_rad == pytest.approx(0.7 * (t - 3.0), abs=1e-12)


def test_the_bias_converges_while_still_and_is_removed_from_a_turn():
    spec = GyroSpec()                             # 0.5 deg/s on z, 0.005 rad/s/sqrt(Hz)
    gyro = SimGyro(spec, seed=3)
    g = GyroYaw(max_age_s=0.1)
    dt = 1.0 / spec.rate_hz
    t = 0.0
    for _ in range(int(5.0 / dt)):                 # 5 s still
        t += dt
        g.add(t, gyro.measure((0.0, 0.0, 0.0), dt))
    true_bias = spec.bias_rad_s[2]
    # white noise of 0.005 rad/s/sqrt(Hz) over ~4 s of still samples: about 0.0025 rad/s
    assert g.bias.bias_rad_s == pytest.approx(true_bias, abs=0.0025)
    assert g.bias.still and g.bias.still_s > 3.5
    y0, t0 = g.at(t).yaw_rad, t
    for _ in range(int(10.0 / dt)):                # then 10 s turning at 0.4 rad/s
        t += dt
        g.add(t, gyro.measure((0.0, 0.0, 0.4), dt))
    assert not g.bias.still
    rate = (g.at(t).yaw_rad - y0) / (t - t0)
    # the mean rate is unbiased within the noise (0.005 / sqrt(10 s) = 0.0016 rad/s); the
    # bias left in would add 0.0087 rad/s
    assert rate == pytest.approx(0.4, abs=0.004)


def test_a_steady_slow_turn_or_a_changing_rate_is_not_taken_for_bias():
    b = GyroBias(window_s=1.0, max_bias_rad_s=0.035, still_std_rad_s=0.05)
    for k in range(400):                            # 2 s at 0.1 rad/s: a turn
        b.add(k * 0.005, 0.1)
    assert not b.still and b.bias_rad_s == 0.0
    for k in range(400):                            # a mean of 0 but a swinging rate
        b.add(2.0 + k * 0.005, 0.2 * math.sin(2 * math.pi * k * 0.005))
    assert not b.still and b.bias_rad_s == 0.0
    for k in range(400):                            # really still at 0.01 rad/s
        b.add(4.0 + k * 0.005, 0.01)
    assert b.still and b.bias_rad_s == pytest.approx(0.01)
    with pytest.raises(ValueError, match="window_s"):
        GyroBias(window_s=0.0)


def test_the_first_samples_of_a_turn_do_not_leak_into_the_bias():
    rng = np.random.default_rng(5)
    b = GyroBias(window_s=1.0)
    for k in range(400):                            # 2 s still at 200 Hz: bias 0.01 rad/s
        b.add(k * 0.005, 0.01 + 0.01 * rng.standard_normal())
    for k in range(400, 410):                       # a turn at 1 rad/s begins
        b.add(k * 0.005, 1.0)
    # the window stays "still" for the turn's first samples (its mean below
    # max_bias_rad_s), but they are judged only from the window's middle: none is taken for
    # bias (one would add 1 rad/s x 5 ms / ~1.5 s = 0.0033 rad/s)
    assert b.bias_rad_s == pytest.approx(0.01, abs=0.0012)
    for k in range(410, 1000):
        b.add(k * 0.005, 1.0)
    assert b.bias_rad_s == pytest.approx(0.01, abs=0.0012)


def test_the_edges_of_slow_turns_do_not_leak_into_the_bias():
    # 5 s still, then 3 s turns at 0.125 rad/s (the hall's) between 3 s straights: for the
    # first ~0.3 s of each turn the window's mean stays below max_bias_rad_s and its spread
    # within the noise; judged at the window's end those samples added ~0.007 rad/s
    spec = GyroSpec()
    errors = []
    for seed in range(5):
        gyro, b = SimGyro(spec, seed=seed), GyroBias(window_s=1.0, still_std_rad_s=0.15)
        t, dt = 0.0, 1.0 / spec.rate_hz
        for duration, w in [(5.0, 0.0)] + [(3.0, 0.125), (3.0, 0.0)] * 5:
            for _ in range(int(round(duration / dt))):
                t += dt
                b.add(t, gyro.measure((0.0, 0.0, w), dt)[2])
        errors.append(b.bias_rad_s - spec.bias_rad_s[2])
    # the noise's share over ~16 s of still samples: 0.005 / sqrt(16) = 0.0013 rad/s
    assert np.all(np.abs(errors) < 0.004) and abs(np.mean(errors)) < 0.0015, errors


def test_a_stale_gyro_is_flagged_and_its_yaw_held():
    g = GyroYaw(max_age_s=0.05)
    for k in range(11):
        g.add(k * 0.01, (0.0, 0.0, 1.0))
    assert g.at(0.12).fresh                                       # within max_age
    late = g.at(0.5)
    assert not late.fresh and late.yaw_rad == pytest.approx(0.1 + 0.05, abs=1e-12)
    with pytest.raises(ValueError, match="finite"):
        g.add(0.2, (0.0, 0.0, math.nan))
    assert g.integrator.newest_s == pytest.approx(0.1)          # the bad sample changed nothing


def test_frame_yaw_takes_the_first_source_covering_both_frames_and_never_jumps():
    imu, odom = YawIntegrator(max_age_s=0.05), YawIntegrator(max_age_s=0.05)
    for k in range(101):                          # both turn at 1 rad/s; odometry's zero 5 rad off
        t = k * 0.01
        odom.add(t, 1.0)
        if t <= 0.5:
            imu.add(t, 1.0)
    odom_zero = 5.0
    odom._held = odom_zero                        # (a different zero: reset and replay)
    odom.reset()
    odom._held = odom_zero
    for k in range(101):
        odom.add(k * 0.01, 1.0)
    fy = FrameYaw({"imu": imu, "odom": odom})
    got = [fy.at(k * 0.01) for k in range(0, 101, 2)]
    assert [r.source for r in got[:26]] == ["imu"] * 26             # imu first while fresh
    assert {r.source for r in got[29:]} == {"odom"}                 # then odometry takes over
    yaws = np.array([r.yaw_rad for r in got])
    # one turn throughout: no jump where the source changed, whatever its zero
    assert np.diff(yaws) == pytest.approx(np.full(yaws.size - 1, 0.02), abs=1e-9)


def test_frame_yaw_holds_the_yaw_where_no_source_covers_the_frame():
    imu = YawIntegrator(max_age_s=0.05)
    for k in range(31):
        imu.add(k * 0.01, 2.0)
    fy = FrameYaw({"imu": imu})
    assert fy.at(0.1).source == "imu" and fy.at(0.2).yaw_rad == pytest.approx(0.2)
    stale = [fy.at(t) for t in (0.4, 0.5)]
    assert [r.source for r in stale] == [None, None]
    assert [r.yaw_rad for r in stale] == pytest.approx([0.2, 0.2])    # held, not extrapolated
    assert fy.at(0.5).source is None                                  # a repeated stamp
    for k in range(60, 71):                                           # the gyro is back
        imu.add(k * 0.01, 2.0)
    assert fy.at(0.6).source is None          # the turn since 0.5 is unknown: held once more
    back = fy.at(0.7)
    assert back.source == "imu" and back.yaw_rad == pytest.approx(0.2 + 0.2)


def test_the_simulated_gyro_has_its_bias_and_noise_density():
    spec = GyroSpec(rate_hz=100.0)
    gyro = SimGyro(spec, seed=1)
    x = np.array([gyro.measure((0.0, 0.0, 0.0), 0.01) for _ in range(20000)])
    assert x.mean(axis=0) == pytest.approx(spec.bias_rad_s, abs=0.002)
    # per-sample standard deviation: density / sqrt(dt) = 0.005 * 10 = 0.05 rad/s
    assert x.std(axis=0) == pytest.approx([0.05] * 3, rel=0.03)
    # the bias's random walk: after 100 s of 1 s steps its spread is 0.01 * sqrt(100) = 0.1
    ends = []
    for seed in range(300):
        walk = SimGyro(GyroSpec(noise_density=0.0, bias_walk=0.01), seed=seed)
        for _ in range(101):
            last = walk.measure((0.0, 0.0, 0.0), 1.0)
        ends.append(last - spec.bias_rad_s)
    assert np.std(ends, axis=0) == pytest.approx([0.1] * 3, rel=0.15)


def test_gyro_samples_follow_the_trajectorys_turn():
    # a turn of 2 rad over 4 s, then on to -3 rad, the short way (1.28 rad more, across pi)
    inner = WaypointTrajectory([0.0, 4.0, 9.0], [0.0, 1000.0, 2000.0], [0.0, 0.0, 0.0],
                               [0.0, 2.0, -3.0])
    traj = StartStop(inner, still_s=1.0, drive_s=9.0, end_still_s=1.0)
    spec = GyroSpec(bias_rad_s=(0.0, 0.0, 0.0), noise_density=0.0, rate_hz=100.0)
    samples = list(gyro_samples(traj, SimGyro(spec), traj.duration_s))
    stamps = np.array([s for s, _ in samples])
    assert stamps[0] == pytest.approx(0.01) and np.all(np.diff(stamps) > 0)
    yaw = np.cumsum([w[2] for _, w in samples]) * 0.01
    h = np.unwrap([traj.pose(float(t)).heading_rad for t in stamps])
    assert yaw == pytest.approx(h - h[0], abs=1e-9)
    assert yaw[-1] == pytest.approx(2 * math.pi - 3.0, abs=1e-6)       # across pi: no jump
    tail = list(gyro_samples(traj, SimGyro(spec), 5.0, t_start_s=4.995))
    assert [round(s, 3) for s, _ in tail] == [5.0]

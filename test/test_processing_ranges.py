"""Odometry fusion (processing/ranges.py): range = forward speed x time to impact on a regular
REP-103 beam grid, with the REP-117 rules (+inf nothing within range, NaN invalid)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.processing.ranges import (Motion, MotionBuffer, ScanConfig, beam_angles,
                                            estimates_to_scan, forward_speed, to_mavros)

RING = np.array([k * 22.5 - 180.0 for k in range(16)])   # -180 .. 157.5


def scan(tau, motion, az=RING, conf=None, el=None, cfg=None, stamp=10.0):
    tau = np.asarray(tau, dtype=float)
    conf = np.ones_like(tau) if conf is None else np.asarray(conf, dtype=float)
    el = np.zeros_like(tau) if el is None else np.asarray(el, dtype=float)
    return estimates_to_scan(stamp, az, el, tau, conf, motion, cfg)


def ring_tau(**by_az: float) -> np.ndarray:
    t = np.full(16, np.inf)
    t[[0, 8]] = np.nan                         # tail (-180) and heading (0): no flow
    for k, v in by_az.items():
        t[int(np.flatnonzero(RING == float(k.replace("m", "-")))[0])] = v
    return t


def beam(s, az_deg: float) -> float:
    k = int(np.argmin(np.abs(np.rad2deg(beam_angles(ScanConfig())) - az_deg)))
    return float(s.ranges[k])


def test_grid_is_regular_rep103_full_circle() -> None:
    s = scan(ring_tau(), Motion(10.0, 0.5))
    assert s.ranges.dtype == np.float32 and s.ranges.size == 16
    assert s.angle_min == pytest.approx(-math.pi)
    assert s.angle_increment == pytest.approx(math.radians(22.5))
    assert s.angle_max == pytest.approx(math.pi - math.radians(22.5))
    assert s.angle_min + 15 * s.angle_increment == pytest.approx(s.angle_max)
    cfg = ScanConfig(angle_increment_deg=5.0)
    assert scan(ring_tau(), Motion(10.0, 0.5), cfg=cfg).ranges.size == 72


def test_range_is_speed_times_time_and_rep117() -> None:
    s = scan(ring_tau(**{"90": 2.0, "m45": 4.0, "135": 12.0}), Motion(10.0, 0.5))
    assert s.status == "ok" and s.speed_m_s == 0.5
    assert beam(s, 90.0) == pytest.approx(1.0)          # left: 0.5 m/s x 2 s
    assert beam(s, -45.0) == pytest.approx(2.0)
    assert beam(s, 135.0) == math.inf                   # beyond max_tti_s (10 s) -> +inf
    assert beam(s, 22.5) == math.inf                    # +inf estimate: nothing approaching
    assert math.isnan(beam(s, 0.0)) and math.isnan(beam(s, -180.0))   # NaN estimates
    assert (s.range_min, s.range_max) == (0.0, 2.5)      # constant, not 0.5 m/s x 10 s
    assert s.intensities[8] == 0.0 and s.intensities[12] == 1.0
    # 0.5 m/s x 6 s = 3 m is beyond range_max (2.5 m): clipped to +inf, nothing within 2.5 m
    assert beam(scan(ring_tau(**{"90": 6.0}), Motion(10.0, 0.5)), 90.0) == math.inf


def test_range_max_is_constant_and_speed_enters_the_values_only() -> None:
    """range_max is range_max_m at every speed (PX4 keys a sensor by it); the speed scales
    the ranges, clips them to +inf beyond range_max, and a beam with nothing approaching is
    +inf only where the calibrated time covers range_max at that speed (else NaN)."""
    tau = ring_tau(**{"90": 2.0, "m90": 8.0})          # 135 deg etc.: +inf estimates
    cfg = ScanConfig(range_max_m=3.0, max_tti_s=10.0)
    rows = []
    for v in (0.1, 0.2, 0.3, 0.5, 2.0):
        s = scan(tau, Motion(10.0, v), cfg=cfg)
        rows.append((s.range_min, s.range_max))
        near, far, clear = beam(s, 90.0), beam(s, -90.0), beam(s, 135.0)
        assert near == pytest.approx(2.0 * v) if 2.0 * v <= 3.0 else near == math.inf
        assert far == pytest.approx(8.0 * v) if 8.0 * v <= 3.0 else far == math.inf
        if v * 10.0 >= 3.0:
            assert clear == math.inf, v         # clear to v x 10 s >= 3 m
        else:
            assert math.isnan(clear), v         # clear to 1-2 m only: not +inf to 3 m
    assert set(rows) == {(0.0, 3.0)}
    # standing still: every beam NaN, the same range_max
    still = scan(tau, Motion(10.0, 0.0), cfg=cfg)
    assert still.status == "speed below threshold" and np.isnan(still.ranges).all()
    assert (still.range_min, still.range_max) == (0.0, 3.0)
    with pytest.raises(ValueError, match="range_max_m must be > 0"):
        ScanConfig(range_max_m=0.0)


def test_beams_without_field_are_nan_and_nearest_beam_wins() -> None:
    wide = ScanConfig(range_max_m=10.0)                 # 1 m/s x 3 s within range
    s = scan([2.0, 3.0], Motion(10.0, 1.0), az=np.array([90.0, -80.0]), cfg=wide)
    finite = np.flatnonzero(~np.isnan(s.ranges))
    assert list(np.rad2deg(beam_angles(ScanConfig()))[finite]) == [-90.0, 90.0]
    assert beam(s, -90.0) == pytest.approx(3.0)         # -80 deg -> the -90 deg beam
    # two fields on one beam: the shorter range (the conservative one); NaN does not win
    s = scan([3.0, 1.5, np.nan], Motion(10.0, 1.0), az=np.array([90.0, 95.0, 88.0]), cfg=wide)
    assert beam(s, 90.0) == pytest.approx(1.5)
    # azimuths wrap: 270 deg is the -90 deg beam
    assert beam(scan([2.0], Motion(10.0, 1.0), az=np.array([270.0])), -90.0) == 2.0


def test_odometry_rules_give_nan_never_stale_numbers() -> None:
    tau = ring_tau(**{"90": 2.0})
    for motion, status in [(None, "no odometry"), (Motion(9.4, 0.5), "odometry stale"),
                           (Motion(10.6, 0.5), "odometry stale"),
                           (Motion(10.0, 0.01), "speed below threshold"),
                           (Motion(10.0, -0.5), "speed below threshold"),
                           (Motion(10.0, 0.5, 0.2), "sideslip")]:
        s = scan(tau, motion)
        assert s.status == status
        assert np.isnan(s.ranges).all(), status
        assert (s.range_min, s.range_max) == (0.0, 2.5) and math.isnan(s.speed_m_s)
    assert scan(tau, Motion(9.55, 0.5)).status == "ok"    # 0.45 s old: within 0.5 s
    assert scan(tau, Motion(10.0, 0.5, 0.05)).status == "ok"   # 5.7 deg sideslip < 10


def test_rotation_gate_per_beam() -> None:
    # omega 0.2 rad/s: ratio = 0.2 tau / |sin phi|; at 90 deg, tau 2 s -> 0.4 <= 0.5: kept;
    # at 22.5 deg, tau 2 s -> 1.05: NaN; +inf is judged at max_tti_s (ratio 2): NaN
    tau = ring_tau(**{"90": 2.0, "22.5": 2.0})
    s = scan(tau, Motion(10.0, 0.5, 0.0, 0.2))
    assert beam(s, 90.0) == pytest.approx(1.0)
    assert math.isnan(beam(s, 22.5)) and math.isnan(beam(s, 45.0))
    s = scan(tau, Motion(10.0, 0.5, 0.0, 0.2), cfg=ScanConfig(max_rotation_flow_ratio=10.0))
    assert beam(s, 22.5) == pytest.approx(1.0) and beam(s, 45.0) == math.inf


def test_confidence_elevation_min_tti_and_camera_yaw() -> None:
    tau = np.array([2.0, 2.0])
    az = np.array([90.0, -90.0])
    s = scan(tau, Motion(10.0, 1.0), az=az, conf=[0.2, 0.8], cfg=ScanConfig(min_confidence=0.5))
    assert math.isnan(beam(s, 90.0)) and beam(s, -90.0) == 2.0
    s = scan(tau, Motion(10.0, 1.0), az=az, el=[45.0, 0.0])
    assert math.isnan(beam(s, 90.0)) and s.beam_of_field[0] == -1
    s = scan([0.5, 2.0], Motion(10.0, 1.0), az=az, cfg=ScanConfig(min_tti_s=1.0))
    assert beam(s, 90.0) == -math.inf and s.range_min == 0.0
    # a camera mounted yawed by 90 deg on a base driving along +y sees v forward
    assert forward_speed(Motion(0.0, 0.0, 0.5), 90.0) == pytest.approx((0.5, 0.0))
    assert scan(tau, Motion(10.0, 0.0, 0.5), az=az,
                cfg=ScanConfig(camera_yaw_deg=90.0)).status == "ok"


def test_motion_buffer_picks_the_sample_nearest_the_image() -> None:
    buf = MotionBuffer(horizon_s=1.0)
    assert buf.at(5.0) is None
    for t, v in [(9.0, 0.1), (9.5, 0.2), (10.0, 0.3), (10.5, 0.4)]:
        buf.add(Motion(t, v))
    assert len(buf) == 3                       # 9.0 dropped (older than 1 s before 10.5)
    assert buf.at(10.1).linear_x_m_s == 0.3
    buf.add(Motion(2.0, 0.9))                  # the clock jumped back: history dropped
    assert len(buf) == 1 and buf.at(10.0).linear_x_m_s == 0.9
    with pytest.raises(ValueError, match="must be finite"):
        buf.add(Motion(3.0, math.nan))


@pytest.mark.parametrize("kwargs, match", [
    ({"angle_increment_deg": 7.0}, "must divide 360"),
    ({"angle_increment_deg": 0.0}, "must divide 360"),
    ({"max_odom_age_s": 0.0}, "max_odom_age_s must be > 0"),
    ({"min_speed_m_s": -1.0}, "min_speed_m_s must be > 0"),
    ({"min_tti_s": 20.0}, "min_tti_s must be >= 0 and < max_tti_s"),
    ({"max_sideslip_deg": 100.0}, r"max_sideslip_deg must be in \[0, 90\]"),
    ({"max_tti_s": math.inf}, "max_tti_s must be a finite number"),
])
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ScanConfig(**kwargs)


def test_input_validation() -> None:
    with pytest.raises(ValueError, match="differ in length"):
        estimates_to_scan(0.0, [90.0], [0.0, 0.0], [1.0], [1.0], None)
    with pytest.raises(ValueError, match="must be finite"):
        estimates_to_scan(0.0, [np.nan], [0.0], [1.0], [1.0], None)


def px4_element(bin_deg: float, angle_offset_deg: float, increment_deg: float) -> int:
    """The OBSTACLE_DISTANCE element PX4's collision prevention reads for its internal bin at
    ``bin_deg`` clockwise from the front (CollisionPrevention::_addObstacleSensorData, frame
    BODY_FRD): ``ceil(wrap_360(bin - angle_offset) / increment)``."""
    return math.ceil(((bin_deg - angle_offset_deg) % 360.0) / increment_deg)


def test_mavros_layout_gives_px4_the_nearest_beam_and_clear_is_max_distance_plus_one() -> None:
    s = scan(ring_tau(**{"90": 2.0, "m45": 4.0}), Motion(10.0, 0.5))   # range_max 2.5 m
    m = to_mavros(s)
    # MAVROS: angle_offset = angle_min, increment_f = angle_increment, in degrees
    offset, inc = math.degrees(m.angle_min), math.degrees(m.angle_increment)
    assert m.ranges.size == 17 and offset == pytest.approx(-180.0 + 11.25)
    assert math.degrees(m.angle_max) == pytest.approx(offset + 16 * inc)
    for bin_deg in range(0, 360, 5):        # PX4's internal bins (5 or 10 deg)
        j = px4_element(bin_deg, offset, inc)
        # what PX4 puts at bin_deg clockwise is the REP-103 beam nearest -bin_deg
        flu = -bin_deg
        k = int(np.rint(((flu + 180.0) % 360.0) / 22.5)) % 16
        r, want = float(m.ranges[j]), float(s.ranges[k])
        if math.isnan(want):
            assert math.isnan(r), bin_deg
        elif math.isinf(want):
            assert r > m.range_max, bin_deg
        else:
            assert r == pytest.approx(want), bin_deg
    # left (REP-103 +90 deg, 1 m) is 270 deg clockwise; front-right (-45 deg, 2 m) is 45 deg
    assert m.ranges[px4_element(270.0, offset, inc)] == pytest.approx(1.0)
    assert m.ranges[px4_element(45.0, offset, inc)] == pytest.approx(2.0)
    # the bin at 10 deg is nearest the front beam (8); an offset of -180 would give it the
    # beam at 22.5 deg (PX4's ceil)
    assert px4_element(10.0, offset, inc) == 8 and px4_element(10.0, -180.0, inc) == 9
    # MAVROS's conversion: uint16(range * 100) cm; max_distance = uint16(range_max * 100)
    max_cm = int(np.float32(m.range_max) * np.float32(100.0))
    assert max_cm == 250
    clear = [int(np.float32(r) * np.float32(100.0)) for r in m.ranges if np.isfinite(r)
             and r > m.range_max]
    assert clear and set(clear) == {max_cm + 1}      # "no obstacle" for PX4
    assert not np.isinf(m.ranges).any()
    assert m.beam_of_field[12] == (16 - s.beam_of_field[12]) % 16
    # no valid speed: every beam NaN (UINT16_MAX, unknown), max_distance unchanged
    none = to_mavros(scan(ring_tau(), None))
    assert np.isnan(none.ranges).all() and none.range_max == m.range_max
    # 72 beams do not fit with the repeated one
    with pytest.raises(ValueError, match="at most 71 beams"):
        to_mavros(scan(ring_tau(), None, cfg=ScanConfig(angle_increment_deg=5.0)))

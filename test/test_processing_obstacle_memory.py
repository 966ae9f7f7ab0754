"""The egocentric obstacle memory (processing/obstacle_memory.py): points placed at v * tau,
moved by odometry (translation and rotation), decaying and forgotten; read back per
direction; bad odometry and estimates empty it with a counted reason, never stale points."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.processing.avoidance import DirectionEstimate
from ttimpact_ros.processing.estimation import (LEVEL_CLEAR, LEVEL_MONITOR, LEVEL_UNKNOWN,
                                                LEVEL_WARNING)
from ttimpact_ros.processing.obstacle_memory import MemoryConfig, ObstacleMemory

LEVELS = (1.0, 2.0, 5.0)
V = 0.25


def _seen(az: float, tau: float, conf: float = 1.0) -> DirectionEstimate:
    return DirectionEstimate(az, tau, LEVEL_WARNING, conf)


def _one(mem: ObstacleMemory, now: float, az: float, v: float = V) -> DirectionEstimate:
    return mem.estimates(now, v, [az], LEVELS)[0]


def test_a_point_moves_with_the_robot_translation_and_rotation() -> None:
    mem = ObstacleMemory()
    mem.move(0.0, 0.0, 0.0, 0.0)
    assert mem.add(0.0, [_seen(60.0, 1.0 / V)], V) == 1          # 1 m at 60 deg
    mem.move(0.5, 0.5, 0.0, 0.0)                                 # 0.5 m forward
    assert (mem.x[0], mem.y[0]) == pytest.approx((0.0, math.sin(math.radians(60.0))))
    # a quarter turn left on the spot (two odometry updates): the point on the left is now
    # ahead
    mem.move(0.75, 0.5, 0.0, math.pi / 4)
    mem.move(1.0, 0.5, 0.0, math.pi / 2)
    assert (mem.x[0], mem.y[0]) == pytest.approx((math.sin(math.radians(60.0)), 0.0),
                                                 abs=1e-12)
    ahead = _one(mem, 1.0, 0.0)
    assert ahead.time_to_impact_s == pytest.approx(math.sin(math.radians(60.0)) / V)
    assert ahead.level == LEVEL_MONITOR
    assert _one(mem, 1.0, 90.0).level == LEVEL_UNKNOWN           # nothing remembered there
    assert math.isinf(_one(mem, 1.0, 0.0, v=0.0).time_to_impact_s)   # standing still


def test_an_obstacle_seen_aside_is_known_when_it_enters_the_blind_cone() -> None:
    # a post seen at 45 deg, 1.41 m away; the robot turns onto it and drives 1 m towards it,
    # odometry in a world frame with another origin and a yaw offset
    mem = ObstacleMemory()
    x0, y0, yaw0 = 3.0, -2.0, 0.7
    mem.move(0.0, x0, y0, yaw0)
    mem.add(0.0, [_seen(45.0, math.sqrt(2.0) / V), _seen(-90.0, math.inf)], V)
    assert len(mem) == 1                                          # +inf: nothing to place
    h = yaw0 + math.pi / 4
    mem.move(0.1, x0, y0, h)
    for k in range(1, 5):
        mem.move(0.1 + 0.2 * k, x0 + 0.25 * k * math.cos(h), y0 + 0.25 * k * math.sin(h), h)
    est = _one(mem, 0.9, 0.0)
    assert est.time_to_impact_s == pytest.approx((math.sqrt(2.0) - 1.0) / V, rel=1e-9)
    assert est.level == LEVEL_WARNING and est.confidence == pytest.approx(math.exp(-0.9 / 2.0))


def test_points_decay_and_are_forgotten() -> None:
    mem = ObstacleMemory(MemoryConfig(decay_s=1.0, max_age_s=3.0, min_confidence=0.1))
    mem.move(0.0, 0.0, 0.0, 0.0)
    mem.add(0.0, [_seen(0.0, 4.0)], V)
    assert _one(mem, 1.0, 0.0).confidence == pytest.approx(math.exp(-1.0))
    assert _one(mem, 2.2, 0.0).confidence == pytest.approx(math.exp(-2.2))
    assert _one(mem, 2.4, 0.0).level == LEVEL_UNKNOWN and len(mem) == 1   # too faint
    assert _one(mem, 3.1, 0.0).level == LEVEL_UNKNOWN and len(mem) == 0   # forgotten


def test_what_is_not_remembered() -> None:
    mem = ObstacleMemory(MemoryConfig(min_confidence=0.5, max_range_m=2.0, max_points=3))
    assert mem.add(0.0, [_seen(0.0, 4.0, conf=0.4)], V) == 0      # not confident
    assert mem.add(0.0, [_seen(0.0, 4.0)], 0.01) == 0             # too slow for v * tau
    assert mem.add(0.0, [_seen(0.0, 9.0)], V) == 0                # 2.25 m: too far
    assert mem.add(0.0, [DirectionEstimate(0.0, math.nan, LEVEL_UNKNOWN, 0.0)], V) == 0
    mem.add(0.0, [_seen(a, 4.0) for a in (0.0, 10.0, 20.0, 30.0)], V)
    assert len(mem) == 3                                          # the oldest went first


@pytest.mark.parametrize("bad, reason", [
    ((1.0, math.nan, 0.0, 0.0), "odometry_invalid"),
    ((0.5, 0.0, 0.0, 0.0), "time_backwards"),
    ((1.1, 0.8, 0.0, 0.0), "odometry_jump"),
    ((1.1, 0.0, 0.0, 1.5), "odometry_jump"),
    ((3.0, 0.0, 0.0, 0.0), "odometry_gap"),
])
def test_bad_odometry_empties_the_memory_with_a_counted_reason(bad: tuple, reason: str) -> None:
    mem = ObstacleMemory()
    mem.move(1.0, 0.0, 0.0, 0.0)
    mem.add(1.0, [_seen(0.0, 4.0)], V)
    mem.move(*bad)
    assert len(mem) == 0 and mem.cleared[reason] == 1
    assert mem.events[-1][0] == reason and mem.events[-1][1]
    # it starts again from the next usable pose, and moves what it sees from there
    mem.move(10.0, 0.0, 0.0, 0.0)
    mem.move(10.1, 0.02, 0.0, 0.0)
    mem.add(10.1, [_seen(0.0, 4.0)], V)
    mem.move(10.2, 0.04, 0.0, 0.0)
    assert len(mem) == 1 and mem.x[0] == pytest.approx(1.0 - 0.02)


def test_bad_estimates_are_refused() -> None:
    mem = ObstacleMemory()
    mem.move(1.0, 0.0, 0.0, 0.0)
    mem.add(1.0, [_seen(0.0, 4.0)], V)
    assert mem.add(0.5, [_seen(0.0, 2.0)], V) == 0                # before the last odometry
    assert mem.cleared["estimate_late"] == 1 and len(mem) == 1
    assert mem.add(1.0, [_seen(0.0, 2.0)], math.nan) == 0         # a NaN twist
    assert mem.cleared["estimate_invalid"] == 1 and len(mem) == 0
    with pytest.raises(ValueError, match="decay_s must be > 0"):
        MemoryConfig(decay_s=0.0)
    with pytest.raises(ValueError, match="min_confidence must be in"):
        MemoryConfig(min_confidence=2.0)
    with pytest.raises(ValueError, match="finite number"):
        MemoryConfig(max_age_s=math.inf)


def test_points_report_the_robot_frame_positions_and_their_weights() -> None:
    mem = ObstacleMemory()
    mem.move(0.0, 0.0, 0.0, 0.0)
    for t in (0.0, 0.05):
        assert mem.add(t, [DirectionEstimate(90.0, 4.0, LEVEL_CLEAR, 1.0)], 0.25) == 1
    x, y, w = mem.points(1.0)
    assert np.allclose(y, 1.0) and np.allclose(x, 0.0, atol=1e-12)
    assert w == pytest.approx(np.exp(-np.array([1.0, 0.95]) / 2.0))

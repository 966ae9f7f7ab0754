"""The local planner on the obstacle memory (processing/local_planner.py): free distances,
heading choice, speed, stop and fail safe, and the memory carrying a side field's obstacle
into the blind cone ahead."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.processing.avoidance import DirectionEstimate
from ttimpact_ros.processing.estimation import LEVEL_MONITOR
from ttimpact_ros.processing.local_planner import LocalPlanner, PlannerConfig, free_distances
from ttimpact_ros.processing.obstacle_memory import ObstacleMemory


def wall(x_m: float, y_from: float, y_to: float, n: int = 40) -> tuple[np.ndarray, ...]:
    """Points of a wall across the path at ``x_m``, weight 1 each."""
    y = np.linspace(y_from, y_to, n)
    return np.full(n, x_m), y, np.ones(n)


def test_free_distance_of_a_point_ahead_is_where_the_disc_meets_it() -> None:
    x, y, w = np.array([1.0]), np.array([0.0]), np.array([5.0])
    h = np.radians([0.0, 10.0, 90.0])
    d = free_distances(x, y, w, h, corridor_m=0.25, horizon_m=1.5, min_weight=3.0, bin_m=0.01)
    assert d[0] == pytest.approx(0.75, abs=0.011)
    # 10 deg off: across = sin(10 deg) = 0.174 m < 0.25, met later
    along, across = math.cos(math.radians(10)), math.sin(math.radians(10))
    assert d[1] == pytest.approx(along - math.sqrt(0.25 ** 2 - across ** 2), abs=0.011)
    assert d[2] == 1.5          # abeam: the corridor along +y never holds it


def test_light_points_do_not_block_and_points_behind_never_do() -> None:
    h = np.radians([0.0])
    one = free_distances(np.array([0.8]), np.array([0.0]), np.array([0.9]), h, 0.25, 1.5, 3.0)
    assert one[0] == 1.5        # a single flicker: weight below min_weight
    four = free_distances(np.full(4, 0.8), np.zeros(4), np.full(4, 0.9), h, 0.25, 1.5, 3.0)
    assert four[0] < 0.6        # four of them add up to 3.6
    behind = free_distances(np.full(10, -0.5), np.zeros(10), np.ones(10), h, 0.25, 1.5, 3.0)
    assert behind[0] == 1.5
    empty = free_distances(np.zeros(0), np.zeros(0), np.zeros(0), np.radians([0.0, 30.0]),
                           0.25, 1.5, 3.0)
    assert empty.tolist() == [1.5, 1.5]


def planner(**kw: float) -> LocalPlanner:
    p = LocalPlanner(PlannerConfig(**kw))
    p.mark_update(0.0)
    return p


def test_free_way_steers_to_the_preferred_bearing_at_cruise() -> None:
    p = planner()
    cmd = p.command(0.0, np.zeros(0), np.zeros(0), np.zeros(0), preferred_rad=0.0)
    assert cmd.state == "cruise" and cmd.linear_m_s == pytest.approx(0.25)
    assert cmd.angular_rad_s == 0.0
    cmd = planner().command(0.0, np.zeros(0), np.zeros(0), np.zeros(0),
                            preferred_rad=math.radians(30))
    assert cmd.angular_rad_s == pytest.approx(1.0)        # 2/s x 0.52 rad, capped at 1 rad/s
    assert cmd.linear_m_s == pytest.approx(0.25 * math.cos(math.radians(30)), rel=1e-6)


def test_a_wall_ahead_turns_towards_the_open_side_and_slows() -> None:
    x, y, w = wall(0.8, -1.0, 0.3)              # open on the left
    cmd = planner().command(0.0, x, y, w, preferred_rad=0.0)
    assert cmd.angular_rad_s > 0.0 and cmd.state == "turn"
    assert 0.0 < cmd.linear_m_s < 0.25
    x, y, w = wall(0.8, -0.3, 1.0)              # open on the right
    assert planner().command(0.0, x, y, w).angular_rad_s < 0.0


def test_the_last_choice_is_readable_for_diagnostics() -> None:
    p = planner()
    assert math.isnan(p.free_ahead_m) and p.heading_deg == 0.0       # no command yet
    x, y, w = wall(0.8, -1.0, 0.3)              # open on the left
    p.command(0.0, x, y, w)
    # the corridor (0.25 m half-width) meets the wall 0.8 - 0.25 m ahead
    assert p.free_ahead_m == pytest.approx(0.55, abs=0.02)
    assert p.heading_deg > 0.0 and p.heading_deg % 5.0 == pytest.approx(0.0, abs=1e-9)
    p.command(0.0, np.zeros(0), np.zeros(0), np.zeros(0))
    assert p.free_ahead_m == 1.5 and p.heading_deg == 0.0            # the horizon, ahead


def test_a_wall_close_ahead_stops_and_turns_in_place() -> None:
    x, y, w = wall(0.35, -1.5, 1.5)             # 0.10 m of room: below stop_distance_m
    cmd = planner().command(0.0, x, y, w)
    assert cmd.state == "stop" and cmd.linear_m_s == 0.0 and abs(cmd.angular_rad_s) == 1.0


def test_the_last_heading_is_kept_between_two_equal_gaps() -> None:
    # a post dead ahead, equal gaps both sides: the side chosen first is kept
    x, y, w = np.full(20, 0.8), np.linspace(-0.1, 0.1, 20), np.ones(20)
    p = planner()
    first = p.command(0.0, x, y, w).angular_rad_s
    for _ in range(5):
        assert math.copysign(1.0, p.command(0.0, x, y, w).angular_rad_s) == \
            math.copysign(1.0, first)
    # the preference for the last heading does not outweigh a much better bearing
    assert p.command(0.0, x, y, w, preferred_rad=math.copysign(1.2, -first)).angular_rad_s \
        * first < 0.0


def test_fail_safe_without_or_with_stale_estimates() -> None:
    p = LocalPlanner()
    assert p.command(0.0, np.zeros(0), np.zeros(0), np.zeros(0)).state == "failsafe"
    p.mark_update(1.0)
    assert p.command(1.2, np.zeros(0), np.zeros(0), np.zeros(0)).state == "cruise"
    stale = p.command(1.5, np.zeros(0), np.zeros(0), np.zeros(0))
    assert stale.state == "failsafe" and stale.linear_m_s == 0.0
    assert p.command(0.5, np.zeros(0), np.zeros(0), np.zeros(0)).state == "failsafe"
    with pytest.raises(ValueError, match="received_s must be finite"):
        p.mark_update(math.nan)
    p.reset()
    assert p.command(1.0, np.zeros(0), np.zeros(0), np.zeros(0)).state == "failsafe"


@pytest.mark.parametrize("kw, match", [
    ({"stop_distance_m": 0.8}, "stop_distance_m < slow_distance_m"),
    ({"clear_distance_m": 2.0}, "clear_distance_m must be <= horizon_m"),
    ({"margin_m": -0.1}, "margin_m must be >= 0"),
    ({"min_weight": 0.0}, "min_weight must be > 0"),
    ({"heading_gain": math.nan}, "heading_gain must be a finite number"),
    ({"min_speed_factor": 1.5}, "min_speed_factor must be <= 1"),
])
def test_bad_settings_are_refused(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlannerConfig(**kw)


def test_an_obstacle_seen_at_60_deg_is_avoided_once_the_robot_has_turned_to_it() -> None:
    """The memory's point of a field at 60 deg, carried by odometry into the blind cone
    ahead after a 60 deg left turn, still blocks the way."""
    mem = ObstacleMemory()
    mem.move(0.0, 0.0, 0.0, 0.0)
    v = 0.25
    for k in range(10):                     # 0.1 s of a side field reading 0.8 m at 60 deg
        t = 0.01 * k
        mem.move(t, 0.0, 0.0, 0.0)
        mem.add(t, [DirectionEstimate(60.0, 0.8 / v, LEVEL_MONITOR, 1.0)], v)
    p = planner()
    p.mark_update(0.09)
    assert p.command(0.09, *mem.points(0.09)).state == "cruise"   # beside the path: free
    for k in range(1, 11):                  # turn left 60 deg on the spot over 0.1 s
        mem.move(0.09 + 0.01 * k, 0.0, 0.0, math.radians(6.0 * k))
    t = 0.19
    p.mark_update(t)
    x, y, w = mem.points(t)
    assert np.degrees(np.arctan2(y, x)) == pytest.approx(np.zeros(10), abs=1e-6)
    cmd = p.command(t, x, y, w, preferred_rad=0.0)
    assert cmd.state == "turn" and cmd.angular_rad_s != 0.0 and cmd.linear_m_s < 0.25
    assert p.free_m[np.argmin(np.abs(p.candidates_deg))] < 0.6


def test_speed_lag_follows_a_step_as_a_first_order_low_pass() -> None:
    from ttimpact_ros.processing.obstacle_memory import SpeedLag

    lag = SpeedLag(0.2)
    assert lag.update(0.0, 0.25) == 0.25            # starts at the first speed
    v = 0.25
    for k in range(1, 21):                          # brakes to 0 at t = 0; 0.2 s later
        v = lag.update(0.01 * k, 0.0)
    assert v == pytest.approx(0.25 * math.exp(-1.0), rel=1e-9)
    assert SpeedLag(0.0).update(1.0, 0.1) == 0.1    # no lag: the raw speed
    assert math.isnan(lag.update(0.5, math.nan))    # bad input restarts it
    assert lag.update(0.6, 0.2) == 0.2
    assert lag.update(0.3, 0.1) == 0.1              # time going back restarts it
    with pytest.raises(ValueError, match="tau_s must be finite and >= 0"):
        SpeedLag(-1.0)


def test_a_braking_robot_with_lagged_seconds_keeps_the_range_with_the_lagged_speed() -> None:
    """A readout whose rate v / L is low-passed over 0.2 s, as the robot brakes from 0.25 to
    0.05 m/s in front of a wall 1.2 m away: the lagged speed times its seconds stays at the
    range, the raw speed makes the wall too near."""
    from ttimpact_ros.processing.obstacle_memory import SpeedLag

    lag_v, lag_rate = SpeedLag(0.2), SpeedLag(0.2)
    L = 1.2
    for k in range(41):                             # until 0.2 s after the braking
        t = 0.01 * k
        v = 0.25 if t < 0.2 else 0.05
        vl = lag_v.update(t, v)
        rate = lag_rate.update(t, v / L)            # what the readout reports, 1 / tau
    tau = 1.0 / rate
    assert vl * tau == pytest.approx(L, rel=1e-9)
    assert v * tau < 0.5 * L


def test_ranges_are_taken_only_while_the_speed_is_steady() -> None:
    from ttimpact_ros.processing.obstacle_memory import SpeedLag

    lag = SpeedLag(0.2, tolerance=0.15)
    assert lag.range_speed() is None                # nothing yet
    lag.update(0.0, 0.25)
    assert lag.range_speed() == 0.25
    for k in range(1, 6):                           # braking: 0.25 -> 0.05
        lag.update(0.01 * k, 0.05)
        assert lag.range_speed() is None
    for k in range(6, 200):                         # 2 s at 0.05: steady again
        lag.update(0.01 * k, 0.05)
    assert lag.range_speed() == pytest.approx(0.05, rel=0.15)
    assert SpeedLag(0.0).update(0.0, 0.1) == 0.1 and SpeedLag(0.0).range_speed() is None


def test_a_point_abeam_inside_the_margin_does_not_block_the_way_ahead() -> None:
    """0.2 m to the left (outside the 0.15 m body, inside the 0.25 m corridor): driving on
    keeps it abeam, turning left into it is blocked at once."""
    h = np.radians([0.0, 90.0])
    d = free_distances(np.zeros(5), np.full(5, 0.2), np.ones(5), h, 0.25, 1.5, 3.0)
    assert d[0] == 1.5 and d[1] == 0.0
    # the planner ignores points inside the body (a range the robot would have hit)
    cmd = planner().command(0.0, np.full(5, 0.1), np.zeros(5), np.ones(5))
    assert cmd.state == "cruise"

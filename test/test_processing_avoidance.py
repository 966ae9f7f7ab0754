"""The example avoidance controller (processing/avoidance.py): levels -> commands, the turn
away from the side with the shortest time, the fail safe, NaN / UNKNOWN handling and the
validation of its settings."""
from __future__ import annotations

import math

import pytest

from ttimpact_ros.processing.avoidance import (AvoidanceConfig, AvoidanceController, Command,
                                               DirectionEstimate, StallWatch, level_of,
                                               wrap_deg)
from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_MONITOR,
                                                LEVEL_UNKNOWN, LEVEL_WARNING, Estimator)

CFG = AvoidanceConfig()   # cruise 0.25 m/s, monitor x0.5, warning x0.3, turn 1 rad/s


def est(az: float, t: float, level: int | None = None, conf: float = 1.0) -> DirectionEstimate:
    return DirectionEstimate(az, t, level_of(t) if level is None else level, conf)


def ring(times: dict[float, float]) -> list[DirectionEstimate]:
    """A 16-field ring, CLEAR (+inf) except the azimuths given."""
    out = []
    for k in range(16):
        az = wrap_deg(k * 22.5)
        t = times.get(az, math.inf)
        out.append(est(az, math.nan if az in (0.0, 180.0) else t))
    return out


def command(estimates: list[DirectionEstimate], cfg: AvoidanceConfig = CFG,
            ctl: AvoidanceController | None = None) -> Command:
    ctl = ctl or AvoidanceController(cfg)
    ctl.update(10.0, estimates)
    return ctl.command(10.05)


def test_all_clear_cruises() -> None:
    c = command(ring({}))
    assert (c.linear_m_s, c.angular_rad_s, c.state) == (0.25, 0.0, "cruise")


def test_monitor_slows_straight() -> None:
    c = command(ring({45.0: 4.0}))
    assert c.state == "slow"
    assert c.linear_m_s == pytest.approx(0.125)
    assert c.angular_rad_s == 0.0


@pytest.mark.parametrize("az, sign", [(45.0, -1.0), (90.0, -1.0), (-67.5, 1.0), (-22.5, 1.0)])
def test_warning_turns_away_from_the_nearer_side(az: float, sign: float) -> None:
    c = command(ring({az: 1.5}))
    assert c.state == "turn"
    assert c.linear_m_s == pytest.approx(0.25 * 0.3)
    assert c.angular_rad_s == pytest.approx(sign * 1.0)   # left obstacle -> turn right (< 0)


def test_warning_side_is_the_shortest_time_not_the_count() -> None:
    # two WARNING fields on the left (1.8 s), one shorter on the right (1.2 s): turn left
    c = command(ring({45.0: 1.8, 67.5: 1.8, -45.0: 1.2}))
    assert c.state == "turn" and c.angular_rad_s == pytest.approx(1.0)
    # a MONITOR field counts for the side's shortest time too: right 3 s < left +inf
    c = command(ring({22.5: 1.5, 112.5: math.inf, -90.0: 1.4}))
    assert c.angular_rad_s == pytest.approx(1.0)


def test_alert_stops_and_turns_in_place_away() -> None:
    c = command(ring({67.5: 0.6, -90.0: 1.5}))
    assert c.state == "stop"
    assert c.linear_m_s == 0.0
    assert c.angular_rad_s == pytest.approx(-1.0)
    still = command(ring({67.5: 0.6}), AvoidanceConfig(alert_turn_rate_rad_s=0.0))
    assert (still.linear_m_s, still.angular_rad_s, still.state) == (0.0, 0.0, "stop")


def test_worst_level_wins() -> None:
    c = command(ring({22.5: 4.0, -45.0: 1.5, 90.0: 0.9}))
    assert c.state == "stop"


def test_fields_outside_the_field_of_regard_are_ignored() -> None:
    # 135 deg is behind the default 112.5 deg field of regard: an ALERT there is ignored
    assert command(ring({135.0: 0.5})).state == "cruise"
    assert command(ring({112.5: 0.5})).state == "stop"
    assert command(ring({135.0: 0.5}), AvoidanceConfig(field_of_regard_deg=180.0)).state == "stop"
    # azimuths are wrapped: 270 deg is -90 deg
    assert command([est(270.0, 1.5)]).angular_rad_s == pytest.approx(1.0)


def test_low_confidence_is_ignored() -> None:
    cfg = AvoidanceConfig(min_confidence=0.5)
    assert command([est(90.0, 0.5, conf=0.4)], cfg).state == "cruise"
    assert command([est(90.0, 0.5, conf=0.5)], cfg).state == "stop"
    assert command([est(90.0, 0.5, conf=math.nan)], cfg).state == "cruise"


def test_unknown_and_nan_times() -> None:
    # all UNKNOWN: cruise (spec), optionally slower
    unknown = [est(a, math.nan) for a in (-90.0, 0.0, 90.0)]
    assert all(e.level == LEVEL_UNKNOWN for e in unknown)
    c = command(unknown)
    assert (c.state, c.linear_m_s) == ("cruise", 0.25)
    c = command(unknown, AvoidanceConfig(unknown_speed_factor=0.2))
    assert c.linear_m_s == pytest.approx(0.05)
    # a NaN time does not choose the side: WARNING on the right with a known time, a NaN
    # (UNKNOWN) field on the left -> turn left
    ests = [est(-45.0, 1.5), est(45.0, math.nan)]
    assert command(ests).angular_rad_s == pytest.approx(1.0)
    # the level is authoritative: an ALERT level with an unknown time still stops
    assert command([est(45.0, math.nan, LEVEL_ALERT)]).state == "stop"


def test_a_warning_without_seconds_counts_as_the_nearer_side() -> None:
    # a blank view on the left (WARNING, NaN seconds: blank_contrast / blank_ring_deg) and a
    # measured 1.5 s on the right: the blank side is the nearer, turn right
    ests = [est(45.0, math.nan, LEVEL_WARNING), est(-45.0, 1.5)]
    ctl = AvoidanceController()
    ctl.update(1.0, ests)
    assert ctl.side_times() == (0.0, 1.5)
    c = ctl.command(1.0)
    assert c.state == "turn" and c.angular_rad_s == pytest.approx(-1.0)
    # blank on both sides: a tie, the previous turn is kept
    ctl.update(1.1, [est(45.0, math.nan, LEVEL_WARNING), est(-22.5, math.nan, LEVEL_ALERT)])
    assert ctl.side_times() == (0.0, 0.0)
    assert ctl.command(1.1).angular_rad_s < 0
    # a NaN below WARNING still chooses nothing
    ctl.update(1.2, [est(45.0, math.nan, LEVEL_MONITOR), est(-45.0, 1.5)])
    assert ctl.side_times() == (math.inf, 1.5)


def test_side_tie_keeps_previous_turn() -> None:
    ctl = AvoidanceController()
    ctl.update(1.0, ring({45.0: 1.5}))
    assert ctl.command(1.0).angular_rad_s < 0           # right
    ctl.update(1.1, ring({45.0: 1.5, -45.0: 1.5}))       # tie: keep turning right
    assert ctl.command(1.1).angular_rad_s < 0
    # no preference ever: left
    assert command(ring({45.0: 1.5, -45.0: 1.5})).angular_rad_s > 0


def test_turn_hysteresis() -> None:
    ctl = AvoidanceController(AvoidanceConfig(turn_hysteresis_s=0.3))
    ctl.update(1.0, ring({45.0: 1.5}))
    assert ctl.command(1.0).angular_rad_s < 0
    ctl.update(1.1, ring({45.0: 1.6, -45.0: 1.4}))       # right nearer by 0.2 s: keep right
    assert ctl.command(1.1).angular_rad_s < 0
    ctl.update(1.2, ring({45.0: 1.9, -45.0: 1.4}))       # by 0.5 s: switch to left
    assert ctl.command(1.2).angular_rad_s > 0


def ahead_blank(sides: dict[float, float]) -> list[DirectionEstimate]:
    """The ring (``sides``: azimuth -> seconds) plus the frontal looming field at 0 deg
    reading a blank view: WARNING with NaN seconds, on neither side."""
    return ring(sides) + [est(0.0, math.nan, LEVEL_WARNING)]


def test_turn_commit_keeps_a_turn_the_far_sides_would_flip() -> None:
    """The frontal field warns (on neither side); the side fields read 4-7 s, swapping which
    is nearer as the robot turns. Without a commitment the turn flips with them (no net
    turn); with ``turn_commit_s`` it is kept -- until a threat (WARNING or nearer) appears on
    the side turned towards, nearer than the other side, or the turn has lapsed."""
    swaps = [{-22.5: 4.75}, {45.0: 4.8, -45.0: 6.9}, {-45.0: 4.5, 45.0: 4.7},
             {22.5: 3.8, -45.0: 4.0}]
    for commit, want in ((0.0, [1.0, -1.0, 1.0, -1.0]), (1.0, [1.0, 1.0, 1.0, 1.0])):
        ctl = AvoidanceController(AvoidanceConfig(turn_commit_s=commit))
        got = []
        for k, sides in enumerate(swaps):
            ctl.update(1.0 + 0.1 * k, ahead_blank(sides))
            c = ctl.command(1.0 + 0.1 * k)
            assert c.state == "turn"
            got.append(math.copysign(1.0, c.angular_rad_s))
        assert got == want, (commit, got)
    assert "turn kept" in c.reason
    # a WARNING on the side turned towards (left), nearer than the right: flip
    ctl.update(1.5, ahead_blank({22.5: 1.5, -45.0: 4.0}))
    assert ctl.command(1.5).angular_rad_s < 0
    # turning right now: a WARNING on the right nearer than the left's MONITOR flips it back
    ctl.update(1.6, ahead_blank({-22.5: 1.9, 45.0: 2.5}))
    assert ctl.command(1.6).angular_rad_s > 0
    # a blank view (NaN seconds at WARNING) on the side turned towards is the nearest threat
    ctl.update(1.7, ring({22.5: math.nan, -45.0: 0.9}) + [est(22.5, math.nan, LEVEL_WARNING)])
    c = ctl.command(1.7)
    assert c.state == "stop" and c.angular_rad_s < 0
    # lapsed: no turn for longer than turn_commit_s, the next one chooses afresh
    ctl.update(1.8, ring({}))
    assert ctl.command(1.8).state == "cruise"
    ctl.update(3.0, ahead_blank({45.0: 4.8, -45.0: 6.9}))
    assert ctl.command(3.0).angular_rad_s < 0       # away from the nearer left side
    ctl.update(3.1, ahead_blank({-45.0: 4.5, 45.0: 4.7}))
    assert ctl.command(3.1).angular_rad_s < 0       # kept again
    assert ctl.side_times(LEVEL_WARNING) == (math.inf, math.inf)


def test_failsafe_missing_and_stale() -> None:
    ctl = AvoidanceController()
    c = ctl.command(5.0)
    assert (c.linear_m_s, c.angular_rad_s, c.state) == (0.0, 0.0, "failsafe")
    assert "no estimates" in c.reason
    ctl.update(10.0, ring({}))
    assert ctl.command(10.29).state == "cruise"
    c = ctl.command(10.31)
    assert (c.linear_m_s, c.angular_rad_s, c.state) == (0.0, 0.0, "failsafe")
    assert "stale" in c.reason
    # received_s (arrival on the caller's clock) rules over the image stamp
    ctl.update(3.0, ring({}), received_s=100.0)
    assert ctl.command(100.2).state == "cruise"
    assert ctl.command(100.5).state == "failsafe"
    # a stamp from the future (clock mismatch) is not trusted either
    ctl.update(200.0, ring({}))
    assert ctl.command(100.0).state == "failsafe"
    ctl.reset()
    assert ctl.command(200.0).state == "failsafe"
    # an empty set is an update (nothing considered): cruise, not fail safe
    ctl.update(300.0, [])
    assert ctl.command(300.0).state == "cruise"


def test_stale_alert_is_failsafe_not_turn() -> None:
    ctl = AvoidanceController()
    ctl.update(1.0, ring({45.0: 0.5}))
    assert ctl.command(1.2).state == "stop"
    c = ctl.command(2.0)
    assert (c.angular_rad_s, c.state) == (0.0, "failsafe")


def test_levels_agree_with_estimator() -> None:
    e = Estimator(None)
    for t in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 5.1, math.inf, math.nan):
        assert level_of(t) == e.level(t)
    assert level_of(1.5) == LEVEL_WARNING and level_of(4.0) == LEVEL_MONITOR
    assert level_of(math.inf) == LEVEL_CLEAR
    with pytest.raises(ValueError, match="level_alert_s <= level_warning_s"):
        level_of(1.0, 3.0, 2.0, 5.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"cruise_speed_m_s": -0.1}, "cruise_speed_m_s must be >= 0"),
    ({"cruise_speed_m_s": math.nan}, "cruise_speed_m_s must be a finite number"),
    ({"monitor_speed_factor": 1.5}, r"monitor_speed_factor must be in \[0, 1\]"),
    ({"warning_speed_factor": -0.1}, r"warning_speed_factor must be in \[0, 1\]"),
    ({"warning_speed_factor": 0.8}, "warning_speed_factor must be <= monitor_speed_factor"),
    ({"turn_rate_rad_s": -1.0}, "turn_rate_rad_s must be >= 0"),
    ({"stale_timeout_s": 0.0}, "stale_timeout_s must be > 0"),
    ({"stale_timeout_s": math.inf}, "stale_timeout_s must be a finite number"),
    ({"field_of_regard_deg": 200.0}, r"field_of_regard_deg must be in \[0, 180\]"),
    ({"min_confidence": 2.0}, r"min_confidence must be in \[0, 1\]"),
    ({"turn_hysteresis_s": -1.0}, "turn_hysteresis_s must be >= 0"),
    ({"turn_commit_s": -0.5}, "turn_commit_s must be >= 0"),
    ({"cruise_speed_m_s": True}, "must be a finite number"),
])
def test_config_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AvoidanceConfig(**kwargs)


def test_estimate_validation() -> None:
    with pytest.raises(ValueError, match="level must be one of"):
        DirectionEstimate(90.0, 1.0, 7)
    with pytest.raises(ValueError, match="azimuth_deg must be finite"):
        DirectionEstimate(math.nan, 1.0, LEVEL_CLEAR)
    with pytest.raises(ValueError, match="time_to_impact_s must be >= 0"):
        DirectionEstimate(90.0, -1.0, LEVEL_ALERT)
    DirectionEstimate(90.0, math.inf, LEVEL_CLEAR)   # +inf and NaN are valid
    DirectionEstimate(90.0, math.nan, LEVEL_UNKNOWN)
    ctl = AvoidanceController()
    with pytest.raises(ValueError, match="must be finite"):
        ctl.update(math.nan, [])
    with pytest.raises(ValueError, match="must be DirectionEstimate"):
        ctl.update(1.0, [(90.0, 1.0, LEVEL_ALERT)])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="must be an AvoidanceConfig"):
        AvoidanceController({"cruise_speed_m_s": 1.0})  # type: ignore[arg-type]


def test_wrap_deg() -> None:
    assert [wrap_deg(a) for a in (0.0, 180.0, -180.0, 270.0, -270.0, 540.0, 359.0)] == \
        [0.0, 180.0, 180.0, -90.0, 90.0, 180.0, -1.0]


def test_node_parameter_files_and_examples_are_in_sync() -> None:
    """config/{scan,avoidance}_node.yaml are generated from the schema (regenerate with
    `ttimpact params --write-config`); the Nav2 / MAVROS examples name real parameters."""
    from pathlib import Path

    import yaml

    from ttimpact_ros.io.topics import SCAN_TOPIC, absolute
    from ttimpact_ros.nodes.node_params import AVOIDANCE_PARAMS, SCAN_PARAMS
    from ttimpact_ros.processing.processor_schema import read_parameter_file
    from ttimpact_ros.tools.params import node_yaml

    config = Path(__file__).resolve().parents[1] / "config"
    for node, params in (("scan_node", SCAN_PARAMS), ("avoidance_node", AVOIDANCE_PARAMS)):
        assert (config / f"{node}.yaml").read_text() == node_yaml(node, params), \
            f"config/{node}.yaml is stale: run `ttimpact params --write-config`"
    # every AvoidanceConfig field is a node parameter with the same default
    by_name = {p.name: p for p in AVOIDANCE_PARAMS}
    for f in AvoidanceConfig.__dataclass_fields__:
        assert by_name[f].default == getattr(AvoidanceConfig(), f)
    # the MAVROS example's scan_node section validates against the schema
    schema = {p.name: p for p in SCAN_PARAMS}
    values = read_parameter_file(config / "mavros_obstacle_distance.yaml", node="scan_node")
    assert values["convention"] == "mavros"
    for k, v in values.items():
        schema[k].validate(v)
    nav2 = yaml.safe_load((config / "nav2_collision_monitor.yaml").read_text())
    cm = nav2["collision_monitor"]["ros__parameters"]
    (source,) = cm["observation_sources"]
    assert cm[source] == {"type": "scan", "topic": absolute(SCAN_TOPIC), "enabled": True}
    # the costmap example: +inf (inf_is_valid: Nav2 writes range_max - 1e-4 m) clears to
    # range_max and is never marked, which needs obstacle_max_range < range_max <= raytrace
    range_max = schema["range_max_m"].default
    costmap = yaml.safe_load((config / "nav2_local_costmap.yaml").read_text())
    layer = costmap["local_costmap"]["local_costmap"]["ros__parameters"]["tti_obstacle_layer"]
    src = layer[layer["observation_sources"]]
    assert src["topic"] == absolute(SCAN_TOPIC) and src["data_type"] == "LaserScan"
    assert src["inf_is_valid"] is True and src["clearing"] is True and src["marking"] is True
    assert src["obstacle_max_range"] < range_max - 1e-4 <= src["raytrace_max_range"]
    assert src["max_obstacle_height"] > 0.35      # the scan lies at the camera's height


def test_stall_watch_blocks_a_robot_that_does_not_move_when_commanded() -> None:
    w = StallWatch(timeout_s=1.0, turn_s=1.5)
    t = 0.0
    while t < 0.95:                                  # pushing, not yet a second
        w.update(t, 0.25, 0.0)
        t += 0.05
    assert not w.blocked(t) and w.stalls == 0
    w.update(1.0, 0.25, 0.0)
    assert w.blocked(1.0) and w.stalls == 1
    assert w.blocked(2.45) and not w.blocked(2.5)    # turns for turn_s, then drives again
    w.update(2.6, 0.25, 0.0)                         # still stuck: a second stall a second on
    w.update(3.55, 0.25, 0.0)
    assert not w.blocked(3.55)
    w.update(3.6, 0.25, 0.01)
    assert w.blocked(3.6) and w.stalls == 2


def test_stall_watch_ignores_moving_stopping_and_unknown_odometry() -> None:
    w = StallWatch(timeout_s=1.0)
    for k in range(60):                              # moving as commanded
        w.update(k * 0.05, 0.25, 0.24)
    for k in range(60, 120):                         # told to stop, and stopped
        w.update(k * 0.05, 0.0, 0.0)
    for k in range(120, 180):                        # odometry unknown: nothing judged
        w.update(k * 0.05, 0.25, math.nan)
    assert w.stalls == 0 and not w.blocked(9.0)
    off = StallWatch(timeout_s=0.0)
    for k in range(100):
        off.update(k * 0.05, 0.25, 0.0)
    assert off.stalls == 0
    with pytest.raises(ValueError, match="StallWatch.timeout_s must be finite and >= 0"):
        StallWatch(timeout_s=-1.0)

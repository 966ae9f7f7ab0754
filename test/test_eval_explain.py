"""Explaining collisions (evaluate/closed_loop/explain.py, ``ttimpact avoid --explain``): each
cause class from a drive whose estimates are known, the row's keys, the field chosen for the
contact's bearing; and the benchmark's success measures (success rate, SPL, per kind)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.evaluate.closed_loop.benchmark import (BenchmarkConfig, spl_of,
                                                         benchmark_values, explain_collisions,
                                                         summarise_method)
from ttimpact_ros.evaluate.closed_loop.episode import Episode, EpisodeConfig, run_episode
from ttimpact_ros.evaluate.closed_loop.explain import (CAUSES, COLLISION_KEYS, WINDOW_S,
                                                       FieldView, StepWindow,
                                                       explain_collision)
from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_MONITOR,
                                                LEVEL_UNKNOWN, LEVEL_WARNING)
from ttimpact_ros.sim.courses import post_ahead_world

FPS = 100.0
V = 0.25                                    # m/s
FIELDS = [FieldView("ahead", 0.0, False), FieldView("front", 0.0, True),
          FieldView("left45", 45.0, True), FieldView("left", 90.0, True),
          FieldView("right45", -45.0, True)]
WORLD = post_ahead_world()                  # a post of radius 100 mm at (2000, 0)
CONTACT_X = 2000.0 - 100.0 - 150.0          # the body's front touches the post


def _head_on(report: str, *, warn_at_true_s: float | None = None,
             heading_rad: np.ndarray | None = None, y_mm: np.ndarray | None = None
             ) -> StepWindow:
    """The last 2 s of a straight drive into the post; the ``ahead`` field reports the truth
    (``report='truth'``) from ``warn_at_true_s`` on, else CLEAR."""
    n = int(WINDOW_S * FPS)
    t = np.arange(n) / FPS
    x = CONTACT_X - V * 1000.0 * (t[-1] - t)
    truth = (2000.0 - 100.0 - x) / (V * 1000.0)
    tti = np.full((n, len(FIELDS)), math.inf)
    level = np.full((n, len(FIELDS)), LEVEL_CLEAR)
    level[:, 1] = LEVEL_UNKNOWN                     # the front ring field: in the gap
    tti[:, 1] = math.nan
    if warn_at_true_s is not None:
        on = truth <= warn_at_true_s
        tti[on, 0], level[on, 0] = truth[on], LEVEL_ALERT
    return StepWindow(t, x, np.zeros(n) if y_mm is None else y_mm,
                      np.zeros(n) if heading_rad is None else heading_rad, np.full(n, V),
                      ["cruise"] * n, tti, level, np.ones((n, len(FIELDS))),
                      np.zeros(n, bool))


def _explain(window: StepWindow) -> dict:
    return explain_collision(WORLD, "tti", ("post0", "bark"), window, FIELDS,
                             min_flow_angle_deg=30.0, field_of_regard_deg=45.0)


def test_a_head_on_collision_is_read_from_the_looming_field_and_classed() -> None:
    never = _explain(_head_on("clear"))
    assert tuple(never) == COLLISION_KEYS
    assert never["field"] == "ahead" and abs(never["contact_bearing_deg"]) <= 1.0
    assert never["cause"] == "not seen" and never["first_warning_before_contact_s"] is None
    assert never["texture"] == "bark" and never["kind"] == "post_ahead"
    # the truth is the camera's range over the speed: 0.6 s when the 150 mm body touches
    late = _explain(_head_on("truth", warn_at_true_s=0.8))
    assert late["cause"] == "seen late"
    assert late["first_warning_before_contact_s"] == pytest.approx(0.2, abs=0.02)
    assert late["true_s_at_first_warning"] == pytest.approx(0.8, abs=0.02)
    assert late["reported_min_s"] == pytest.approx(0.6, abs=0.01)
    early = _explain(_head_on("truth", warn_at_true_s=1.5))
    assert early["cause"] == "seen, wrong choice" and early["state_at_contact"] == "cruise"
    assert early["state_share"] == {"cruise": 1.0} and early["masked_share"] == 0.0


def test_a_blank_view_warning_is_a_warning() -> None:
    """A blank view warns with NaN seconds (the processor's blank_contrast): the controller
    turns on it, so the row counts it -- seen, and when."""
    w = _head_on("clear")
    truth = (2000.0 - 100.0 - w.x_mm) / (V * 1000.0)
    on = truth <= 1.5
    w.tti_s[on, 0], w.level[on, 0] = math.nan, LEVEL_WARNING
    row = _explain(w)
    assert row["cause"] == "seen, wrong choice" and row["reported_min_s"] is None
    assert row["true_s_at_first_warning"] == pytest.approx(1.5, abs=0.02)
    w.level[on, 0] = LEVEL_MONITOR                   # NaN seconds below WARNING: not seen
    assert _explain(w)["cause"] == "not seen"


def test_a_turn_towards_a_surface_beside_the_path_is_turned_into_it() -> None:
    # 2 s ago the post lay 60 deg to the left; the robot turned left 60 deg onto it
    n = int(WINDOW_S * FPS)
    heading = np.radians(np.linspace(-60.0, 0.0, n))
    w = _head_on("clear", heading_rad=heading)
    row = _explain(w)
    assert row["bearing_at_window_start_deg"] > 45.0 and row["heading_turn_deg"] > 20.0
    assert row["cause"] == "turned into it"
    # the same contact with the post dead ahead all along: not a turn
    assert _explain(_head_on("clear"))["cause"] != "turned into it"
    assert set(CAUSES) == {"turned into it", "not seen", "seen late", "seen, wrong choice"}


def test_a_contact_beside_the_heading_names_the_nearest_ring_field() -> None:
    # the robot passes the post at 45 deg on its right: it meets it on that side
    n = int(WINDOW_S * FPS)
    t = np.arange(n) / FPS
    d = 250.0 / math.sqrt(2.0)
    x = 2000.0 - d - V * 1000.0 * (t[-1] - t)
    w = _head_on("clear")
    w = StepWindow(t, x, np.full(n, d), w.heading_rad, w.v_m_s, w.state, w.tti_s, w.level,
                   w.confidence, w.masked)
    row = _explain(w)
    assert row["contact_bearing_deg"] == pytest.approx(-45.0, abs=2.0)
    assert row["field"] == "right45"
    with pytest.raises(ValueError, match="empty window"):
        _explain(StepWindow(*(np.zeros(0) for _ in range(5)), [], np.zeros((0, 5)),
                            np.zeros((0, 5), int), np.zeros((0, 5)), np.zeros(0, bool)))


def _episode(name: str, *, reached: bool, collided: bool, path_mm: float) -> Episode:
    x = np.array([0.0, path_mm])
    z = np.zeros(2)
    return Episode(name, "tti", np.array([0.0, 1.0]), x, z, z, z, np.full(2, 500.0),
                   np.zeros(2, int), collided, reached, 0.0 if reached else 1000.0, 3300.0)


def test_success_rate_spl_and_the_split_by_kind() -> None:
    eps = [_episode("a", reached=True, collided=False, path_mm=3000.0),      # the ideal path
           _episode("b", reached=True, collided=False, path_mm=6000.0),      # twice as long
           _episode("c", reached=False, collided=True, path_mm=1000.0),
           _episode("d", reached=False, collided=False, path_mm=2000.0)]
    assert spl_of(eps, 300.0) == pytest.approx((1.0 + 0.5 + 0 + 0) / 4)
    s = summarise_method(eps, goal_radius_mm=300.0,
                         kinds={"a": "posts", "b": "wall", "c": "wall", "d": "posts"})
    assert s["success_rate"] == 0.5 and s["spl"] == pytest.approx(0.375)
    lo, hi = s["success_rate_ci95"]
    assert lo < 0.5 < hi and s["timeout_rate"] == 0.25
    assert s["by_kind"] == {"posts": {"episodes": 2, "success": 1, "collisions": 0},
                            "wall": {"episodes": 2, "success": 1, "collisions": 1}}


def test_the_benchmark_keeps_the_window_of_a_collision_and_explains_it() -> None:
    # levels no time reaches: the oracle sees the post and never warns
    values = benchmark_values({"level_alert_s": 0.001, "level_warning_s": 0.001,
                               "level_monitor_s": 0.001})
    ep = run_episode(WORLD, "oracle", values, episode=EpisodeConfig(time_limit_s=12.0,
                                                                    settle_s=0.0))
    assert ep.collided and ep.window is not None and ep.hit == ("post0", "bark")
    assert ep.window.t_s.size == int(WINDOW_S * FPS)
    assert ep.window.tti_s.shape == (ep.window.t_s.size, len(values["receptive_fields"]))
    assert ep.window.t_s[-1] == pytest.approx(ep.t_s[-1])
    rows = explain_collisions(BenchmarkConfig(explain=True), values, {WORLD.name: WORLD},
                              {"oracle": [ep]})
    assert len(rows) == 1 and tuple(rows[0]) == COLLISION_KEYS
    assert rows[0]["field"] == "ahead" and rows[0]["cause"] == "not seen"
    # a run without a collision keeps nothing
    clear = run_episode(WORLD, "oracle", benchmark_values(),
                        episode=EpisodeConfig(time_limit_s=2.0, settle_s=0.0))
    assert not clear.collided and clear.window is None

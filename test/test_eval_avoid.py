"""The closed-loop avoidance benchmark: ``ttimpact avoid``,
:mod:`ttimpact_ros.evaluate.closed_loop.benchmark` and its worlds
(:mod:`ttimpact_ros.sim.courses`).
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.evaluate.closed_loop.benchmark import (GOALS, REPORTED_METHODS, BenchmarkConfig,
                                                         benchmark, benchmark_values,
                                                         paired_comparison, quick_config,
                                                         summarise_method)
from ttimpact_ros.evaluate.closed_loop.dis_reference import (default_dis_calibration_path,
                                                             load_dis_calibration)
from ttimpact_ros.evaluate.closed_loop.episode import (QUICK_TIME_LIMIT_S, EpisodeConfig,
                                                       run_episode)
from ttimpact_ros.evaluate.closed_loop.methods import DisMethod, dis_transfer
from ttimpact_ros.evaluate.closed_loop.robot import Unicycle
from ttimpact_ros.evaluate.dis import DisSettings
from ttimpact_ros.sim.clearance import clearance_mm
from ttimpact_ros.sim.courses import (WORLD_KINDS, line_clearance_mm, make_world,
                                      nearest_surface, post_ahead_world)
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.tools.cli import main


@pytest.fixture(scope="module")
def values() -> dict:
    return benchmark_values()


# ------------------------------------------------------------------ the CLI's report
@pytest.fixture(scope="module")
def quick_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("avoid")
    path = out / "avoid.json"
    rc = main(["avoid", "--quick", "--json", str(path), "--plot", str(out / "fig"), "--quiet"])
    assert rc == 0
    return json.loads(path.read_text()), out / "fig"


@pytest.mark.slow
def test_quick_json_keys_and_types(quick_report: tuple[dict, Path]) -> None:
    report, _ = quick_report
    assert report["worlds"] == 2 and report["complete"] is True
    assert set(REPORTED_METHODS) <= set(report["methods"])
    for m in REPORTED_METHODS:
        b = report["methods"][m]
        assert b["episodes"] == 2
        assert isinstance(b["collision_rate"], float) and 0.0 <= b["collision_rate"] <= 1.0
        assert isinstance(b["mean_speed_mm_s"], float) and 0.0 <= b["mean_speed_mm_s"] <= 260.0
        assert isinstance(b["min_clearance_mm"], float)
        assert b["time_s"] is None or isinstance(b["time_s"], float)
        assert math.isclose(b["collision_rate"] + b["goal_rate"] + b["timeout_rate"], 1.0)
    # no avoidance: the worlds' straight lines collide, so "none" always crashes
    assert report["methods"]["none"]["collision_rate"] == 1.0
    assert report["methods"]["none"]["min_clearance_mm"] < 0.0
    assert [w["kind"] for w in report["per_world"]] == list(WORLD_KINDS[:2])
    for w in report["per_world"]:
        assert set(w["methods"]) == set(report["settings"]["methods"])
        for rec in w["methods"].values():
            assert rec["outcome"] in ("collision", "goal", "timeout")
            assert rec["collided"] == (rec["outcome"] == "collision")
    assert set(report["goals"]) == set(GOALS)
    # the oracle's seconds are the truth: it never warns falsely; counts cover every texture
    # the fields looked at and the looming field, standing still at the start included
    ora = report["methods"]["oracle"]
    assert ora["false_warning_frame_rate"] == 0.0 and ora["false_warning_rate_looming"] == 0.0
    assert set(ora["false_warning_rate_by_texture"]) >= {"photo"}
    for split in ("false_warning_rate_by_texture_centre_ray",
                  "false_warning_rate_blank_by_texture"):
        assert ora[split] == {k: 0.0 for k in ora["false_warning_rate_by_texture"]}
    assert ora["false_warning_counts"]["centre:frames"] == ora["false_warning_counts"]["frames"]
    frames = ora["false_warning_counts"]["frames"][1]
    assert frames >= 2 * 200                 # 2 worlds x at least the 2 s standing still
    assert ora["false_warning_counts"]["looming"][1] == frames
    assert report["methods"]["none"]["false_warning_frame_rate"] is None
    for m in REPORTED_METHODS:
        b = report["methods"][m]
        for key in ("collision_rate", "goal_rate"):
            lo, hi = b[f"{key}_ci95"]
            assert 0.0 <= lo <= b[key] <= hi <= 1.0 and hi - lo > 0.3    # 2 worlds: wide
    # tti against every other method, on the same two worlds
    assert set(report["paired"]) == {f"tti_vs_{m}" for m in report["methods"] if m != "tti"}
    c = report["paired"]["tti_vs_none"]
    tti_hits = sum(w["methods"]["tti"]["collided"] for w in report["per_world"])
    assert c["worlds"] == 2 and c["collided"]["both"] == tti_hits          # none always hits
    assert c["collided"]["only_a"] == 0 and c["collided"]["only_b"] == 2 - tti_hits
    assert report["settings"]["episode"]["time_limit_s"] == QUICK_TIME_LIMIT_S
    assert len(report["settings"]["fields"]) >= 16
    assert report["command"].startswith("ttimpact avoid --quick")


@pytest.mark.slow
def test_quick_plot_writes_pngs(quick_report: tuple[dict, Path]) -> None:
    _, fig = quick_report
    names = sorted(p.name for p in fig.glob("*.png"))
    assert names == ["trajectories.png", "world_000.png", "world_001.png"]
    assert (fig / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ worlds
def test_worlds_are_reproducible_from_the_seed() -> None:
    a, b = make_world(3, 4), make_world(3, 4)
    assert a.to_dict() == b.to_dict()
    cam = PanoramicCamera()
    np.testing.assert_array_equal(cam.render(a.scene, a.start), cam.render(b.scene, b.start))
    assert make_world(4, 4).to_dict() != a.to_dict()      # another seed, another world
    assert make_world(3, 5).to_dict() != a.to_dict()


def test_world_kinds_cycle_and_every_straight_line_collides() -> None:
    worlds = [make_world(0, i) for i in range(6)]
    assert [w.kind for w in worlds] == list(WORLD_KINDS) * 2
    for w in worlds:
        assert line_clearance_mm(w) < 150.0, w.name          # the body would hit something
        assert clearance_mm(w.scene, 0.0, 0.0) > 500.0        # the start is free
        gx, gy = w.goal_xy_mm
        assert clearance_mm(w.scene, gx, gy) > 400.0          # so is the goal
    assert len({t for w in worlds for t in w.textures}) >= 3   # several texture families


def test_bad_world_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="goal_mm must be >= 1500"):
        make_world(0, 0, goal_mm=100.0)
    with pytest.raises(ValueError, match="world index must be >= 0"):
        make_world(0, -1)


# ------------------------------------------------------------------ robot and geometry
def test_unicycle_straight_and_quarter_circle() -> None:
    r = Unicycle()
    for _ in range(100):
        r.step(0.25, 0.0, 0.01)
    assert r.x_mm == pytest.approx(250.0) and r.y_mm == pytest.approx(0.0, abs=1e-9)
    r = Unicycle()
    for _ in range(100):
        r.step(0.25, math.pi / 2, 0.01)           # 1 s: a quarter circle of radius v / w
    radius = 250.0 / (math.pi / 2)
    assert r.x_mm == pytest.approx(radius, rel=1e-9)
    assert r.y_mm == pytest.approx(radius, rel=1e-9)
    assert r.heading_rad == pytest.approx(math.pi / 2)


def test_unicycle_acceleration_limit_and_no_reversing() -> None:
    r = Unicycle(max_accel_m_s2=1.0, max_yaw_accel_rad_s2=2.0)
    for _ in range(10):
        r.step(0.25, 1.0, 0.01)
    assert r.v_m_s == pytest.approx(0.1)           # 1 m/s^2 for 0.1 s
    assert r.w_rad_s == pytest.approx(0.2)
    path = 1000.0 * 0.01 * sum(0.01 * k for k in range(1, 11))     # 5.5 mm
    assert math.hypot(r.x_mm, r.y_mm) == pytest.approx(path, rel=1e-3)
    r = Unicycle(v_m_s=0.1)
    r.step(-1.0, 0.0, 0.01)
    assert r.v_m_s == 0.0
    with pytest.raises(ValueError, match="dt must be > 0"):
        r.step(0.1, 0.0, 0.0)


def test_clearance_to_posts_panels_and_walls() -> None:
    w = post_ahead_world(post_x_mm=2000.0, radius_mm=100.0, goal_mm=4000.0)
    assert clearance_mm(w.scene, 1000.0, 0.0) == pytest.approx(900.0)
    assert clearance_mm(w.scene, 2000.0, 150.0) == pytest.approx(50.0)
    assert clearance_mm(w.scene, 2000.0, 50.0) == pytest.approx(-50.0)    # inside the post
    assert clearance_mm(w.scene, 2000.0, 2400.0) == pytest.approx(100.0)  # the room's wall
    got = clearance_mm(w.scene, np.array([1000.0, 2000.0]), np.array([0.0, 150.0]))
    np.testing.assert_allclose(got, [900.0, 50.0])
    wall = make_world(0, 1)                       # a partition across the line
    p = wall.scene.panels[0]
    assert clearance_mm(wall.scene, p.x0_mm - 300.0, 0.0) == pytest.approx(300.0)


def test_collision_detection_ends_the_episode_at_the_post(values: dict) -> None:
    w = post_ahead_world(post_x_mm=1000.0, radius_mm=100.0, goal_mm=3000.0)
    ep = run_episode(w, "none", values, episode=EpisodeConfig(settle_s=0.0))
    assert ep.collided and not ep.reached and ep.outcome == "collision"
    # body radius 150 mm: contact at x = 1000 - 100 - 150, detected within one step
    assert 747.0 <= ep.x_mm[-1] <= 753.0
    assert -3.0 < ep.min_clearance_mm < 0.0
    assert ep.clearance_mm[:-1].min() >= 0.0
    # what it hit, by name and texture family, in the record and the summary
    assert ep.hit == ("post0", "bark") and ep.record()["hit"] == {"surface": "post0",
                                                                   "texture": "bark"}
    summary = summarise_method([ep])
    assert summary["collisions_by_texture"] == {"bark": 1, "photo": 0, "fabric": 0,
                                                "uniform": 0}


def test_nearest_surface_names_the_obstacle_and_its_texture() -> None:
    w = post_ahead_world(post_x_mm=2000.0, radius_mm=100.0, goal_mm=4000.0)
    assert nearest_surface(w, 1850.0, 0.0) == ("post0", "bark")
    assert nearest_surface(w, 1000.0, 2400.0) == ("room", "photo")    # 100 mm from the wall
    wall = make_world(0, 1)                       # posts first, then the partition
    p = wall.scene.panels[0]
    assert nearest_surface(wall, p.x0_mm - 100.0, 0.5 * (p.y0_mm + p.y1_mm)) == \
        ("panel0", wall.textures[len(wall.scene.cylinders)])


# ------------------------------------------------------------------ behaviour
def test_oracle_avoids_a_post_dead_ahead_where_none_collides(values: dict) -> None:
    w = post_ahead_world(post_x_mm=2000.0, radius_mm=120.0, goal_mm=4000.0)
    cfg = EpisodeConfig(settle_s=0.0, time_limit_s=30.0)
    none = run_episode(w, "none", values, episode=cfg)
    oracle = run_episode(w, "oracle", values, episode=cfg)
    assert none.collided
    assert not oracle.collided and oracle.reached
    assert oracle.min_clearance_mm > 0.0
    assert np.abs(oracle.y_mm).max() > 200.0         # it went round the post
    assert 0.8 * none.mean_speed_mm_s < oracle.mean_speed_mm_s <= 250.0 + 1e-9
    # the controller turned (it saw the post) and the state counts add up
    rec = oracle.record()
    assert rec["state_steps"]["turn"] + rec["state_steps"]["stop"] > 0
    assert sum(rec["state_steps"].values()) == oracle.t_s.size


def test_planner_goes_round_a_post_dead_ahead_on_the_oracles_ranges(values: dict) -> None:
    """``controller: planner``: the oracle's seconds through the memory (ranges v tau) and the
    local planner pass a post dead ahead and reach the goal; a method without lag keeps the
    raw speed, the processor's seconds lag by its low-pass and half its gap."""
    from ttimpact_ros.evaluate.closed_loop.methods import METHODS

    w = post_ahead_world(post_x_mm=2000.0, radius_mm=120.0, goal_mm=4000.0)
    ep = run_episode(w, "oracle", values,
                     episode=EpisodeConfig(settle_s=0.0, time_limit_s=30.0,
                                           controller="planner"))
    assert not ep.collided and ep.reached
    assert np.abs(ep.y_mm).max() > 200.0             # round the post, not through it
    assert ep.min_clearance_mm > 50.0                # the 100 mm margin, less the turn's cut
    assert ep.mean_speed_mm_s > 150.0
    assert METHODS["oracle"].speed_lag_s(values, 100.0) == 0.0
    for smoothed in ("tti", "dis_geometry"):     # both low-pass as the readout does
        assert METHODS[smoothed].speed_lag_s(values, 100.0) == pytest.approx(
            values["interp_tau_s"] + 0.5 * values["interp_gap_frames"] / 100.0)
    with pytest.raises(ValueError, match="controller must be one of reactive, planner"):
        EpisodeConfig(controller="nav2")


def test_dis_transfer_geometry() -> None:
    assert dis_transfer(0.5, 90.0, 0.3) == 0.5
    assert dis_transfer(0.4, 30.0, 0.3) == pytest.approx(0.5)     # 0.3 + 0.1 / 0.5
    assert dis_transfer(0.2, -30.0, 0.3) == pytest.approx(0.1)    # below the floor


def test_methods_and_settings_are_checked(values: dict) -> None:
    with pytest.raises(ValueError, match="unknown method 'lidar'"):
        run_episode(post_ahead_world(), "lidar", values)
    with pytest.raises(ValueError, match="need at least one world"):
        BenchmarkConfig(n_worlds=0)
    with pytest.raises(ValueError, match="methods must be a non-empty subset"):
        BenchmarkConfig(methods=("tti", "sonar"))
    with pytest.raises(ValueError, match="EpisodeConfig.fps must be > 0"):
        EpisodeConfig(fps=0.0)
    with pytest.raises(ValueError, match="needs dis_calibrations"):
        run_episode(post_ahead_world(), "dis", values)


def test_partial_reports_after_each_world() -> None:
    seen: list[dict] = []
    cfg = quick_config(n_worlds=3, methods=("oracle", "none"))
    final = benchmark(cfg, partial=seen.append)
    assert [(r["worlds"], r["complete"]) for r in seen] == [(1, False), (2, False)]
    assert final["worlds"] == 3 and final["complete"] is True
    assert final["settings"]["n_worlds"] == 3
    # the partial report's worlds are the final one's first worlds
    assert seen[1]["per_world"] == final["per_world"][:2]
    assert set(final["methods"]) == {"oracle", "none"}
    assert final["goals"]["tti_collision_rate"]["pass"] is None     # tti not run


def test_turning_masks_the_estimates(values: dict) -> None:
    """While the robot turns faster than the gate, the controller gets UNKNOWN fields; with
    the gate off it gets the estimates."""
    w = post_ahead_world(post_x_mm=2000.0, radius_mm=120.0, goal_mm=4000.0)
    cfg = EpisodeConfig(settle_s=0.0, time_limit_s=30.0)
    masked = run_episode(w, "oracle", values, episode=cfg)
    off = run_episode(w, "oracle", values,
                            episode=EpisodeConfig(settle_s=0.0, time_limit_s=30.0,
                                                        gate_mode="off"))
    assert masked.masked > 0 and off.masked == 0
    assert masked.record()["masked_steps"] == masked.masked
    with pytest.raises(ValueError, match="gate_mode must be one of all, side, off"):
        EpisodeConfig(gate_mode="sometimes")


def test_derotate_hands_the_robot_heading_to_the_pipeline_with_every_frame(
        values: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.processing.frame_processor import FrameProcessor

    seen: list = []
    real = FrameProcessor.process

    def spy(self, stamp_s, frame, *, stages=False, yaw_rad=None):
        seen.append(yaw_rad)
        return real(self, stamp_s, frame, stages=stages, yaw_rad=yaw_rad)

    monkeypatch.setattr(FrameProcessor, "process", spy)
    # (started off the goal's bearing: goal seeking turns it, so the heading changes)
    w = dataclasses.replace(post_ahead_world(post_x_mm=2000.0, radius_mm=120.0, goal_mm=4000.0),
                            start=Pose2D(0.0, 0.0, 0.3))
    cfg = EpisodeConfig(settle_s=0.2, time_limit_s=0.5, derotate=True)
    ep = run_episode(w, "tti", values, episode=cfg)
    assert len(seen) == 20 + ep.t_s.size
    # the heading when each frame was captured: the start pose, then the robot's
    assert all(isinstance(y, float) for y in seen)
    assert np.ptp(ep.heading_rad) > 0.05                # it did turn
    assert seen[0] == pytest.approx(w.start.heading_rad)
    np.testing.assert_allclose(seen[21:], ep.heading_rad[:-1], atol=1e-12)
    seen.clear()
    run_episode(w, "tti", values, episode=EpisodeConfig(settle_s=0.2,
                                                                   time_limit_s=0.5))
    assert seen and all(y is None for y in seen)      # off by default


def test_derotate_hands_dis_the_image_shift_of_each_yaw_change(
        values: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.core.derotation import yaw_columns
    from ttimpact_ros.evaluate.dis import DisFlow

    shifts: list = []
    real = DisFlow.step

    def spy(self, frame, *, scale, shift_cols=0.0):
        shifts.append(shift_cols)
        return real(self, frame, scale=scale, shift_cols=shift_cols)

    monkeypatch.setattr(DisFlow, "step", spy)
    w = dataclasses.replace(post_ahead_world(post_x_mm=2000.0, radius_mm=120.0, goal_mm=4000.0),
                            start=Pose2D(0.0, 0.0, 0.3))
    cal, flow = load_dis_calibration(default_dis_calibration_path())
    cfg = EpisodeConfig(settle_s=0.2, time_limit_s=0.5, derotate=True)
    ep = run_episode(w, "dis", values, episode=cfg, dis_calibrations=cal, dis_flow=flow)
    assert len(shifts) == 20 + ep.t_s.size and np.ptp(ep.heading_rad) > 0.05
    headings = np.concatenate([[w.start.heading_rad] * 21, ep.heading_rad[:-1]])
    want = [0.0] + [yaw_columns(b - a, 180) for a, b in zip(headings[:-1], headings[1:])]
    np.testing.assert_allclose(shifts, want, atol=1e-9)
    assert any(abs(x) > 0.01 for x in shifts)          # it turned, so some shift was handed
    shifts.clear()
    run_episode(w, "dis", values, episode=EpisodeConfig(settle_s=0.2,
                                                                   time_limit_s=0.5),
                      dis_calibrations=cal, dis_flow=flow)
    assert shifts and all(x == 0.0 for x in shifts)   # off by default


def test_the_cli_warns_before_it_drives_on_a_calibration_of_other_energies(capsys) -> None:
    assert main(["avoid", "--quick", "--worlds", "1", "--methods", "tti", "--time-limit", "0.2",
                 "--quiet", "-p", "lmc_gain:=3.0"]) == 0
    err = capsys.readouterr().err
    # the ring reads the geometry; the looming field's curve was fitted with another pipeline
    assert "ttimpact avoid: warning: calibration: 14 ring fields from the geometry" in err
    assert "MISMATCH: fitted with another pipeline: lmc_gain 2.638 (running 3) (seconds off)" in err
    assert main(["avoid", "--quick", "--worlds", "1", "--methods", "tti", "--time-limit", "0.2",
                 "--quiet"]) == 0
    assert "warning: calibration" not in capsys.readouterr().err


def test_dis_reads_its_looming_field_by_the_processors_rule(values: dict) -> None:
    # the looming field sits at the heading, inside min_flow_angle_deg, but measures the
    # expansion there: the processor estimates it, and the DIS reference must too when its
    # file has a curve for it (it was blanked with the ring's heading fields before)
    cal, flow = load_dis_calibration(default_dis_calibration_path())
    assert "ahead" in cal
    src = DisMethod(values, post_ahead_world(), dis_calibrations=cal, dis_flow=flow)
    plan = {rf.name: est for rf, est, _ in src.plan}
    assert plan["ahead"] is not None and plan["ahead"].calibration is cal["ahead"]
    assert plan["front"] is None and plan["rear"] is None        # the heading and the tail
    assert plan["left22"] is not None            # outside the interpolation readout's gap
    assert plan["left45"] is not None and plan["right135"] is not None
    # a file without a looming curve (the paper-grid one names left and right only): the
    # ring's fields get the left curve through the sine geometry, the looming field nothing
    paper = load_dis_calibration(default_dis_calibration_path().with_name(
        "calibration_dis.yaml"))[0]
    assert "ahead" not in paper
    src = DisMethod(values, post_ahead_world(), dis_calibrations=paper,
                    dis_flow=DisSettings("medium"))
    plan = {rf.name: (est, floor) for rf, est, floor in src.plan}
    assert plan["ahead"][0] is None
    assert plan["left67"][0] is not None and plan["left67"][1] is not None
    assert plan["left"][1] is None                 # its own curve, no transfer


def test_paired_comparison_counts_the_worlds_where_the_methods_differ() -> None:
    def rec(name: str, **methods: tuple[bool, bool]) -> dict:
        return {"name": name, "methods": {m: {"collided": c, "reached_goal": g}
                                          for m, (c, g) in methods.items()}}

    a = [rec("w0", tti=(True, False)), rec("w1", tti=(False, True)),
         rec("w2", tti=(True, False)), rec("w3", tti=(False, False)), rec("only_a", tti=(1, 0))]
    b = [rec("w0", dis=(True, False)), rec("w1", dis=(True, False)),
         rec("w2", dis=(False, False)), rec("w3", dis=(False, False)), rec("only_b", dis=(1, 0))]
    c = paired_comparison(a, "tti", b, "dis")
    assert c["worlds"] == 4                  # joined by name; unmatched worlds left out
    assert c["collided"] == {"both": 1, "only_a": 1, "only_b": 1, "neither": 1, "p_value": 1.0}
    assert c["reached_goal"]["only_a"] == 1 and c["reached_goal"]["only_b"] == 0
    assert c["reached_goal"]["p_value"] == 1.0          # one discordant world: 2 x 1/2
    # nine worlds where only tti collides, none the other way: exact p = 2 / 2^9
    many_a = [rec(f"w{i}", tti=(True, False)) for i in range(9)]
    many_b = [rec(f"w{i}", dis=(False, False)) for i in range(9)]
    p = paired_comparison(many_a, "tti", many_b, "dis")["collided"]["p_value"]
    assert math.isclose(p, 2.0 / 512.0)


def test_cli_compare_pairs_two_saved_reports(tmp_path: Path, capsys) -> None:
    def report(path: Path, method: str, outcomes: dict[str, tuple[bool, bool]],
               extra: tuple[str, ...] = ()) -> Path:
        per_world = [{"name": w, "methods": {m: {"collided": c, "reached_goal": g}
                                             for m in (method, *extra)}}
                     for w, (c, g) in outcomes.items()]
        path.write_text(json.dumps({"methods": {m: {} for m in (method, *extra)},
                                    "per_world": per_world}))
        return path

    a = report(tmp_path / "a.json", "tti", {"w0": (True, False), "w1": (False, True),
                                            "w2": (True, False), "x": (True, False)})
    b = report(tmp_path / "b.json", "dis", {"w0": (False, False), "w1": (False, False),
                                            "w2": (False, True)}, extra=("oracle",))
    assert main(["avoid", "--compare", str(a), f"{b}:dis"]) == 0
    out = capsys.readouterr().out
    assert "a.json:tti (a) vs b.json:dis (b) over 3 common worlds" in out
    assert "collided: both 0, only a 2, only b 0, neither 1; exact McNemar p 0.5" in out
    assert "reached_goal: both 0, only a 1, only b 1, neither 1; exact McNemar p 1" in out
    # a report of several methods needs one named; a method it lacks, or no common world
    assert main(["avoid", "--compare", str(a), str(b)]) == 2
    assert "holds methods ['dis', 'oracle']: say which" in capsys.readouterr().err
    assert main(["avoid", "--compare", str(a), f"{b}:none"]) == 2
    assert "has no method 'none'" in capsys.readouterr().err
    c = report(tmp_path / "c.json", "tti", {"other": (True, True)})
    assert main(["avoid", "--compare", str(a), str(c)]) == 2
    assert "share no world" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("[1, 2]")
    assert main(["avoid", "--compare", str(a), str(tmp_path / "bad.json")]) == 2
    assert "not a ttimpact avoid report" in capsys.readouterr().err
    # two seeds pooled on each side: the worlds of both, paired by name
    a2 = report(tmp_path / "a2.json", "tti", {"v0": (True, False), "v1": (True, False)})
    b2 = report(tmp_path / "b2.json", "dis", {"v0": (False, False), "v1": (False, True)})
    assert main(["avoid", "--compare", f"{a},{a2}", f"{b},{b2}:dis"]) == 0
    out = capsys.readouterr().out
    assert "a.json+a2.json:tti (a) vs b.json+b2.json:dis (b) over 5 common worlds" in out
    assert "collided: both 0, only a 4, only b 0, neither 1" in out
    # pooling a report with itself would count its worlds twice
    assert main(["avoid", "--compare", f"{a},{a}", str(c)]) == 2
    assert "appears twice" in capsys.readouterr().err


def test_dis_geometry_reads_dis_flow_through_the_geometric_readout(values: dict) -> None:
    """The fair DIS reference: standing still its ring reads nothing approaching (CLEAR);
    driving past a post 0.5 m to the left, ``left`` reads the pass within a factor of two of
    the truth's shortest time, and the room's wall 2.5 m away as far (the same readout as
    ``tti``: ``|sin azimuth| / omega``, gated by the t statistic)."""
    from ttimpact_ros.evaluate.closed_loop.episode import Renderer
    from ttimpact_ros.evaluate.closed_loop.methods import DisGeometryMethod, OracleMethod

    cal, flow = load_dis_calibration(default_dis_calibration_path(), "medium")
    world = post_ahead_world(post_x_mm=1000.0, post_y_mm=500.0)
    geo = DisGeometryMethod(values, world, dis_calibrations=cal, dis_flow=flow)
    oracle = OracleMethod(values, world)
    assert geo.geo_dis is geo.dis          # the shipped file's flow is signed and wrapped
    renderer, robot = Renderer(world), Unicycle(0.0, 0.0, 0.0)
    j = [rf.name for rf in geo.fields].index("left")
    ring = [k for k, g in enumerate(geo.geometric) if g]
    still, est, truth = [], [], []
    for k in range(800):
        t = k / 100.0
        robot.step(0.0 if t < 2.0 else 0.25, 0.0, 0.01)
        got = geo.estimates(t, renderer.capture(robot.pose, t, k), robot.heading_rad, robot)
        if 0.5 <= t < 2.0:
            still += [got[i].time_to_impact_s for i in ring]
        est.append(got[j].time_to_impact_s)
        truth.append(oracle.estimates(t, None, None, robot)[j].time_to_impact_s)
    # standing still: the gate holds most frames at +inf, and what passes it reads far
    # (CLEAR: beyond the monitor level), never an approach
    assert np.mean(np.isinf(still)) >= 0.8
    assert np.min(still) > float(values["level_monitor_s"]), np.min(still)
    est, truth = np.array(est), np.array(truth)
    k_min = int(np.argmin(truth))
    assert truth[k_min] < 2.0
    near = est[max(0, k_min - 50):k_min + 50]
    assert np.isfinite(near).any() and 0.5 * truth[k_min] <= np.nanmin(near) <= 2.0 * truth[k_min]
    wall = est[250:450]                    # driving, the post still ahead: the wall at 10 s
    assert np.all(~np.isfinite(wall) | (wall > 5.0))


def test_false_warnings_count_warnings_the_truth_does_not_back() -> None:
    """A WARNING while standing still (truth +inf) is false; the same WARNING driving at a
    post 1 s away is not; a CLEAR is never counted; counts go to the texture seen."""
    from ttimpact_ros.evaluate.closed_loop.episode import FalseWarnings
    from ttimpact_ros.processing.avoidance import DirectionEstimate
    from ttimpact_ros.processing.estimation import LEVEL_CLEAR, LEVEL_WARNING

    world = post_ahead_world(post_x_mm=400.0, post_y_mm=0.0)
    fw = FalseWarnings(world, 2.0, [True])
    robot = Unicycle(0.0, 0.0, 0.0)
    warn = [DirectionEstimate(0.0, 1.5, LEVEL_WARNING, 1.0)]
    fw.observe(robot, warn)                                  # still: false
    fw.observe(robot, [DirectionEstimate(0.0, math.inf, LEVEL_CLEAR, 1.0)])
    robot.v_m_s = 0.25                                       # the post 300 mm ahead: 1.2 s
    fw.observe(robot, warn)
    assert fw.frames == [1, 3]
    assert fw.counts["looming"] == [1, 3] and fw.counts["bark"] == [1, 3]


def test_false_warnings_take_the_nearest_surface_in_the_window() -> None:
    """A field whose centre ray meets the far wall but whose window's outer columns hold a
    post 1.6 s away warns rightly: not false on the window's truth, false on the centre
    ray's (counted apart under "centre:"); a field with no offsets is read on its centre."""
    from ttimpact_ros.core.receptive_field import ReceptiveField
    from ttimpact_ros.evaluate.closed_loop.episode import FalseWarnings, window_offsets_deg
    from ttimpact_ros.processing.avoidance import DirectionEstimate
    from ttimpact_ros.processing.estimation import LEVEL_WARNING

    # the post spans 3.5-10.7 deg: the centre ray (0 deg) misses it, the column at 5 deg not
    world = post_ahead_world(post_x_mm=400.0, post_y_mm=50.0, radius_mm=25.0)
    rf = ReceptiveField("front", 0.0, 0.0, 6, 12)
    offsets = window_offsets_deg([rf])
    assert offsets == [(5.0, 3.0, 1.0, -1.0, -3.0, -5.0)]
    fw = FalseWarnings(world, 2.0, [False], offsets)
    robot = Unicycle(0.0, 0.0, 0.0)
    robot.v_m_s = 0.25
    warn = [DirectionEstimate(0.0, 1.5, LEVEL_WARNING, 1.0)]
    fw.observe(robot, warn)
    assert fw.counts["photo"] == [0, 1] and fw.counts["centre:photo"] == [1, 1]
    assert fw.frames == [0, 1] and fw.centre_frames == [1, 1]
    robot.heading_rad = math.radians(90.0)          # the post now outside the window
    fw.observe(robot, warn)
    assert fw.counts["photo"] == [1, 2] and fw.frames == [1, 2]
    assert fw.counts["blank:photo"] == [0, 2]       # a measured time, not a blank view
    fw.observe(robot, [DirectionEstimate(0.0, math.nan, LEVEL_WARNING, 1.0)])
    assert fw.counts["photo"] == [2, 3] and fw.counts["blank:photo"] == [1, 3]
    centre_only = FalseWarnings(world, 2.0, [False])
    centre_only.observe(Unicycle(0.0, 0.0, 0.0, v_m_s=0.25), warn)   # the post in view
    assert centre_only.counts["photo"] == [1, 1]
    with pytest.raises(ValueError, match="one entry per field"):
        FalseWarnings(world, 2.0, [False, True], offsets)


def test_cli_controller_param_sets_the_benchmark_controller(tmp_path: Path) -> None:
    """``--controller-param NAME=VALUE`` replaces one of the benchmark controller's settings
    (recorded in the report and its command); a bad name, value or range is refused."""
    from ttimpact_ros.evaluate.closed_loop.episode import BENCHMARK_CONTROLLER
    from ttimpact_ros.tools.avoid import controller_config

    cfg = controller_config(["turn_commit_s=1.5", "turn_rate_rad_s=0.8"])
    assert cfg.turn_commit_s == 1.5 and cfg.turn_rate_rad_s == 0.8
    assert cfg.field_of_regard_deg == BENCHMARK_CONTROLLER.field_of_regard_deg
    assert controller_config([]) == BENCHMARK_CONTROLLER
    for bad, match in (("turn_commit", "expected NAME=VALUE"), ("nope=1", "expected NAME"),
                       ("turn_commit_s=fast", "is not a number"),
                       ("turn_commit_s=-1", "turn_commit_s must be >= 0")):
        with pytest.raises(ValueError, match=match):
            controller_config([bad])
    path = tmp_path / "commit.json"
    assert main(["avoid", "--quick", "--worlds", "1", "--methods", "oracle",
                 "--controller-param", "turn_commit_s=1", "--json", str(path), "--quiet"]) == 0
    report = json.loads(path.read_text())
    assert report["settings"]["controller"]["turn_commit_s"] == 1.0
    assert "--controller-param turn_commit_s=1" in report["command"]
    assert main(["avoid", "--quick", "--controller-param", "nope=1"]) == 2


def test_cli_controller_planner_is_recorded_in_the_report(tmp_path: Path) -> None:
    path = tmp_path / "planner.json"
    assert main(["avoid", "--quick", "--methods", "oracle", "--controller", "planner",
                 "--json", str(path), "--quiet"]) == 0
    report = json.loads(path.read_text())
    assert "--controller planner" in report["command"]
    assert report["settings"]["episode"]["controller"] == "planner"
    assert report["methods"]["oracle"]["collision_rate"] == 0.0
    with pytest.raises(SystemExit):
        main(["avoid", "--quick", "--controller", "nav2"])


def test_the_dis_references_confirm_warnings_like_the_processor(values: dict) -> None:
    """``level_confirm_s`` holds a DIS reference's WARNING as MONITOR until it has lasted,
    as the processor does with its own fields (the comparison stays one of front ends)."""
    from ttimpact_ros.evaluate.closed_loop.methods import DisGeometryMethod
    from ttimpact_ros.processing.avoidance import DirectionEstimate
    from ttimpact_ros.processing.estimation import LEVEL_CLEAR, LEVEL_MONITOR, LEVEL_WARNING

    cal, flow = load_dis_calibration(default_dis_calibration_path(), "medium")
    world = post_ahead_world(post_x_mm=1000.0, post_y_mm=500.0)
    geo = DisGeometryMethod({**values, "level_confirm_s": 0.03}, world, dis_calibrations=cal,
                            dis_flow=flow)
    raw = np.zeros((36, 180), np.uint16)
    scripted = [LEVEL_WARNING] * 5 + [LEVEL_CLEAR, LEVEL_WARNING]
    robot = Unicycle(0.0, 0.0, 0.0)
    got = []
    for k, lev in enumerate(scripted):
        geo._read = lambda raw, shift, t, lev=lev: [DirectionEstimate(90.0, 1.5, lev, 1.0),
                                                     DirectionEstimate(-90.0, 9.0, LEVEL_CLEAR)]
        out = geo.estimates(0.01 * k, raw, None, robot)
        got.append(out[0].level)
        assert out[0].time_to_impact_s == 1.5 and out[1].level == LEVEL_CLEAR
    assert got == [LEVEL_MONITOR] * 3 + [LEVEL_WARNING] * 2 + [LEVEL_CLEAR, LEVEL_MONITOR]
    assert values["level_confirm_s"] > 0.0            # the default confirms (0.04 s)
    off = DisGeometryMethod({**values, "level_confirm_s": 0.0}, world, dis_calibrations=cal,
                            dis_flow=flow)
    off._read = lambda raw, shift, t: [DirectionEstimate(90.0, 1.5, LEVEL_WARNING, 1.0)]
    assert off.estimates(0.0, raw, None, robot)[0].level == LEVEL_WARNING

"""``ttimpact accuracy``: per-frame accuracy in closed loop (evaluate/closed_loop/).

The metrics are checked on hand-made series whose answers are known (a perfect estimator, one
that always says 0.5 s, a step that alarms a known delay late, one that never alarms), the
ground truth of the new worlds on their simple geometry, the streaming DIS helper against the
grid's DIS, the shipped DIS calibration, and the keys, types and ranges of the ``--quick``
JSON.
"""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import yaml

from ttimpact_ros.core.calibration import LogisticCalibration, load_calibrations
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.closed_loop.dis_reference import (default_dis_calibration_path,
                                                             fit_dis_calibration,
                                                             load_dis_calibration)
from ttimpact_ros.evaluate.closed_loop.metrics import (METRIC_KEYS, detection_events,
                                                       goal_checks, series_tally, summarise)
from ttimpact_ros.evaluate.closed_loop.runs import (RunResult, RunSpec, default_runs,
                                                    run_closed_loop)
from ttimpact_ros.evaluate.jsonio import json_safe
from ttimpact_ros.processing import processor_values
from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_UNKNOWN,
                                                Estimator)
from ttimpact_ros.sim import StadiumLoop, StartStop, perpendicular_tti
from ttimpact_ros.sim.world_table import WORLDS, DriveWorld
from ttimpact_ros.sim.worlds import (CORRIDOR, HALL_LOOP, HALL_OBSTACLES, corridor_trajectory,
                                     corridor_world, hall_trajectory, hall_world, posts_world)

W = 2.0                     # the processor's default level_warning_s
FPS = 100.0


def _levels(estimates: np.ndarray) -> np.ndarray:
    """Levels as the processor assigns them (default thresholds 1 / 2 / 5 s)."""
    est = Estimator(LogisticCalibration(A=0.0, K=1.0, B=-1.5, Q=0.2))
    return np.array([est.level(float(x)) for x in estimates])


def _series():
    """Still 3 s (stationary after 2 s), an approach from 8 s to 0.5 s over 7.5 s, still 2 s."""
    t = np.arange(int(12.5 * FPS)) / FPS
    truth = np.full(t.size, np.inf)
    drive = (t >= 3.0) & (t < 10.5)
    truth[drive] = 8.0 - (t[drive] - 3.0)
    stationary = (t >= 2.0) & (t < 3.0)
    return t, truth, stationary


def _tally(t, truth, est, stationary):
    return series_tally(t, truth, est, _levels(est), stationary, warning_s=W)


# -------------------------------------------------------------------------------- metrics
def test_a_perfect_estimator_scores_perfectly() -> None:
    t, truth, still = _series()
    m = _tally(t, truth, truth.copy(), still).metrics()
    assert m["within_25pct"] == 1.0
    assert m["false_alarm_rate"] == 0.0
    assert m["stationary_clear_rate"] == 1.0
    assert m["detection_latency_s"] == 0.0 and m["detection_rate"] == 1.0
    assert m["median_relative_error"] == 0.0 and m["band_no_estimate"] == 0.0
    c = m["counts"]
    assert c["frames"] == t.size
    assert c["frames_truth_1_6"] == np.sum((truth >= 1) & (truth <= 6)) == 501
    assert c["frames_truth_above_2w"] == np.sum(truth > 2 * W)      # still frames included
    assert c["stationary_frames"] == 100
    assert (c["events"], c["detected"], c["missed"], c["censored"]) == (1, 1, 0, 0)


def test_an_estimator_that_always_says_half_a_second_alarms_everywhere() -> None:
    t, truth, still = _series()
    est = np.full(t.size, 0.5)
    m = _tally(t, truth, est, still).metrics()
    assert m["false_alarm_rate"] == 1.0
    assert m["stationary_clear_rate"] == 0.0
    assert m["within_25pct"] == 0.0           # 0.5 s is never within 25 % of 1..6 s
    assert m["detection_latency_s"] == 0.0    # alarming all along: no delay (but no use)
    assert _levels(est)[0] == LEVEL_ALERT


def test_latency_of_a_step_estimator_is_the_step_delay() -> None:
    t, truth, still = _series()
    onset = float(t[np.argmax(truth <= W)])              # truth reaches 2 s at t = 9 s
    assert onset == pytest.approx(9.0)
    for delay in (0.0, 0.13, 0.4, 1.2, 1.8):    # 1.8 s: after the event's end, in the grace
        est = np.where(t >= onset + delay - 1e-9, 1.0, np.inf)
        m = _tally(t, truth, est, still).metrics()
        assert m["detection_latency_s"] == pytest.approx(delay, abs=0.5 / FPS)
        assert m["counts"]["detected"] == 1
    # later than the event's end (10.5 s) + the 0.5 s grace: a miss, no latency
    est = np.where(t >= 11.2, 1.0, np.inf)
    m = _tally(t, truth, est, still).metrics()
    assert (m["counts"]["detected"], m["counts"]["missed"]) == (0, 1)
    assert math.isnan(m["detection_latency_s"]) and m["detection_rate"] == 0.0


def test_nan_and_inf_are_misses_in_the_band_and_never_alarms() -> None:
    t, truth, still = _series()
    for bad in (np.nan, np.inf):
        est = np.full(t.size, bad)
        m = _tally(t, truth, est, still).metrics()
        assert m["within_25pct"] == 0.0 and m["band_no_estimate"] == 1.0
        assert m["false_alarm_rate"] == 0.0
        assert m["counts"]["missed"] == 1
    assert _levels(np.array([np.nan]))[0] == LEVEL_UNKNOWN
    assert _levels(np.array([np.inf]))[0] == LEVEL_CLEAR


def test_tolerance_edges_and_relative_error() -> None:
    t = np.arange(4) / FPS
    truth = np.array([2.0, 2.0, 2.0, 4.0])
    est = np.array([2.5, 1.5, 2.51, 3.2])            # +25 %, -25 %, +25.5 %, -20 %
    m = series_tally(t, truth, est, _levels(est), np.zeros(4, bool),
                         warning_s=W).metrics()
    assert m["counts"]["frames_within_25pct"] == 3 and m["within_25pct"] == 0.75
    assert m["median_relative_error"] == pytest.approx(0.025, abs=1e-9)
    assert math.isnan(m["stationary_clear_rate"])    # no stationary frames: not measured
    assert math.isnan(m["false_alarm_rate"])         # no frame with truth above 2 W


def test_events_censored_when_the_recording_ends_in_the_window() -> None:
    t = np.arange(300) / FPS
    truth = np.where(t >= 2.5, 1.5, 5.0)             # ends in an event: window past the end
    ev = detection_events(t, truth, np.full(t.size, np.inf), warning_s=W)
    assert [e.status for e in ev] == ["censored"]
    ev = detection_events(t, truth, np.where(t > 2.7, 1.0, 5.0), warning_s=W)
    assert ev[0].status == "detected" and ev[0].latency_s == pytest.approx(0.21)
    # two separate approaches, the second alarmed 0.3 s late, the first missed
    truth = np.full(t.size, 9.0)
    truth[20:50] = 1.8
    truth[200:230] = 1.0
    est = np.full(t.size, 9.0)
    est[230:240] = 1.9
    ev = detection_events(t, truth, est, warning_s=W)
    assert [e.status for e in ev] == ["missed", "detected"]
    assert ev[1].latency_s == pytest.approx(0.3) and ev[1].min_truth_s == 1.0
    assert ev[0].start_s == pytest.approx(0.2) and ev[0].end_s == pytest.approx(0.49)


def test_tallies_add_and_all_fields_together() -> None:
    t, truth, still = _series()
    good = _tally(t, truth, truth.copy(), still)
    bad = _tally(t, truth, np.full(t.size, 0.5), still)
    both = good + bad
    m = both.metrics()
    assert m["within_25pct"] == 0.5 and m["false_alarm_rate"] == 0.5
    assert m["counts"]["frames"] == 2 * t.size and m["counts"]["events"] == 2
    # a run with one clear and one alarming field is clear on no still frame together
    est = np.stack([truth, np.full(t.size, 0.5)], axis=1)
    run = RunResult(RunSpec("corridor"), ["left", "right"], t,
                        np.stack([truth, truth], axis=1), ~np.isinf(truth), still,
                        {"tti": est}, {"tti": np.stack([_levels(c) for c in est.T], axis=1)},
                        {"tti": 1.0 / est})
    block = summarise([run], "tti", warning_s=W)
    assert block["stationary_clear_rate"] == 0.0
    assert block["receptive_fields"]["left"]["stationary_clear_rate"] == 1.0
    assert block["receptive_fields"]["right"]["stationary_clear_rate"] == 0.0
    assert block["within_25pct"] == 0.5
    # responses falling as the time grows: the left field's determines the truth (a curve
    # could be perfect), the right field's is constant (no curve beats one value)
    fields = block["receptive_fields"]
    assert fields["left"]["within_25pct_ceiling"] == 1.0
    assert fields["right"]["within_25pct_ceiling"] == fields["right"]["within_25pct_constant"]
    band = (truth >= 1.0) & (truth <= 6.0)
    best_constant = max(np.mean(np.abs(c - truth[band]) <= 0.25 * truth[band])
                        for c in np.unique(truth[band]))
    assert fields["right"]["within_25pct_constant"] >= best_constant
    assert block["within_25pct_ceiling"] == pytest.approx(
        (1.0 + fields["right"]["within_25pct_ceiling"]) / 2)
    assert "within_25pct_ceiling" not in summarise([run], "tti", warning_s=W,
                                                       ceiling=False)
    assert set(block["worlds"]) == {"corridor"} and set(block["runs"]) == {"corridor"}
    assert {e["receptive_field"] for e in block["events"]} == {"left", "right"}


def test_goal_checks() -> None:
    g = goal_checks({"within_25pct": 0.8, "false_alarm_rate": 0.011,
                         "stationary_clear_rate": math.nan})
    assert g["within_25pct"]["pass"] is True
    assert g["false_alarm_rate"]["pass"] is False and g["false_alarm_rate"]["goal"] == "<= 0.01"
    assert g["stationary_clear_rate"]["pass"] is False      # nothing measured is no pass
    assert json_safe({"a": [math.nan, np.float64(1.5), math.inf]}) == {"a": [None, 1.5,
                                                                              None]}


# -------------------------------------------------------------------------------- worlds
def test_start_stop_wraps_a_trajectory() -> None:
    loop = StadiumLoop(4000.0, 1000.0, 200.0)
    run = StartStop(loop, still_s=2.0, drive_s=5.0, end_still_s=1.0, start_s=1.0)
    assert run.duration_s == 8.0
    assert run.pose(0.0) == run.pose(1.99) == loop.pose(1.0)
    assert run.pose(4.0) == loop.pose(3.0)
    assert run.pose(7.5) == loop.pose(6.0)
    assert [run.speed_mm_s(x) for x in (1.9, 2.0, 6.99, 7.0, 7.9)] == [0, 200, 200, 0, 0]
    with pytest.raises(ValueError, match="drive_s"):
        StartStop(loop, still_s=1.0, drive_s=0.0)
    with pytest.raises(ValueError, match="still"):
        StartStop(loop, still_s=-1.0, drive_s=1.0)


def test_corridor_truth_is_the_wall_range_over_speed() -> None:
    world = corridor_world()
    v = 250.0
    run = corridor_trajectory(v, still_s=1.0, end_still_s=1.0)
    assert run.drive_s == pytest.approx(math.hypot(CORRIDOR["sweep_mm"],
                                                   CORRIDOR["drift_mm"]) / v)
    half = CORRIDOR["width_mm"] / 2
    for t in (0.5, run.duration_s - 0.5):
        assert math.isinf(perpendicular_tti(world, run, t))           # still: +inf
    for t in (1.0, 10.0, 25.0):
        p = run.pose(t)
        cos_h = math.cos(p.heading_rad)                  # the ray is tilted by the heading
        assert perpendicular_tti(world, run, t, side_deg=90.0) == pytest.approx(
            (half - p.y_mm) / cos_h / v, rel=1e-9)
        assert perpendicular_tti(world, run, t, side_deg=-90.0) == pytest.approx(
            (half + p.y_mm) / cos_h / v, rel=1e-9)
    # the sweep crosses the warning level on both sides within the [1, 6] s band
    t0, t1 = 1.0, 1.0 + run.drive_s - 0.01
    assert perpendicular_tti(world, run, t0) == pytest.approx(4.2, abs=0.02)
    assert perpendicular_tti(world, run, t1) == pytest.approx(1.8, abs=0.02)
    assert perpendicular_tti(world, run, t0, side_deg=-90) == pytest.approx(1.8, abs=0.02)
    with pytest.raises(ValueError, match="longer than"):
        corridor_trajectory(v, drive_s=40.0)


def test_hall_truth_at_an_obstacle_abeam() -> None:
    world = hall_world()
    v = 250.0
    run = hall_trajectory(v, still_s=2.0, drive_s=30.0)
    s, side, gap, kind, radius = HALL_OBSTACLES[0]
    assert (side, kind) == (+1, "cylinder")
    t = 2.0 + s / v                                          # the post is abeam on the LEFT
    assert perpendicular_tti(world, run, t, side_deg=90.0) == pytest.approx(gap / v, rel=1e-6)
    # nothing but the far wall on the right: y0 of the loop / v
    assert perpendicular_tti(world, run, t, side_deg=-90.0) == pytest.approx(
        HALL_LOOP.y0_mm / v, rel=1e-6)
    part = [o for o in HALL_OBSTACLES if o[3] == "partition"][0]
    tp = 2.0 + part[0] / v
    assert perpendicular_tti(world, run, tp, side_deg=90.0) == pytest.approx(part[2] / v,
                                                                              rel=1e-6)
    assert len(world.cylinders) == 4 and len(world.panels) == 1


def test_run_closed_loop_series_and_masks() -> None:
    spec = RunSpec("corridor", seed=1, still_s=0.3, drive_s=0.2, end_still_s=0.1)
    values = processor_values({"warmup_s": 0.1, "receptive_fields": ["left:90:0:2:8",
                                                                         "right:-90:0:2:8"]})
    r = run_closed_loop(spec, values, methods=("tti",))
    assert r.t_s.size == 60 and r.receptive_fields == ["left", "right"]
    assert r.stationary.sum() == 20 and r.stationary[10] and not r.stationary[9]
    assert r.moving.sum() == 20 and r.moving[30] and not r.moving[50]
    assert np.all(np.isinf(r.truth_s[~r.moving]))
    _, traj = spec.build()
    for k in (30, 49):
        p = traj.pose(k / FPS)
        assert r.truth_s[k, 0] == pytest.approx((750 - p.y_mm) / math.cos(p.heading_rad)
                                                / 250.0)
    assert r.estimates["tti"].shape == (60, 2) and r.rejected == 0
    assert set(np.unique(r.levels["tti"])) <= {0, 1, 2, 3, 4}
    with pytest.raises(ValueError, match="dis_calibrations"):
        run_closed_loop(spec, values, methods=("dis",))


def test_default_runs() -> None:
    quick = default_runs(quick=True)
    assert [r.name for r in quick] == ["posts-s0", "corridor"]
    assert all(r.still_s + r.drive_s + r.end_still_s <= 10 for r in quick)
    full = default_runs(seeds=(4, 5))
    assert [r.name for r in full] == ["posts-s4", "posts-s5", "corridor", "hall"]
    assert all(20 <= r.still_s + r.drive_s + r.end_still_s <= 40 for r in full)
    assert [r.world for r in default_runs(worlds=["hall"])] == ["hall"]
    with pytest.raises(ValueError, match="unknown world"):
        default_runs(worlds=["moon"])


# -------------------------------------------------------------------------------- DIS
def test_dis_flow_streams_what_dis_stream_computes() -> None:
    from ttimpact_ros.core.receptive_field import paper_receptive_field
    from ttimpact_ros.evaluate.dis import DisFlow, dis_stream

    rng = np.random.default_rng(3)
    base = rng.integers(0, 4096, (36, 200)).astype(np.float32)
    base = cv2.GaussianBlur(base, (0, 0), 2.0)
    frames = np.stack([base[:, k:k + 180] for k in range(6)]).astype(np.uint16)
    rf = paper_receptive_field()
    scale = 1.0 / 4095
    ref = dis_stream(frames, [rf.window()], scale=scale)[:, 0]
    flow = DisFlow()
    got = [rf.mean(flow.step(f, scale=scale)) for f in frames]
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-7)
    assert got[0] == 0.0 and max(got) > 0.5          # one pixel per frame of shift
    flow.reset()
    assert rf.mean(flow.step(frames[3], scale=scale)) == 0.0


def test_dis_flow_subtracts_a_known_rotation() -> None:
    """A camera turning on the spot: the panorama rolls by whole columns between frames. DIS
    sees that shift everywhere; told the shift (the yaw change in columns, signed as
    ``yaw_columns``), the flow left is about zero."""
    from ttimpact_ros.core.derotation import yaw_columns
    from ttimpact_ros.evaluate.dis import DisFlow

    rng = np.random.default_rng(4)
    base = cv2.GaussianBlur(rng.integers(0, 4096, (36, 180)).astype(np.float32), (0, 0), 2.0)
    # a left turn of 2 deg (one column) per frame moves the image towards larger columns
    frames = [np.roll(base, k, axis=-1).astype(np.uint16) for k in range(6)]
    step = yaw_columns(math.radians(2.0), 180)
    assert step == pytest.approx(1.0)
    raw, comp = DisFlow(), DisFlow()
    inner = (slice(8, 28), slice(20, 160))             # away from DIS's image borders
    for f in frames:
        m_raw = raw.step(f, scale=1.0 / 4095)
        m_comp = comp.step(f, scale=1.0 / 4095, shift_cols=step)
    assert float(np.median(m_raw[inner])) == pytest.approx(1.0, abs=0.15)
    assert float(np.median(m_comp[inner])) < 0.15
    # the wrong sign doubles it: the sign convention is the yaw's
    wrong = DisFlow()
    for f in frames:
        m_wrong = wrong.step(f, scale=1.0 / 4095, shift_cols=-step)
    assert float(np.median(m_wrong[inner])) == pytest.approx(2.0, abs=0.3)


def test_shipped_paper_grid_dis_calibration() -> None:
    path = find_config("calibration_dis.yaml")
    cals = load_calibrations(path)
    assert {"left", "right"} <= set(cals)
    left = cals["left"]
    assert left.decreasing                       # more flow = sooner impact
    assert left.tti_range == pytest.approx((1.563, 9.376))
    assert cals["right"].params == left.params
    # the metadata says how it was made, and its Table 4 is the curve's own inverse
    meta = yaml.safe_load(path.read_text())["metadata"]
    assert meta["source"].startswith("ttimpact accuracy --fit-dis-calibration")
    assert meta["method"] == "dis" and meta["fixed"] == {"C": 1.0}
    for row in meta["fits"]["left"]["table4"]:
        assert left.energy_to_tti(row["energy_mean"]) == pytest.approx(row["estimate_mean"])


@pytest.mark.slow
def test_fit_dis_calibration_is_the_calibrate_procedure_on_dis(tiny_manifest) -> None:
    """The DIS fit is ``ttimpact calibrate``'s: target peaks of the grid's DIS responses vs
    TTI through fit_logistic; 'right' mirrors 'left'."""
    from ttimpact_ros.core.calibration import fit_logistic
    from ttimpact_ros.evaluate import GridEvaluation

    fixed = {"C": 1.0, "V": 1.0, "A": 0.0}             # 3 TTI groups: 3 free parameters
    cals, meta = fit_dis_calibration(tiny_manifest, fixed=fixed, jobs=1)
    ev = GridEvaluation(tiny_manifest)
    target = ev.responses("dis")["left"].target
    direct = fit_logistic([p.tti_s for p in ev.plans], target, fixed=fixed).calibration
    assert set(cals) == {"left", "right"}
    assert cals["left"].params == pytest.approx(direct.params)
    assert cals["right"].params == cals["left"].params
    assert meta["recordings"] == 6 and len(meta["fits"]["left"]["table4"]) == 3
    assert meta["method"] == "dis" and meta["fixed"] == fixed


# -------------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    from ttimpact_ros.tools.cli import main

    out = tmp_path_factory.mktemp("accuracy") / "quick.json"
    assert main(["accuracy", "--quick", "--json", str(out), "--no-progress"]) == 0
    return json.loads(out.read_text())


def _rate(x) -> bool:
    return x is None or (isinstance(x, float) and 0.0 <= x <= 1.0)


@pytest.mark.slow
def test_quick_json_keys_types_and_ranges(quick_report) -> None:
    r = quick_report
    for key in ("within_25pct", "false_alarm_rate", "stationary_clear_rate"):
        assert key in r and _rate(r[key]), key
    assert "detection_latency_s" in r
    assert r["detection_latency_s"] is None or r["detection_latency_s"] >= 0
    assert r["primary_method"] == "tti"
    assert set(r["methods"]) == {"tti", "dis"}
    for m, block in r["methods"].items():
        for key in METRIC_KEYS + ("detection_rate", "counts", "goals", "worlds",
                                      "receptive_fields", "runs", "events"):
            assert key in block, (m, key)
        # what a calibration of the response could reach at best, and a blind constant
        assert block["within_25pct_constant"] <= block["within_25pct_ceiling"] <= 1.0
        assert block["within_25pct"] <= block["within_25pct_ceiling"]
        assert set(block["worlds"]) == {"posts", "corridor"}
        assert set(block["runs"]) == {"posts-s0", "corridor"}
        ring = [rf.name for rf in parse_receptive_fields(processor_values({})["receptive_fields"])]
        assert len(ring) == 17 and set(block["receptive_fields"]) == set(ring)
        for sub in [block, *block["worlds"].values()]:
            for key in ("within_25pct", "false_alarm_rate", "stationary_clear_rate"):
                assert _rate(sub[key]), (m, key)
            c = sub["counts"]
            assert all(isinstance(v, int) and v >= 0 for v in c.values())
            assert c["frames_within_25pct"] <= c["frames_truth_1_6"] <= c["frames"]
            assert c["false_alarms"] <= c["frames_truth_above_2w"]
            assert c["events"] == c["detected"] + c["missed"] + c["censored"]
        # (frame, field) pairs of the 14 ring fields outside min_flow_angle_deg of the
        # heading and the tail and the frontal looming field (front and rear report nothing
        # by design: not in the totals)
        assert block["counts"]["frames"] == 1600 * 15
        assert block["counts"]["stationary_frames"] == 200      # 2..3 s of both runs
        assert block["counts"]["frames_truth_1_6"] > 400         # the corridor's 4.2 -> 3.8 s
        for g in block["goals"].values():
            assert isinstance(g["pass"], bool) and g["goal"][:2] in (">=", "<=")
    # the top level is the tti method's
    for key in METRIC_KEYS:
        assert r[key] == r["methods"]["tti"][key]
    assert r["goals"] == r["methods"]["tti"]["goals"]
    s = r["settings"]
    assert s["derotate"] is False
    defaults = processor_values({})                  # the processor's own defaults apply
    assert s["algorithm"] == defaults["algorithm"]
    assert s["receptive_fields"] == defaults["receptive_fields"]
    assert s["calibration_file"] == defaults["calibration_file"]
    assert s["calibration"]["source"] in ("file", "parameters", "none")
    # the ring: every field that reports seconds is calibrated by default; the heading and
    # the tail are listed apart
    assert s["calibration"]["uncalibrated"] == []
    assert s["no_flow_receptive_fields"] == ["front", "rear"]
    assert s["level_warning_s"] == 2.0 and s["seeds"] == [0] and s["speed_mm_s"] == [250.0]
    assert s["quick"] is True
    assert s["dis"]["calibration_file"].endswith("calibration_dis_ring.yaml")
    assert s["dis"]["flow"] == {"preset": "medium", "gap_frames": 10, "flow_projection": "signed",
                                "wrap": True}
    assert [x["name"] for x in r["runs"]] == ["posts-s0", "corridor"]
    assert r["frames"] == 1600 and r["command"].startswith("ttimpact accuracy --quick")


def test_cli_overrides_reach_the_processor(tmp_path, capsys) -> None:
    from ttimpact_ros.tools.cli import main

    out = tmp_path / "a.json"
    assert main(["accuracy", "--quick", "--worlds", "corridor", "--methods", "tti",
                 "--derotate", "-p", "level_warning_s:=3.0", "-p", "readout:=energy",
                 "-p", "receptive_fields:=[\"r:-90:0:2:8\"]",
                 "--calibration", "config/calibration_algorithm4.yaml", "--json", str(out),
                 "--no-progress"]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["methods"]) == {"tti"} and [x["name"] for x in doc["runs"]] == ["corridor"]
    assert doc["settings"]["level_warning_s"] == 3.0 and doc["settings"]["derotate"] is True
    assert doc["settings"]["readout"] == "energy"
    assert " --derotate" in doc["command"] and doc["settings"]["rotation"] == "heading"
    assert doc["settings"]["receptive_fields"] == ["r:-90:0:2:8"]
    assert doc["settings"]["calibration_file"] == "config/calibration_algorithm4.yaml"
    assert doc["settings"]["calibration"]["source"] == "file"
    assert doc["settings"]["calibration"]["uncalibrated"] == ["r"]   # the file has no 'r'
    assert doc["settings"]["calibration_parameters"] is None
    tti = doc["methods"]["tti"]
    assert tti["band_no_estimate"] == 1.0 and tti["within_25pct"] == 0.0
    printed = capsys.readouterr().out
    assert "tti    corridor" in printed
    assert f"headroom (tti): within25 0.000; the best decreasing curve of the response " \
        f"could reach {tti['within_25pct_ceiling']:.3f}" in printed
    assert main(["accuracy", "--quick", "--methods", "sift"]) == 2
    assert main(["accuracy", "--quick", "-p", "no_such_param:=1"]) == 2


def _spin(speed_mm_s: float):
    """The camera turning on the spot at the posts loop's start at 0.6 rad/s (no translation:
    truth +inf throughout)."""
    from ttimpact_ros.sim.motion import WaypointTrajectory

    start = WORLDS["posts"].path(speed_mm_s).pose(0.0)
    t = np.arange(0.0, 10.0, 0.5)       # waypoints closer than half a turn (unwrapping)
    return WaypointTrajectory(t, np.full(t.size, start.x_mm), np.full(t.size, start.y_mm),
                              start.heading_rad + 0.6 * t)


def test_derotate_gives_both_methods_the_heading(monkeypatch) -> None:
    """A camera turning on the spot: without its heading, the turn's flow reads as an approach
    on one side (false alarms; the truth is +inf); with it (``derotate``: the processor's yaw
    input, DIS's column shift) both methods stay quiet, and each was handed the heading."""
    from ttimpact_ros.evaluate import dis as dis_mod
    from ttimpact_ros.processing.frame_processor import FrameProcessor

    # a new world is one function (the path) and one table entry: the posts world's scene
    monkeypatch.setitem(WORLDS, "spin", DriveWorld(posts_world, _spin, seeded=True))
    spec = RunSpec("spin", still_s=2.5, drive_s=3.0, end_still_s=0.0)
    yaws: list = []
    shifts: list = []
    process, step = FrameProcessor.process, dis_mod.DisFlow.step

    def spy_process(self, stamp_s, frame, **kw):
        yaws.append(kw.get("yaw_rad"))
        return process(self, stamp_s, frame, **kw)

    def spy_step(self, frame, **kw):
        shifts.append(kw.get("shift_cols", 0.0))
        return step(self, frame, **kw)

    monkeypatch.setattr(FrameProcessor, "process", spy_process)
    monkeypatch.setattr(dis_mod.DisFlow, "step", spy_step)
    values = processor_values({})
    dis_cals, dis_flow = load_dis_calibration(default_dis_calibration_path())
    alarms = {}
    for derotate in (False, True):
        yaws.clear()
        shifts.clear()
        r = run_closed_loop(spec, values, dis_calibrations=dis_cals, dis_flow=dis_flow,
                                derotate=derotate)
        assert np.isinf(r.truth_s).all()
        counted = [j for j, n in enumerate(r.receptive_fields) if n not in r.no_flow]
        spinning = r.t_s >= 3.0                          # past the first 0.5 s of the turn
        for m in ("tti", "dis"):
            est = r.estimates[m][spinning][:, counted]
            alarms[m, derotate] = float(np.mean(est <= W))
        if derotate:
            heading = [spec.build()[1].pose(float(t)).heading_rad for t in r.t_s]
            np.testing.assert_allclose(yaws, heading)
            assert shifts[0] == 0.0
            # 0.6 rad/s at 100 Hz is 0.006 rad per frame: 180 columns per 2 pi
            np.testing.assert_allclose(shifts[260:270], 0.006 * 180 / (2 * math.pi),
                                       rtol=1e-6)
        else:
            assert yaws == [None] * r.t_s.size and not any(shifts)
    for m in ("tti", "dis"):
        assert alarms[m, False] > 0.05, (m, alarms)
        assert alarms[m, True] < 0.01, (m, alarms)


def test_a_simulated_gyro_gives_the_heading_through_the_processors_gyro_path(monkeypatch
                                                                                  ) -> None:
    """``--rotation gyro``: the camera turning on the spot, its heading from a cheap gyro
    (0.5 deg/s bias, 0.005 rad/s/sqrt(Hz)) through the processor's gyro path: the bias is
    learnt in the still stretch, the yaw follows the heading within the noise's random walk,
    and the turn reads no approach."""
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.sim.imu import GyroSpec

    monkeypatch.setitem(WORLDS, "spin", DriveWorld(posts_world, _spin, seeded=True))
    spec = RunSpec("spin", still_s=6.0, drive_s=3.0, end_still_s=0.0)
    yaws: list = []
    process = FrameProcessor.process

    def spy_process(self, stamp_s, frame, **kw):
        yaws.append(kw.get("yaw_rad"))
        return process(self, stamp_s, frame, **kw)

    monkeypatch.setattr(FrameProcessor, "process", spy_process)
    gyro = GyroSpec()
    r = run_closed_loop(spec, processor_values({}), methods=["tti"], derotate=True, gyro=gyro)
    heading = np.array([spec.build()[1].pose(float(t)).heading_rad for t in r.t_s])
    err = np.asarray(yaws) - heading
    # over the 3 s turn: the noise's random walk (0.005 x sqrt(3) = 0.009 rad) and the bias
    # learnt from ~5 s of still samples (0.005 / sqrt(5) x 3 s = 0.007 rad), 1 sigma each
    assert np.abs(err).max() < 0.08 and abs(err[-1] - err[600]) < 0.035
    assert r.gyro["bias_rad_s"] == gyro.bias_rad_s[2]
    # 3 sigma of the noise over ~5 s of still samples: 0.0067 rad/s, under the bias itself
    assert r.gyro["bias_estimate_rad_s"] == pytest.approx(gyro.bias_rad_s[2], abs=0.0067)
    assert 4.5 < r.gyro["still_s"] < 6.0 and r.gyro["uncompensated"] == 0
    counted = [j for j, n in enumerate(r.receptive_fields) if n not in r.no_flow]
    est = r.estimates["tti"][r.t_s >= 6.5][:, counted]
    assert float(np.mean(est <= W)) < 0.01


def test_the_dis_reference_of_a_run_confirms_warnings_like_the_processor() -> None:
    """The accuracy runs' DIS levels take ``level_confirm_s`` as the processor's do (the
    false-alarm figures compare front ends, not level rules); the seconds are left alone."""
    from ttimpact_ros.evaluate.closed_loop.runs import _DisReader, _Series
    from ttimpact_ros.processing.estimation import LEVEL_MONITOR, LEVEL_WARNING, Estimate

    rfs = parse_receptive_fields(["left:90:0:2:8"])
    dis_cals, dis_flow = load_dis_calibration(default_dis_calibration_path())
    raw = np.zeros((36, 180), np.uint16)
    for confirm_s, expected in ((0.03, [LEVEL_MONITOR] * 3 + [LEVEL_WARNING] * 2),
                                (0.0, [LEVEL_WARNING] * 5)):
        reader = _DisReader(processor_values({"level_confirm_s": confirm_s}), rfs,
                            {"left": dis_cals["left"]}, dis_flow)
        reader.estimators = {"left": lambda flow, t: Estimate(1.5, 1.0, LEVEL_WARNING)}
        series = _Series.empty(["dis"], (5, 1))
        for k in range(5):
            reader.frame(series, k, 0.01 * k, raw, None)
        assert series.levels["dis"][:, 0].tolist() == expected
        assert (series.estimates["dis"][:, 0] == 1.5).all()

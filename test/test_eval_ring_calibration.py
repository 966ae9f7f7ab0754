"""The ring's closed-loop calibration: per-frame (energy, truth) pairs reduced to
robust bin medians, one eq. 18 curve per receptive field, a calibrated range that ends at the
no-motion energy, re-estimation of recorded runs through other curves, and the shipped file."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import yaml
import pytest

from ttimpact_ros.core.calibration import LogisticCalibration, load_calibrations
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.closed_loop.calibration_fit import (NOISE_MARGIN, binned_medians,
                                                               calibration_runs,
                                                               compare_calibrations,
                                                               fit_closed_loop_calibration,
                                                               reestimate)
from ttimpact_ros.evaluate.closed_loop.dis_reference import load_dis_calibration
from ttimpact_ros.evaluate.closed_loop.metrics import METRIC_KEYS
from ttimpact_ros.evaluate.closed_loop.runs import RunResult, RunSpec, run_closed_loop
from ttimpact_ros.processing.estimation import field_in_flow_gap, in_flow_gap
from ttimpact_ros.processing.processor_schema import ENERGY_MIN_FLOW_ANGLE_DEG, processor_values
from ttimpact_ros.tools import calibrate

REPO = Path(__file__).resolve().parents[1]
TRUE = LogisticCalibration(A=0.01, K=0.06, B=-1.2, C=1.0, Q=0.5, V=1.0, tti_min=1.0,
                           tti_max=10.0)


def _synthetic_run(seed: int, *, still_energy: float = 0.0, flip: bool = False,
                   names: tuple[str, ...] = ("left", "flat")) -> RunResult:
    """A 40 s run: 5 s still, then truth sweeping 1..10 s; ``left`` follows :data:`TRUE`
    with noise (``flip``: the negated energy, a run whose texture is misread), ``flat`` is
    constant."""
    rng = np.random.default_rng(seed)
    n = 4000
    t = np.arange(n) / 100.0
    moving = t >= 5.0
    truth = np.where(moving, 1.0 + 9.0 * ((t - 5.0) % 10.0) / 10.0, np.inf)
    e = np.where(moving, TRUE.tti_to_energy(np.where(moving, truth, 1.0)), 0.0)
    e = e + rng.normal(0.0, 0.002, n)
    e[~moving] = still_energy + rng.normal(0.0, 0.0005, int((~moving).sum()))
    if flip:
        e[moving] = -e[moving]
    energy = np.stack([e, np.full(n, 0.02)], axis=1)[:, :len(names)]
    truth2 = np.stack([truth, truth], axis=1)[:, :len(names)]
    stationary = (t >= 2.0) & (t < 5.0)
    shape = truth2.shape
    return RunResult(RunSpec("corridor", seed), list(names), t, truth2, moving,
                         stationary, {"tti": np.full(shape, np.nan)},
                         {"tti": np.zeros(shape, np.int8)}, {"tti": energy})


def test_bin_medians_give_one_vote_per_run() -> None:
    truth = np.concatenate([np.full(300, 4.0), np.full(100, 4.1), np.full(100, 4.05)])
    energy = np.concatenate([np.full(300, -1.0), np.full(100, 1.0), np.full(100, 2.0)])
    runs = np.concatenate([np.zeros(300), np.ones(100), np.full(100, 2)]).astype(int)
    pooled = binned_medians(truth, energy, min_frames=25)
    voted = binned_medians(truth, energy, runs, min_frames=25)
    assert pooled["energy"].tolist() == [-1.0]          # the long run outvotes the others
    assert voted["energy"].tolist() == [1.0]            # median of -1, 1, 2
    assert voted["n"].tolist() == [500] and voted["tti"][0] == pytest.approx(4.03, abs=0.02)
    # sparse bins are dropped
    assert binned_medians(truth[:10], energy[:10], min_frames=25)["tti"].size == 0


def test_closed_loop_fit_recovers_the_curve_and_cuts_at_the_noise() -> None:
    runs = [_synthetic_run(s) for s in range(3)] + [_synthetic_run(9, flip=True)]
    cals, meta = fit_closed_loop_calibration(runs, settle_s=0.0)
    assert set(cals) == {"left"}                           # flat: nothing to fit
    assert "failed" in meta["fits"]["flat"] or "does not vary" in str(meta["fits"]["flat"])
    left = cals["left"]
    for tti in (1.5, 3.0, 6.0):
        assert left.energy_to_tti(TRUE.tti_to_energy(tti)) == pytest.approx(tti, rel=0.1)
    # no motion at energy ~0: the whole fitted range is usable
    assert left.tti_max == pytest.approx(meta["fits"]["left"]["fitted_tti_range"][1])
    assert meta["fits"]["left"]["margin"] > NOISE_MARGIN
    # a field whose still energy sits at the curve's 5 s value: its range ends before 5 s,
    # where the curve is NOISE_MARGIN x that energy -- longer times read +inf
    e5 = float(TRUE.tti_to_energy(5.0))
    noisy = [_synthetic_run(s, still_energy=e5) for s in range(3)]
    cals, meta = fit_closed_loop_calibration(noisy, settle_s=0.0)
    cut = cals["left"]
    p99 = meta["fits"]["left"]["no_motion_p99"]
    assert p99 == pytest.approx(e5, rel=0.2)
    assert float(cut.tti_to_energy(cut.tti_max)) == pytest.approx(NOISE_MARGIN * p99,
                                                                 rel=1e-6)
    assert cut.tti_max < 5.0
    assert meta["fits"]["left"]["margin"] == pytest.approx(NOISE_MARGIN)
    # skipped fields are reported as such
    _, meta = fit_closed_loop_calibration(runs, skip=["left"], settle_s=0.0)
    assert "skipped" in meta["fits"]["left"]


def test_reestimate_equals_the_processor() -> None:
    """Recorded energies through a calibration give what the processor gave with it."""
    spec = RunSpec("corridor", seed=1, still_s=0.3, drive_s=0.6, end_still_s=0.1)
    specs = ["left:90:0:2:8", "right:-90:0:2:8", "front:0:0:2:8"]
    cal = {"left": TRUE, "right": TRUE}
    path = REPO / "build" / "test_ring_cal.yaml"
    from ttimpact_ros.core.calibration import save_calibrations

    save_calibrations(path, cal)
    try:
        values = processor_values({"warmup_s": 0.1, "receptive_fields": specs,
                                   "calibration_file": str(path), "readout": "energy"})
        live = run_closed_loop(spec, values, methods=("tti",))
    finally:
        path.unlink()
    assert live.no_flow == ("front",)
    with pytest.raises(ValueError, match="readout 'energy', not 'interpolation'"):
        reestimate([live], {**values, "readout": "interpolation"}, cal)
    redone = reestimate([live], values, cal)[0]
    assert np.array_equal(np.isnan(redone.estimates["tti"]), np.isnan(live.estimates["tti"]))
    ok = ~np.isnan(live.estimates["tti"])
    assert np.array_equal(redone.estimates["tti"][ok], live.estimates["tti"][ok])
    assert np.array_equal(redone.levels["tti"], live.levels["tti"])
    # and through no curve at all: nothing but UNKNOWN
    none = reestimate([live], values, {})[0]
    assert np.isnan(none.estimates["tti"]).all() and (none.levels["tti"] == 0).all()
    table = compare_calibrations([live], values, {"a": cal, "b": {}},
                                     subsets={"all": live.receptive_fields, "l": ["left"]})
    assert set(table) == {"a", "b"} and set(table["a"]) == {"all", "l"}
    for key in METRIC_KEYS:
        assert key in table["a"]["all"]
    # the totals leave the heading field out: its UNKNOWN does not spoil "all clear"
    left_right_clear = (redone.levels["tti"][redone.stationary][:, :2] == 1).all(axis=1)
    assert table["a"]["all"]["stationary_clear_rate"] == float(np.mean(left_right_clear))


def test_the_shipped_calibration_covers_the_ring() -> None:
    values = processor_values({})
    path = REPO / "config" / "calibration_algorithm5.yaml"
    cals = load_calibrations(path)
    # the energy readout's curves, fitted with its heading/tail gap (#5's interpolation
    # readout reads the 22.5 deg fields from the geometry)
    gap = ENERGY_MIN_FLOW_ANGLE_DEG
    assert values["min_flow_angle_deg"] < gap
    rfs = parse_receptive_fields(values["receptive_fields"])
    ring = [rf for rf in rfs if rf.kind == "window"]
    measured = [rf.name for rf in ring if not in_flow_gap(rf.azimuth_deg, gap)]
    assert len(measured) == 10 and {"left", "right"} <= set(measured)
    # the ring's measured fields and the frontal looming field (fitted on head-on drives by
    # ttimpact calibrate-looming, so not in the closed-loop metadata)
    looming = [rf.name for rf in rfs if rf.kind == "looming"]
    assert looming == ["ahead"] and not field_in_flow_gap(rfs[-1], gap)
    assert set(cals) == set(measured) | set(looming)
    ahead = cals["ahead"]
    assert ahead.decreasing and 1.0 < ahead.tti_min < ahead.tti_max <= 10.0

    meta = yaml.safe_load(path.read_text())["metadata"]
    assert meta["source"] == "closed_loop" and meta["min_flow_angle_deg"] == gap
    for n in measured:
        c = cals[n]
        assert c.decreasing and c.tti_min < c.tti_max <= 10.0
        fit = meta["fits"][n]
        # the longest calibrated time sits clearly above the field's own no-motion energy
        # (for a field with its mirror's curve, a margin measured, not imposed)
        if n in meta["mirrored"]:
            assert fit["mirrored_from"] == meta["mirrored"][n] and "failed" in fit
            assert fit["margin"] > 1.0
        else:
            assert fit["margin"] >= NOISE_MARGIN - 1e-9
        assert float(c.tti_to_energy(c.tti_max)) == pytest.approx(
            fit["margin"] * fit["no_motion_p99"], rel=1e-6)
    # it beat the rail-grid calibration on the held-out worlds (why it is the default)
    held = meta["held_out"]["metrics"]
    assert held["closed_loop"]["all"]["within_25pct"] > held["baseline"]["all"]["within_25pct"]
    assert held["closed_loop"]["all"]["false_alarm_rate"] <= 0.01
    assert "rail" in meta["held_out"]["baseline"]
    # the rail-grid file stays, with its provenance
    rail = load_calibrations(REPO / "config" / "calibration_algorithm5_rail.yaml")
    assert set(rail) == {"left", "right"}
    assert "rail-grid" in (REPO / "config" / "calibration_algorithm5_rail.yaml").read_text()


@pytest.mark.slow
@pytest.mark.slow
def test_closed_loop_cli_quick(tmp_path) -> None:
    from ttimpact_ros.tools.cli import main

    out, report = tmp_path / "cal.yaml", tmp_path / "cal.json"
    assert main(["calibrate", "--closed-loop", "--quick", "--out", str(out), "--json",
                 str(report), "--no-progress"]) == 0
    doc = json.loads(report.read_text())
    assert [r["name"] for r in doc["fit"]] == ["posts-s0", "posts-s1", "corridor"]
    assert [r["name"] for r in doc["held_out"]] == ["posts-s4", "hall"]
    assert set(doc["comparison"]) == {"closed_loop", "baseline"}
    assert set(doc["comparison"]["closed_loop"]) == {"all", "left_right"}
    for name in ("front", "rear", "left22", "right157"):
        assert "skipped" in doc["fits"][name]
    # the file: the fields fitted on their own data, and those given a mirror's curve
    own = {n for n, f in doc["fits"].items() if "skipped" not in f and "failed" not in f}
    borrowed = {n for n, f in doc["fits"].items() if "mirrored_from" in f}
    assert set(load_calibrations(out)) == own | borrowed and own
    assert math.isfinite(doc["comparison"]["baseline"]["all"]["false_alarm_rate"])
    # the file records the pipeline its energies came from: the processor's defaults
    from ttimpact_ros.processing.estimation import pipeline_provenance
    from ttimpact_ros.processing.processor_schema import processor_values

    meta = yaml.safe_load(out.read_text())["metadata"]
    assert meta["pipeline"] == pipeline_provenance(processor_values())
    assert meta["derotate"] is False


def test_a_field_without_a_fit_takes_its_mirror_about_the_perpendicular() -> None:
    runs = [_synthetic_run(s, names=("left45", "left135")) for s in range(3)]
    az = {"left45": 45.0, "left135": 135.0}
    cals, meta = fit_closed_loop_calibration(runs, settle_s=0.0, azimuths=az)
    assert meta["mirrored"] == {"left135": "left45"}
    assert "failed" in meta["fits"]["left135"]              # its own energies are flat
    assert cals["left135"].params == cals["left45"].params
    assert cals["left135"].tti_range == cals["left45"].tti_range
    # without azimuths nothing is borrowed
    cals, meta = fit_closed_loop_calibration(runs, settle_s=0.0)
    assert set(cals) == {"left45"} and meta["mirrored"] == {}


def test_the_fit_and_reestimation_take_the_dis_responses() -> None:
    """``method="dis"``: the same procedure on the DIS flow recorded beside the energy (here
    the energy is flat, so only the DIS responses can give a curve)."""
    runs = []
    for s in range(3):
        r = _synthetic_run(s)
        flat = np.full_like(r.responses["tti"], 0.02)
        runs.append(RunResult(r.spec, r.receptive_fields, r.t_s, r.truth_s, r.moving,
                                  r.stationary, {**r.estimates, "dis": r.estimates["tti"]},
                                  {**r.levels, "dis": r.levels["tti"]},
                                  {"tti": flat, "dis": r.responses["tti"]}))
    assert not fit_closed_loop_calibration(runs, settle_s=0.0)[0]     # energy: flat
    cals, meta = fit_closed_loop_calibration(runs, settle_s=0.0, method="dis")
    assert set(cals) == {"left"} and meta["responses"] == "dis"
    assert cals["left"].energy_to_tti(TRUE.tti_to_energy(3.0)) == pytest.approx(3.0, rel=0.1)
    values = processor_values({"warmup_s": 0.0,
                               "receptive_fields": ["left:90:0:2:8", "flat:80:0:2:8"]})
    table = compare_calibrations(runs, values, {"fit": cals}, method="dis",
                                     subsets={"left": ["left"]})
    assert table["fit"]["left"]["within_25pct"] > 0.8
    redone = reestimate(runs, values, cals, method="dis")
    assert np.isfinite(redone[0].estimates["dis"][:, 0]).any()
    assert np.isnan(redone[0].estimates["tti"]).all()       # the other method's untouched


@pytest.mark.slow
@pytest.mark.slow
def test_closed_loop_cli_fits_the_dis_baseline(tmp_path, capsys) -> None:
    """``--method dis``: the conventional baseline through the same closed-loop procedure; the
    file records the DIS flow its curves map, and marks itself as no pipeline's."""
    from ttimpact_ros.evaluate.dis import DisSettings
    from ttimpact_ros.tools.cli import main

    out, report = tmp_path / "dis.yaml", tmp_path / "dis.json"
    assert main(["calibrate", "--closed-loop", "--quick", "--method", "dis", "--dis-gap", "5",
                 "--derotate", "--out", str(out), "--json", str(report), "--no-progress"]) == 0
    doc = json.loads(report.read_text())
    assert set(doc["comparison"]) == {"closed_loop"}        # no baseline of the same flow
    assert doc["baseline"] is None
    for name in ("front", "rear"):
        assert "skipped" in doc["fits"][name]
    meta = yaml.safe_load(out.read_text())["metadata"]
    assert meta["dis_flow"] == DisSettings(gap_frames=5, flow_projection="signed",
                                           wrap=True).to_dict()
    assert meta["pipeline"] == {"algorithm": "dis"} and meta["responses"] == "dis"
    assert meta["derotate"] is True
    cals, flow = load_dis_calibration(out)
    assert flow.gap_frames == 5 and {"left", "right"} <= set(cals)
    # a baseline fitted for another flow cannot be compared on these responses (said before
    # any drive)
    capsys.readouterr()
    assert main(["calibrate", "--closed-loop", "--quick", "--method", "dis", "--out",
                 str(tmp_path / "b.yaml"), "--baseline", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "maps another DIS flow (DIS medium, flow over 5 frames" in err
    assert "posts-s0" not in err and not (tmp_path / "b.yaml").exists()


def test_calibration_runs_take_other_fit_layouts_but_never_the_held_out_ones() -> None:
    fit, held = calibration_runs()
    assert [r.name for r in fit] == ["posts-s0", "posts-s1", "posts-s2", "posts-s3", "corridor"]
    assert [r.name for r in held] == ["posts-s4", "posts-s5", "hall"]
    fit, held = calibration_runs(fit_seeds=[0, 1, 2, 3, 6, 7, 7])
    assert [r.name for r in fit] == ["posts-s0", "posts-s1", "posts-s2", "posts-s3",
                                     "posts-s6", "posts-s7", "corridor"]
    assert [r.name for r in held] == ["posts-s4", "posts-s5", "hall"]
    with pytest.raises(ValueError, match=r"include held-out posts layouts \[5\]"):
        calibration_runs(fit_seeds=[0, 5])
    with pytest.raises(ValueError, match="fit_seeds is empty"):
        calibration_runs(fit_seeds=[])


def test_the_dis_flow_projection_option_keeps_its_old_spelling() -> None:
    parser = argparse.ArgumentParser()
    calibrate.add_arguments(parser)
    base = ["--closed-loop", "-o", "x.yaml"]
    new = parser.parse_args(base + ["--dis-flow-projection", "magnitude"])
    old = parser.parse_args(base + ["--dis-readout", "magnitude"])
    assert new.dis_flow_projection == old.dis_flow_projection == "magnitude"
    assert parser.parse_args(base).dis_flow_projection == "signed"
    with pytest.raises(SystemExit):
        parser.parse_args(base + ["--dis-flow-projection", "sideways"])

"""``ttimpact reproduce`` and ``ttimpact calibrate`` end to end on the tiny grid: the report's
structure, the figures, and a calibration file the processor loads and inverts."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ttimpact_ros.evaluate import GridEvaluation



def _cli(*argv: str) -> int:
    from ttimpact_ros.tools.cli import main

    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def report(tiny_manifest, tmp_path_factory):
    from ttimpact_ros.evaluate.report import reproduce

    out = tmp_path_factory.mktemp("repro")
    ev = GridEvaluation(tiny_manifest, warmup_s=1.0)
    rep = reproduce(ev, out, algorithms=("1", "4", "dis"), jobs=1)
    return out, rep


@pytest.mark.slow
def test_report_json_structure_and_figures(report) -> None:
    out, rep = report
    doc = json.loads((out / "report.json").read_text())
    assert set(doc["algorithms"]) == {"1", "4", "dis"}
    for a, r in doc["algorithms"].items():
        for key in ("gadj", "g_raw", "spearman_mean", "spearman_ci95", "overlap_free",
                    "table4", "separation", "responses"):
            assert key in r, (a, key)
        assert isinstance(r["overlap_free"], bool)
        assert len(r["responses"]["left"]["target"]) == 6
        assert r["paper"] == (None if a == "dis" else doc["paper"]["algorithms"][a])
    assert doc["paper"]["algorithms"]["4"]["gadj"] == 14.910
    assert len(doc["algorithms"]["4"]["table4"]) == 3
    row = doc["algorithms"]["4"]["table4"][0]
    assert {"tti", "estimate_plus_sigma", "estimate_mean", "estimate_minus_sigma"} <= set(row)
    assert len(doc["recordings"]) == 6 and doc["timing"]["evaluate_s"] > 0
    assert doc["fig11"]["backgrounds"] == ["black", "white"]
    for f in ("fig7_responses.png", "fig8_spearman.png", "fig9_fit.png",
              "fig10_by_distance.png", "fig11_stages.png"):
        assert f in doc["figures"]
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "| #4 |" in md and "14.910" in md and "DIS optical flow" in md


def test_reproduce_cli(tiny_manifest, tmp_path, capsys) -> None:
    out = tmp_path / "r"
    assert _cli("reproduce", "--manifest", tiny_manifest, "--out", out, "--algorithms", "2",
                "--no-figures", "--jobs", "1", "--warmup-s", "1", "--no-progress") == 0
    doc = json.loads((out / "report.json").read_text())
    assert list(doc["algorithms"]) == ["2"] and doc["figures"] == []
    assert "| #2 |" in capsys.readouterr().out
    # the preset is the tuned one unless --untuned; the report says which
    from ttimpact_ros.core.schema import preset
    from ttimpact_ros.evaluate.report import _preset_origin

    assert doc["algorithms"]["2"]["preset"] == json.loads(json.dumps(_preset_origin("2", None)))
    assert _cli("reproduce", "--manifest", tiny_manifest, "--out", tmp_path / "u",
                "--algorithms", "2", "--no-figures", "--jobs", "1", "--warmup-s", "1",
                "--no-progress", "--untuned") == 0
    untuned = json.loads((tmp_path / "u" / "report.json").read_text())["algorithms"]["2"]
    assert untuned["preset"] == {"values": "untuned schema defaults"}
    assert (untuned["gadj"] == doc["algorithms"]["2"]["gadj"]) == \
        (preset(2) == preset(2, tuned=False))
    assert "- #2: untuned schema defaults" in (tmp_path / "u" / "report.md").read_text()
    assert _cli("reproduce", "--manifest", tiny_manifest, "--out", tmp_path / "x",
                "--algorithms", "7") == 2
    assert "--algorithms: 7 not in 1, 2, 3, 4, 5, dis" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("lmc_gain: 5.0\nnot_a_param: 1\n")
    assert _cli("reproduce", "--manifest", tiny_manifest, "--out", tmp_path / "y",
                "--params", f"4={bad}") == 2
    assert "not_a_param" in capsys.readouterr().err


@pytest.mark.slow
def test_reproduce_runs_its_default_algorithm_set(tiny_manifest, tmp_path, capsys) -> None:
    """Every method of the report (the paper's #1-#4, our #5 -- the processor's default --
    and DIS), as ``ttimpact reproduce`` runs them without --algorithms."""
    from ttimpact_ros.evaluate.report import METHODS

    out = tmp_path / "all"
    assert _cli("reproduce", "--manifest", tiny_manifest, "--out", out, "--no-figures",
                "--jobs", "1", "--warmup-s", "1", "--no-progress") == 0
    doc = json.loads((out / "report.json").read_text())
    assert set(doc["algorithms"]) == set(METHODS) and "5" in METHODS
    assert all(math.isfinite(r["gadj"]) for r in doc["algorithms"].values())
    assert "| #5 |" in capsys.readouterr().out


@pytest.mark.slow
def test_calibrate_from_report_writes_a_file_the_processor_uses(report, tmp_path) -> None:
    from ttimpact_ros.core.calibration import load_calibrations
    from ttimpact_ros.processing.offline import OfflineProcessor

    out, rep = report
    cal_path = tmp_path / "cal.yaml"
    assert _cli("calibrate", "--responses", out / "report.json", "--algorithm", "4",
                "--out", cal_path, "--fix", "C=1", "--fix", "V=1", "--fix", "A=0") == 0
    cal = load_calibrations(cal_path)["left"]
    target = np.array(rep["algorithms"]["4"]["responses"]["left"]["target"])
    tti = np.array([r["tti_s"] for r in rep["recordings"]])
    for t in np.unique(tti):
        est = cal.energy_to_tti(float(target[tti == t].mean()))
        assert est == pytest.approx(t, rel=0.25)
    # the processor loads it: an energy far below the curve is "nothing approaching"
    proc = OfflineProcessor({"calibration_file": str(cal_path)})
    assert math.isinf(proc.readout.estimators["left"].tti(cal.A - 1.0))


def test_calibrate_csv_recovers_a_known_curve(tmp_path, capsys) -> None:
    from ttimpact_ros.core.calibration import generalised_logistic, load_calibrations

    rng = np.random.default_rng(7)
    truth = dict(A=0.02, K=0.9, B=-2.0, C=1.0, Q=0.05, V=1.0)
    tti = np.repeat([1.563, 1.875, 2.344, 3.125, 4.688, 6.251, 9.376], 12)
    e = generalised_logistic(tti, **truth) * (1 + 0.01 * rng.standard_normal(tti.size))
    csv_path = tmp_path / "r.csv"
    csv_path.write_text("tti_s,left\n" + "".join(f"{t},{x}\n" for t, x in zip(tti, e)))
    assert _cli("calibrate", "--responses", csv_path, "--out", tmp_path / "c.yaml",
                "--fix", "C=1", "--fix", "V=1") == 0
    text = capsys.readouterr().out
    assert "receptive field left" in text and "est(mean)" in text
    cal = load_calibrations(tmp_path / "c.yaml")["left"]
    for t in (1.563, 3.125, 9.376):
        assert cal.energy_to_tti(generalised_logistic(t, **truth)) == pytest.approx(t, rel=0.03)
    assert _cli("calibrate", "--out", tmp_path / "d.yaml") == 2      # no source
    # --mirror: the other side takes the fitted field's curve, recorded in the metadata
    assert _cli("calibrate", "--responses", csv_path, "--out", tmp_path / "m.yaml",
                "--fix", "C=1", "--mirror", "left=right") == 0
    both = load_calibrations(tmp_path / "m.yaml")
    assert set(both) == {"left", "right"}
    assert both["right"].to_mapping() == both["left"].to_mapping()
    assert "mirrored: {right: left}" in (tmp_path / "m.yaml").read_text()
    assert _cli("calibrate", "--responses", csv_path, "--out", tmp_path / "n.yaml",
                "--mirror", "front=back") == 2                        # front was not fitted


def test_calibrate_from_manifest(tiny_manifest, tmp_path) -> None:
    from ttimpact_ros.core.calibration import load_calibrations

    assert _cli("calibrate", "--manifest", tiny_manifest, "--algorithm", "2", "--out",
                tmp_path / "c.yaml", "--warmup-s", "1", "--fix", "C=1", "--fix", "V=1",
                "--fix", "A=0", "--no-progress") == 0
    cals = load_calibrations(tmp_path / "c.yaml")
    assert list(cals) == ["left"] and cals["left"].decreasing
    # it records algorithm #2's pipeline (its preset switches), which #5 does not run
    from ttimpact_ros.core.calibration import load_calibration_file
    from ttimpact_ros.processing.estimation import pipeline_provenance, resolve_calibration
    from ttimpact_ros.processing.processor_schema import processor_values

    _, meta = load_calibration_file(tmp_path / "c.yaml")
    assert meta["pipeline"] == pipeline_provenance(processor_values({"algorithm": 2}))
    assert meta["pipeline"]["contrast_adaptation_enabled"] is False
    five = resolve_calibration(processor_values({"calibration_file": str(tmp_path / "c.yaml")}),
                               ["left"])
    assert {"algorithm", "contrast_adaptation_enabled"} <= {k for k, _, _ in
                                                            five.pipeline_mismatch}


def test_grid_readout_cli(tiny_manifest, tmp_path, capsys) -> None:
    """``ttimpact grid-readout`` on the tiny grid: the headline figures on stdout, the whole
    report in the JSON file."""
    from ttimpact_ros.evaluate.grid_readout import SUMMARY_KEYS

    out = tmp_path / "readout.json"
    assert _cli("grid-readout", "--grid", tiny_manifest, "--json", out) == 0
    printed = json.loads(capsys.readouterr().out)
    assert tuple(printed) == SUMMARY_KEYS
    assert printed["receptive_field"] == "left:90:0:6:12" and len(printed["tti_groups"]) == 3
    assert math.isfinite(printed["gadj"]) and 0.0 <= printed["peak_within_25pct"] <= 1.0
    doc = json.loads(out.read_text())
    assert doc["grid"] == str(tiny_manifest)
    same = [k for k in SUMMARY_KEYS if k != "seconds"]    # NaN-safe: compared as JSON text
    assert json.dumps([doc[k] for k in same]) == json.dumps([printed[k] for k in same])

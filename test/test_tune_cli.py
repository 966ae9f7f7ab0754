"""``ttimpact tune`` on a tiny grid end to end, and loading its YAML into a live processor."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from ttimpact_ros.core.schema import ALGORITHMS, preset
from ttimpact_ros.tools.cli import main

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow



@pytest.fixture(scope="module")
def tuned(tiny_manifest: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune")
    rc = main(["tune", "--algorithm", "4", "--grid", str(tiny_manifest), "--generations", "2",
               "--popsize", "4", "--params", "emd_tau_s", "lptc_cutoff_hz", "nl_semisat",
               "--out", str(out), "--cache", str(tmp_path_factory.getbasetemp() / "cache"),
               "--plot", "--seed", "2"])
    assert rc == 0
    return out


def test_short_tuning_run_keeps_or_improves_fitness_and_writes_its_outputs(tuned: Path) -> None:
    log = json.loads((tuned / "log.json").read_text())
    assert log["evaluations"] == 1 + 2 * 4  # the start point, then 2 generations of 4
    best = [g["best_fitness"] for g in log["generations"]]
    assert best == sorted(best) and best[-1] >= log["start_fitness"]
    assert set(log["best"]["values"]) == {"emd_tau_s", "lptc_cutoff_hz", "nl_semisat"}
    assert {"gadj", "spearman_mean", "separation"} <= set(log["best"]["metrics"])
    assert (tuned / "fitness.png").stat().st_size > 1000
    assert isinstance(json.loads((tuned / "pareto.json").read_text()), list)
    assert (tuned / "checkpoint.pkl").is_file()


def test_tuned_yaml_is_a_valid_processor_parameter_file(tuned: Path) -> None:
    from ttimpact_ros.processing.processor_schema import check_processor_consistency, processor_defaults
    from ttimpact_ros.nodes.param_load import live_changes
    from ttimpact_ros.processing.processor_schema import read_parameter_file

    text = (tuned / "algorithm4_tuned.yaml").read_text()
    values = read_parameter_file(tuned / "algorithm4_tuned.yaml")
    best = json.loads((tuned / "log.json").read_text())["best"]["values"]
    for k, v in best.items():
        assert values[k] == pytest.approx(v, rel=1e-6)
    assert "tuned by `ttimpact tune --algorithm 4" in text
    merged = {**processor_defaults(4), **values}
    check_processor_consistency(merged)
    changes, skipped = live_changes(values)
    assert "emd_tau_s" in changes and "algorithm" in skipped  # read-only at start-up only


def test_load_params_sets_a_running_processor_live(tuned: Path, tmp_path: Path) -> None:
    from ttimpact_ros.nodes.harness import NodeProcess, Probe

    cfg = yaml.safe_load((tuned / "algorithm4_tuned.yaml").read_text())
    params = cfg["processor_node"]["ros__parameters"]
    params["emd_tau_s"] = 0.0123  # a value the defaults do not have
    custom = tmp_path / "custom.yaml"
    custom.write_text(yaml.safe_dump(cfg))
    probe = Probe("test_load_params_probe")
    proc = NodeProcess("processor", params_file=REPO / "config" / "algorithm4.yaml").start()
    try:
        assert probe.get_parameters("processor_node", ["emd_tau_s"], timeout=30)["emd_tau_s"] \
            == pytest.approx(preset(4)["emd_tau_s"])
        assert main(["load-params", str(custom), "--timeout", "30"]) == 0
        got = probe.get_parameters("processor_node", ["emd_tau_s", "lptc_cutoff_hz"])
        assert got["emd_tau_s"] == pytest.approx(0.0123)
        assert got["lptc_cutoff_hz"] == pytest.approx(params["lptc_cutoff_hz"])
        # an out-of-range value is refused (validated against the schema before sending)
        params["lmc_gain"] = -5.0
        custom.write_text(yaml.safe_dump(cfg))
        assert main(["load-params", str(custom)]) == 2
        assert probe.get_parameters("processor_node", ["lmc_gain"])["lmc_gain"] > 0
        assert proc.alive()
    finally:
        proc.close()
        probe.close()


def test_a_run_is_adopted_as_the_tuned_preset(tuned: Path, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.core import tuned as tuned_mod
    from ttimpact_ros.tools.params import adopt

    monkeypatch.setattr(tuned_mod, "TUNED", {})     # the package's own presets stay untouched
    log = json.loads((tuned / "log.json").read_text())
    (tmp_path / "config").mkdir()
    module = tmp_path / "tuned.py"
    written = adopt([tuned], module=module, config_dir=tmp_path / "config",
                    docs=tmp_path / "parameters.md")
    # the tuned module, one processor file per algorithm, the scan and avoidance node files, docs
    assert module in written and len(written) == 2 + len(ALGORITHMS) + 2
    assert {p.name for p in written} >= {"scan_node.yaml", "avoidance_node.yaml",
                                        "parameters.md"}
    best = log["best"]["values"]
    assert all(preset(4)[k] == pytest.approx(v) for k, v in best.items())
    assert any(preset(4, tuned=False)[k] != v for k, v in best.items())
    assert preset(3) == preset(3, tuned=False)   # only algorithm 4 was adopted
    ns: dict = {}
    exec(module.read_text(), ns)
    entry = ns["TUNED"][4]
    assert entry["values"] == pytest.approx(best)
    prov = entry["provenance"]
    assert prov["gadj"] == pytest.approx(log["best"]["fitness"])
    assert prov["gadj_start"] == pytest.approx(log["start_fitness"])
    assert prov["evaluations"] == 9 and prov["generations"] == 2
    assert prov["command"].startswith("ttimpact tune --algorithm 4 --grid ")
    cfg = (tmp_path / "config" / "algorithm4.yaml").read_text()
    assert "# Values: tuned on the " in cfg and "9 evaluations" in cfg
    assert "not tuned yet" in (tmp_path / "config" / "algorithm1.yaml").read_text()
    from ttimpact_ros.processing.processor_schema import read_parameter_file

    assert read_parameter_file(tmp_path / "config" / "algorithm4.yaml")["emd_tau_s"] == \
        pytest.approx(preset(4)["emd_tau_s"])
    assert "| `emd_tau_s` |" in (tmp_path / "parameters.md").read_text().split(
        "## Pipeline")[0]


def test_a_run_of_the_wrong_shape_is_not_adopted(tuned: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.core import tuned as tuned_mod
    from ttimpact_ros.tools.params import adopt, adoption_entry

    monkeypatch.setattr(tuned_mod, "TUNED", {})
    with pytest.raises(ValueError, match="not a finished tuner log"):
        adoption_entry(tmp_path)   # no log.json there
    log = json.loads((tuned / "log.json").read_text())
    log["best"]["values"]["lamina_enabled"] = False   # would turn #4 into another algorithm
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(log))
    module = tmp_path / "tuned.py"
    with pytest.raises(ValueError, match="stage switches"):
        adopt([bad], module=module, config_dir=tmp_path, docs=tmp_path / "p.md")
    assert not module.exists() and tuned_mod.TUNED == {}
    with pytest.raises(ValueError, match="stage switches"):
        adoption_entry(bad)   # refused when read, whoever reads it
    del log["best"]["values"]["lamina_enabled"]
    del log["run"]
    bad.write_text(json.dumps(log))
    with pytest.raises(ValueError, match="give --grid"):
        adoption_entry(bad)
    assert adoption_entry(bad, grid="paper")[1]["provenance"]["grid"] == "paper"


def test_tune_starts_from_a_given_yaml_or_log(tuned: Path, tmp_path: Path) -> None:
    from ttimpact_ros.tools.arguments import start_values

    log = json.loads((tuned / "log.json").read_text())
    from_log = start_values(4, tuned / "log.json")
    from_yaml = start_values(4, tuned / "algorithm4_tuned.yaml")
    for k, v in log["best"]["values"].items():
        assert from_log[k] == pytest.approx(v) and from_yaml[k] == pytest.approx(v, rel=1e-6)
    assert start_values(4, None) == preset(4)
    with pytest.raises(ValueError, match="log of algorithm 4, not 2"):
        start_values(2, tuned / "log.json")
    with pytest.raises(ValueError, match="does not match algorithm 1"):
        start_values(1, tuned / "algorithm4_tuned.yaml")   # #4's switches are on
    broken = tmp_path / "log.json"
    broken.write_text("{")
    with pytest.raises(ValueError, match="not a tuner log"):
        start_values(4, broken)


def test_reproduce_records_which_preset_each_algorithm_ran(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.core import tuned as tuned_mod
    from ttimpact_ros.evaluate.report import _preset_origin

    prov = {"grid": "paper", "gadj": 1.0, "gadj_start": -2.0, "evaluations": 9}
    monkeypatch.setattr(tuned_mod, "TUNED", {2: {"values": {"emd_tau_s": 0.05},
                                                 "provenance": prov}})
    assert preset(2)["emd_tau_s"] == 0.05 and preset(2, tuned=False)["emd_tau_s"] != 0.05
    assert _preset_origin("2", None) == {"values": "tuned preset", "tuned": prov}
    assert _preset_origin("3", None)["values"].startswith("schema defaults")
    assert _preset_origin("2", preset(2, tuned=False)) == {"values": "untuned schema defaults"}
    over = _preset_origin("2", {"emd_tau_s": 0.05, "lmc_gain": 3.0})
    assert over["overridden"] == ["lmc_gain"] and over["tuned"] == prov
    assert _preset_origin("dis", None) is None


def test_contrast_constraint_skips_the_grid_for_candidates_that_lose_invariance(
        tiny_manifest: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ttimpact_ros.tuning import objectives as tune_mod
    from ttimpact_ros.tuning.tuner import pareto_front

    objective = tune_mod.GridObjective(4, str(tiny_manifest), str(tmp_path / "cache"),
                                       contrast_limit=1.6)
    # the slowest photoreceptor low-pass and a far too high contrast-adaptation operating point:
    # blind to slow drift, so the response no longer rises with speed
    bad = {"pr_tau_s": 0.1, "ca_semisat": 0.5, "nl_semisat": 1e-2}
    called = []
    monkeypatch.setattr(tune_mod, "_evaluation", lambda *a: called.append(a) or None)
    m = objective(bad)
    assert m["infeasible"] and m["gadj"] is None and not called
    assert m["fitness"] < tune_mod.INFEASIBLE_FITNESS
    assert m["speed_ratio"] < 3.0 or m["contrast_ratio"] > 1.6
    monkeypatch.undo()
    good = objective({})    # the schema defaults of #4 keep the property
    assert not good.get("infeasible") and good["contrast_ratio"] < 1.6
    assert good["speed_ratio"] > 3.0 and good["fitness"] == good["gadj"]
    assert good["fitness"] > m["fitness"]
    front = pareto_front([{"metrics": m}, {"metrics": good}])
    assert front == [{"metrics": good}]
    with pytest.raises(ValueError, match=">= 1"):
        tune_mod.GridObjective(4, "quick", contrast_limit=0.5)

"""The one parameter schema and the algorithm presets."""
from __future__ import annotations

from pathlib import Path

import pytest

from ttimpact_ros.core import ALGORITHMS as CORE_ALGORITHMS
from ttimpact_ros.core import schema as P
from ttimpact_ros.core import tuned as tuned_mod
from ttimpact_ros.core.backend import STAGE_ORDER
from ttimpact_ros.core.mli import CONTRAST_SOURCES
from ttimpact_ros.core.presets import (DEFAULT_ALGORITHM, PAPER_ALGORITHMS, PRESETS,
                                       PRESETS_BY_NUMBER, AlgorithmPreset)
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.tools.params import parameters_markdown


def test_every_default_validates_and_has_documentation() -> None:
    assert len({p.name for p in P.SCHEMA}) == len(P.SCHEMA)
    for p in P.SCHEMA:
        assert p.validate(p.default) == p.default
        assert p.description and p.stage in P.STAGES and p.source
        if p.kind in ("float", "int"):
            assert p.low <= p.default <= p.high
            if p.log:
                assert p.low > 0


def test_out_of_range_errors_name_the_parameter_and_its_range() -> None:
    p = P.SCHEMA_BY_NAME["emd_tau_s"]
    with pytest.raises(ValueError, match=r"'emd_tau_s' = 9.0 is out of range \[0.005, 1.0\] s"):
        p.validate(9.0)
    with pytest.raises(ValueError, match="must be a number"):
        p.validate("fast")
    with pytest.raises(ValueError, match="out of range"):
        p.validate(float("nan"))
    with pytest.raises(ValueError, match=r"must be one of \[1, 2, 3, 4\]"):
        P.SCHEMA_BY_NAME["ca_source"].validate(5)
    assert P.SCHEMA_BY_NAME["ca_source"].validate(2.0) == 2
    assert P.SCHEMA_BY_NAME["wrap_columns"].validate("false") is False
    with pytest.raises(ValueError, match="must be a bool"):
        P.SCHEMA_BY_NAME["wrap_columns"].validate(3)
    with pytest.raises(ValueError, match="unknown parameter 'nope'"):
        P.validate({"nope": 1})


def test_a_renamed_parameter_is_refused_with_its_new_name() -> None:
    assert all(new in P.SCHEMA_BY_NAME and old not in P.SCHEMA_BY_NAME
               for old, new in P.RENAMED.items())
    with pytest.raises(ValueError, match=r"unknown parameter 'mli_readout' \(renamed: "
                                         r"'mli_output'\)"):
        P.validate({"mli_readout": "opponent"})
    with pytest.raises(ValueError, match=r"'mli_readout' \(renamed: 'mli_output'\), 'zz'$"):
        processor_values({"mli_readout": "opponent", "zz": 1})


def test_a_misspelt_parameter_gets_a_suggestion() -> None:
    with pytest.raises(ValueError, match=r"unknown parameter 'lmc_gian' \(did you mean "
                                         r"'lmc_gain'\?\)"):
        P.validate({"lmc_gian": 5.0})
    with pytest.raises(ValueError, match=r"'readuot' \(did you mean 'readout'\?\)"):
        processor_values({"readuot": "energy"})
    with pytest.raises(ValueError, match=r"unknown processor parameter\(s\): 'xyzzy'$"):
        processor_values({"xyzzy": 1})                   # nothing close: no guess


def test_presets_and_tunables() -> None:
    for alg in P.ALGORITHMS:
        values = P.preset(alg)
        assert set(values) == set(P.SCHEMA_BY_NAME)
    names = {p.name for p in P.tunable()}
    assert "emd_tau_s" in names and "wrap_columns" not in names and "os_offset" not in names
    table = P.markdown_table()
    assert all(f"`{p.name}`" in table for p in P.SCHEMA)


def test_parameter_docs_are_generated_from_the_schema() -> None:
    doc = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"
    assert doc.read_text() == parameters_markdown(), \
        "docs/parameters.md is stale: run `ttimpact params -o docs/parameters.md`"


def test_parameter_groups_are_the_stage_order() -> None:
    assert P.STAGES == ("pipeline", "photoreceptor", "lamina", "emd", "mli", "lptc")
    assert P.STAGES[1:] == STAGE_ORDER


def test_contrast_source_choices_come_from_the_table() -> None:
    p = P.SCHEMA_BY_NAME["ca_source"]
    assert p.choices == tuple(CONTRAST_SOURCES) == (1, 2, 3, 4)
    assert p.description == ("contrast-adaptation intensity source: 1 PR adaptation state, "
                             "2 PR output, 3 LMC output, 4 EMD delay arm")


def test_algorithms_come_from_the_preset_table() -> None:
    assert P.ALGORITHMS == CORE_ALGORITHMS == (1, 2, 3, 4, 5)
    assert [p.number for p in PRESETS] == list(P.ALGORITHMS)
    assert PAPER_ALGORITHMS == (1, 2, 3, 4) and DEFAULT_ALGORITHM in P.ALGORITHMS
    # structural settings: the stage switches, and the readout choice of our variant #5
    structural = {q.name for q in P.SCHEMA if q.name.endswith("_enabled")} | {"mli_output"}
    for entry in PRESETS:
        assert entry.name and entry.description
        assert set(entry.switches) <= structural
        values = P.preset(entry.number, tuned=False)
        assert all(values[k] is v for k, v in entry.switches.items())
    with pytest.raises(TypeError):
        PRESETS[0].switches["lamina_enabled"] = True  # type: ignore[index]


def test_a_new_preset_is_one_table_entry(monkeypatch: pytest.MonkeyPatch) -> None:
    sixth = AlgorithmPreset(6, "no_lamina", "#4 without the lamina",
                            dict(PRESETS_BY_NUMBER[4].switches, lamina_enabled=False))
    monkeypatch.setattr(P, "PRESETS_BY_NUMBER", {**PRESETS_BY_NUMBER, 6: sixth})
    monkeypatch.setattr(P, "ALGORITHMS", (*P.ALGORITHMS, 6))
    monkeypatch.setattr(tuned_mod, "TUNED", {6: {"values": {"emd_tau_s": 0.05},
                                                 "provenance": {}}})
    assert P.preset(6)["lamina_enabled"] is False and P.preset(6)["emd_tau_s"] == 0.05
    with pytest.raises(ValueError, match="change its stage switches"):
        P.check_tuned(6, {"lamina_enabled": True})


def test_variant_5_runs_4s_tuned_values_with_its_readout_and_override(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """#5 is ours: #4's switches and tuned values, the opponent output, and the one operating
    point its preset moves -- until it is tuned itself, when its own values win."""
    five, four = P.preset(5), P.preset(4)
    assert five["mli_output"] == "opponent" and four["mli_output"] == "magnitude"
    assert not PRESETS_BY_NUMBER[5].paper and PRESETS_BY_NUMBER[5].tuned_from == 4
    differ = {k for k in five if five[k] != four[k]}
    assert differ == {"mli_output", *PRESETS_BY_NUMBER[5].overrides}
    prov = P.tuned_provenance(5)
    assert prov["tuned_for_algorithm"] == 4 and prov["overrides"] == {"nl_semisat": 1e-3}
    with pytest.raises(ValueError, match="change its stage switches"):
        P.check_tuned(5, {"mli_output": "magnitude"})      # tuning may not change the readout
    monkeypatch.setattr(tuned_mod, "TUNED", {**tuned_mod.TUNED,
                                             5: {"values": {"nl_semisat": 2e-3},
                                                 "provenance": {"gadj": 1.0}}})
    assert P.preset(5)["nl_semisat"] == 2e-3 and P.preset(5)["emd_tau_s"] == P.defaults()[
        "emd_tau_s"]
    assert "tuned_for_algorithm" not in P.tuned_provenance(5)

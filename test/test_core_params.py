"""The one parameter schema."""
from __future__ import annotations

import pytest

from ttimpact_ros.core import schema as P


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


def test_presets_and_tunables() -> None:
    for alg in P.ALGORITHMS:
        values = P.preset(alg)
        assert set(values) == set(P.SCHEMA_BY_NAME)
    names = {p.name for p in P.tunable()}
    assert "emd_tau_s" in names and "wrap_columns" not in names and "os_offset" not in names
    table = P.markdown_table()
    assert all(f"`{p.name}`" in table for p in P.SCHEMA)


def test_parameter_docs_are_generated_from_the_schema() -> None:
    from pathlib import Path

    from ttimpact_ros.tools.params import parameters_markdown

    doc = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"
    assert doc.read_text() == parameters_markdown(), \
        "docs/parameters.md is stale: run `ttimpact params -o docs/parameters.md`"

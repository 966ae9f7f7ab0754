"""The bench's regression guard (``ttimpact bench --check``): figures normalised by DIS in the
same run, compared with a baseline within a tolerance, measured again before failing; bad
baselines and options are clear errors. The suites are replaced by fixed reports: this tests
the guard, not the machine's speed."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest

from ttimpact_ros.tools import bench

REPORT_CORE = {"algorithms": {"1": {"single": 400.0, "batch32": 900.0},
                              "4": {"single": 150.0}},
               "dis_optical_flow_ultrafast": 1000.0}
REPORT_PROCESSOR = {"fps": {"interpolation": 50.0, "energy": 80.0}}


def _args(**kw: Any) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    argv = [x for k, v in kw.items() for x in (f"--{k.replace('_', '-')}", str(v))]
    return parser.parse_args(argv)


@pytest.fixture
def fake_suites(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """The core suite returns the reports queued in the list (the last one again when it
    runs out), the processor suite a fixed one."""
    queue: list[dict[str, Any]] = []

    def core(**_: Any) -> dict[str, Any]:
        return queue.pop(0) if len(queue) > 1 else queue[0]

    monkeypatch.setattr(bench, "_suite", lambda name: {"core": core, "processor":
                                                        lambda **_: REPORT_PROCESSOR}[name])
    return queue


def test_figures_are_normalised_by_the_dis_rate_of_the_same_run() -> None:
    figures = bench.normalised_figures({"core": REPORT_CORE, "processor": REPORT_PROCESSOR})
    assert figures == {"core/1/single": 0.4, "core/1/batch32": 0.9, "core/4/single": 0.15,
                       "processor/interpolation": 0.05, "processor/energy": 0.08}
    with pytest.raises(ValueError, match="no DIS rate"):
        bench.normalised_figures({"processor": REPORT_PROCESSOR})


def test_a_slowdown_beyond_the_tolerance_fails_and_a_missing_figure_too() -> None:
    base = {"core/1/single": 0.4, "core/4/single": 0.15, "core/9/single": 0.1}
    now = {"core/1/single": 0.3, "core/4/single": 0.07}
    failed = bench.slower_than_baseline(now, base, 1.5)
    assert len(failed) == 2
    assert failed[0].startswith("core/4/single: 0.0700 of DIS, 2.14x slower")
    assert failed[1] == "core/9/single: not measured (baseline 0.1000)"
    assert bench.slower_than_baseline(now, base, 2.2) == [failed[1]]
    with pytest.raises(ValueError, match="tolerance must be > 1"):
        bench.slower_than_baseline(now, base, 1.0)


def test_check_passes_fails_and_measures_again(tmp_path: Path, fake_suites: list,
                                               capsys: pytest.CaptureFixture) -> None:
    base = tmp_path / "baseline.json"
    fake_suites.append(REPORT_CORE)
    assert bench.run(_args(write_baseline=base)) == 0
    written = json.loads(base.read_text())
    assert written["figures"]["core/4/single"] == 0.15 and written["tolerance"] == 1.5
    assert bench.run(_args(check=base)) == 0
    assert "5 figures within 1.5x of the baseline" in capsys.readouterr().err
    # #4 twice as slow: a busy moment the second measurement clears passes ...
    slow = {**REPORT_CORE, "algorithms": {**REPORT_CORE["algorithms"],
                                          "4": {"single": 75.0}}}
    fake_suites[:] = [slow, REPORT_CORE]
    assert bench.run(_args(check=base)) == 0
    assert "measuring again" in capsys.readouterr().err
    # ... one that stays fails, with the figure named
    fake_suites[:] = [slow]
    assert bench.run(_args(check=base)) == 1
    err = capsys.readouterr().err
    assert "SLOWER core/4/single: 0.0750 of DIS, 2.00x slower than the baseline's 0.1500" in err
    assert bench.run(_args(check=base, tolerance=2.5)) == 0


def test_bad_baselines_and_options_are_clear_errors(tmp_path: Path, fake_suites: list,
                                                    capsys: pytest.CaptureFixture) -> None:
    fake_suites.append(REPORT_CORE)
    bad = tmp_path / "bad.json"
    for text, message in (("{not json", "cannot read bench baseline"),
                          ('{"figures": {"core/1/single": -1}}', "rates > 0"),
                          ('{"figures": {}}', "rates > 0")):
        bad.write_text(text)
        assert bench.run(_args(check=bad)) == 2
        assert message in capsys.readouterr().err
    assert bench.run(_args(check=tmp_path / "missing.json")) == 2
    assert "cannot read bench baseline" in capsys.readouterr().err
    assert bench.run(_args(check=bad, tolerance=0.5)) == 2
    assert "--tolerance must be > 1" in capsys.readouterr().err


def test_the_committed_baseline_is_readable_and_covers_the_checked_suites() -> None:
    path = Path(__file__).resolve().parents[1] / "docs" / "bench" / "baseline.json"
    figures = bench.read_baseline(path)["figures"]
    assert {"core/4/single", "core/4/batch32", "core/1/single",
            "processor/interpolation"} <= set(figures)


def test_stage_lines_name_every_part_and_the_switched_off_ones() -> None:
    report = {"stages_single": {"1": {"photoreceptor": None, "emd": 94197.4, "readout": 9965.1},
                                "4": {"photoreceptor": 73416.0, "mli": 14223.7}}}
    assert bench.stage_lines(report) == [
        "#1 single, frames/s per stage: photoreceptor off | emd 94,197 | readout 9,965",
        "#4 single, frames/s per stage: photoreceptor 73,416 | mli 14,224"]
    assert bench.stage_lines({"fps": {}}) == [] and bench.stage_lines({"error": "x"}) == []

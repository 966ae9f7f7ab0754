"""The bias study (evaluate/bias_study.py, ``ttimpact bias``): a drifting texture of known
speed reads its speed after the matched filters, and read fast by the central difference;
the factor table and the family summary compute what they say."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.evaluate.bias_study import (ESTIMATORS, drift_ratio, factor_rows, ramp_ratio,
                                              smooth_texture, summarize_family)


@pytest.mark.parametrize("sigma", [0.7, 1.5])
@pytest.mark.parametrize("speed", [0.1, 0.3])
def test_a_drifting_texture_of_known_speed_reads_within_5_percent(sigma: float,
                                                                  speed: float) -> None:
    assert drift_ratio(sigma, speed, n_frames=200) == pytest.approx(1.0, abs=0.05)


def test_the_central_difference_reads_a_fine_texture_fast() -> None:
    """The estimator before the matched filters: 14-25 % fast on a texture correlated over
    0.7 px, at 0.1 and 0.3 px per frame."""
    slow = drift_ratio(0.7, 0.1, ESTIMATORS["central"], n_frames=200)
    fast = drift_ratio(0.7, 0.3, ESTIMATORS["central"], n_frames=200)
    assert 1.10 <= slow <= 1.20 and 1.20 <= fast <= 1.32, (slow, fast)
    # without the photoreceptor the same: the bias is the estimator's, not the input's
    raw = drift_ratio(0.7, 0.1, ESTIMATORS["central"], n_frames=200, photoreceptor=False)
    assert raw == pytest.approx(slow, abs=0.03)


def test_the_low_pass_lags_a_rising_speed() -> None:
    # speed = start (1 + t): the 0.2 s low-pass reads about tau / (1 + t) low (t = 1-3 s)
    lag = ramp_ratio(1.0, n_frames=300)
    assert 0.88 <= lag <= 0.95, lag
    from dataclasses import replace
    assert ramp_ratio(1.0, replace(ESTIMATORS["matched+corr"], tau_s=0.0)) > lag + 0.04


def test_the_factor_table_and_bad_input() -> None:
    rows = factor_rows(sigmas=(1.0,), speeds=(0.4,), n_frames=160)
    by = {r["factor"]: r for r in rows}
    assert by["central difference (vs matched)"]["effect"] > 0.05
    assert by["two-frame difference (uncorrected vs corrected)"]["effect"] > 0.05
    assert abs(by["estimator matched+corr"]["with"] - 1.0) < 0.05
    assert math.isnan(by["estimator central"]["effect"])
    t = smooth_texture(2.0)
    assert t.shape == (36, 180) and abs(t.mean()) < 1e-9 and np.abs(t).max() == 1.0
    with pytest.raises(ValueError, match="sigma_px"):
        smooth_texture(0.0)
    with pytest.raises(ValueError, match="speed"):
        drift_ratio(1.0, 0.0)


def test_summarize_family_gives_median_signed_errors_of_the_seconds() -> None:
    rows = [{"tti_s": 2.0, "distance_mm": 450.0, **{f"{s}_{n}": r for s in ("peak", "inside")
                                                   for n, r in (("a", 0.625), ("b", 0.5))}},
            {"tti_s": 4.0, "distance_mm": 900.0, **{f"{s}_{n}": r for s in ("peak", "inside")
                                                   for n, r in (("a", 0.25), ("b", 0.0))}}]
    s = summarize_family(rows, ["a", "b"])
    assert s["recordings"] == 2
    assert s["peak_a"] == pytest.approx(-0.1)            # 1.6 s for 2 s, 4 s for 4 s
    assert s["inside_b"] == math.inf                     # 2 s for 2 s, +inf for 4 s
    assert s["surface_vs_axis"] == pytest.approx(-0.075)  # -45/450, -45/900


def test_the_bias_tool_prints_the_tables_and_refuses_too_few_frames() -> None:
    import argparse

    from ttimpact_ros.tools import bias

    drift = [{"factor": f, "sigma_px": 1.0, "speed_px_per_frame": 0.1, "with": w,
              "without": 1.0, "effect": e}
             for f, w, e in (("central difference (vs matched)", 1.15, 0.12),
                             ("estimator central", 1.15, math.nan))]
    summary = {"recordings": 8, "surface_vs_axis": -0.06, "peak_central": -0.126,
               "peak_matched+corr": -0.017, "inside_central": -0.106,
               "inside_matched+corr": math.inf, "peak_parts": -0.031,
               "inside_parts": -0.042, "peak_default": 0.012, "inside_default": 0.02}
    text = bias.tables({"drift": drift, "families": {"grass": {"summary": summary}}})
    assert "| central difference (vs matched) | +12.0 % |" in text
    assert "| estimator central | +15.0 % |" in text
    assert ("| grass | 8 | -12.6 % | -1.7 % | -3.1 % | +1.2 % | -10.6 % | — | -4.2 % | +2.0 % "
            "| -6.0 % |") in text
    del summary["peak_parts"]           # a report from before the readout's column
    assert "| grass | 8 | -12.6 % | -1.7 % | — |" in bias.tables(
        {"drift": drift, "families": {"grass": {"summary": summary}}})
    parser = argparse.ArgumentParser()
    bias.add_arguments(parser)
    with pytest.raises(SystemExit, match="150"):
        bias.run(parser.parse_args(["--frames", "100"]))


def test_the_bias_tool_records_its_command() -> None:
    import argparse

    from ttimpact_ros.tools import bias

    parser = argparse.ArgumentParser()
    bias.add_arguments(parser)
    args = parser.parse_args(["--families", "grass", "near200", "--full", "--json", "o.json"])
    assert bias.command_line(args) == "ttimpact bias --families grass near200 --full --json o.json"

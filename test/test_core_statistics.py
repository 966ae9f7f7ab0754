"""Tests for ttimpact_ros.core.statistics: G_adj (eq. 20-23), overlap, Spearman (eq. 24-25)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.core.statistics import (D_CAP, distinctiveness, extended_log,
                                          geometric_score, group_by_tti,
                                          mean_confidence_interval, overlap_free,
                                          percentile_overlaps, points_per_decade,
                                          spearman_by_configuration, spearman_summary)

# 21 evenly spaced values: with numpy's linear percentiles P5 = c - 0.9, P50 = c, P95 = c + 0.9
UNIT = np.linspace(-1.0, 1.0, 21)


def _groups(centres, spread: float = 1.0) -> list[np.ndarray]:
    return [c + spread * UNIT for c in centres]


# --------------------------------------------------------------------------------------------
# D_i and G_adj on hand-computed examples
# --------------------------------------------------------------------------------------------
def test_points_per_decade() -> None:
    np.testing.assert_allclose(points_per_decade([1.0, 10.0, 100.0]), [1.0, 1.0])
    assert points_per_decade([1.0, 2.0])[0] == pytest.approx(1 / math.log10(2))


def test_distinctiveness_hand_computed() -> None:
    # eq. 20 with PPD = 1: D_2 = (10 - 6) / (0.9 + 0.9), D_3 = (6 - 5) / 1.8
    d = distinctiveness(_groups([10.0, 6.0, 5.0]), [1.0, 10.0, 100.0])
    np.testing.assert_allclose(d, [4 / 1.8, 1 / 1.8])
    # asymmetric spreads: the denominator uses the shorter TTI's lower half-spread and the
    # longer TTI's upper half-spread
    g = [10.0 + 2.0 * UNIT, 6.0 + 0.5 * UNIT]
    assert distinctiveness(g, [1.0, 2.0])[0] == pytest.approx(
        (1 / math.log10(2)) * 4.0 / (1.8 + 0.45))
    # the order the groups come in does not matter, the TTIs decide
    np.testing.assert_allclose(distinctiveness(_groups([5.0, 10.0, 6.0]), [100.0, 1.0, 10.0]),
                               [4 / 1.8, 1 / 1.8])


def test_geometric_score_hand_computed() -> None:
    s = geometric_score(_groups([10.0, 6.0, 5.0]), [1.0, 10.0, 100.0])
    d = np.array([4 / 1.8, 1 / 1.8])
    y = np.log(d)
    assert s.g_raw == pytest.approx(math.sqrt(d[0] * d[1]))                 # eq. 22
    # G_U/G_L: exp(mean(ln D) +/- t_{0.95, n-1} sd / sqrt(n)), t_{0.95, 1} = 6.313752
    half = 6.313752 * np.std(y, ddof=1) / math.sqrt(2)
    assert s.g_upper == pytest.approx(math.exp(y.mean() + half), rel=1e-6)
    assert s.g_lower == pytest.approx(math.exp(y.mean() - half), rel=1e-6)
    assert s.gadj == pytest.approx(s.g_raw - (s.g_upper - s.g_lower), rel=1e-12)   # eq. 23
    assert s.n_non_positive == 0


def test_consistent_separation_gives_gadj_equal_graw() -> None:
    # equal log spacing (PPD = 10) and equal spacing of medians (9) -> every D_i = 50;
    # no spread in ln D so G_U = G_L and G_adj = G_raw = 50
    s = geometric_score(_groups([40.0, 31.0, 22.0, 13.0]), 10.0 ** np.array([0, .1, .2, .3]))
    np.testing.assert_allclose(s.d, 50.0)
    assert s.g_raw == pytest.approx(50.0) and s.gadj == pytest.approx(50.0)


def test_two_groups_give_nan_gadj() -> None:
    s = geometric_score(_groups([10.0, 6.0]), [1.0, 10.0])
    assert s.g_raw == pytest.approx(4 / 1.8)
    assert math.isnan(s.gadj) and math.isnan(s.g_upper)


# --------------------------------------------------------------------------------------------
# separated > overlapping > inverted, and the rule for D_i <= 0
# --------------------------------------------------------------------------------------------
TTI5 = np.array([1.563, 2.344, 3.125, 4.688, 6.251])


@pytest.fixture
def scenarios(rng: np.random.Generator) -> dict[str, list[np.ndarray]]:
    noise = [rng.normal(0.0, 1.0, 60) for _ in TTI5]
    return {
        "separated": [10.0 * (5 - k) + n for k, n in enumerate(noise)],      # 10 sd apart
        "overlapping": [0.8 * (5 - k) + n for k, n in enumerate(noise)],     # 0.8 sd apart
        "inverted": [0.8 * k + n for k, n in enumerate(noise)],              # rises with TTI
    }


def test_gadj_orders_separated_overlapping_inverted(scenarios) -> None:
    s = {k: geometric_score(g, TTI5) for k, g in scenarios.items()}
    assert s["separated"].gadj > 5.0 and s["separated"].n_non_positive == 0
    assert s["overlapping"].n_non_positive == 0            # ordered medians: D > 0, but small
    assert s["inverted"].n_non_positive == 4
    assert s["separated"].gadj > s["overlapping"].gadj > s["inverted"].gadj
    assert s["separated"].g_raw > s["overlapping"].g_raw > s["inverted"].g_raw
    assert s["inverted"].gadj < 0.0
    assert overlap_free(scenarios["separated"], TTI5)
    assert not overlap_free(scenarios["overlapping"], TTI5)


def test_extended_log_is_ln_above_knee_and_strictly_monotone() -> None:
    x = np.linspace(-5.0, 5.0, 2001)
    f = extended_log(x, knee=0.1)
    assert np.all(np.diff(f) > 0) and np.all(np.isfinite(f))
    above = x >= 0.1
    np.testing.assert_allclose(f[above], np.log(x[above]))
    # continuous and C1 at the knee; a tie (D = 0) maps to ln(knee) - 1
    eps = 1e-7
    assert extended_log(0.1 - eps) == pytest.approx(math.log(0.1), abs=1e-5)
    assert (extended_log(0.1) - extended_log(0.1 - eps)) / eps == pytest.approx(10.0, rel=1e-4)
    assert extended_log(0.0) == pytest.approx(math.log(0.1) - 1.0)
    with pytest.raises(ValueError, match="knee"):
        extended_log(1.0, knee=0.0)


def test_graw_strictly_increases_through_tie_and_inversion() -> None:
    # move the middle group's median from far above the first (inverted) to far below (well
    # separated): G_raw must rise strictly the whole way, through D = 0
    tti = [1.0, 2.0, 4.0]
    shifts = np.linspace(-30.0, 5.0, 141)
    g_raw = []
    for c in shifts:
        g = [20.0 + UNIT, 20.0 - c + UNIT, -40.0 + UNIT]
        s = geometric_score(g, tti)
        g_raw.append(s.g_raw)
    assert np.all(np.diff(g_raw) > 0)
    tie = geometric_score([20.0 + UNIT, 20.0 + UNIT, -40.0 + UNIT], tti)
    assert tie.d[0] == 0.0 and tie.n_non_positive == 1 and math.isfinite(tie.gadj)


def test_zero_spread_groups() -> None:
    g = [np.full(5, 3.0), np.full(5, 2.0), np.full(5, 2.0), np.full(5, 4.0)]
    d = distinctiveness(g, [1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(d, [D_CAP, 0.0, -D_CAP])


def test_input_validation() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        geometric_score([UNIT], [1.0])
    with pytest.raises(ValueError, match="distinct"):
        geometric_score(_groups([2.0, 1.0]), [1.0, 1.0])
    with pytest.raises(ValueError, match="groups but"):
        geometric_score(_groups([2.0, 1.0]), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="empty"):
        distinctiveness([UNIT, np.array([])], [1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        distinctiveness([UNIT, np.array([np.nan])], [1.0, 2.0])


# --------------------------------------------------------------------------------------------
# percentile overlap (section 4.5)
# --------------------------------------------------------------------------------------------
def test_percentile_overlaps() -> None:
    tti = [1.0, 2.0, 3.0]
    # ranges [9.1, 10.9], [7.1, 8.9], [8.1, 9.9]: group 3 overlaps both others
    g = _groups([10.0, 8.0, 9.0])
    assert percentile_overlaps(g, tti) == [(1.0, 3.0), (2.0, 3.0)]
    assert percentile_overlaps(g, tti, consecutive_only=True) == [(2.0, 3.0)]
    # touching closed ranges count as overlapping: [9.1, 10.9] and [7.3, 9.1]
    assert percentile_overlaps([10.0 + UNIT, 8.2 + UNIT], [1.0, 2.0]) == [(1.0, 2.0)]
    assert overlap_free(_groups([10.0, 8.0, 6.0]), tti)
    # wider limits find overlaps the 5-95 range does not
    assert not overlap_free(_groups([10.0, 8.05]), [1.0, 2.0], lower=0.0, upper=100.0)
    with pytest.raises(ValueError, match="lower < upper"):
        percentile_overlaps(g, tti, lower=95, upper=5)


# --------------------------------------------------------------------------------------------
# grouping
# --------------------------------------------------------------------------------------------
def test_group_by_tti() -> None:
    tti = [1.875, 200 / 127.98, 300 / 191.98, 1.875, 400 / 255.96]
    t, g = group_by_tti(tti, [5.0, 1.0, 2.0, 6.0, 3.0])
    assert t.size == 2 and t[0] == pytest.approx(1.563, abs=1e-3) and t[1] == 1.875
    assert sorted(g[0].tolist()) == [1.0, 2.0, 3.0] and sorted(g[1].tolist()) == [5.0, 6.0]
    with pytest.raises(ValueError, match="same length"):
        group_by_tti([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="> 0"):
        group_by_tti([0.0], [1.0])


# --------------------------------------------------------------------------------------------
# Spearman (eq. 24-25)
# --------------------------------------------------------------------------------------------
RANKS = np.arange(1, 13)


def test_spearman_known_answers(rng: np.random.Generator) -> None:
    cfg = [("a",)] * 12 + [("b",)] * 12 + [("c",)] * 12 + [("d",)] * 12
    ranks = np.tile(RANKS, 4)
    resp = np.concatenate([
        np.exp(RANKS / 3.0),                 # rises with intensity: +1 (monotone, not linear)
        -RANKS * 2.0,                        # falls: -1
        np.r_[RANKS[:6], RANKS[6:][::-1]],   # hand value below
        np.full(12, 0.5),                    # constant: undefined
    ])
    rho = spearman_by_configuration(cfg, ranks, resp)
    assert list(rho) == [("a",), ("b",), ("c",), ("d",)]
    assert rho[("a",)] == pytest.approx(1.0) and rho[("b",)] == pytest.approx(-1.0)
    # eq. 24: rs = 1 - 6 sum d^2 / (n (n^2 - 1)) on ranks of [1..6, 12..7]
    yr = np.r_[np.arange(1, 7), np.arange(12, 6, -1)]
    expected = 1 - 6 * np.sum((RANKS - yr) ** 2) / (12 * (144 - 1))
    assert rho[("c",)] == pytest.approx(expected)
    assert math.isnan(rho[("d",)])
    summ = spearman_summary(cfg, ranks, resp)
    vals = np.array([1.0, -1.0, expected])
    assert summ.n_undefined == 1 and summ.summary.n == 3
    assert summ.mean == pytest.approx(vals.mean())
    # 95% t-interval: t_{0.975, 2} = 4.302653
    assert summ.ci95 == pytest.approx(4.302653 * vals.std(ddof=1) / math.sqrt(3), rel=1e-6)


def test_mean_confidence_interval() -> None:
    x = np.array([0.2, 0.4, 0.3, 0.5, 0.1, np.nan])
    ci = mean_confidence_interval(x)
    assert ci.n == 5 and ci.mean == pytest.approx(0.3)
    assert ci.half_width == pytest.approx(2.776445 * np.std(x[:5], ddof=1) / math.sqrt(5),
                                          rel=1e-6)
    assert ci.low == pytest.approx(0.3 - ci.half_width)
    const = mean_confidence_interval([0.998] * 30)
    assert const.mean == pytest.approx(0.998) and const.half_width == 0.0
    assert math.isnan(mean_confidence_interval([1.0]).half_width)
    boot = mean_confidence_interval(np.linspace(-1, 1, 30) ** 3, method="bootstrap")
    assert boot.low < boot.mean < boot.high
    with pytest.raises(ValueError, match="method"):
        mean_confidence_interval(x, method="z")


def test_wilson_interval_against_known_values() -> None:
    from ttimpact_ros.core.statistics import wilson_interval
    # 0 of 50: the upper limit is not 0 (a Wald interval would say [0, 0])
    lo, hi = wilson_interval(0, 50)
    assert lo == 0.0 and math.isclose(hi, 0.0713, abs_tol=5e-4)
    lo, hi = wilson_interval(19, 50)             # tti's 0.38 collisions
    assert math.isclose(lo, 0.259, abs_tol=1e-3) and math.isclose(hi, 0.518, abs_tol=1e-3)
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and math.isclose(lo, 0.9287, abs_tol=5e-4)
    assert wilson_interval(5, 10, confidence=0.99)[0] < wilson_interval(5, 10)[0]
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(3, 2)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, confidence=1.0)


def test_mcnemar_exact_is_the_two_sided_binomial_tail() -> None:
    from ttimpact_ros.core.statistics import mcnemar_exact
    assert mcnemar_exact(0, 0) == 1.0
    assert math.isclose(mcnemar_exact(0, 6), 2.0 / 64.0)
    assert math.isclose(mcnemar_exact(6, 0), mcnemar_exact(0, 6))         # symmetric
    assert math.isclose(mcnemar_exact(2, 8), 2.0 * (1 + 10 + 45) / 1024.0)
    assert mcnemar_exact(5, 5) == 1.0
    with pytest.raises(ValueError, match=">= 0"):
        mcnemar_exact(-1, 2)

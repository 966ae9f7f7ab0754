"""The monotone ceiling of within_25pct (evaluate/closed_loop/ceiling.py): exact against brute
force, the bounds it must respect, and its errors."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ttimpact_ros.evaluate.closed_loop.ceiling import ceiling_counts, monotone_ceiling


def _brute_force(truth: np.ndarray, response: np.ndarray, tol: float = 0.25) -> int:
    """Largest subset of the frames that one non-increasing curve puts within tolerance:
    feasibility of a subset by the greedy rule (in rising response, take the highest value
    the interval and the previous value allow)."""
    order = np.argsort(response, kind="stable")
    t = truth[order]
    best = 0
    for mask in itertools.product((False, True), repeat=t.size):
        upper, ok = math.inf, True
        for keep, ti in zip(mask, t):
            if not keep:
                continue
            value = min(upper, ti * (1 + tol))
            if value < ti * (1 - tol):
                ok = False
                break
            upper = value
        if ok:
            best = max(best, sum(mask))
    return best


def test_equals_brute_force_on_small_random_sets() -> None:
    rng = np.random.default_rng(11)
    for _ in range(25):
        n = 9
        truth = rng.uniform(1.0, 6.0, n)
        response = 1.0 / truth * np.exp(rng.normal(0.0, 0.6, n))
        got, band = ceiling_counts(truth, response, levels=4000)
        assert band == n
        assert got == _brute_force(truth, response)


def test_a_response_that_determines_the_truth_reaches_one() -> None:
    truth = np.linspace(1.0, 6.0, 500)
    assert monotone_ceiling(truth, 0.2 / truth) == 1.0
    # any strictly falling function will do: the curve is free
    assert monotone_ceiling(truth, -np.log(truth) ** 3) == 1.0


def test_hand_computed_orders() -> None:
    truth = np.array([1.0, 2.0, 4.0])
    assert ceiling_counts(truth, np.array([3.0, 2.0, 1.0])) == (3, 3)
    # rising with the truth: one level at most, and no +/-25 % interval holds two of them
    assert ceiling_counts(truth, np.array([1.0, 2.0, 3.0])) == (1, 3)
    # 1.0 and 1.2 fit one level (1.0-1.25 and 0.9-1.5 overlap) even in the wrong order
    assert ceiling_counts(np.array([1.0, 1.2]), np.array([1.0, 2.0])) == (2, 2)


def test_noise_lowers_the_ceiling_towards_a_response_blind_constant() -> None:
    rng = np.random.default_rng(2)
    truth = rng.uniform(1.0, 6.0, 1500)
    clean = 1.0 / truth
    values = [monotone_ceiling(truth, clean * np.exp(rng.normal(0.0, s, truth.size)))
              for s in (0.05, 0.3, 1.0)]
    constant = monotone_ceiling(truth, np.zeros_like(truth))
    assert values[0] > 0.95 and values[0] > values[1] > values[2] >= constant
    # a response rising with the truth is no better than no response at all
    assert monotone_ceiling(truth, truth) == pytest.approx(constant, abs=0.01)
    # one value c holds the truths in [c / 1.25, c / 0.75]: at best c = 4.5 s, 3.6-6 s,
    # 48 % of a uniform 1-6 s band
    assert constant == pytest.approx(2.4 / 5.0, abs=0.04)


def test_band_non_finite_and_counts() -> None:
    truth = np.array([0.5, 1.0, 2.0, 4.0, 8.0, np.inf, 3.0])
    response = np.array([9.0, 3.0, 2.0, 1.0, 0.5, 0.0, np.nan])
    # in the band: 1, 2, 4 (all fit) and 3 (NaN response: a miss)
    assert ceiling_counts(truth, response) == (3, 4)
    assert monotone_ceiling(truth, response) == 0.75
    assert math.isnan(monotone_ceiling(np.array([0.2, np.inf]), np.array([1.0, 0.0])))
    assert ceiling_counts(np.array([2.0]), np.array([np.nan])) == (0, 1)


@pytest.mark.parametrize("kwargs,message", [
    ({"band_s": (0.0, 6.0)}, "band_s"), ({"band_s": (6.0, 1.0)}, "band_s"),
    ({"band_s": (1.0, math.inf)}, "band_s"), ({"tolerance": 0.0}, "tolerance"),
    ({"tolerance": 1.0}, "tolerance"), ({"levels": 1}, "levels"),
])
def test_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ceiling_counts(np.ones(3), np.ones(3), **kwargs)
    with pytest.raises(ValueError, match="differ in length"):
        ceiling_counts(np.ones(3), np.ones(2))

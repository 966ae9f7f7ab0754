"""The drifting-texture property check the tuner can use as a constraint."""
from __future__ import annotations

import math

import pytest

from ttimpact_ros.evaluate.invariance import property_check, violation


def test_property_check_separates_the_plain_emd_from_the_full_algorithm() -> None:
    emd = property_check(1, textures=("gravel",))
    full = property_check(4, textures=("gravel",))
    # 9x the contrast: the plain correlator follows it, the elaborated pipeline does not
    assert emd["contrast_ratio"] > 5.0 and full["contrast_ratio"] < 1.6
    assert full["speed_ratio"] > 3.0 and set(full["contrast_ratios"]) == {"gravel"}
    assert violation(full, 1.6) == 0.0
    assert violation(emd, 1.6) >= math.log(emd["contrast_ratio"] / 1.6) > 1.0


def test_violation_grows_with_the_miss_and_caps_a_missing_signal() -> None:
    ok = {"contrast_ratio": 1.2, "speed_ratio": 5.0}
    assert violation(ok, 1.6) == 0.0
    assert violation({**ok, "contrast_ratio": 3.2}, 1.6) == pytest.approx(math.log(2))
    assert violation({**ok, "speed_ratio": 1.5}, 1.6) == pytest.approx(math.log(2))
    assert violation({**ok, "contrast_ratio": math.inf}, 1.6) == 1e3
    assert violation({**ok, "speed_ratio": 0.0}, 1.6) == 1e3   # not rising with speed
    assert violation({"contrast_ratio": 3.2, "speed_ratio": 0.0}, 1.6) > \
        violation({"contrast_ratio": 1.7, "speed_ratio": 0.0}, 1.6)

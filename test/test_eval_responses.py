"""Tests for ttimpact_ros.core.responses: the section 4.2 response sampling."""
from __future__ import annotations

import numpy as np
import pytest

from ttimpact_ros.core.responses import (background_response, no_motion_response,
                                         sample_responses, segment_response, target_response)


def _trace(n: int = 1000) -> np.ndarray:
    # 0..99 still (0.1), background from 100 (1.0), a target bump peaking at 600 (5.0), then
    # the last 100 frames still again (0.2)
    x = np.full(n, 1.0)
    x[:100] = 0.1
    x[550:651] = 1.0 + 4.0 * (1.0 - np.abs(np.arange(550, 651) - 600) / 50.0)
    x[-100:] = 0.2
    x[-50:] = 0.3
    return x


def test_scalar_trace() -> None:
    x = _trace()
    assert no_motion_response(x) == pytest.approx(0.3)              # last 50 frames
    assert background_response(x) == pytest.approx(1.0)             # frames [200, 300)
    assert target_response(x) == pytest.approx(5.0)
    assert target_response(x, window=(0, 500)) == pytest.approx(1.0)
    s = sample_responses(x)
    assert (s.no_motion, s.background, s.target) == pytest.approx((0.3, 1.0, 5.0))
    assert isinstance(s.target, float)


def test_background_window_is_half_open() -> None:
    x = np.zeros(400)
    x[300] = 1e6                                                    # frame 300 is excluded
    x[200] = 100.0                                                  # frame 200 is included
    assert background_response(x) == pytest.approx(1.0)


def test_batched_traces_match_singles() -> None:
    xs = np.stack([_trace() * k for k in (1.0, 2.0, 3.0)], axis=1)   # (T, B)
    s = sample_responses(xs, xs[100:])
    for k in range(3):
        one = sample_responses(xs[:, k], xs[100:, k])
        assert s.no_motion[k] == pytest.approx(one.no_motion)
        assert s.background[k] == pytest.approx(one.background)
        assert s.target[k] == pytest.approx(one.target)
    assert s.target.shape == (3,)


def test_errors() -> None:
    with pytest.raises(ValueError, match="fewer than the 50"):
        no_motion_response(np.zeros(10))
    with pytest.raises(ValueError, match="needs 300"):
        background_response(np.zeros(299))
    with pytest.raises(ValueError, match="frame axis"):
        target_response(3.0)
    with pytest.raises(ValueError, match="start < stop"):
        target_response(np.zeros(10), window=(5, 5))
    with pytest.raises(ValueError, match="no frames"):
        target_response(np.zeros(0))


def test_segment_response_is_the_section_4_2_sampling_per_segment() -> None:
    """The grid evaluation's per-segment reduction: the same numbers as the whole-recording
    functions when the segments are cut from one trace."""
    x = _trace()
    s = sample_responses(x, x[100:])
    assert segment_response(x, "background", (200, 300)) == s.background
    assert segment_response(x[100:], "target", (0, 900)) == s.target
    assert segment_response(x[-80:], "no_motion", (30, 80)) == s.no_motion
    batch = np.stack([x, 2 * x], axis=1)
    assert segment_response(batch, "target", (100, 1000)).tolist() == [s.target, 2 * s.target]
    with pytest.raises(ValueError, match="unknown segment 'clip'"):
        segment_response(x, "clip", (0, 10))
    with pytest.raises(ValueError, match="needs 300"):
        segment_response(x[:250], "background", (200, 300))

"""Contrast invariance of a parameter set on drifting natural textures: the property the
elaborated pipeline exists for (paper sections 1 and 3.2.4; docs/algorithm.md section 3).

Gadj on the simulated experiment only sees the contrasts that grid contains (one target
texture against its backgrounds), so a tuner maximising it alone can reach a point that
responds to the approaching target but has lost contrast invariance on other scenes. This
check runs the same stimulus as ``test/test_core_pipeline.py``: three scikit-image textures
drifting at 0.25 px/frame past the perpendicular receptive fields at Michelson contrasts
0.05 / 0.15 / 0.45, and reports per texture the ratio of the largest to the smallest steady
response (1 = contrast-invariant; the plain EMD #1 gives about 9 for 9x the contrast).
It takes about 2 s per parameter set, next to minutes for a paper-grid evaluation, so the
tuner can use it as a feasibility constraint (``ttimpact tune --contrast-limit``).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ttimpact_ros.core import Pipeline, ReceptiveField
from ttimpact_ros.core.schema import ParamSet
from ttimpact_ros.core.stimuli import drift, natural_texture

TEXTURES: tuple[str, ...] = ("gravel", "grass", "brick")
CONTRASTS: tuple[float, ...] = (0.05, 0.15, 0.45)
SPEED_PX_PER_FRAME: float = 0.25
#: Speeds (px/frame) and contrast of the speed-discrimination half of the check.
SPEEDS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)
SPEED_CONTRAST: float = 0.15
#: The fastest speed must give at least this times the slowest one's response.
MIN_SPEED_RATIO: float = 3.0
DT_S: float = 0.01


def steady_responses(algorithm: int, params: Mapping[str, Any] | None,
                     streams: Sequence[tuple[str, float, float]], *, n_frames: int = 400,
                     tail: int = 200, dt: float = DT_S) -> np.ndarray:
    """Mean size of the left/right perpendicular receptive fields' response over the last
    ``tail`` of ``n_frames`` frames for each ``(texture, contrast, speed)`` stream; all streams
    run in one batch through one :class:`~ttimpact_ros.core.Pipeline`."""
    if not 0 < tail <= n_frames:
        raise ValueError(f"need 0 < tail <= n_frames, got tail={tail}, n_frames={n_frames}")
    fields = [ReceptiveField("left", 90, 0, 2, 8), ReceptiveField("right", -90, 0, 2, 8)]
    textures = {t: natural_texture(t) for t in {s[0] for s in streams}}
    gens = [drift(textures[t], v, n_frames, contrast=c) for t, c, v in streams]
    pipe = Pipeline(algorithm, ParamSet.for_algorithm(algorithm, params), fields)
    left = np.zeros(len(gens))
    right = np.zeros(len(gens))
    for i in range(n_frames):
        out = pipe.step(np.stack([next(g) for g in gens]), dt)
        if i >= n_frames - tail:
            left += out.receptive_fields["left"]
            right += out.receptive_fields["right"]
    # Each field's steady response by its size: a drift of the whole panorama is a rotation,
    # which the direction-opponent output (mli_output "opponent") reads as approach on one
    # side and as receding (negative) on the other; the magnitude output is positive anyway.
    return (np.abs(left) + np.abs(right)) / (2 * tail)


def _ratio(hi: float, lo: float) -> float:
    return float(hi / lo) if np.isfinite(hi) and np.isfinite(lo) and lo > 0 else math.inf


def property_check(algorithm: int, params: Mapping[str, Any] | None = None, *,
                   textures: Sequence[str] = TEXTURES) -> dict[str, Any]:
    """Contrast invariance and speed discrimination on drifting textures.

    Returns per texture ``contrast_ratios`` (max/min steady response over ``CONTRASTS`` at
    0.25 px/frame; ``inf`` without a positive response) and ``speed_ratios`` (response at
    0.5 over 0.05 px/frame, ``0`` unless the response rises strictly with every speed step of
    ``SPEEDS``), and their worst values ``contrast_ratio`` and ``speed_ratio``.
    """
    streams = [(t, c, SPEED_PX_PER_FRAME) for t in textures for c in CONTRASTS]
    streams += [(t, SPEED_CONTRAST, v) for t in textures for v in SPEEDS]
    r = steady_responses(algorithm, params, streams)
    nc = len(textures) * len(CONTRASTS)
    by_contrast = r[:nc].reshape(len(textures), len(CONTRASTS))
    by_speed = r[nc:].reshape(len(textures), len(SPEEDS))
    contrast = {t: _ratio(row.max(), row.min()) for t, row in zip(textures, by_contrast)}
    speed = {t: (_ratio(row[-1], row[0]) if np.all(np.diff(row) > 0) else 0.0)
             for t, row in zip(textures, by_speed)}
    return {"contrast_ratios": contrast, "speed_ratios": speed,
            "contrast_ratio": max(contrast.values()), "speed_ratio": min(speed.values())}


def violation(check: Mapping[str, Any], contrast_limit: float,
              min_speed_ratio: float = MIN_SPEED_RATIO) -> float:
    """How far a :func:`property_check` result is from ``contrast_ratio <= contrast_limit``
    and ``speed_ratio >= min_speed_ratio`` (0 when both hold; log-ratio units, capped)."""
    def excess(a: float, b: float) -> float:   # ln(a / b) where a > b, else 0
        if a <= b:
            return 0.0
        return 1e3 if not math.isfinite(a) or b <= 0 else math.log(a / b)

    speed = check["speed_ratio"]
    return excess(check["contrast_ratio"], contrast_limit) + \
        (excess(min_speed_ratio, speed) if speed > 0 else 1e3)

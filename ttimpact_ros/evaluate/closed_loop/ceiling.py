"""How good could any calibration of a response be? The monotone ceiling of ``within_25pct``.

A receptive field's seconds are a fixed, decreasing function of its response (eq. 18: the
motion energy, or DIS's flow, falls as the time to impact grows). Whatever curve is fitted,
a frame whose response is shared by frames of very different truths cannot have all of them
within +/-25 %. :func:`monotone_ceiling` measures that limit: the largest share of the frames
with truth in the band (``[1, 6]`` s) that *any* non-increasing function of the response,
chosen with hindsight on those very frames, puts within the tolerance of the truth.

It separates the two ways a field can miss the issue's goal (``within_25pct >= 0.8``):

* the ceiling is high and the shipped curve is below it -- the calibration is at fault (its
  form, its bins, its range cut), and a better fit helps;
* the ceiling itself is low -- the response does not determine the time to impact (it also
  depends on the texture, its contrast and spatial frequencies, or on noise), and no
  calibration can reach the goal: only a different response can.

It is an upper bound: it is fitted on the frames it scores (a curve fitted elsewhere does
worse), ignores false alarms (the curve is free outside the band), and lets a frame whose
response is non-finite count as a miss, as ``within_25pct`` does.

Exact optimum (over a grid of ``levels`` log-spaced output values, finer than the
tolerance): with the frames sorted by response, a non-increasing curve is a non-increasing
sequence of levels, and the best one follows from a dynamic programme over (frame, level)
-- the running best count for each level is the running maximum over the levels at or above
it plus whether the frame is within tolerance at that level. Frames with equal responses
form one step (a curve gives them one value: a constant response scores what the best
single value does). ``O(frames x levels)``.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ["monotone_ceiling", "ceiling_counts"]


def ceiling_counts(truth_s: np.ndarray, response: np.ndarray, *,
                   band_s: Sequence[float] = (1.0, 6.0), tolerance: float = 0.25,
                   levels: int = 400) -> tuple[int, int]:
    """``(best, band)``: the most frames with truth in ``band_s`` that one non-increasing
    function of ``response`` puts within ``tolerance`` of their truth, and how many frames
    have truth in the band. Both ``(N,)``; frames outside the band, or with a non-finite
    truth, only count towards nothing; a non-finite response is always a miss."""
    tr = np.asarray(truth_s, dtype=float).ravel()
    rs = np.asarray(response, dtype=float).ravel()
    if tr.shape != rs.shape:
        raise ValueError(f"truth_s and response differ in length: {tr.size} vs {rs.size}")
    lo, hi = float(band_s[0]), float(band_s[1])
    if not (0.0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"band_s must be 0 < low <= high < inf, got {tuple(band_s)}")
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f"tolerance must be in (0, 1), got {tolerance}")
    if levels < 2:
        raise ValueError(f"levels must be >= 2, got {levels}")
    band = (tr >= lo) & (tr <= hi)
    n_band = int(band.sum())
    use = band & np.isfinite(rs)
    if not use.any():
        return 0, n_band
    t, r = tr[use], rs[use]
    # levels from high to low: a curve falling with the response steps down this list
    grid = np.geomspace(hi * (1.0 + tolerance), lo * (1.0 - tolerance), levels)
    order = np.argsort(r, kind="stable")
    t, r = t[order], r[order]
    # frames with equal responses get the same value: one step of the programme per group
    starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
    ends = np.r_[starts[1:], r.size]
    best = np.zeros(levels, dtype=np.int64)
    for a, b in zip(starts, ends):
        group = t[a:b, None]
        inside = (np.abs(grid[None, :] - group) <= tolerance * group).sum(axis=0)
        # best count ending at level l = max over levels at or above l (grid index <= l)
        best = np.maximum.accumulate(best) + inside
    return int(best.max()), n_band


def monotone_ceiling(truth_s: np.ndarray, response: np.ndarray, *,
                     band_s: Sequence[float] = (1.0, 6.0), tolerance: float = 0.25,
                     levels: int = 400) -> float:
    """The ceiling share (module docstring): :func:`ceiling_counts` ``best / band``, NaN when
    no frame has its truth in the band."""
    best, n = ceiling_counts(truth_s, response, band_s=band_s, tolerance=tolerance,
                             levels=levels)
    return best / n if n else math.nan

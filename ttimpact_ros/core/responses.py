"""Response sampling from per-frame receptive-field traces (paper section 4.2, Fig. 7).

Each recording gives three numbers:

* **no motion**: the mean of the last 50 frames of the *full* recording (which ends with 1 s
  standing still). The end is used, not the start, because the adaptive stages give
  "spurious initialisation outputs" for the first frames.
* **background**: the mean of frames 200-300 -- taken here as the half-open index range
  ``[200, 300)`` (100 frames, 1 s at 100 fps) of the full recording, i.e. 1-2 s after the
  platform starts moving (frames 0-99 stand still), well before the target enters the
  receptive field. Pass another trace or window to :func:`background_response` to change this.
* **target**: the peak of the *clipped* recording (the one that gives every configuration the
  same adaptation time before the target enters), optionally within a frame window.

Traces may be ``(T,)`` or batched ``(T, ...)`` (frames on axis 0, e.g. ``(T, B)`` for a batch of
recordings processed together); results then have the trailing shape. Pure numpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "BACKGROUND_WINDOW", "NO_MOTION_FRAMES", "SEGMENTS", "ResponseSample",
    "background_response", "no_motion_response", "sample_responses", "segment_response",
    "target_response",
]

#: Frames averaged at the end of the full recording for the no-motion response.
NO_MOTION_FRAMES: int = 50
#: Half-open frame range of the background response.
BACKGROUND_WINDOW: tuple[int, int] = (200, 300)
#: The three responses of a recording, in the order the paper lists them.
SEGMENTS: tuple[str, ...] = ("background", "target", "no_motion")


def _trace(x: ArrayLike, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        raise ValueError(f"{what} must have a frame axis (shape (T,) or (T, ...)), got a scalar")
    return a


def _result(a: np.ndarray) -> Any:
    return float(a) if a.ndim == 0 else a


def no_motion_response(full_trace: ArrayLike, *, n_last: int = NO_MOTION_FRAMES) -> Any:
    """Mean of the last ``n_last`` frames of the full recording (section 4.2).

    Parameters
    ----------
    full_trace : array_like, shape (T,) or (T, ...)
        Receptive-field response per frame of the full recording.
    n_last : int
        Frames at the end to average (50 in the paper).

    Returns
    -------
    float or ndarray, shape (...)
    """
    a = _trace(full_trace, "full_trace")
    if n_last < 1:
        raise ValueError(f"n_last must be >= 1, got {n_last}")
    if a.shape[0] < n_last:
        raise ValueError(f"the full recording has {a.shape[0]} frames, fewer than the "
                         f"{n_last} needed for the no-motion response")
    return _result(a[-n_last:].mean(axis=0))


def _in_window(a: np.ndarray, window: tuple[int, int], what: str, recording: str
               ) -> np.ndarray:
    """Frames ``[window[0], window[1])`` of ``a``; ``ValueError`` if the window is empty or
    the trace is too short (a shorter window would silently mix in other parts)."""
    start, stop = int(window[0]), int(window[1])
    if not 0 <= start < stop:
        raise ValueError(f"{what} window must satisfy 0 <= start < stop, got {window}")
    if a.shape[0] < stop:
        raise ValueError(f"the {recording} has {a.shape[0]} frames; the {what} window "
                         f"needs {stop}")
    return a[start:stop]


def background_response(trace: ArrayLike, *, window: tuple[int, int] = BACKGROUND_WINDOW
                        ) -> Any:
    """Mean over frames ``[window[0], window[1])`` (section 4.2: frames 200 to 300).

    Raises ``ValueError`` if the trace does not reach ``window[1]`` frames: a shorter window
    would silently mix in other parts of the recording.
    """
    a = _trace(trace, "trace")
    return _result(_in_window(a, window, "background", "recording").mean(axis=0))


def target_response(clipped_trace: ArrayLike, *, window: tuple[int, int] | None = None) -> Any:
    """Peak response of the clipped recording (section 4.2), optionally within a half-open
    frame ``window``. NaNs propagate (a NaN frame means the trace is not trustworthy)."""
    a = _trace(clipped_trace, "clipped_trace")
    if window is not None:
        a = _in_window(a, window, "target", "clipped recording")
    if a.shape[0] == 0:
        raise ValueError("the clipped recording has no frames")
    return _result(a.max(axis=0))


@dataclass(frozen=True)
class ResponseSample:
    """The three responses of one recording (or arrays for a batch), section 4.2."""

    no_motion: Any
    background: Any
    target: Any


def sample_responses(full_trace: ArrayLike, clipped_trace: ArrayLike | None = None, *,
                     n_last: int = NO_MOTION_FRAMES,
                     background_window: tuple[int, int] = BACKGROUND_WINDOW,
                     target_window: tuple[int, int] | None = None) -> ResponseSample:
    """No-motion, background and target responses of one recording (or a batch).

    ``clipped_trace`` defaults to ``full_trace`` (then pass ``target_window`` to restrict the
    peak search to the clipped part).
    """
    clipped = full_trace if clipped_trace is None else clipped_trace
    return ResponseSample(
        no_motion=no_motion_response(full_trace, n_last=n_last),
        background=background_response(full_trace, window=background_window),
        target=target_response(clipped, window=target_window),
    )


def segment_response(trace: ArrayLike, segment: str, window: tuple[int, int]) -> Any:
    """The response of one segment from a trace of that segment's frames and its half-open
    ``window``: the peak for ``"target"``, the mean for ``"background"`` and ``"no_motion"``
    (the window then holds the recording's last :data:`NO_MOTION_FRAMES` frames). This is
    what the grid evaluation (:mod:`ttimpact_ros.evaluate.fitness`) computes per recording."""
    if segment == "target":
        return target_response(trace, window=window)
    if segment not in SEGMENTS:
        raise ValueError(f"unknown segment {segment!r} (one of {', '.join(SEGMENTS)})")
    a = _trace(trace, "trace")
    return _result(_in_window(a, window, segment.replace("_", "-"), "segment").mean(axis=0))

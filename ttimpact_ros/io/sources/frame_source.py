"""The frame-source interface: :class:`FrameSource` (the base every kind implements) and
:class:`SourceInfo` (what a source holds)."""
from __future__ import annotations

import abc
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Iterator

import numpy as np

from ttimpact_ros.core.intensity import ENCODING_DTYPES, intensity_scale


@dataclass(frozen=True)
class SourceInfo:
    """What a frame source holds.

    Attributes
    ----------
    kind : str
        One of :data:`ttimpact_ros.io.sources.KINDS`.
    path : str
        Path or spec it was opened from.
    width, height : int
        Frame size (pixels).
    encoding : str
        ``mono8``, ``mono16`` or ``32FC1`` (the ROS names).
    bit_depth : int
        Significant bits (12 for the project's sensor in mono16; 32 for float).
    fps : float or None
        Nominal frame rate (Hz); for bags and raw dumps an estimate or the given value.
    frames : int or None
        Frames the source yields when known in advance (video: the container's count).
    duration_s : float or None
        Time span covered (s): ``(frames - 1) / fps`` or the stamps' span.
    topic : str or None
        Image topic read (bags).
    topics : dict or None
        Bags: every topic with ``type`` and ``count``.
    warnings : tuple of str
        Recoverable problems found while opening (interrupted recording, skipped frames...).
    recorded_encoding : str or None
        Bags: the recorded encoding when the frames are its luminance (a colour, YUV or
        Bayer topic, converted as the processor converts it); None when the frames are the
        recorded ones.
    """

    kind: str
    path: str
    width: int
    height: int
    encoding: str
    bit_depth: int
    fps: float | None
    frames: int | None
    duration_s: float | None
    topic: str | None = None
    topics: dict[str, dict[str, Any]] | None = None
    warnings: tuple[str, ...] = field(default=())
    recorded_encoding: str | None = None

    @property
    def dtype(self) -> np.dtype:
        return ENCODING_DTYPES[self.encoding]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (``ttimpact info --json``); bag-only keys dropped elsewhere."""
        d = asdict(self)
        d["warnings"] = list(self.warnings)
        if self.kind != "bag":
            d.pop("topic")
            d.pop("topics")
        if self.recorded_encoding is None:
            d.pop("recorded_encoding")
        return d


def with_warnings(info: SourceInfo, *more: str) -> SourceInfo:
    """A copy of ``info`` with extra warnings appended."""
    return replace(info, warnings=tuple(info.warnings) + tuple(more))


class FrameSource(abc.ABC):
    """Base class of frame sources.

    Subclasses implement :meth:`_iter` (yield ``(timestamp_s, frame)``) and set
    ``self._info`` in ``__init__``, whose first argument is the path or spec and whose
    options are keyword-only (the kind's entry in
    :data:`ttimpact_ros.io.sources.SOURCE_KINDS` lists them). Problems met while iterating
    that are skipped rather than raised (a bag message in another encoding, a frame whose
    stamp goes backwards) are appended to :attr:`skipped` as one-line reports.

    Sources are context managers; iterating twice restarts from the first frame.
    """

    _info: SourceInfo

    def __init__(self) -> None:
        self.skipped: list[str] = []

    @property
    def info(self) -> SourceInfo:
        return self._info

    # Convenience accessors, so `src.width` etc. read naturally.
    @property
    def kind(self) -> str:
        return self._info.kind

    @property
    def width(self) -> int:
        return self._info.width

    @property
    def height(self) -> int:
        return self._info.height

    @property
    def encoding(self) -> str:
        return self._info.encoding

    @property
    def bit_depth(self) -> int:
        return self._info.bit_depth

    @property
    def fps(self) -> float | None:
        return self._info.fps

    @property
    def frames(self) -> int | None:
        return self._info.frames

    @property
    def scale(self) -> float:
        """Native value -> [0, 1] intensity factor (see
        :func:`ttimpact_ros.core.intensity.intensity_scale`)."""
        return intensity_scale(self._info.encoding, self._info.bit_depth)

    @abc.abstractmethod
    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        ...

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        """Yield ``(timestamp_s, frame)``; timestamps never decrease (backward ones are
        skipped and reported in :attr:`skipped`)."""
        last = -math.inf
        for t, frame in self._iter():
            if not math.isfinite(t) or t < last:
                self.skipped.append(f"frame at {t!r} s skipped: timestamp goes backwards "
                                    f"(previous {last:.6f} s)" if math.isfinite(t) else
                                    "frame skipped: non-finite timestamp")
                continue
            last = t
            yield t, frame

    def close(self) -> None:
        """Release files (idempotent)."""

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        i = self._info
        return (f"<{type(self).__name__} {i.path!r} {i.width}x{i.height} {i.encoding} "
                f"frames={i.frames} fps={i.fps}>")

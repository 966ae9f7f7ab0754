"""ttimpact recordings (``kind='binary'``, ``.ttrec``) as a frame source; the format itself
is :mod:`ttimpact_ros.io.recording`."""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np

from ttimpact_ros.io.recording import RecordingReader
from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo


class RecordingSource(FrameSource):
    """A ttimpact recording (``kind='binary'``).

    Parameters
    ----------
    path : str or Path
    strict : bool
        Raise :class:`~ttimpact_ros.io.recording.RecordingError` on recoverable problems
        (interrupted writer, truncation, backward stamps) instead of reporting them in
        ``info.warnings``.
    """

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__()
        self.reader = RecordingReader(path, strict=strict)
        h = self.reader.header
        n = self.reader.frames_valid
        ts = self.reader.timestamps
        good = ts[np.isfinite(ts)]
        span = float(good.max() - good.min()) if good.size > 1 else 0.0
        self._info = SourceInfo(
            kind="binary", path=str(path), width=h.width, height=h.height,
            encoding=h.pixel_format, bit_depth=h.bit_depth, fps=h.fps, frames=n,
            duration_s=span if n > 1 else 0.0, warnings=tuple(self.reader.warnings))

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        return iter(self.reader)

    def close(self) -> None:
        self.reader.close()

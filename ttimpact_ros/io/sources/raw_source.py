"""Headerless raw dumps (``kind='raw'``): back-to-back frames of a size given by the user."""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from ttimpact_ros.core.intensity import default_bit_depth, intensity_scale
from ttimpact_ros.io.image_codec import DTYPE_ENCODINGS
from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo

#: ``dtype`` option (lower case) -> numpy dtype code of the file's pixels.
RAW_DTYPES: dict[str, str] = {
    "uint8": "u1", "u1": "u1", "mono8": "u1",
    "uint16": "<u2", "<u2": "<u2", "u2": "<u2", "mono16": "<u2", "uint16le": "<u2",
    ">u2": ">u2", "uint16be": ">u2",
    "float32": "<f4", "<f4": "<f4", "f4": "<f4", "32fc1": "<f4", "float32le": "<f4",
    ">f4": ">f4", "float32be": ">f4"}


class RawSource(FrameSource):
    """A headerless raw dump: back-to-back frames of ``width x height`` pixels.

    Parameters
    ----------
    path : str or Path
    width, height : int
        Frame size (pixels); required -- a headerless file cannot say.
    dtype : str
        ``uint16`` (little-endian, default), ``uint16be``, ``uint8``, ``float32``,
        ``float32be`` (or numpy codes ``<u2``, ``>u2``, ``u1``, ``<f4``, ``>f4``).
    fps : float
        Frame rate used to make timestamps ``i / fps`` (s).
    bit_depth : int, optional
        Significant bits (default 12 for 16-bit, 8 for 8-bit).
    offset : int
        Bytes to skip at the start of the file.

    A trailing partial frame is ignored and reported in ``info.warnings``.
    """

    def __init__(self, path: str | Path, *, width: int | None = None,
                 height: int | None = None, dtype: str = "uint16", fps: float = 100.0,
                 bit_depth: int | None = None, offset: int = 0) -> None:
        super().__init__()
        if width is None or height is None:
            raise ValueError(f"{path}: a headerless raw dump needs width and height "
                             f"(e.g. --width 1936 --height 1216)")
        width, height, offset = int(width), int(height), int(offset)
        if not (1 <= width <= 1 << 16 and 1 <= height <= 1 << 16):
            raise ValueError(f"{path}: impossible raw frame size {width} x {height}")
        code = RAW_DTYPES.get(str(dtype).lower())
        if code is None:
            raise ValueError(f"{path}: raw dtype {dtype!r} is not one of "
                             f"uint8, uint16, uint16be, float32, float32be")
        if not (math.isfinite(float(fps)) and float(fps) > 0):
            raise ValueError(f"{path}: fps {fps!r} must be > 0")
        if offset < 0:
            raise ValueError(f"{path}: offset {offset} must be >= 0")
        self._wire = np.dtype(code)
        self._native = self._wire.newbyteorder("=")
        encoding = DTYPE_ENCODINGS[self._native]
        if bit_depth is None:
            bit_depth = default_bit_depth(self._native)
        intensity_scale(self._native, bit_depth)        # validates bit_depth
        size = os.path.getsize(path)
        frame_bytes = width * height * self._wire.itemsize
        if size < offset:
            raise ValueError(f"{path}: file ({size} bytes) is shorter than offset {offset}")
        n = (size - offset) // frame_bytes
        rest = (size - offset) - n * frame_bytes
        warnings: list[str] = []
        if rest:
            warnings.append(f"{path}: {rest} trailing bytes (a partial {width} x {height} "
                            f"{dtype} frame) ignored")
        if n == 0:
            raise ValueError(f"{path}: holds no complete {width} x {height} {dtype} frame "
                             f"({size - offset} bytes, one frame is {frame_bytes})")
        self.path = Path(path)
        self._mm = np.memmap(path, dtype=self._wire, mode="r", offset=offset,
                             shape=(n, height, width))
        self._fps = float(fps)
        self._info = SourceInfo(
            kind="raw", path=str(path), width=width, height=height, encoding=encoding,
            bit_depth=int(bit_depth), fps=float(fps), frames=int(n),
            duration_s=(n - 1) / float(fps), warnings=tuple(warnings))

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        mm = self._mm
        if mm is None:
            raise ValueError(f"{self.path}: source is closed")
        for i in range(mm.shape[0]):
            f = mm[i]
            yield i / self._fps, (f if self._wire == self._native else f.astype(self._native))

    def close(self) -> None:
        # Dropping the reference unmaps the file once no yielded frame view is alive.
        self._mm = None

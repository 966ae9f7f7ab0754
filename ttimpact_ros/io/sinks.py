"""Frame sinks, the counterpart of the sources: write ``(timestamp_s, frame)`` streams to a
ttimpact recording, a headerless raw dump or a rosbag2 bag (``ttimpact convert`` uses them).
"""
from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ttimpact_ros.io.bag import BagWriter, bag_path_and_storage
from ttimpact_ros.io.image_codec import DTYPE_ENCODINGS
from ttimpact_ros.io.recording import RecordingWriter
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID, IMAGE_TOPIC, absolute

SINK_KINDS: tuple[str, ...] = ("binary", "raw", "bag")
DEFAULT_IMAGE_TOPIC = absolute(IMAGE_TOPIC)


def sink_kind_of(path: str | Path) -> str:
    """``.ttrec`` -> binary, ``.raw``/``.bin`` -> raw, anything else a bag (``.mcap`` and
    ``.db3`` choose the storage)."""
    ext = Path(path).suffix.lower()
    if ext == ".ttrec":
        return "binary"
    if ext in (".raw", ".bin"):
        return "raw"
    return "bag"


class FrameSink:
    """Write frames of one size and dtype to ``path`` (which must not exist).

    Parameters
    ----------
    path : str or Path
    kind : {"binary", "raw", "bag"}, optional
        Default from the extension (:func:`sink_kind_of`).
    width, height : int
        Frame size.
    encoding : {"mono8", "mono16", "32FC1"}
        Pixel encoding of the frames written.
    bit_depth : int
        Significant bits (recordings store it).
    fps : float
        Nominal rate (recordings store it).
    topic : str
        Bags: image topic.
    storage : {"sqlite3", "mcap"}, optional
        Bags: storage plugin.
    frame_id : str
        Bags: ``header.frame_id``.
    """

    def __init__(self, path: str | Path, *, width: int, height: int, encoding: str,
                 bit_depth: int, fps: float | None, kind: str | None = None,
                 topic: str = DEFAULT_IMAGE_TOPIC, storage: str | None = None,
                 frame_id: str = DEFAULT_FRAME_ID) -> None:
        self.kind = kind or sink_kind_of(path)
        if self.kind not in SINK_KINDS:
            raise ValueError(f"cannot write kind {self.kind!r} (one of {', '.join(SINK_KINDS)})")
        self.path = Path(path)
        self.encoding = encoding
        self._shape = (int(height), int(width))
        self._topic = topic
        self._frame_id = frame_id
        self.frames = 0
        self._impl: Any
        if self.kind == "bag":
            target, _ = bag_path_and_storage(path, storage)
            if target.exists():
                raise FileExistsError(f"{target}: exists already; not overwriting")
            self._impl = BagWriter(path, storage=storage)
            self.path = self._impl.path
        else:
            if self.path.exists():
                raise FileExistsError(f"{self.path}: exists already; not overwriting")
            if self.kind == "binary":
                self._impl = RecordingWriter(self.path, width, height, pixel_format=encoding,
                                             bit_depth=bit_depth, fps=fps or 100.0)
            else:
                self._impl = open(self.path, "wb")

    def write(self, timestamp_s: float, frame: np.ndarray) -> None:
        if frame.shape != self._shape:
            raise ValueError(f"frame shape {frame.shape} changed from {self._shape}")
        enc = DTYPE_ENCODINGS.get(frame.dtype.newbyteorder("="))
        if enc != self.encoding:
            raise ValueError(f"frame dtype {frame.dtype} is not {self.encoding}")
        if self.kind == "bag":
            self._impl.write_image(self._topic, timestamp_s, frame, encoding=self.encoding,
                                   frame_id=self._frame_id)
        elif self.kind == "binary":
            self._impl.write(frame, timestamp_s)
        else:
            le = np.ascontiguousarray(frame, dtype=frame.dtype.newbyteorder("<"))
            self._impl.write(memoryview(le).cast("B"))
        self.frames += 1

    def close(self) -> None:
        impl, self._impl = getattr(self, "_impl", None), None
        if impl is not None:
            impl.close()

    def discard(self) -> None:
        """Close and delete what this sink created (after a failed conversion)."""
        try:
            self.close()
        finally:
            if self.path.is_dir():
                shutil.rmtree(self.path, ignore_errors=True)
            elif self.path.exists():
                self.path.unlink()

    def __enter__(self) -> "FrameSink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

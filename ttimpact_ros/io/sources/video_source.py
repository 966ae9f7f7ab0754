"""Video files (``kind='video'``) read with OpenCV, as mono8 frames."""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo


class VideoSource(FrameSource):
    """A video file read with OpenCV, converted to mono8 (``cv2.COLOR_BGR2GRAY``).

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        Frame rate for the timestamps ``i / fps`` (default: the container's timestamps).

    Timestamps come from the container (``CAP_PROP_POS_MSEC``) when it has them, otherwise
    ``i / fps``. ``frames`` is the container's count (may be approximate for some codecs).
    """

    def __init__(self, path: str | Path, *, fps: float | None = None) -> None:
        super().__init__()
        self.path = str(path)
        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such video file")
        cap = cv2.VideoCapture(self.path)
        if not cap.isOpened():
            raise ValueError(f"{path}: OpenCV cannot open this video")
        ok, first = cap.read()
        if not ok or first is None:
            cap.release()
            raise ValueError(f"{path}: video holds no decodable frame")
        c_fps = cap.get(cv2.CAP_PROP_FPS)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        self._fps_given = fps
        rate = float(fps) if fps else (float(c_fps) if c_fps and c_fps > 0 else None)
        h, w = first.shape[:2]
        enc = "mono16" if first.dtype == np.uint16 else "mono8"
        self._info = SourceInfo(
            kind="video", path=self.path, width=int(w), height=int(h), encoding=enc,
            bit_depth=16 if enc == "mono16" else 8, fps=rate, frames=n if n > 0 else None,
            duration_s=((n - 1) / rate) if (rate and n > 0) else None,
            warnings=() if rate else (f"{path}: no frame rate in the container; "
                                      f"timestamps from the decoder",))

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        cap = cv2.VideoCapture(self.path)
        try:
            i = 0
            while True:
                ok, img = cap.read()
                if not ok or img is None:
                    break
                if img.ndim == 3:
                    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if img.shape[2] == 3
                                       else cv2.COLOR_BGRA2GRAY)
                if self._fps_given:
                    t = i / float(self._fps_given)
                else:
                    ms = cap.get(cv2.CAP_PROP_POS_MSEC)
                    rate = self._info.fps
                    t = ms / 1e3 if ms or i == 0 else (i / rate if rate else float(i))
                yield t, np.ascontiguousarray(img)
                i += 1
        finally:
            cap.release()

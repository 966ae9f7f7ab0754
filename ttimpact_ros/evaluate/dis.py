"""Conventional-vision reference: OpenCV's DIS optical flow (Kroeger et al. 2016) in the
same receptive field, sampled like the bio-inspired algorithms.

Each segment's frames (the same working images the pipeline sees, converted to 8 bits as
``round(255 * x)``) are passed pairwise to ``cv2.DISOpticalFlow`` (preset ``medium`` by
default); the response of a frame is the mean flow magnitude (pixels per frame) over the
receptive field's window, 0 for a segment's first frame. No temporal filtering, no
adaptation: the reference shows what a standard dense-flow method gives on the same
recordings.

:class:`DisFlow` is the same computation one frame at a time, for closed-loop runs
(:mod:`.closed_loop.runs`): ``DisFlow().step(frame, scale=...)`` gives the frame's
flow-magnitude map, whose receptive-field mean is the response ``dis_stream`` reports for
that frame.

That per-frame, magnitude-of-flow reference is noise-bound at 100 Hz: standing still its
99th percentile in a ring field (0.05-0.17 px/frame) lies above the flow of an approach
(0.03-0.09 px/frame), so its calibration is degenerate (docs/accuracy.md). A conventional
engineer would not run DIS that way, so :class:`DisSettings` describes the reference a
closed-loop calibration is fitted for, and the calibration file records it
(``metadata.dis_flow``; :func:`dis_settings_of`):

* ``gap_frames`` -- flow from the frame ``gap_frames`` back (divided by the gap: still
  px/frame). Measured on a calibration drive (posts, the first calibration seed, 250 mm/s):
  a gap of 10 frames (0.1 s) lowers the no-motion 99th percentile of ``left`` from 0.070 to
  0.006 px/frame while an approach reads 0.04 (correlation of the flow with log L / v from
  -0.21 to -0.58).
* ``flow_projection`` -- how a pixel's flow vector becomes its response: ``magnitude``
  (noise has a positive mean) or ``signed``: the horizontal flow along the direction forward
  translation moves each column (towards the tail, on both sides), whose noise has zero
  mean -- the projection #5 uses for the EMD.
* ``wrap`` -- pad the panorama circularly before DIS, so a field across the image's seam
  (``right``, at azimuth -90 deg) is not at an image border.
"""
from __future__ import annotations

from collections import deque
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Iterator, Mapping

import cv2
import numpy as np

from ttimpact_ros.core.interpolation import translation_sign
from .frames import SCALE_12BIT, SEGMENTS

if TYPE_CHECKING:  # pragma: no cover
    from .fitness import GridEvaluation

__all__ = ["DIS_FLOW_PROJECTIONS", "DIS_PRESETS", "DisFlow", "DisSettings", "dis_settings_of",
           "dis_stream", "dis_traces", "single_cv2_thread", "translation_sign"]

DIS_PRESETS: tuple[str, ...] = ("ultrafast", "fast", "medium")
DIS_FLOW_PROJECTIONS: tuple[str, ...] = ("magnitude", "signed")
#: Columns of circular padding with ``wrap``: DIS's coarsest pyramid level of a 36-row image
#: spans a few pixels, its patches 8-12; 16 columns keep the seam out of every patch.
WRAP_COLS = 16


@dataclass(frozen=True)
class DisSettings:
    """How the DIS reference's per-pixel response is computed (module docstring).

    The defaults are the original per-frame magnitude, which ``config/calibration_dis.yaml``
    (fitted on the paper grid) maps.
    """

    preset: str = "medium"
    gap_frames: int = 1
    flow_projection: str = "magnitude"
    wrap: bool = False

    def __post_init__(self) -> None:
        if self.preset not in DIS_PRESETS:
            raise ValueError(f"DIS preset {self.preset!r} is not one of {', '.join(DIS_PRESETS)}")
        if not (isinstance(self.gap_frames, (int, np.integer)) and 1 <= self.gap_frames <= 100):
            raise ValueError(f"DIS gap_frames must be an integer in [1, 100], got "
                             f"{self.gap_frames!r}")
        if self.flow_projection not in DIS_FLOW_PROJECTIONS:
            raise ValueError(f"DIS flow_projection {self.flow_projection!r} is not one of "
                             f"{', '.join(DIS_FLOW_PROJECTIONS)}")
        if not isinstance(self.wrap, (bool, np.bool_)):
            raise ValueError(f"DIS wrap must be true or false, got {self.wrap!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], what: str) -> "DisSettings":
        """Settings from a mapping of their fields (a file's, options); a key that is not a
        field is an error naming ``what``, not a silently different reference."""
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"unknown {what} {unknown}; known: "
                             f"{', '.join(cls.__dataclass_fields__)}")
        return cls(**dict(values))

    def to_dict(self) -> dict[str, Any]:
        return {k: (bool(v) if k == "wrap" else v) for k, v in asdict(self).items()}

    def describe(self) -> str:
        return (f"DIS {self.preset}, flow over {self.gap_frames} frame"
                f"{'s' if self.gap_frames != 1 else ''}, {self.flow_projection}"
                f"{', wrapped' if self.wrap else ''}")


def dis_settings_of(metadata: Mapping[str, Any] | None) -> DisSettings:
    """The settings a DIS calibration file was fitted for: its ``metadata.dis_flow``, or
    (a file without it, such as the paper-grid fit) the original per-frame magnitude with
    the file's ``preset``. An unknown key is an error, not a silently different reference."""
    meta = dict(metadata or {})
    block = meta.get("dis_flow")
    if block is None:
        return DisSettings(preset=str(meta.get("preset", "medium")))
    if not isinstance(block, Mapping):
        raise ValueError(f"metadata.dis_flow must be a mapping, got {block!r}")
    return DisSettings.from_mapping(block, "key(s) in metadata.dis_flow")


@contextmanager
def single_cv2_thread() -> Iterator[None]:
    """OpenCV on one thread inside the block (DIS is then deterministic, and lean on shared
    CPUs); the caller's thread count is restored after it."""
    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(old)


def _make(preset: str) -> Any:
    try:
        code = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
                "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}[preset]
    except KeyError:
        raise ValueError(f"DIS preset {preset!r} is not one of {', '.join(DIS_PRESETS)}"
                         ) from None
    return cv2.DISOpticalFlow_create(code)


def dis_stream(frames: np.ndarray, windows: list[tuple[slice, np.ndarray]], *,
               scale: float, preset: str = "medium") -> np.ndarray:
    """Mean DIS flow magnitude per frame in each window, ``(T, len(windows))``.

    ``frames`` are native values, ``scale`` maps them to [0, 1].
    """
    dis = _make(preset)
    T = frames.shape[0]
    out = np.zeros((T, len(windows)))
    prev = None
    for t in range(T):
        cur = np.clip(np.rint(np.asarray(frames[t], np.float32) * (255.0 * scale)), 0,
                      255).astype(np.uint8)
        if prev is not None:
            flow = dis.calc(prev, cur, None)
            mag = np.hypot(flow[..., 0], flow[..., 1])
            for j, (rows, cols) in enumerate(windows):
                out[t, j] = float(mag[rows][:, cols].mean())
        prev = cur
    return out


def dis_traces(ev: "GridEvaluation", options: Mapping[str, Any] | None = None
               ) -> dict[tuple[int, str], np.ndarray]:
    """DIS traces per (plan index, segment) of a grid evaluation. ``options``: the
    :class:`DisSettings` fields (``preset``, ``gap_frames``, ``flow_projection``, ``wrap``); the
    defaults give :func:`dis_stream`'s per-frame magnitude, exactly (tested)."""
    settings = DisSettings.from_mapping(options or {}, "DIS option(s)")
    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out = {}
        for i, _p in enumerate(ev.plans):
            for s in SEGMENTS:
                fr = ev.frames(i, s)
                wins = [rf.window(fr.shape[1], fr.shape[2]) for rf in ev.receptive_fields]
                flow = DisFlow(settings)     # each segment from its own first frame
                tr = np.zeros((fr.shape[0], len(wins)))
                for t in range(fr.shape[0]):
                    m = flow.step(fr[t], scale=float(SCALE_12BIT))
                    for j, (rows, cols) in enumerate(wins):
                        tr[t, j] = float(m[rows][:, cols].mean())
                out[(i, s)] = tr
        return out
    finally:
        cv2.setNumThreads(old)


class DisFlow:
    """Streaming DIS flow response: one frame in, its per-pixel response map out.

    Each frame is converted to 8 bits exactly as :func:`dis_stream` does
    (``round(255 * scale * frame)``, clipped) and compared with the one ``gap_frames`` back
    (fewer at the start: the oldest kept, the response divided by the frames actually
    between); the first frame after construction or :meth:`reset` has no predecessor and
    gives a zero map (the 0 response ``dis_stream`` reports for a segment's first frame).
    With the default settings the map is ``dis_stream``'s flow magnitude.

    Parameters
    ----------
    preset : str or DisSettings
        One of :data:`DIS_PRESETS`, or the complete settings.
    """

    def __init__(self, preset: "str | DisSettings" = "medium") -> None:
        self.settings = preset if isinstance(preset, DisSettings) else DisSettings(preset)
        self.preset = self.settings.preset
        self._dis = _make(self.preset)
        # (8-bit frame, cumulative camera shift in columns at that frame)
        self._buf: deque[tuple[np.ndarray, float]] = deque(maxlen=self.settings.gap_frames + 1)
        self._shift = 0.0
        self._sign: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous frames (the next one gives a zero map)."""
        self._buf.clear()
        self._shift = 0.0

    def step(self, frame: np.ndarray, *, scale: float, shift_cols: float = 0.0) -> np.ndarray:
        """Response (pixels per frame, float32, the frame's shape) from the frame
        ``gap_frames`` back to ``frame`` (native values; ``scale`` maps them to [0, 1]).

        ``shift_cols``: for a panorama (columns = azimuth), the columns the camera's own yaw
        moved the image by since the previous frame (+ = towards larger columns, a left turn:
        :func:`~ttimpact_ros.core.derotation.yaw_columns` of the yaw change). Their sum over
        the gap is subtracted from the horizontal flow before its projection: the rotation
        compensation the pipeline's ``yaw_rad`` gives the EMD, for a flow method (exact for a
        camera whose axis is vertical: a yaw moves every pixel by the same number of
        columns)."""
        cur = np.clip(np.rint(np.asarray(frame, np.float32) * (255.0 * scale)), 0,
                      255).astype(np.uint8)
        st = self.settings
        n_cols = cur.shape[1]
        w = min(WRAP_COLS, n_cols) if st.wrap else 0
        if w:                                  # kept padded: each frame is padded once
            cur = np.pad(cur, ((0, 0), (w, w)), mode="wrap")
        if self._buf and self._buf[-1][0].shape != cur.shape:
            self.reset()
        self._shift += float(shift_cols)
        self._buf.append((cur, self._shift))
        if len(self._buf) < 2:
            return np.zeros((cur.shape[0], n_cols), np.float32)
        prev, prev_shift = self._buf[0]
        gap = len(self._buf) - 1
        flow = self._dis.calc(prev, cur, None)
        if w:
            flow = flow[:, w:w + n_cols]
        u = flow[..., 0]
        moved = self._shift - prev_shift
        if moved:
            u = u - np.float32(moved)
        if st.flow_projection == "signed":
            if self._sign is None or self._sign.size != n_cols:
                self._sign = translation_sign(n_cols)
            out = u * self._sign
        else:
            out = np.hypot(u, flow[..., 1])
        if gap != 1:
            out = out * np.float32(1.0 / gap)
        return out.astype(np.float32, copy=False)

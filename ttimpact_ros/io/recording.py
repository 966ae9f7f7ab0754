"""The ttimpact raw recording format (``.ttrec``), version 1 -- spec: docs/recording_format.md.

Layout (all little-endian)::

    header (64 bytes)
      0  8s   magic        b"TTIMPREC"
      8  u16  version      1
     10  u16  header_size  64 (bytes before the first record; readers skip unknown extra)
     12  u32  width        pixels
     16  u32  height       pixels
     20  u16  bit_depth    significant bits per pixel (1..16 for integer formats, 32 float)
     22  u16  pixel_format 1 = mono16 (uint16), 2 = mono8 (uint8), 3 = 32FC1 (float32)
     24  f64  fps          nominal frame rate (Hz), > 0
     32  u64  frame_count  complete records; 0xFFFF_FFFF_FFFF_FFFF while recording
     40  u32  flags        0 (reserved)
     44  20s  reserved     zeros
    record i, at header_size + i * (16 + frame_bytes)
      0  f64  timestamp    seconds (sensor time, e.g. since the epoch); non-decreasing
      8  u64  sequence     frame number as counted by the writer
     16  ...  pixels       height rows x width pixels, no padding

The writer flushes every record and writes ``frame_count`` only when closed, so a recording
that was interrupted (crash, ``kill -9``, full disk) still opens: the reader then counts the
complete records from the file size and reports the partial one it ignores.

:func:`write_simulation` renders a :class:`ttimpact_ros.sim.Simulation` into a recording (the
simulator itself writes no files: sim is below io).
"""
from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np

from ttimpact_ros.core.intensity import default_bit_depth

if TYPE_CHECKING:     # the annotation only: importing the simulator costs ~0.5 s
    from ttimpact_ros.sim.simulation import Simulation

MAGIC: bytes = b"TTIMPREC"
VERSION: int = 1
HEADER_SIZE: int = 64
RECORD_HEADER_SIZE: int = 16
#: ``frame_count`` of a recording that was never finalised.
COUNT_UNFINALISED: int = 0xFFFF_FFFF_FFFF_FFFF
#: Largest accepted frame (bytes): anything larger is a corrupt header, not a camera.
MAX_FRAME_BYTES: int = 1 << 31
MAX_SIDE: int = 1 << 16

_HEADER = struct.Struct("<8sHHIIHHdQI20s")
assert _HEADER.size == HEADER_SIZE
_RECORD = struct.Struct("<dQ")

#: pixel_format code -> (name, numpy little-endian dtype)
PIXEL_FORMATS: dict[int, tuple[str, np.dtype]] = {
    1: ("mono16", np.dtype("<u2")),
    2: ("mono8", np.dtype("u1")),
    3: ("32FC1", np.dtype("<f4")),
}
_FORMAT_CODES = {name: code for code, (name, _) in PIXEL_FORMATS.items()}


class RecordingError(ValueError):
    """A recording file is not readable as what it claims to be (one-line message)."""


@dataclass(frozen=True)
class RecordingHeader:
    """Parsed header of a recording (validated)."""

    version: int
    header_size: int
    width: int
    height: int
    bit_depth: int
    pixel_format: str
    fps: float
    frame_count: int | None      #: None when the recording was not finalised
    flags: int = 0

    @property
    def dtype(self) -> np.dtype:
        return PIXEL_FORMATS[_FORMAT_CODES[self.pixel_format]][1]

    @property
    def frame_bytes(self) -> int:
        return self.width * self.height * self.dtype.itemsize

    @property
    def record_bytes(self) -> int:
        return RECORD_HEADER_SIZE + self.frame_bytes

    def pack(self) -> bytes:
        count = COUNT_UNFINALISED if self.frame_count is None else self.frame_count
        return _HEADER.pack(MAGIC, self.version, self.header_size, self.width, self.height,
                            self.bit_depth, _FORMAT_CODES[self.pixel_format], self.fps, count,
                            self.flags, b"\0" * 20)


def parse_header(data: bytes, *, source: str = "recording") -> RecordingHeader:
    """Parse and validate a recording header.

    Parameters
    ----------
    data : bytes
        At least the first 64 bytes of the file.
    source : str
        Named in error messages (usually the path).

    Raises
    ------
    RecordingError
        Anything wrong: short file, bad magic, unsupported version, impossible sizes,
        unknown pixel format, bit depth exceeding the container, non-positive fps.
    """
    if len(data) < HEADER_SIZE:
        if len(data) >= len(MAGIC) and data[:len(MAGIC)] != MAGIC:
            raise RecordingError(f"{source}: not a ttimpact recording (bad magic "
                                 f"{bytes(data[:8])!r})")
        raise RecordingError(f"{source}: file too short for a recording header "
                             f"({len(data)} of {HEADER_SIZE} bytes)")
    (magic, version, header_size, width, height, bit_depth, fmt, fps, count, flags,
     _reserved) = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise RecordingError(f"{source}: not a ttimpact recording (bad magic {magic!r}, "
                             f"expected {MAGIC!r})")
    if version != VERSION:
        raise RecordingError(f"{source}: recording format version {version} is not "
                             f"supported (this reader knows version {VERSION})")
    if header_size < HEADER_SIZE or header_size % 8:
        raise RecordingError(f"{source}: impossible header_size {header_size} (must be a "
                             f"multiple of 8, >= {HEADER_SIZE})")
    if fmt not in PIXEL_FORMATS:
        raise RecordingError(f"{source}: unknown pixel_format code {fmt} (known: "
                             + ", ".join(f"{c} = {n}" for c, (n, _) in PIXEL_FORMATS.items())
                             + ")")
    name, dtype = PIXEL_FORMATS[fmt]
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise RecordingError(f"{source}: impossible frame size {width} x {height} "
                             f"(each side must be 1..{MAX_SIDE})")
    if width * height * dtype.itemsize > MAX_FRAME_BYTES:
        raise RecordingError(f"{source}: impossible frame size {width} x {height} "
                             f"({width * height * dtype.itemsize} bytes per frame)")
    if dtype.kind == "f":
        if bit_depth != 32:
            raise RecordingError(f"{source}: bit_depth {bit_depth} is impossible for {name} "
                                 f"(must be 32)")
    elif not 1 <= bit_depth <= dtype.itemsize * 8:
        raise RecordingError(f"{source}: bit_depth {bit_depth} does not fit {name} "
                             f"(1..{dtype.itemsize * 8})")
    if not (math.isfinite(fps) and 0.0 < fps <= 1e6):
        raise RecordingError(f"{source}: impossible nominal fps {fps!r} (must be in (0, 1e6])")
    if flags != 0:
        raise RecordingError(f"{source}: unknown header flags 0x{flags:x} (version 1 "
                             f"defines none)")
    return RecordingHeader(version, header_size, width, height, bit_depth, name, fps,
                           None if count == COUNT_UNFINALISED else count, flags)


class RecordingWriter:
    """Append frames to a new recording; :meth:`close` finalises the frame count.

    Parameters
    ----------
    path : str or Path
        Output file (created or truncated).
    width, height : int
        Frame size (pixels).
    pixel_format : {"mono16", "mono8", "32FC1"}
        Container of the pixels (mono16: uint16 little-endian).
    bit_depth : int, optional
        Significant bits (default 12 for mono16 -- the paper's sensor --, 8 for mono8, 32
        for 32FC1).
    fps : float
        Nominal frame rate (Hz).
    flush_every : int
        Flush the file every this many frames (default 1: a killed writer loses at most the
        frame it was writing).

    Notes
    -----
    Frames must match the size and the format's dtype exactly (no silent conversion), and
    timestamps must not decrease; both raise ``ValueError``.
    """

    def __init__(self, path: str | Path, width: int, height: int, *,
                 pixel_format: str = "mono16", bit_depth: int | None = None,
                 fps: float = 100.0, flush_every: int = 1) -> None:
        if pixel_format not in _FORMAT_CODES:
            raise ValueError(f"pixel_format {pixel_format!r} is not one of "
                             f"{', '.join(_FORMAT_CODES)}")
        if bit_depth is None:
            bit_depth = default_bit_depth(pixel_format)
        header = RecordingHeader(VERSION, HEADER_SIZE, int(width), int(height), int(bit_depth),
                                 pixel_format, float(fps), None)
        parse_header(header.pack(), source=str(path))      # the same validation as reading
        self.header = header
        self.path = Path(path)
        self._dtype = header.dtype
        self._flush_every = max(1, int(flush_every))
        self._f = open(self.path, "wb")
        self._f.write(header.pack())
        self._f.flush()
        self._count = 0
        self._last_t = -math.inf

    def write(self, frame: np.ndarray, timestamp_s: float) -> None:
        """Append one frame with its timestamp (seconds)."""
        if self._f is None:
            raise ValueError(f"{self.path}: recording is closed")
        h, w = self.header.height, self.header.width
        if frame.shape != (h, w):
            raise ValueError(f"frame shape {frame.shape} does not match the recording's "
                             f"{(h, w)}")
        if frame.dtype.newbyteorder("=") != self._dtype.newbyteorder("="):
            raise ValueError(f"frame dtype {frame.dtype} does not match pixel format "
                             f"{self.header.pixel_format} ({self._dtype})")
        t = float(timestamp_s)
        if not math.isfinite(t):
            raise ValueError(f"timestamp {timestamp_s!r} is not finite")
        if t < self._last_t:
            raise ValueError(f"timestamp {t} goes backwards (previous {self._last_t})")
        data = np.ascontiguousarray(frame, dtype=self._dtype)
        self._f.write(_RECORD.pack(t, self._count))
        self._f.write(memoryview(data).cast("B"))
        self._count += 1
        self._last_t = t
        if self._count % self._flush_every == 0:
            self._f.flush()

    def close(self) -> None:
        """Finalise the frame count and close (idempotent)."""
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            f.flush()
            f.seek(32)
            f.write(struct.pack("<Q", self._count))
            f.flush()
        finally:
            f.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


class RecordingReader:
    """Memory-mapped reader of a recording.

    Opening validates the header, derives the number of complete records from the file size
    and checks the timestamps. What is wrong but recoverable is reported in :attr:`warnings`
    (and, with ``strict=True``, raised as :class:`RecordingError`):

    - not finalised (interrupted writer): the complete records are read, a trailing partial
      record is ignored;
    - finalised count larger than the file holds (truncated copy): the complete records are
      read;
    - timestamps that go backwards or are not finite: those frames are skipped by
      :meth:`__iter__` (random access with :meth:`frame` still returns them).

    Raises
    ------
    RecordingError
        Unreadable header (bad magic, version, impossible sizes) or, with ``strict``, any of
        the above.
    OSError
        The file cannot be opened.
    """

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        self.path = Path(path)
        src = str(self.path)
        with open(self.path, "rb") as f:
            head = f.read(HEADER_SIZE)
            self.header = hdr = parse_header(head, source=src)
            size = os.fstat(f.fileno()).st_size
        self.warnings: list[str] = []
        if size < hdr.header_size:
            raise RecordingError(f"{src}: file ends inside its {hdr.header_size}-byte header")
        avail = (size - hdr.header_size) // hdr.record_bytes
        partial = (size - hdr.header_size) - avail * hdr.record_bytes
        if hdr.frame_count is None:
            n = avail
            msg = f"{src}: recording was not finalised (interrupted writer); {n} complete frames"
            if partial:
                msg += f", a partial frame of {partial} bytes ignored"
            self.warnings.append(msg)
        elif hdr.frame_count > avail:
            n = avail
            self.warnings.append(f"{src}: truncated: header says {hdr.frame_count} frames, "
                                 f"the file holds {avail} complete frames"
                                 + (f" and {partial} bytes of a partial one" if partial else ""))
        else:
            n = hdr.frame_count
            if avail > n or partial:
                self.warnings.append(f"{src}: {size - hdr.header_size - n * hdr.record_bytes}"
                                     f" bytes after the last of {n} frames ignored")
        self._n = n
        rec = np.dtype([("t", "<f8"), ("seq", "<u8"),
                        ("pix", hdr.dtype, (hdr.height, hdr.width))])
        assert rec.itemsize == hdr.record_bytes
        if n > 0:
            self._mm = np.memmap(self.path, dtype=rec, mode="r", offset=hdr.header_size,
                                 shape=(n,))
            self._pix = self._mm["pix"]
            ts = np.array(self._mm["t"], dtype=float)
        else:
            self._mm = None
            self._pix = None
            ts = np.zeros(0)
        self.timestamps = ts
        # Frames to skip when iterating: non-finite stamps and stamps before the running
        # maximum (a clock that jumped back), so the stream the pipeline sees is monotonic.
        finite = np.isfinite(ts)
        running = np.maximum.accumulate(np.where(finite, ts, -np.inf)) if n else ts
        back = np.zeros(n, bool)
        if n > 1:
            back[1:] = finite[1:] & (ts[1:] < running[:-1])
        self._skip = ~finite | back
        if np.any(~finite):
            idx = np.flatnonzero(~finite)
            self.warnings.append(f"{src}: {idx.size} frame(s) with non-finite timestamps "
                                 f"skipped (first at frame {idx[0]})")
        if np.any(back):
            idx = np.flatnonzero(back)
            self.warnings.append(f"{src}: timestamps go backwards at {idx.size} frame(s) "
                                 f"(first at frame {idx[0]}: {ts[idx[0]]:.6f} s after "
                                 f"{running[idx[0] - 1]:.6f} s); those frames are skipped")
        if strict and self.warnings:
            raise RecordingError(self.warnings[0])

    def __len__(self) -> int:
        return self._n

    @property
    def frames_valid(self) -> int:
        """Frames that :meth:`__iter__` yields (complete, monotonic timestamps)."""
        return int(self._n - np.count_nonzero(self._skip))

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as a read-only view of the mapped file (native dtype)."""
        if not -self._n <= i < self._n or self._mm is None:
            raise IndexError(f"frame {i} out of range ({self._n} frames)")
        return self._pix[i]

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        """Yield ``(timestamp_s, frame)`` for every complete frame with a valid stamp."""
        for i in range(self._n):
            if not self._skip[i]:
                yield float(self.timestamps[i]), self.frame(i)

    def close(self) -> None:
        """Drop the mapping. The file is unmapped once no frame view handed out is alive;
        closing the mmap explicitly would leave such views dangling (a segfault on use)."""
        self._mm = None
        self._pix = None

    def __enter__(self) -> "RecordingReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_recording(path: str | Path) -> bool:
    """True when the file starts with the recording magic."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def write_simulation(simulation: "Simulation", path: str | Path, *, start: int = 0,
                     stop: int | None = None, progress: Callable[[int], object] | None = None
                     ) -> int:
    """Render frames ``start..stop-1`` of a simulation into a recording file (``.ttrec``).

    Frames keep their own timestamps (a clipped recording keeps its original times); the
    header takes the sensor's bit depth and the recording's timestamp rate
    (``simulation.recording_fps``). ``progress(1)`` is called per written frame.

    Parameters
    ----------
    simulation : ttimpact_ros.sim.Simulation
        Anything with ``shape``, ``sensor.bit_depth``, ``recording_fps`` and
        ``frames(start, stop)`` yielding objects with ``raw`` (uint16) and ``t_s``.
    path : str or Path
        Output file (created or truncated).
    start, stop : int
        Half-open frame range (default: the whole recording).
    progress : callable, optional
        Called with 1 after each frame.

    Returns
    -------
    int
        Frames written.
    """
    h, w = simulation.shape
    n = 0
    # Flush in blocks of 256: a simulated recording can simply be rendered again, so the
    # per-frame flush that protects a camera's recording would only cost time here.
    with RecordingWriter(path, w, h, pixel_format="mono16",
                         bit_depth=int(simulation.sensor.bit_depth),
                         fps=simulation.recording_fps, flush_every=256) as rec:
        for f in simulation.frames(start, stop):
            rec.write(f.raw, f.t_s)
            n += 1
            if progress is not None:
                progress(1)
    return n

"""The simulator as a frame source (``kind='sim'``).

Wraps the simulator's streaming renderer (:class:`ttimpact_ros.sim.Simulation`, frames
rendered on demand, uint16 12-bit values -- the camera's native format):

- ``open_source("sim")`` / ``open_source("sim:rail", distance_mm=400, background="orange")``:
  one recording of the paper's rail experiment (:class:`ttimpact_ros.sim.RailRecording`;
  ``entry=i`` takes Table 3's i-th distance-velocity combination instead). ``raw=False``
  (default) renders the 36 x 180 working image directly; ``raw=True`` full 1936 x 1216
  annular frames through the lens (:class:`~ttimpact_ros.sim.AnnularCamera`, about a second
  per frame) to exercise the optics path.
- ``SimSource(simulation=sim.Simulation(...))``: any simulation.
- ``SimSource(stream=iterable)``: any stream of ``(timestamp_s, frame)``.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Iterator

import numpy as np

from ttimpact_ros.core.intensity import default_bit_depth
from ttimpact_ros.io.image_codec import DTYPE_ENCODINGS
from ttimpact_ros.io.sources.frame_source import FrameSource, SourceInfo

SCENARIOS: tuple[str, ...] = ("rail",)


class SimSource(FrameSource):
    """Simulated frames.

    Parameters
    ----------
    spec : str
        ``""`` or ``"rail"`` (the built-in scenario); ignored with ``simulation``/``stream``.
    simulation : ttimpact_ros.sim.Simulation, optional
        A streaming simulation to wrap.
    stream : iterable of (float, ndarray), optional
        Frames to wrap; the first frame fixes size and encoding. ``fps`` and ``frames``
        describe it (``frames`` may be None).
    background : str or float
        Rail: Table 2 background by name (``"orange"``) or relative intensity 0..1.
    distance_mm, velocity_mm_s : float
        Rail: distance L of the rail from the target's axis (mm) and rail speed (mm/s).
    entry : int, optional
        Rail: index into Table 3 (``ttimpact_ros.sim.TABLE3``), replacing distance, speed and
        decimation.
    decimated : bool
        Rail: the paper's playback decimation (every other frame).
    duration_s : float, optional
        Stop after this long (default: the whole recording).
    raw : bool
        Rail: full annular raw frames through the lens instead of the working image.
    noise : bool
        Rail: sensor noise (False: expected values, still quantised).
    seed : int
        Rail: base seed.
    fps : float, optional
        Stream: its frame rate (Hz); rail: the camera's (default the dataset's 100.027).
    frames : int, optional
        Stream: its length when known.
    bit_depth : int, optional
        Stream: significant bits (default 12 for uint16, 8 for uint8).
    """

    def __init__(self, spec: str = "", *, simulation: Any = None,
                 stream: Iterable[tuple[float, np.ndarray]] | None = None,
                 background: str | float = "middle grey", distance_mm: float = 400.0,
                 velocity_mm_s: float = 42.66, entry: int | None = None,
                 decimated: bool = False, duration_s: float | None = None, raw: bool = False,
                 noise: bool = True, seed: int = 0, fps: float | None = None,
                 frames: int | None = None, bit_depth: int | None = None, **_ignored: Any
                 ) -> None:
        super().__init__()
        if fps is not None and not (math.isfinite(float(fps)) and float(fps) > 0):
            raise ValueError(f"sim: fps {fps!r} must be > 0")
        self._stream: Iterator[tuple[float, np.ndarray]] | None = None
        self._sim: Any = None
        if stream is not None:
            self._fps = float(fps or 100.0)
            self._wrap(stream, frames, bit_depth)
            return
        name = "stream"
        if simulation is None:
            name = spec or "rail"
            if name not in SCENARIOS:
                raise ValueError(f"sim: unknown scenario {name!r} (known: "
                                 f"{', '.join(SCENARIOS)})")
            # lazy: start-up time (the renderer pulls in SciPy and numba, ~0.5 s; only sim needs it)
            from ttimpact_ros import sim

            kw: dict[str, Any] = {"seed": int(seed)}
            if fps is not None:
                kw["fps"] = float(fps)
            bg = sim.background_by_name(str(background))
            if entry is not None:
                if not -len(sim.TABLE3) <= int(entry) < len(sim.TABLE3):
                    raise ValueError(f"sim: entry {entry} is not a Table 3 row "
                                     f"(0..{len(sim.TABLE3) - 1})")
                rec = sim.RailRecording.from_entry(sim.TABLE3[int(entry)], bg, **kw)
            else:
                rec = sim.RailRecording(float(distance_mm), float(velocity_mm_s), bg,
                                        bool(decimated), **kw)
            camera = sim.AnnularCamera() if raw else None
            simulation = rec.simulation(camera=camera, noise=bool(noise))
            name = f"rail:{rec.name}"
        self._sim = simulation
        rate = float(getattr(simulation, "recording_fps", None) or simulation.fps)
        n = len(simulation)
        if duration_s is not None:
            if not float(duration_s) >= 0:
                raise ValueError(f"sim: duration_s {duration_s!r} must be >= 0")
            n = min(n, int(math.floor(float(duration_s) * rate + 1e-9)) + 1)
        self._n = n
        h, w = simulation.shape
        self._info = SourceInfo(
            kind="sim", path=f"sim:{name}", width=int(w), height=int(h), encoding="mono16",
            bit_depth=int(simulation.sensor.bit_depth), fps=rate, frames=int(n),
            duration_s=max(0, n - 1) / rate)

    def _wrap(self, stream: Iterable[tuple[float, np.ndarray]], frames: int | None,
              bit_depth: int | None) -> None:
        it = iter(stream)
        try:
            first = next(it)
        except StopIteration:
            raise ValueError("sim: the stream holds no frames") from None
        t0, f0 = first
        enc = DTYPE_ENCODINGS.get(np.asarray(f0).dtype.newbyteorder("="))
        if enc is None or np.ndim(f0) != 2:
            raise ValueError(f"sim: stream frames must be 2-D uint8/uint16/float32, got "
                             f"{np.asarray(f0).dtype} {np.shape(f0)}")
        bits = bit_depth or default_bit_depth(enc)

        def chained() -> Iterator[tuple[float, np.ndarray]]:
            yield float(t0), f0
            for t, f in it:
                yield float(t), f

        self._stream = chained()
        h, w = np.shape(f0)
        frames = int(frames) if frames is not None else None
        self._info = SourceInfo(
            kind="sim", path="sim:stream", width=int(w), height=int(h), encoding=enc,
            bit_depth=int(bits), fps=self._fps, frames=frames,
            duration_s=((frames - 1) / self._fps) if frames else None)

    def _iter(self) -> Iterator[tuple[float, np.ndarray]]:
        if self._sim is not None:
            for f in self._sim.frames(0, self._n):
                yield float(f.t_s), f.raw
            return
        stream, self._stream = self._stream, None
        if stream is None:
            raise ValueError("sim: a wrapped stream can be iterated only once")
        yield from stream

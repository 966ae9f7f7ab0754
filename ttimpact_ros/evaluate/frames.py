"""Which frames an evaluation needs, and where they come from (rendered once, cached on disk).

The paper samples three responses per recording (section 4.2, :mod:`ttimpact_ros.core.responses`):

============  ===============================================  ==============================
response      paper                                            segment processed here
============  ===============================================  ==============================
background    mean of frames 200-300 of the *full* recording   frames ``[0, 300)``, from a
                                                               cold start at frame 0: exact
target        peak of the *clipped* recording                  the clip ``[clip_start,
                                                               clip_stop)`` from a cold start
                                                               at the clip's first frame:
                                                               exact (the paper's clipped
                                                               recording); the peak is taken
                                                               from the frame the target
                                                               enters the receptive field to
                                                               ``lag_s`` after it leaves
no motion     mean of the last 50 frames of the full           the last ``50 + warmup_s * fps``
              recording                                        frames, from a cold start:
                                                               an approximation (below)
============  ===============================================  ==============================

**No-motion warm-up.** Processing a whole recording (up to 12,200 frames at 21.33 mm/s) only
to read its last 50 frames would dominate the cost, so the no-motion segment starts
``warmup_s`` (default :data:`NO_MOTION_WARMUP_S` = 5 s) before those 50 frames, from fresh
filter states. Every stage is a first-order (or adaptive first-order) filter, so the error
decays as ``exp(-warmup_s / tau)``: with the schema's default time constants (the slowest,
``pr_adapt_tau_s`` = 0.5 s and ``ma_cutoff_hz`` = 0.5 Hz, i.e. tau = 0.32 s) 5 s is ten
time constants: on the quick grid the segmented no-motion responses of algorithms #1-#4
differ from whole-recording processing by at most 3e-6 (relative). A parameter set with a
time constant above ~1.5 s makes it a coarser approximation (raise ``warmup_s``;
``warmup_s=inf`` processes the whole recording). The
segment reaches back into the last part of the run, so the filters see the motion stop,
as they do in the full recording.

**Frames.** Grid recordings (:mod:`ttimpact_ros.sim.experiment`) are rendered by the
simulator; the union of a recording's segments is rendered once and each segment stored as
a ``uint16`` ``.npy`` file (12-bit values, as the camera delivers them) under the cache
directory, keyed by the recording's parameters (``repr`` of the :class:`RailRecording`,
which includes the seed) *and a digest of the simulator's source code*, so a change to the
renderer can never serve stale frames. Recordings of a ``ttimpact simulate`` manifest are
read from their ``.ttrec`` files (memory-mapped; nothing is cached).

Frames are converted to the pipeline's [0, 1] floats exactly as the processor node does
(``uint16 * float32(1 / 4095)``), so a calibration fitted here applies to the live node.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import cv2
import numpy as np

import ttimpact_ros.sim as sim_pkg
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.responses import BACKGROUND_WINDOW, NO_MOTION_FRAMES, SEGMENTS
from ttimpact_ros.io.recording import RecordingReader

__all__ = [
    "CACHE_ENV", "NO_MOTION_WARMUP_S", "SEGMENTS", "TARGET_LAG_S", "FrameStore",
    "RecordingPlan", "default_cache_dir", "plans_from_manifest", "plans_from_recordings",
    "sim_digest",
]

#: Seconds of frames processed before the last 50 (no-motion) frames (module docstring).
NO_MOTION_WARMUP_S: float = 5.0
#: The target peak is searched until this long after the target leaves the receptive field
#: (the adaptive stages delay the response; the paper reports peaks up to ~25-30 frames
#: apart between backgrounds, section 4.6).
TARGET_LAG_S: float = 0.3
#: Environment variable naming the default cache directory.
CACHE_ENV = "TTIMPACT_CACHE"
#: Native value -> [0, 1] for the simulator's 12-bit frames: the one scaling rule
#: (:func:`ttimpact_ros.core.intensity.intensity_scale`, as float32, as the processor node).
SCALE_12BIT = np.float32(intensity_scale(np.uint16, 12))


def default_cache_dir() -> Path:
    """``$TTIMPACT_CACHE``, else ``~/.cache/ttimpact`` (frames go in its ``frames/``)."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "ttimpact"


_SIM_DIGEST: str | None = None


def sim_digest() -> str:
    """SHA-256 (16 hex digits) of the simulator's source files: part of every cache key."""
    global _SIM_DIGEST
    if _SIM_DIGEST is None:
        h = hashlib.sha256()
        for p in sorted(Path(sim_pkg.__file__).parent.glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
        _SIM_DIGEST = h.hexdigest()[:16]
    return _SIM_DIGEST


@dataclass(frozen=True)
class RecordingPlan:
    """One recording of an evaluation: ground truth, and the frame segments to process.

    Attributes
    ----------
    name, background, intensity, rank, distance_mm, velocity_mm_s, decimated, tti_s :
        From the recording's metadata (``rank``: Table 2 order, black = 1).
    fps : float
        Playback rate; the pipeline runs with ``dt = 1 / fps``.
    n_frames : int
        Frames of the full recording.
    segments : dict
        Segment name (:data:`SEGMENTS`) -> half-open frame range ``(start, stop)`` of the
        full recording, processed from a cold start.
    windows : dict
        Segment name -> half-open range *within the segment* that is sampled (mean for
        background and no motion, peak for the target).
    key : str
        Cache key (empty for manifest recordings).
    recording : RailRecording or None
        The simulator recording (grid plans).
    file : str or None
        The ``.ttrec`` file (manifest plans).
    """

    name: str
    background: str
    intensity: float
    rank: int | None
    distance_mm: float
    velocity_mm_s: float
    decimated: bool
    tti_s: float
    fps: float
    n_frames: int
    segments: dict[str, tuple[int, int]]
    windows: dict[str, tuple[int, int]]
    key: str = ""
    recording: Any = field(default=None, compare=False, repr=False)
    file: str | None = None

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def configuration(self) -> tuple[float, float, bool]:
        """The experimental configuration (one Table 3 cell): distance, velocity, decimated."""
        return (round(self.distance_mm, 3), round(self.velocity_mm_s, 3), bool(self.decimated))

    @property
    def frames_needed(self) -> int:
        return sum(b - a for a, b in _merge(self.segments.values()))

    @classmethod
    def from_metadata(cls, meta: Mapping[str, Any], *, warmup_s: float = NO_MOTION_WARMUP_S,
                      lag_s: float = TARGET_LAG_S, key: str = "", recording: Any = None,
                      file: str | None = None) -> "RecordingPlan":
        """Plan from a manifest entry / :meth:`RailRecording.metadata` (full recording)."""
        name = str(meta.get("name", file or "recording"))
        if not (warmup_s >= 0):
            raise ValueError(f"warmup_s must be >= 0, got {warmup_s!r}")
        if not (lag_s >= 0) or not math.isfinite(lag_s):
            raise ValueError(f"lag_s must be a finite number >= 0, got {lag_s!r}")
        n = int(meta["frames"])
        if int(meta.get("frame_offset", 0) or 0) != 0 or meta.get("full_frames", n) != n:
            raise ValueError(f"{name}: the evaluation needs full recordings (background and "
                             f"no-motion responses); this one holds frames "
                             f"{meta.get('frame_offset', 0)}..+{n} of {meta.get('full_frames')}"
                             " (render without --clip/--frames)")
        clip = meta.get("clip")
        bg = meta.get("background_frames") or list(BACKGROUND_WINDOW)
        nm = meta.get("no_motion_frames") or [n - NO_MOTION_FRAMES, n]
        if clip is None:
            raise ValueError(f"{name}: metadata has no 'clip'")
        fps = float(meta["fps"])
        c0, c1 = int(clip[0]), int(clip[1])
        entry, exit_ = int(meta["entry_frame"]), int(meta["exit_frame"])
        t0 = entry - c0
        t1 = min(c1, exit_ + int(round(lag_s * fps))) - c0
        if not (0 <= t0 < t1 <= c1 - c0):
            raise ValueError(f"{name}: the target window [{entry}, {t1 + c0}) does not lie "
                             f"inside the clip [{c0}, {c1})")
        b0, b1 = int(bg[0]), int(bg[1])
        if b1 > n:
            raise ValueError(f"{name}: {n} frames, fewer than the background window needs "
                             f"({b1})")
        m0 = int(nm[0])
        w = n if math.isinf(warmup_s) else int(round(warmup_s * fps))
        s0 = max(0, m0 - w)
        segments = {"background": (0, b1), "target": (c0, c1), "no_motion": (s0, n)}
        windows = {"background": (b0, b1), "target": (t0, t1), "no_motion": (m0 - s0, n - s0)}
        rank = meta.get("rank")
        return cls(name=name, background=str(meta.get("background", "")),
                   intensity=float(meta.get("intensity", math.nan)),
                   rank=int(rank) if rank is not None else None,
                   distance_mm=float(meta["distance_mm"]),
                   velocity_mm_s=float(meta["velocity_mm_s"]),
                   decimated=bool(meta.get("decimated", False)), tti_s=float(meta["tti_s"]),
                   fps=fps, n_frames=n, segments=segments, windows=windows, key=key,
                   recording=recording, file=file)


def _merge(ranges: Iterable[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[list[int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def recording_key(rec: Any) -> str:
    """Cache key of a simulator recording: its parameters and the simulator's source."""
    text = json.dumps({"recording": repr(rec), "sim": sim_digest(), "noise": True,
                       "format": 1}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def plans_from_recordings(recordings: Sequence[Any], *, warmup_s: float = NO_MOTION_WARMUP_S,
                          lag_s: float = TARGET_LAG_S) -> list[RecordingPlan]:
    """Plans for simulator recordings (:class:`ttimpact_ros.sim.RailRecording`)."""
    plans = []
    for rec in recordings:
        plans.append(RecordingPlan.from_metadata(rec.metadata(), warmup_s=warmup_s,
                                                 lag_s=lag_s, key=recording_key(rec),
                                                 recording=rec))
    _check_names(plans)
    return plans


def plans_from_manifest(path: str | os.PathLike[str], *,
                        warmup_s: float = NO_MOTION_WARMUP_S,
                        lag_s: float = TARGET_LAG_S) -> list[RecordingPlan]:
    """Plans for the recordings of a ``ttimpact simulate`` output (directory or its
    ``manifest.json``)."""
    p = Path(path)
    man = p / "manifest.json" if p.is_dir() else p
    try:
        doc = json.loads(man.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{man}: not valid JSON ({exc.msg})") from None
    recs = doc.get("recordings") if isinstance(doc, dict) else None
    if not recs:
        raise ValueError(f"{man}: no 'recordings' listed")
    if doc.get("clipped"):
        raise ValueError(f"{man}: holds clipped recordings; the background and no-motion "
                         "responses need the full ones (ttimpact simulate without --clip)")
    if doc.get("raw"):
        raise ValueError(f"{man}: holds full-resolution raw frames; evaluate the 36 x 180 "
                         "recordings (ttimpact simulate without --raw)")
    plans = []
    for entry in recs:
        f = man.parent / entry["file"]
        if not f.is_file():
            raise FileNotFoundError(f"{f}: listed in {man} but missing")
        plans.append(RecordingPlan.from_metadata(entry, warmup_s=warmup_s, lag_s=lag_s,
                                                 file=str(f)))
    _check_names(plans)
    return plans


def _check_names(plans: Sequence[RecordingPlan]) -> None:
    seen: set[str] = set()
    for p in plans:
        if p.name in seen:
            raise ValueError(f"recording {p.name!r} appears twice")
        seen.add(p.name)


# --------------------------------------------------------------------------------------------
# frame store
# --------------------------------------------------------------------------------------------
def _segment_path(root: Path, plan: RecordingPlan, rng: tuple[int, int]) -> Path:
    return root / f"{plan.name}_{plan.key}_{rng[0]}-{rng[1]}.npy"


def _save_atomic(path: Path, arr: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, arr)
    os.replace(tmp, path)


def render_plan(plan: RecordingPlan, root: Path) -> int:
    """Render the missing segments of one grid recording into the cache; frames rendered."""
    need = [rng for rng in plan.segments.values() if not _segment_path(root, plan, rng).is_file()]
    if not need:
        return 0
    sim = plan.recording.simulation()
    done = 0
    for a, b in _merge(need):
        block = np.empty((b - a,) + tuple(sim.shape), np.uint16)
        for i, f in enumerate(sim.frames(a, b)):
            block[i] = f.raw
        done += b - a
        for rng in need:
            if a <= rng[0] and rng[1] <= b:
                _save_atomic(_segment_path(root, plan, rng), block[rng[0] - a:rng[1] - a])
    return done


def _render_job(job: tuple[list[RecordingPlan], str]) -> int:
    plans, root = job
    cv2.setNumThreads(1)  # one process per job: OpenCV threads would oversubscribe
    return sum(render_plan(p, Path(root)) for p in plans)


class FrameStore:
    """Segments of frames (``uint16``, ``(T, 36, 180)``) for recording plans.

    Parameters
    ----------
    cache_dir : path, optional
        Root of the cache (default :func:`default_cache_dir`); frames go in ``frames/``.
    """

    def __init__(self, cache_dir: str | os.PathLike[str] | None = None) -> None:
        base = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
        self.cache_dir = base
        self.root = base / "frames"

    def missing(self, plans: Sequence[RecordingPlan]) -> list[RecordingPlan]:
        """Grid plans with at least one segment not yet cached."""
        return [p for p in plans if p.recording is not None and any(
            not _segment_path(self.root, p, r).is_file() for r in p.segments.values())]

    def ensure(self, plans: Sequence[RecordingPlan], *, jobs: int = 1,
               progress: Callable[[int], None] | None = None) -> int:
        """Render every missing segment (``jobs`` processes); returns frames rendered.

        ``progress(n)`` is called with the frames of each finished recording.
        """
        todo = self.missing(plans)
        if not todo:
            return 0
        self.root.mkdir(parents=True, exist_ok=True)
        # group by background (the scene is built once per background and process)
        groups: dict[str, list[RecordingPlan]] = {}
        for p in todo:
            groups.setdefault(p.background, []).append(p)
        work = []
        per = max(1, math.ceil(len(todo) / max(1, 4 * jobs)))
        for g in groups.values():
            for i in range(0, len(g), per):
                work.append(g[i:i + per])
        total = 0
        if jobs <= 1 or len(work) == 1:
            for chunk in work:
                for p in chunk:
                    n = render_plan(p, self.root)
                    total += n
                    if progress is not None:
                        progress(p.frames_needed)
            return total
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for chunk, n in zip(work, pool.map(_render_job, [(c, str(self.root))
                                                             for c in work])):
                total += n
                if progress is not None:
                    progress(sum(p.frames_needed for p in chunk))
        return total

    def segment(self, plan: RecordingPlan, name: str, *, mmap: bool = True) -> np.ndarray:
        """Frames of segment ``name`` of ``plan`` (native ``uint16``), ``(T, rows, cols)``."""
        a, b = plan.segments[name]
        if plan.file is not None:
            reader = RecordingReader(plan.file)
            if len(reader) < b:
                raise ValueError(f"{plan.file}: {len(reader)} frames, the {name} segment "
                                 f"needs {b}")
            if reader.header.pixel_format != "mono16" or reader.header.bit_depth != 12:
                raise ValueError(f"{plan.file}: expected 12-bit mono16 frames, got "
                                 f"{reader.header.bit_depth}-bit {reader.header.pixel_format}")
            return np.stack([reader.frame(i) for i in range(a, b)])
        path = _segment_path(self.root, plan, (a, b))
        if not path.is_file():
            self.root.mkdir(parents=True, exist_ok=True)
            render_plan(plan, self.root)
        arr = np.load(path, mmap_mode="r" if mmap else None)
        if arr.shape[0] != b - a:
            raise ValueError(f"{path}: holds {arr.shape[0]} frames, expected {b - a}; "
                             "delete it to re-render")
        return arr

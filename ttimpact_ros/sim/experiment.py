"""The paper's experiment: Table 2 backgrounds x Table 3 rail runs, with ground truth.

Geometry (3.1, Tables 1 and 3, Figs. 1-2): the camera's optical centre 350 mm above the floor
travels 2600 mm along a rail at ``y = -L`` (``L`` = distance to the target's axis, 200-1000
mm), 1 s still before and after, captured at 100.027 fps; the target (90 mm pipe, 1200 mm)
stands at ``(target_x_mm, 0)`` with the fabric background touching its back at
``y = 45`` (``L + 45`` from the rail). Ground truth ``t_I = L / v`` (eq. 15).

Table 3's velocities
--------------------
The printed velocities (21.33 ... 127.98 mm/s) are multiples of 32/3 mm/s (2, 3, 4, 6, 8,
9, 10 and 12 times) scaled by 0.99985: that single factor reproduces *every* printed
velocity to 0.01 mm/s *and* every printed time to impact to 1 ms (the printed velocities
alone do not: 200 mm / 32.00 mm/s = 6.250 s, printed 6.251). :data:`RAIL_SPEED_FACTOR`
holds it. A manifest's ``tti_s`` is Table 3's printed value (what the analysis groups by);
``tti_exact_s = distance_mm / velocity_mm_s`` differs from it by under 0.05 %.

Decimation
----------
Where Table 3 marks a cross, "every other frame was decimated during playback to increase
the velocity": the recording keeps every second captured frame and is played (stamped) at
the camera's frame rate, so ``velocity_mm_s`` is twice the rail speed and the still periods
last 0.5 s of recording time. (Stamping the frames with their capture times instead would
make the recording a 50 fps recording of the *undoubled* speed; see
:class:`RailRecording`'s ``decimated_timestamps``.)

Clipping
--------
"Recordings were clipped in post-processing to between t2 and t3, where t2 was variable to
provide equal adaptation time for the algorithm(s) before the target entered the receptive
field" (Fig. 1b); the PRs "were adapted to the background for ~6 seconds prior to the target
entering the FOV" (4.6). Here the target *enters the receptive field* when its silhouette's
leading edge (the pipe's tangent ray, half-width ``asin(45 / rho)``) reaches the near edge of
the paper's receptive field (columns 89-90, azimuth 88..92 deg), and *leaves* it when its
trailing edge passes the far edge. The clip ``[clip_start, clip_stop)`` starts exactly
``round(adaptation_s * fps)`` frames (default 6 s) before the entry frame -- the same number
for every recording -- and ends ``post_s`` (1 s) after the exit. The target sits at
``target_x_mm = 1500`` along the rail (the paper's "approximately 800 mm from the left
extent" leaves a decimated 255.96 mm/s run only ~3 s before the target arrives; "exact
target location along the x-axis of the rail was not critical"), so that every one of the
360 recordings has the full 6 s. Full recordings keep the still periods (no-motion response:
the last 50 frames) and frames 200-300 (background response, the half-open ``[200, 300)`` of
:mod:`ttimpact_ros.core.responses`), section 4.2.

Sizes: the 360 clipped recordings hold 304,596 frames (the paper: "321,565 frames were used
for analyses after the recordings ... were clipped"); the full ones 1,234,392 (the paper's
dataset: 779,267 -- consistent with about 1.6 m of the 2.6 m travel recorded per run, which
the paper does not state; ``travel_mm`` is configurable).
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

from ttimpact_ros.core import geometry
from ttimpact_ros.core.responses import BACKGROUND_WINDOW, NO_MOTION_FRAMES

from .camera import PanoramicCamera
from .motion import RailProfile
from .worlds import PAPER_GEOMETRY, paper_scene
from .sensor import SensorModel
from .simulation import Simulation

__all__ = [
    "BACKGROUNDS", "Background", "DATASET_FPS", "GRIDS", "GridEntry", "RAIL_SPEED_FACTOR",
    "RailRecording", "TABLE3", "TTI_VALUES", "background_by_name", "grid",
    "paper_grid", "quick_grid", "rail_velocity",
]

#: The dataset's measured frame rate (4.6: "100.027 frames per second").
DATASET_FPS: float = 100.027

#: Printed Table 3 velocities are ``k * 32/3 mm/s * RAIL_SPEED_FACTOR`` (module docstring).
RAIL_SPEED_FACTOR: float = 0.99985
_SPEED_UNIT_MM_S: float = 32.0 / 3.0
#: Printed Table 3 velocity (mm/s) -> multiple of 32/3 mm/s.
_VELOCITY_MULTIPLE: dict[float, int] = {21.33: 2, 32.00: 3, 42.66: 4, 63.99: 6, 85.32: 8,
                                        95.99: 9, 106.65: 10, 127.98: 12}


def rail_velocity(printed_mm_s: float) -> float:
    """The rail speed (mm/s) behind a velocity printed in Table 3."""
    try:
        k = _VELOCITY_MULTIPLE[round(float(printed_mm_s), 2)]
    except KeyError:
        raise ValueError(f"{printed_mm_s} mm/s is not one of Table 3's velocities "
                         f"({', '.join(f'{v:.2f}' for v in _VELOCITY_MULTIPLE)})") from None
    return k * _SPEED_UNIT_MM_S * RAIL_SPEED_FACTOR


@dataclass(frozen=True)
class Background:
    """A Table 2 background: name and relative intensity (0 black .. 1 white)."""

    name: str
    intensity: float

    @property
    def rank(self) -> int:
        """Intensity rank, black = 1 ... white = 12 (the Spearman ranking of 3.8)."""
        return BACKGROUNDS.index(self) + 1

    @property
    def slug(self) -> str:
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")


#: Table 2, in its (intensity) order.
BACKGROUNDS: tuple[Background, ...] = (
    Background("black", 0.000), Background("dark green", 0.036), Background("blue", 0.083),
    Background("dark grey", 0.095), Background("purple", 0.143),
    Background("light green", 0.238), Background("middle grey", 0.262),
    Background("orange", 0.476), Background("light grey", 0.560), Background("pink", 0.690),
    Background("yellow", 0.798), Background("white", 1.000),
)


def background_by_name(name: str) -> Background:
    """Look a background up by name (case, spaces, ``_``/``-`` ignored) or by intensity."""
    key = re.sub(r"[^a-z0-9.]+", "", str(name).lower())
    for b in BACKGROUNDS:
        if re.sub(r"[^a-z0-9]+", "", b.name) == key:
            return b
    try:
        value = float(name)
    except ValueError:
        raise ValueError(f"unknown background {name!r}; Table 2 has: "
                         f"{', '.join(b.name for b in BACKGROUNDS)} (or give an intensity "
                         f"0..1)") from None
    for b in BACKGROUNDS:
        if abs(b.intensity - value) < 5e-4:
            return b
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"background intensity {value} must be within 0..1")
    return Background(f"intensity {value:g}", value)


@dataclass(frozen=True)
class GridEntry:
    """One Table 3 distance-velocity combination."""

    tti_s: float                 #: Table 3's printed time to impact (s)
    distance_mm: float
    printed_velocity_mm_s: float  #: Table 3's rail velocity (before decimation)
    decimated: bool

    @property
    def rail_velocity_mm_s(self) -> float:
        return rail_velocity(self.printed_velocity_mm_s)

    @property
    def velocity_mm_s(self) -> float:
        """Apparent velocity of the recording (after decimation)."""
        return self.rail_velocity_mm_s * (2.0 if self.decimated else 1.0)


_T = True
_F = False
#: Table 3: (time to impact, distance, printed rail velocity, decimated) -- 30 entries.
TABLE3: tuple[GridEntry, ...] = tuple(GridEntry(*e) for e in (
    (1.563, 200, 127.98, _F), (1.563, 300, 95.99, _T), (1.563, 400, 127.98, _T),
    (1.875, 200, 106.65, _F), (1.875, 400, 106.65, _T),
    (2.344, 200, 85.32, _F), (2.344, 300, 127.98, _F), (2.344, 400, 85.32, _T),
    (2.344, 600, 127.98, _T),
    (3.125, 200, 63.99, _F), (3.125, 300, 95.99, _F), (3.125, 400, 127.98, _F),
    (3.125, 600, 95.99, _T), (3.125, 800, 127.98, _T),
    (4.688, 200, 42.66, _F), (4.688, 300, 63.99, _F), (4.688, 400, 85.32, _F),
    (4.688, 600, 127.98, _F), (4.688, 800, 85.32, _T), (4.688, 1000, 106.65, _T),
    (6.251, 200, 32.00, _F), (6.251, 400, 63.99, _F), (6.251, 600, 95.99, _F),
    (6.251, 800, 127.98, _F),
    (9.376, 200, 21.33, _F), (9.376, 300, 32.00, _F), (9.376, 400, 42.66, _F),
    (9.376, 600, 63.99, _F), (9.376, 800, 85.32, _F), (9.376, 1000, 106.65, _F),
))
#: Table 3's seven times to impact (s).
TTI_VALUES: tuple[float, ...] = tuple(sorted({e.tti_s for e in TABLE3}))


@dataclass(frozen=True)
class RailRecording:
    """One recording of the rail experiment: geometry, timing, ground truth, clip.

    Parameters
    ----------
    distance_mm : float
        ``L``: rail to target axis (mm).
    rail_velocity_mm_s : float
        Platform speed (mm/s).
    background : Background
    decimated : bool
        Keep every other captured frame (the paper's playback decimation).
    tti_table_s : float, optional
        Table 3's printed time to impact, reported as ``tti_s``; default ``L / v``.
    fps : float
        Camera frame rate (Hz), 100.027.
    travel_mm, still_s : float
        Rail run (2600 mm, 1 s still at each end).
    target_x_mm : float
        Target position along the rail from its start (mm).
    adaptation_s : float
        Clip: time before the target enters the receptive field (s).
    post_s : float
        Clip: time kept after it leaves (s).
    rf_width_px : int
        Width of the receptive field at the LEFT perpendicular (columns), 2 in the paper.
    seed : int
        Base seed; the recording's own seed mixes in background, distance and rail speed,
        so a decimated recording is its undecimated twin's every other frame.
    decimated_timestamps : {"playback", "capture"}
        Timestamps of a decimated recording: ``k / fps`` (default, what the paper's
        algorithm saw) or the capture times ``2 k / fps``.
    """

    distance_mm: float
    rail_velocity_mm_s: float
    background: Background
    decimated: bool = False
    tti_table_s: float | None = None
    fps: float = DATASET_FPS
    travel_mm: float = PAPER_GEOMETRY["travel_mm"]
    still_s: float = 1.0
    target_x_mm: float = PAPER_GEOMETRY["target_x_mm"]
    adaptation_s: float = 6.0
    post_s: float = 1.0
    rf_width_px: int = 2
    seed: int = 0
    decimated_timestamps: str = "playback"

    def __post_init__(self) -> None:
        if not self.distance_mm > PAPER_GEOMETRY["target_radius_mm"]:
            raise ValueError(f"distance_mm={self.distance_mm} must exceed the target radius")
        if not self.rail_velocity_mm_s > 0:
            raise ValueError(f"rail velocity {self.rail_velocity_mm_s} mm/s must be > 0")
        if not 0.0 < self.target_x_mm < self.travel_mm:
            raise ValueError(f"target_x_mm={self.target_x_mm} must lie on the rail run "
                             f"(0..{self.travel_mm} mm)")
        if self.adaptation_s < 0 or self.post_s < 0:
            raise ValueError("adaptation_s and post_s must be >= 0")
        if self.decimated_timestamps not in ("playback", "capture"):
            raise ValueError(f"decimated_timestamps must be 'playback' or 'capture', got "
                             f"{self.decimated_timestamps!r}")

    # ------------------------------------------------------------------ basics
    @classmethod
    def from_entry(cls, entry: GridEntry, background: Background, **kw) -> "RailRecording":
        return cls(entry.distance_mm, entry.rail_velocity_mm_s, background, entry.decimated,
                   entry.tti_s, **kw)

    @property
    def frame_step(self) -> int:
        return 2 if self.decimated else 1

    @property
    def playback_fps(self) -> float:
        """Frame rate the recording is stamped at (Hz)."""
        if self.decimated and self.decimated_timestamps == "capture":
            return self.fps / self.frame_step
        return self.fps

    @property
    def _playback(self) -> bool:
        return self.decimated_timestamps == "playback"

    @property
    def velocity_mm_s(self) -> float:
        """Apparent velocity in recording time (mm/s): doubled by playback decimation."""
        return self.rail_velocity_mm_s * (self.frame_step if self._playback else 1)

    @property
    def tti_exact_s(self) -> float:
        """Eq. (15): ``L / v`` with the apparent velocity (s)."""
        return self.distance_mm / self.velocity_mm_s

    @property
    def tti_s(self) -> float:
        """Table 3's time to impact when given (and it applies), else :attr:`tti_exact_s`."""
        if self.tti_table_s is not None and (self._playback or not self.decimated):
            return float(self.tti_table_s)
        return self.tti_exact_s

    @cached_property
    def rail(self) -> RailProfile:
        return RailProfile(self.rail_velocity_mm_s, self.travel_mm, self.still_s, 0.0,
                           -float(self.distance_mm))

    @property
    def capture_frames(self) -> int:
        """Frames the camera captured over the whole run."""
        return int(math.floor(self.rail.duration_s * self.fps + 1e-9)) + 1

    @property
    def n_frames(self) -> int:
        """Frames in the recording (after decimation)."""
        return -(-self.capture_frames // self.frame_step)

    def capture_time(self, k: float) -> float:
        """Capture time (s) of recording frame ``k``."""
        return k * self.frame_step / self.fps

    def frame_at_capture_time(self, t_s: float) -> float:
        """Fractional recording frame index captured at ``t_s``."""
        return t_s * self.fps / self.frame_step

    @property
    def recording_seed(self) -> int:
        key = (f"{self.seed}|{self.background.intensity:.4f}|{self.distance_mm:.3f}|"
               f"{self.rail_velocity_mm_s:.6f}")
        return int.from_bytes(hashlib.sha256(key.encode()).digest()[:4], "little")

    @property
    def name(self) -> str:
        dec = "_dec" if self.decimated else ""
        return (f"{self.background.slug}_L{self.distance_mm:04.0f}_"
                f"v{self.rail_velocity_mm_s:06.2f}{dec}")

    # ------------------------------------------------------------------ geometry
    def target_azimuth_deg(self, x_mm: float | np.ndarray) -> float | np.ndarray:
        """Azimuth (deg, REP-103) of the target's axis seen from rail position ``x_mm``."""
        return np.degrees(np.arctan2(self.distance_mm, self.target_x_mm - np.asarray(x_mm)))

    def target_half_width_deg(self, x_mm: float | np.ndarray) -> float | np.ndarray:
        """Half the angular width of the pipe (tangent rays) from rail position ``x_mm``."""
        rho = np.hypot(self.distance_mm, self.target_x_mm - np.asarray(x_mm, dtype=float))
        return np.degrees(np.arcsin(PAPER_GEOMETRY["target_radius_mm"] / rho))

    @property
    def rf_azimuth_range_deg(self) -> tuple[float, float]:
        """Azimuth span of the receptive field's columns (pixel edges), deg."""
        c = geometry.CARDINAL_COLUMNS["LEFT"]
        half = self.rf_width_px / 2.0
        a = float(geometry.azimuth_of_column(c + half))
        b = float(geometry.azimuth_of_column(c - half))
        return (min(a, b), max(a, b))

    def _solve_x(self, fn, lo: float, hi: float) -> float:
        return float(brentq(fn, lo, hi, xtol=1e-6))

    @cached_property
    def _entry_exit_x(self) -> tuple[float, float]:
        near, far = self.rf_azimuth_range_deg
        xt = self.target_x_mm
        lo, hi = xt - 1e5, xt + 1e5

        def entry(x):
            return self.target_azimuth_deg(x) + self.target_half_width_deg(x) - near

        def exit_(x):
            return self.target_azimuth_deg(x) - self.target_half_width_deg(x) - far
        return self._solve_x(entry, lo, xt), self._solve_x(exit_, xt, hi)

    @property
    def entry_time_s(self) -> float:
        """Capture time (s) at which the target enters the receptive field."""
        x = self._entry_exit_x[0]
        if x <= 0.0:
            raise ValueError(f"{self.name}: the target is already in the receptive field "
                             "when the camera starts")
        return self.rail.time_at_x(x)

    @property
    def exit_time_s(self) -> float:
        x = self._entry_exit_x[1]
        return self.rail.time_at_x(min(x, self.travel_mm))

    @property
    def crossing_time_s(self) -> float:
        """Capture time (s) when the target's axis crosses the LEFT perpendicular."""
        return self.rail.time_at_x(self.target_x_mm)

    @property
    def crossing_frame(self) -> float:
        """Fractional recording frame at which the target's centre crosses columns 89|90."""
        return self.frame_at_capture_time(self.crossing_time_s)

    @property
    def entry_frame(self) -> int:
        """First recording frame with the target in the receptive field."""
        return int(math.ceil(self.frame_at_capture_time(self.entry_time_s) - 1e-9))

    @property
    def exit_frame(self) -> int:
        """First recording frame after the target has left the receptive field."""
        return int(math.ceil(self.frame_at_capture_time(self.exit_time_s) - 1e-9))

    @property
    def adaptation_frames(self) -> int:
        """Frames of background before the target enters (the same for every recording)."""
        return int(round(self.adaptation_s * self.playback_fps))

    @property
    def clip(self) -> tuple[int, int]:
        """Half-open frame range of the clipped recording (module docstring)."""
        start = self.entry_frame - self.adaptation_frames
        if start < 0:
            raise ValueError(
                f"{self.name}: only {self.entry_frame / self.playback_fps:.2f} s of recording "
                f"before the target enters the receptive field, fewer than adaptation_s="
                f"{self.adaptation_s} s; lower adaptation_s or move target_x_mm further along")
        stop = min(self.n_frames, self.exit_frame + int(round(self.post_s * self.playback_fps)))
        return start, stop

    @property
    def still_frames(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """Half-open frame ranges standing still at the start and at the end."""
        start_end = int(math.floor(self.frame_at_capture_time(self.still_s) + 1e-9)) + 1
        end_start = int(math.ceil(self.frame_at_capture_time(self.still_s + self.rail.travel_s)
                                  - 1e-9))
        return (0, start_end), (end_start, self.n_frames)

    @property
    def background_frames(self) -> tuple[int, int]:
        """Frames of the background response (4.2), as :mod:`ttimpact_ros.core.responses`."""
        return BACKGROUND_WINDOW

    @property
    def no_motion_frames(self) -> tuple[int, int]:
        return (self.n_frames - NO_MOTION_FRAMES, self.n_frames)

    @property
    def max_motion_px_per_frame(self) -> float:
        """Largest image motion of the target's axis between frames (pixels, 2 deg each).

        Eq. (14): aliasing-free needs < 0.5 px, i.e. ``v < f_s L tan(theta_p / 2)``.
        """
        x = self.rail.x_at(self.capture_time(np.arange(self.n_frames)))
        az = self.target_azimuth_deg(x)
        return float(np.max(np.abs(np.diff(az)))) / geometry.deg_per_column()

    @property
    def v_max_mm_s(self) -> float:
        """Eq. (14): ``f_s L tan(theta_p / 2)`` with ``theta_p`` = 2 deg (mm/s)."""
        return self.playback_fps * self.distance_mm * math.tan(math.radians(1.0))

    # ------------------------------------------------------------------ rendering
    def scene(self, **kw):
        """The lit scene (:func:`ttimpact_ros.sim.worlds.paper_scene`, cached)."""
        return paper_scene(self.background.intensity, seed=self.seed,
                           target_x_mm=self.target_x_mm, **kw)

    def simulation(self, *, camera=None, sensor: SensorModel | None = None,
                   noise: bool = True, scene_kw: dict | None = None) -> Simulation:
        """A streaming :class:`Simulation` of this recording."""
        return Simulation(self.scene(**(scene_kw or {})), self.rail, self.n_frames,
                          fps=self.fps, frame_step=self.frame_step,
                          camera=camera if camera is not None else PanoramicCamera(
                              height_mm=PAPER_GEOMETRY["camera_height_mm"]),
                          sensor=sensor if sensor is not None else SensorModel(),
                          seed=self.recording_seed, noise=noise,
                          stamp_fps=self.playback_fps)

    def metadata(self) -> dict:
        """The manifest entry (all frame indices are of this recording, half-open)."""
        clip = self.clip
        still = self.still_frames
        return {
            "name": self.name,
            "background": self.background.name,
            "intensity": self.background.intensity,
            "rank": self.background.rank if self.background in BACKGROUNDS else None,
            "distance_mm": float(self.distance_mm),
            "velocity_mm_s": round(self.velocity_mm_s, 6),
            "rail_velocity_mm_s": round(self.rail_velocity_mm_s, 6),
            "decimated": bool(self.decimated),
            "tti_s": self.tti_s,
            "tti_exact_s": round(self.tti_exact_s, 6),
            "frames": self.n_frames,
            "fps": self.playback_fps,
            "capture_fps": self.fps,
            "frame_step": self.frame_step,
            "seed": self.recording_seed,
            "cross_frame": round(self.crossing_frame, 3),
            "entry_frame": self.entry_frame,
            "exit_frame": self.exit_frame,
            "clip": list(clip),
            "adaptation_frames": self.adaptation_frames,
            "still_frames": [list(still[0]), list(still[1])],
            "background_frames": list(self.background_frames),
            "no_motion_frames": list(self.no_motion_frames),
            "max_motion_px_per_frame": round(self.max_motion_px_per_frame, 4),
            "target_x_mm": self.target_x_mm,
            "travel_mm": self.travel_mm,
        }


# ====================================================================== grids
def paper_grid(*, seed: int = 0, backgrounds: tuple[Background, ...] = BACKGROUNDS,
               **kw) -> list[RailRecording]:
    """The paper's 360 recordings: Table 3's 30 combinations x Table 2's 12 backgrounds."""
    return [RailRecording.from_entry(e, b, seed=seed, **kw) for b in backgrounds
            for e in TABLE3]


#: Backgrounds of the quick grid: the darkest, a middle and the brightest.
QUICK_BACKGROUNDS: tuple[str, ...] = ("black", "middle grey", "white")


def quick_grid(*, seed: int = 0, **kw) -> list[RailRecording]:
    """A reduced grid for tests and smoke runs: 21 recordings, ~33,000 frames.

    Every Table 3 time to impact once -- its shortest recording (fewest frames) -- against
    three backgrounds (black, middle grey, white). Enough to fit and check a calibration
    (seven TTI groups, three contrasts) in a few minutes of rendering.
    """
    bgs = [background_by_name(n) for n in QUICK_BACKGROUNDS]
    chosen = []
    for tti in TTI_VALUES:
        entries = [e for e in TABLE3 if e.tti_s == tti]
        chosen.append(min(entries, key=lambda e: (
            RailRecording.from_entry(e, bgs[0], **kw).n_frames, e.distance_mm)))
    # Background-major, like paper_grid: consecutive recordings share one lit scene.
    return [RailRecording.from_entry(e, b, seed=seed, **kw) for b in bgs for e in chosen]


GRIDS = {"paper": paper_grid, "quick": quick_grid}


def grid(name: str, **kw) -> list[RailRecording]:
    """A named grid (:data:`GRIDS`)."""
    try:
        fn = GRIDS[name]
    except KeyError:
        raise ValueError(f"unknown grid {name!r}; known: {', '.join(GRIDS)}") from None
    return fn(**kw)

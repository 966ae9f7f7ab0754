"""Streaming recordings and closed-loop capture: scene + camera + sensor + motion.

:class:`Simulation` produces a recording frame by frame (a generator: nothing but the current
batch is held in memory); :func:`ttimpact_ros.io.recording.write_simulation` writes it to the
project's recording format (files are the io layer's, above this one). :class:`SimCamera`
captures one frame at whatever pose a controller reports (closed loop, the camera node).

Frame ``k`` of a recording is captured at ``capture_t = k * frame_step / fps`` and stamped
``t = k / fps`` (the playback time). With ``frame_step = 2`` this is the paper's decimation:
"every other frame was decimated during playback to increase the velocity of the recording"
(3.4, Table 3) -- the algorithm sees the frames at the camera's frame rate, so the apparent
velocity doubles and the time to impact halves. Noise is drawn per *captured* frame
(:func:`ttimpact_ros.sim.sensor.frame_rng`), so a decimated recording is exactly every other
frame of its undecimated twin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from .camera import PanoramicCamera
from .motion import Pose2D, Trajectory
from .scene import Scene
from .sensor import SensorModel, frame_rng

__all__ = ["SimCamera", "SimFrame", "Simulation", "perpendicular_tti"]


def perpendicular_tti(scene: Scene, trajectory: Trajectory, t_s: float, *,
                      side_deg: float = 90.0, height_mm: float = 350.0) -> float:
    """Ground-truth time to impact (eq. 15, ``t_I = L / v``) at the receptive field.

    ``L`` is the horizontal range to the first surface seen at the horizon in the camera
    direction ``side_deg`` (deg, REP-103; 90 = LEFT, the paper's receptive field), ``v`` the
    trajectory's speed at ``t_s``. Returns ``inf`` while standing still.
    """
    pose = trajectory.pose(t_s)
    v = trajectory.speed_mm_s(t_s)
    if not v > 0:
        return math.inf
    az = math.degrees(pose.heading_rad) + side_deg
    return scene.range_at(pose.x_mm, pose.y_mm, az, height_mm) / v


@dataclass(frozen=True)
class SimFrame:
    """One simulated frame.

    ``raw`` is uint16 holding ``sensor.bit_depth``-bit values; ``t_s`` the recording
    timestamp (s), ``capture_t_s`` when it was captured on the trajectory (s).
    """

    index: int
    t_s: float
    capture_t_s: float
    pose: Pose2D
    raw: np.ndarray


@dataclass
class SimCamera:
    """Closed-loop capture: render and expose one frame at a given pose.

    Parameters
    ----------
    scene : Scene
    camera : PanoramicCamera, optional
        Default: the 36 x 180 working camera at 350 mm.
    sensor : SensorModel, optional
    seed : int
        Noise seed; frame ``index`` draws from ``frame_rng(seed, index)``.
    """

    scene: Scene
    camera: PanoramicCamera = field(default_factory=PanoramicCamera)
    sensor: SensorModel = field(default_factory=SensorModel)
    seed: int = 0

    def capture(self, pose: Pose2D, t_s: float, index: int) -> np.ndarray:
        """uint16 raw frame at ``pose``, captured at ``t_s`` (flicker) as frame ``index``."""
        radiance = self.camera.render(self.scene, pose)
        return self.sensor.expose(radiance, frame_rng(self.seed, index), t_s=t_s)


@dataclass
class Simulation:
    """A recording, rendered on demand.

    Parameters
    ----------
    scene : Scene
    trajectory : Trajectory
        Camera motion over capture time.
    n_frames : int
        Frames in the recording (after decimation).
    fps : float
        Camera frame rate (Hz); also the playback rate of the recording.
    frame_step : int
        Captured frames per recorded frame (2 = the paper's decimation).
    camera : PanoramicCamera or AnnularCamera
        Anything with ``render(scene, pose)``; ``render_batch`` is used when present.
    sensor : SensorModel
    seed : int
        Noise seed (per captured frame).
    batch : int
        Frames rendered per vectorised batch.
    noise : bool
        False: noise-free expected values (still quantised).
    stamp_fps : float, optional
        Rate of the timestamps ``k / stamp_fps`` (default ``fps``: playback time). Set
        ``fps / frame_step`` to stamp decimated frames with their capture times.
    """

    scene: Scene
    trajectory: Trajectory
    n_frames: int
    fps: float = 100.027
    frame_step: int = 1
    camera: object = field(default_factory=PanoramicCamera)
    sensor: SensorModel = field(default_factory=SensorModel)
    seed: int = 0
    batch: int = 8
    noise: bool = True
    stamp_fps: float | None = None

    def __post_init__(self) -> None:
        if self.n_frames < 0:
            raise ValueError(f"n_frames={self.n_frames} must be >= 0")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps={self.fps} must be > 0")
        if self.frame_step < 1:
            raise ValueError(f"frame_step={self.frame_step} must be >= 1")

    def __len__(self) -> int:
        return int(self.n_frames)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.camera.shape)

    @property
    def recording_fps(self) -> float:
        """Rate of the recording's timestamps (Hz)."""
        return self.stamp_fps if self.stamp_fps is not None else self.fps

    def timestamp(self, k: int) -> float:
        """Recording timestamp of frame ``k`` (s)."""
        return k / self.recording_fps

    def capture_time(self, k: int) -> float:
        """Capture time of frame ``k`` on the trajectory (s)."""
        return k * self.frame_step / self.fps

    def _rng(self, k: int) -> np.random.Generator | None:
        return frame_rng(self.seed, k * self.frame_step) if self.noise else None

    def frame(self, k: int) -> np.ndarray:
        """Frame ``k`` alone (random access; identical to the streamed one)."""
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} outside 0..{self.n_frames - 1}")
        tc = self.capture_time(k)
        radiance = self.camera.render(self.scene, self.trajectory.pose(tc))
        return self.sensor.expose(radiance, self._rng(k), t_s=tc)

    def radiance(self, start: int = 0, stop: int | None = None) -> Iterator[np.ndarray]:
        """Noise-free radiance images of frames ``start..stop-1`` (float32), streamed."""
        for _, _, _, rad in self._batches(start, stop):
            yield from rad

    def _batches(self, start: int, stop: int | None):
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        render_batch = getattr(self.camera, "render_batch", None)
        for a in range(start, stop, max(1, self.batch)):
            ks = range(a, min(stop, a + max(1, self.batch)))
            poses = [self.trajectory.pose(self.capture_time(k)) for k in ks]
            if render_batch is not None:
                rad = render_batch(self.scene, poses)
            else:
                rad = [self.camera.render(self.scene, p) for p in poses]
            yield a, ks, poses, rad

    def __iter__(self) -> Iterator[SimFrame]:
        return self.frames()

    def frames(self, start: int = 0, stop: int | None = None) -> Iterator[SimFrame]:
        """Stream frames ``start..stop-1``."""
        for _, ks, poses, rad in self._batches(start, stop):
            for k, pose, r in zip(ks, poses, rad):
                tc = self.capture_time(k)
                raw = self.sensor.expose(r, self._rng(k), t_s=tc)
                yield SimFrame(k, self.timestamp(k), tc, pose, raw)

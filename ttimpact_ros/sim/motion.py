"""Camera motion: the paper's rail profile and general planar trajectories.

Poses are planar (the camera height is the camera's): position in millimetres in the world
frame of :mod:`ttimpact_ros.sim.scene` and heading in radians (REP-103: 0 along ``+x``,
positive turning left). Every trajectory is a function of time with no hidden state, so frames
can be rendered in any order (streaming, decimation, random access) with identical results.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Pose2D", "RailProfile", "StadiumLoop", "StartStop", "Trajectory",
           "WaypointTrajectory"]


@dataclass(frozen=True)
class Pose2D:
    """Planar camera pose: ``x_mm``, ``y_mm`` (mm) and ``heading_rad`` (REP-103)."""

    x_mm: float
    y_mm: float
    heading_rad: float = 0.0


@runtime_checkable
class Trajectory(Protocol):
    """Anything with ``pose(t_s) -> Pose2D``, ``speed_mm_s(t_s) -> float`` and
    ``duration_s`` (``math.inf`` for an endless, periodic trajectory)."""

    duration_s: float

    def pose(self, t_s: float) -> Pose2D: ...

    def speed_mm_s(self, t_s: float) -> float: ...


@dataclass(frozen=True)
class RailProfile:
    """The paper's rail run (Fig. 1b): still, constant velocity along ``+x``, still.

    Parameters
    ----------
    velocity_mm_s : float
        Platform speed during travel (mm/s).
    travel_mm : float
        Distance travelled (mm); 2600 in the paper ("2600 mm of encoded linear travel").
    still_s : float
        Seconds standing still before and after the travel (1 s in the paper, t0-t1, t4-t5).
    start_x_mm, y_mm : float
        Start position of the optical centre and the rail's ``y`` (mm).

    Notes
    -----
    The start and stop are instantaneous: the paper gives no acceleration, and its encoded
    drive reaches speed within a frame or two at these speeds.
    """

    velocity_mm_s: float
    travel_mm: float = 2600.0
    still_s: float = 1.0
    start_x_mm: float = 0.0
    y_mm: float = 0.0

    def __post_init__(self) -> None:
        if not self.velocity_mm_s > 0:
            raise ValueError(f"rail velocity must be > 0 mm/s, got {self.velocity_mm_s}")
        if not self.travel_mm > 0:
            raise ValueError(f"rail travel must be > 0 mm, got {self.travel_mm}")
        if not self.still_s >= 0:
            raise ValueError(f"still time must be >= 0 s, got {self.still_s}")

    @property
    def travel_s(self) -> float:
        """Duration of the constant-velocity part (s)."""
        return self.travel_mm / self.velocity_mm_s

    @property
    def duration_s(self) -> float:
        """Whole run: still + travel + still (s)."""
        return 2.0 * self.still_s + self.travel_s

    def x_at(self, t_s: float | np.ndarray) -> float | np.ndarray:
        """Rail position (mm) at time ``t_s`` (s), vectorised."""
        moved = np.clip(np.asarray(t_s, dtype=float) - self.still_s, 0.0, self.travel_s)
        x = self.start_x_mm + self.velocity_mm_s * moved
        return float(x) if np.ndim(x) == 0 else x

    def time_at_x(self, x_mm: float) -> float:
        """Time (s) at which the camera passes ``x_mm`` during the travel."""
        if not self.start_x_mm <= x_mm <= self.start_x_mm + self.travel_mm:
            raise ValueError(f"x={x_mm} mm is not on the rail run "
                             f"[{self.start_x_mm}, {self.start_x_mm + self.travel_mm}]")
        return self.still_s + (x_mm - self.start_x_mm) / self.velocity_mm_s

    def pose(self, t_s: float) -> Pose2D:
        return Pose2D(float(self.x_at(t_s)), self.y_mm, 0.0)

    def speed_mm_s(self, t_s: float) -> float:
        moving = self.still_s <= t_s < self.still_s + self.travel_s
        return self.velocity_mm_s if moving else 0.0


@dataclass(frozen=True, eq=False)
class WaypointTrajectory:
    """Any planar trajectory given as samples ``(t, x, y, heading)``, linearly interpolated.

    For closed-loop use build it incrementally, or skip trajectories altogether and render
    each frame at the pose the controller reports (:meth:`PanoramicCamera.render` takes a
    pose).

    Parameters
    ----------
    t_s, x_mm, y_mm, heading_rad : array_like, shape (n,)
        Strictly increasing times (s) and the pose at each; headings are unwrapped before
        interpolation so the camera turns the short way.
    periodic : bool
        Repeat with period ``t_s[-1] - t_s[0]`` (the last pose should equal the first).
    """

    t_s: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    heading_rad: np.ndarray
    periodic: bool = False

    def __post_init__(self) -> None:
        arrs = [np.asarray(a, dtype=float).ravel() for a in
                (self.t_s, self.x_mm, self.y_mm, self.heading_rad)]
        n = arrs[0].size
        if n < 2 or any(a.size != n for a in arrs):
            raise ValueError("waypoint trajectory needs >= 2 samples of t, x, y, heading of "
                             "equal length")
        if np.any(np.diff(arrs[0]) <= 0):
            raise ValueError("waypoint times must be strictly increasing")
        arrs[3] = np.unwrap(arrs[3])
        for name, a in zip(("t_s", "x_mm", "y_mm", "heading_rad"), arrs):
            object.__setattr__(self, name, a)

    @property
    def duration_s(self) -> float:
        return math.inf if self.periodic else float(self.t_s[-1] - self.t_s[0])

    def _t(self, t_s: float) -> float:
        t0, t1 = float(self.t_s[0]), float(self.t_s[-1])
        if self.periodic:
            return t0 + (t_s - t0) % (t1 - t0)
        return min(max(t_s, t0), t1)

    def pose(self, t_s: float) -> Pose2D:
        t = self._t(t_s)
        return Pose2D(float(np.interp(t, self.t_s, self.x_mm)),
                      float(np.interp(t, self.t_s, self.y_mm)),
                      float(np.interp(t, self.t_s, self.heading_rad)))

    def speed_mm_s(self, t_s: float) -> float:
        t = self._t(t_s)
        i = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, self.t_s.size - 2))
        dt = self.t_s[i + 1] - self.t_s[i]
        return float(math.hypot(self.x_mm[i + 1] - self.x_mm[i],
                                self.y_mm[i + 1] - self.y_mm[i]) / dt)


@dataclass(frozen=True)
class StadiumLoop:
    """An endless loop at constant speed: two straights joined by half circles.

    The loop runs anticlockwise seen from above (the camera turns left), so the inside of the
    loop is on the camera's LEFT -- where the paper's receptive field looks. On the straights
    the motion is a pure translation, as on the paper's rail.

    Parameters
    ----------
    straight_mm : float
        Length of each straight (mm).
    radius_mm : float
        Radius of the half circles (mm).
    velocity_mm_s : float
        Constant speed along the path (mm/s).
    x0_mm, y0_mm : float
        Start of the first straight (heading ``+x``); the loop's centre line is at
        ``y0 + radius``.
    """

    straight_mm: float = 4000.0
    radius_mm: float = 1200.0
    velocity_mm_s: float = 250.0
    x0_mm: float = 0.0
    y0_mm: float = 0.0

    def __post_init__(self) -> None:
        if not (self.straight_mm >= 0 and self.radius_mm > 0 and self.velocity_mm_s > 0):
            raise ValueError("stadium loop needs straight_mm >= 0, radius_mm > 0, "
                             "velocity_mm_s > 0")

    duration_s = math.inf   # endless (not a dataclass field)

    @property
    def length_mm(self) -> float:
        return 2.0 * self.straight_mm + 2.0 * math.pi * self.radius_mm

    @property
    def period_s(self) -> float:
        return self.length_mm / self.velocity_mm_s

    def pose(self, t_s: float) -> Pose2D:
        s = (t_s * self.velocity_mm_s) % self.length_mm
        L, R = self.straight_mm, self.radius_mm
        arc = math.pi * R
        if s < L:                                         # bottom straight, +x
            return Pose2D(self.x0_mm + s, self.y0_mm, 0.0)
        s -= L
        if s < arc:                                       # right half circle, turning left
            a = s / R
            return Pose2D(self.x0_mm + L + R * math.sin(a), self.y0_mm + R - R * math.cos(a), a)
        s -= arc
        if s < L:                                         # top straight, -x
            return Pose2D(self.x0_mm + L - s, self.y0_mm + 2.0 * R, math.pi)
        s -= L
        a = s / R                                         # left half circle
        return Pose2D(self.x0_mm - R * math.sin(a), self.y0_mm + R + R * math.cos(a),
                      math.pi + a)

    def speed_mm_s(self, t_s: float) -> float:
        return self.velocity_mm_s


@dataclass(frozen=True, eq=False)
class StartStop:
    """Stand still, drive a stretch of another trajectory, stand still again.

    The camera holds the inner trajectory's pose at ``start_s`` for ``still_s`` seconds, then
    follows it from ``start_s`` for ``drive_s`` seconds, then holds the pose it reached for
    ``end_still_s`` seconds. The speed is 0 while still, so ground truth (eq. 15,
    :func:`ttimpact_ros.sim.simulation.perpendicular_tti`) is ``+inf`` there: the still
    stretches measure what a processor reports when nothing approaches, and the end gives the
    last approach time to be detected before the recording stops. Start and stop are
    instantaneous, like :class:`RailProfile`'s.

    Parameters
    ----------
    inner : Trajectory
        The motion driven (e.g. :class:`StadiumLoop`, a straight :class:`WaypointTrajectory`).
    still_s : float
        Seconds standing still before driving (>= 0).
    drive_s : float
        Seconds driving (> 0).
    end_still_s : float
        Seconds standing still after driving (>= 0).
    start_s : float
        Inner-trajectory time where the drive starts (a phase of an endless loop).
    """

    inner: Trajectory
    still_s: float
    drive_s: float
    end_still_s: float = 0.0
    start_s: float = 0.0

    def __post_init__(self) -> None:
        if not (self.still_s >= 0 and self.end_still_s >= 0):
            raise ValueError(f"still times must be >= 0 s, got {self.still_s}, "
                             f"{self.end_still_s}")
        if not (self.drive_s > 0 and math.isfinite(self.drive_s)):
            raise ValueError(f"drive_s must be finite and > 0, got {self.drive_s}")
        if self.start_s + self.drive_s > self.inner.duration_s + 1e-9:
            raise ValueError(f"the drive ({self.start_s} + {self.drive_s} s) runs past the "
                             f"inner trajectory's {self.inner.duration_s} s")

    @property
    def duration_s(self) -> float:
        """Still + drive + still (s)."""
        return self.still_s + self.drive_s + self.end_still_s

    def moving(self, t_s: float) -> bool:
        """True while driving: ``still_s <= t_s < still_s + drive_s``."""
        return self.still_s <= t_s < self.still_s + self.drive_s

    def pose(self, t_s: float) -> Pose2D:
        driven = min(max(t_s - self.still_s, 0.0), self.drive_s)
        return self.inner.pose(self.start_s + driven)

    def speed_mm_s(self, t_s: float) -> float:
        if not self.moving(t_s):
            return 0.0
        return float(self.inner.speed_mm_s(self.start_s + t_s - self.still_s))

"""A short-term egocentric obstacle memory (no rclpy): what the fields saw, kept while the
robot moves, so that an obstacle seen at 60 deg is still known when it enters the blind cone
ahead.

Each confident, finite estimate of a field at azimuth ``phi`` becomes a point at range
``r = v tau`` (``v`` the forward speed when it was seen: ``tau = L / v``, eq. 15) in the robot
frame (REP-103: x forward, y left, m). Odometry moves every point by the inverse of the
robot's motion; a point's weight decays as ``exp(-age / decay_s)`` and it is forgotten after
``max_age_s`` (the world changes, and odometry drifts). :meth:`ObstacleMemory.estimates` reads
the memory back as :class:`~.avoidance.DirectionEstimate` s -- per direction, the nearest
remembered point inside a sector, its time ``r / v`` at the current speed and the processor's
level -- which a controller considers beside the live ones.

Bad input never leaves stale obstacles: odometry that is not finite, goes back in time, jumps
further than ``max_step_m`` / ``max_step_rad`` in one update or comes after a gap longer than
``max_gap_s`` empties the memory, with a counted, logged reason (:attr:`ObstacleMemory.events`,
:attr:`ObstacleMemory.cleared`); an estimate stamped before the last odometry it would be
placed with is refused the same way.
"""
from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from ttimpact_ros.processing.avoidance import DirectionEstimate, level_of, wrap_deg
from ttimpact_ros.processing.estimation import LEVEL_UNKNOWN

__all__ = ["MemoryConfig", "ObstacleMemory", "SpeedLag"]


class SpeedLag:
    """Whether the forward speed has been steady over the estimates' lag, and its value.

    The range of an estimate is ``v tau``; a readout that low-passes its rate ``v / L`` with
    a time constant ``T`` reads ``v_T / L`` (``v_T`` the speed through the same first-order
    low-pass), and at the start, where its low-pass is seeded, something between. Either
    way, while the robot accelerates or brakes no single speed turns its seconds into the
    range: with the raw speed a braking robot places every surface too near (``v`` falls at
    once, ``tau`` only after ``T``) and stops for obstacles it made up, with the lagged one an
    accelerating robot does the same. So a range is taken only while the raw and the lagged
    speed agree within ``tolerance`` (:meth:`range_speed`); the memory keeps what it had
    meanwhile. ``tau_s = 0``: the raw speed is always steady (an estimate without lag, e.g.
    the truth)."""

    def __init__(self, tau_s: float, tolerance: float = 0.15) -> None:
        tau, tol = float(tau_s), float(tolerance)
        if not (math.isfinite(tau) and tau >= 0.0):
            raise ValueError(f"SpeedLag tau_s must be finite and >= 0, got {tau_s!r}")
        if not (math.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"SpeedLag tolerance must be finite and >= 0, got {tolerance!r}")
        self.tau_s, self.tolerance = tau, tol
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self.value = math.nan
        self.raw = math.nan

    def update(self, stamp_s: float, speed_m_s: float) -> float:
        """The lagged speed at ``stamp_s`` after the raw ``speed_m_s``; a stamp that goes back
        or a speed that is not finite restarts it (NaN until a finite speed comes)."""
        t, v = float(stamp_s), float(speed_m_s)
        if not (math.isfinite(t) and math.isfinite(v)) or (self._t is not None and t < self._t):
            self.reset()
            if not (math.isfinite(t) and math.isfinite(v)):
                return self.value
        if self._t is None or self.tau_s == 0.0 or not math.isfinite(self.value):
            self.value = v
        else:
            a = 1.0 - math.exp(-(t - self._t) / self.tau_s)
            self.value += a * (v - self.value)
        self._t, self.raw = t, v
        return self.value

    def range_speed(self) -> float | None:
        """The speed to turn the latest seconds into ranges, or None while the speed is
        changing (the raw and lagged speeds differ by more than ``tolerance`` of the
        larger) or unknown."""
        v, vl = self.raw, self.value
        if not (math.isfinite(v) and math.isfinite(vl)):
            return None
        if abs(v - vl) > self.tolerance * max(abs(v), abs(vl)):
            return None
        return vl


@dataclass(frozen=True)
class MemoryConfig:
    """The memory's settings (SI units, degrees)."""

    decay_s: float = 2.0          # a point's weight: exp(-age / decay_s)
    max_age_s: float = 4.0        # forgotten after this
    min_confidence: float = 0.5   # estimates below it are not remembered
    min_speed_m_s: float = 0.05   # below it v tau says nothing about the range
    max_range_m: float = 2.0      # farther points are not kept (nothing to avoid yet)
    max_points: int = 2000        # the oldest go first beyond this
    max_step_m: float = 0.5       # one odometry update moving farther empties the memory
    max_step_rad: float = 1.0     # ... or turning further
    max_gap_s: float = 1.0        # ... or coming after a longer gap
    sector_deg: float = 11.25     # half-width of the sector a direction reads

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"MemoryConfig.{f.name} must be a finite number, got {v!r}")
        for name in ("decay_s", "max_age_s", "max_range_m", "max_step_m", "max_step_rad",
                     "max_gap_s", "sector_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MemoryConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"MemoryConfig.min_confidence must be in [0, 1], got "
                             f"{self.min_confidence!r}")
        if self.min_speed_m_s < 0 or int(self.max_points) != self.max_points or \
                self.max_points < 1:
            raise ValueError("MemoryConfig.min_speed_m_s must be >= 0 and max_points an "
                             "integer >= 1")


class ObstacleMemory:
    """Remembered obstacle points in the robot frame (module docstring)."""

    def __init__(self, config: MemoryConfig | None = None) -> None:
        self.config = config if config is not None else MemoryConfig()
        self.cleared: Counter[str] = Counter()
        #: the latest (reason, detail) of each refusal or clearing, for the caller's log
        self.events: deque[tuple[str, str]] = deque(maxlen=100)
        self._pose: tuple[float, float, float, float] | None = None   # t, x, y, yaw
        self.clear()

    def clear(self, reason: str = "", detail: str = "") -> None:
        """Forget every point (``reason``: counted in :attr:`cleared`, logged in
        :attr:`events`)."""
        self.x = np.zeros(0)
        self.y = np.zeros(0)
        self.t = np.zeros(0)
        if reason:
            self.cleared[reason] += 1
            self.events.append((reason, detail))

    def __len__(self) -> int:
        return int(self.x.size)

    # -- odometry ----------------------------------------------------------------------
    def move(self, stamp_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """The robot's odometry pose at ``stamp_s`` (any fixed frame): every point moves by the
        inverse of the motion since the last pose. Bad odometry empties the memory (module
        docstring) and restarts it from this pose when the pose itself is usable."""
        c = self.config
        pose = (float(stamp_s), float(x_m), float(y_m), float(yaw_rad))
        if not all(math.isfinite(v) for v in pose):
            self.clear("odometry_invalid", f"odometry not finite: {pose}")
            self._pose = None
            return
        last, self._pose = self._pose, pose
        if last is None:
            return
        dt = pose[0] - last[0]
        dx, dy = pose[1] - last[1], pose[2] - last[2]
        dyaw = math.radians(wrap_deg(math.degrees(pose[3] - last[3])))
        if dt < 0:
            self.clear("time_backwards", f"odometry went back {-dt:.3f} s")
        elif dt > c.max_gap_s:
            self.clear("odometry_gap", f"no odometry for {dt:.2f} s > {c.max_gap_s:g} s")
        elif math.hypot(dx, dy) > c.max_step_m or abs(dyaw) > c.max_step_rad:
            self.clear("odometry_jump", f"odometry jumped {math.hypot(dx, dy):.2f} m, "
                       f"{math.degrees(dyaw):.0f} deg in {dt:.3f} s")
        elif self.x.size:
            # the motion in the old robot frame, then the points into the new one
            ca, sa = math.cos(last[3]), math.sin(last[3])
            fx, fy = ca * dx + sa * dy, -sa * dx + ca * dy
            px, py = self.x - fx, self.y - fy
            cb, sb = math.cos(dyaw), math.sin(dyaw)
            self.x, self.y = cb * px + sb * py, -sb * px + cb * py

    # -- what the fields saw -------------------------------------------------------------
    def add(self, stamp_s: float, estimates: Sequence[DirectionEstimate],
            speed_m_s: float) -> int:
        """Remember the confident, finite estimates of one frame seen at forward speed
        ``speed_m_s``; returns how many points were added. An estimate stamped before the
        last odometry pose is refused (the motion since is not known)."""
        c = self.config
        t, v = float(stamp_s), float(speed_m_s)
        if not (math.isfinite(t) and math.isfinite(v)):
            self.clear("estimate_invalid", f"stamp {stamp_s!r} or speed {speed_m_s!r} not "
                       "finite")
            return 0
        if self._pose is not None and t < self._pose[0] - 1e-9:
            self.events.append(("estimate_late", f"estimates of {t:.3f} s before the last "
                                f"odometry ({self._pose[0]:.3f} s): not remembered"))
            self.cleared["estimate_late"] += 1
            return 0
        if v < c.min_speed_m_s:
            return 0
        az, r = [], []
        for e in estimates:
            tau = e.time_to_impact_s
            if math.isfinite(tau) and e.confidence >= c.min_confidence and \
                    v * tau <= c.max_range_m:
                az.append(math.radians(e.azimuth_deg))
                r.append(v * tau)
        if not r:
            return 0
        a, rr = np.asarray(az), np.asarray(r)
        self.x = np.concatenate([self.x, rr * np.cos(a)])
        self.y = np.concatenate([self.y, rr * np.sin(a)])
        self.t = np.concatenate([self.t, np.full(rr.size, t)])
        if self.x.size > c.max_points:
            keep = slice(self.x.size - int(c.max_points), None)
            self.x, self.y, self.t = self.x[keep], self.y[keep], self.t[keep]
        return int(rr.size)

    def forget(self, now_s: float) -> None:
        """Drop the points older than ``max_age_s`` (and any from the future: a clock
        mismatch)."""
        age = float(now_s) - self.t
        keep = (age <= self.config.max_age_s) & (age >= -1e-9)
        if not keep.all():
            self.x, self.y, self.t = self.x[keep], self.y[keep], self.t[keep]

    # -- read back -----------------------------------------------------------------------
    def points(self, now_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, weight)`` of the points still remembered at ``now_s`` (robot frame, m;
        weight ``exp(-age / decay_s)``), what :class:`~.local_planner.LocalPlanner` plans
        against."""
        self.forget(now_s)
        weight = np.exp(-(float(now_s) - self.t) / self.config.decay_s)
        return self.x.copy(), self.y.copy(), weight

    def estimates(self, now_s: float, speed_m_s: float, azimuths_deg: Sequence[float],
                  thresholds: tuple[float, float, float]) -> list[DirectionEstimate]:
        """Per direction of ``azimuths_deg``: the nearest remembered point within
        ``sector_deg`` of it whose weight is still at least ``min_confidence``, as a time at
        the current speed (``+inf`` when still), the processor's level for ``thresholds``
        (alert, warning, monitor) and its weight as the confidence; UNKNOWN where the sector
        holds no such point."""
        self.forget(now_s)
        v = float(speed_m_s)
        rng = np.hypot(self.x, self.y)
        bearing = np.degrees(np.arctan2(self.y, self.x))
        weight = np.exp(-(float(now_s) - self.t) / self.config.decay_s)
        fresh = weight >= self.config.min_confidence
        out = []
        for a in azimuths_deg:
            d = np.abs((bearing - float(a) + 180.0) % 360.0 - 180.0)
            inside = np.flatnonzero((d <= self.config.sector_deg) & fresh)
            if inside.size == 0:
                out.append(DirectionEstimate(float(a), math.nan, LEVEL_UNKNOWN, 0.0))
                continue
            k = inside[int(np.argmin(rng[inside]))]
            tau = float(rng[k]) / v if v > 0 else math.inf
            out.append(DirectionEstimate(float(a), tau, level_of(tau, *thresholds),
                                         float(weight[k])))
        return out

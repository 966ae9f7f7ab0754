"""The camera's yaw at each image stamp from gyro / odometry yaw rates (no rclpy), for the
pipeline's rotation compensation (:mod:`ttimpact_ros.core.derotation`).

The pipeline needs the yaw up to a constant: what matters is how far the camera turned between
frames. So the yaw is the integral of the measured yaw rate (``nav_msgs/Odometry``
``twist.twist.angular.z`` or ``sensor_msgs/Imu`` ``angular_velocity.z``, REP-103), never a
pose's yaw, which a localisation correction may make jump -- a jump would read as a fast
turn. The integral is piecewise linear in the rate samples (trapezoids); a stamp between two
samples interpolates, a stamp after the newest sample extrapolates that sample's rate for up
to ``max_age_s``. Older than that, the odometry is *stale*: the yaw is held (as if the camera
had stopped turning), so the compensation falls back to none without a jump, and
:meth:`YawIntegrator.at` says so; when samples come again, the integral goes on from the held
value. A stamp before the oldest kept sample (older than ``horizon_s``) is answered with the
oldest sample's yaw, also flagged stale.

Bad samples (non-finite stamp or rate) raise ``ValueError``; a sample older than the newest
is dropped and counted (``out_of_order``); a clock jump back by more than ``horizon_s``
(a bag loop, a simulator restart) starts the integral anew from the held yaw.

:class:`FrameYaw` hands the pipeline one yaw per frame from one or more such sources
(odometry, a gyro: :mod:`.gyro`), each with its own arbitrary zero: a frame's yaw is the
previous frame's plus the turn between the two stamps, taken from the first source in order
that covers both; a frame no source covers keeps the previous yaw (no compensation for that
frame, reported as such), so changing source or losing one never makes the yaw jump.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Mapping, Protocol


@dataclass(frozen=True)
class YawReading:
    """The yaw (rad, REP-103, arbitrary zero) at a stamp and whether the odometry covered
    it (``fresh``)."""

    yaw_rad: float
    fresh: bool


class YawIntegrator:
    """Yaw-rate samples -> the integrated yaw at any recent stamp (module doc)."""

    def __init__(self, max_age_s: float = 0.2, horizon_s: float = 5.0) -> None:
        if not (math.isfinite(max_age_s) and max_age_s >= 0.0):
            raise ValueError(f"max_age_s must be finite and >= 0, got {max_age_s!r}")
        if not (math.isfinite(horizon_s) and horizon_s > 0.0):
            raise ValueError(f"horizon_s must be finite and > 0, got {horizon_s!r}")
        self.max_age_s = float(max_age_s)
        self.horizon_s = float(horizon_s)
        self.out_of_order = 0
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget the samples; the yaw starts again at 0."""
        self._t: list[float] = []
        self._rate: list[float] = []
        self._yaw: list[float] = []      # the integral at each sample
        self._held = 0.0

    def __len__(self) -> int:
        return len(self._t)

    @property
    def newest_s(self) -> float | None:
        """The newest sample's stamp (``None`` before any)."""
        return self._t[-1] if self._t else None

    def add(self, stamp_s: float, yaw_rate_rad_s: float) -> None:
        """One yaw-rate sample (rad/s, REP-103: counter-clockwise positive) at ``stamp_s``."""
        t, w = float(stamp_s), float(yaw_rate_rad_s)
        if not (math.isfinite(t) and math.isfinite(w)):
            raise ValueError(f"yaw-rate sample must be finite, got stamp {stamp_s!r}, "
                             f"rate {yaw_rate_rad_s!r}")
        if self._t and t < self._t[-1] - self.horizon_s:
            # the clock jumped back: a new stream, continuing from where the yaw was held
            self._held = self._yaw[-1]
            self._t, self._rate, self._yaw = [], [], []
            self.restarts += 1
        if self._t and t <= self._t[-1]:
            self.out_of_order += 1
            return
        if not self._t:
            yaw = self._held
        else:
            t0, w0, y0 = self._t[-1], self._rate[-1], self._yaw[-1]
            if t - t0 > self.max_age_s:
                yaw = y0 + w0 * self.max_age_s   # a gap: the rate is trusted max_age_s only
            else:
                yaw = y0 + 0.5 * (w0 + w) * (t - t0)
        self._t.append(t)
        self._rate.append(w)
        self._yaw.append(yaw)
        while self._t[0] < t - self.horizon_s:
            del self._t[0], self._rate[0], self._yaw[0]

    def at(self, stamp_s: float) -> YawReading:
        """The yaw at ``stamp_s`` (module doc); before any sample: 0 (or the held yaw), not
        fresh."""
        t = float(stamp_s)
        if not self._t:
            return YawReading(self._held, False)
        if t < self._t[0]:
            return YawReading(self._yaw[0], False)
        i = bisect.bisect_right(self._t, t) - 1
        t0, w0, y0 = self._t[i], self._rate[i], self._yaw[i]
        if i + 1 < len(self._t):
            t1, w1 = self._t[i + 1], self._rate[i + 1]
            if t1 - t0 > self.max_age_s:                  # inside a gap of the odometry
                dt = min(t - t0, self.max_age_s)
                return YawReading(y0 + w0 * dt, t - t0 <= self.max_age_s)
            # the rate is linear between the samples: integrate it exactly
            f = (t - t0) / (t1 - t0)
            w_t = w0 + f * (w1 - w0)
            return YawReading(y0 + 0.5 * (w0 + w_t) * (t - t0), True)
        age = t - t0
        return YawReading(y0 + w0 * min(age, self.max_age_s), age <= self.max_age_s)


class YawSource(Protocol):
    """Anything that answers the yaw at a stamp (:class:`YawIntegrator`, :class:`.gyro.GyroYaw`)."""

    def at(self, stamp_s: float) -> YawReading: ...


@dataclass(frozen=True)
class FrameYawReading:
    """A frame's yaw (rad, arbitrary zero) and the source of its turn since the previous
    frame (``None``: no source covered the frame; the yaw was held)."""

    yaw_rad: float
    source: str | None


class FrameYaw:
    """One yaw per frame from several sources, the first fresh one in ``sources``' order
    winning (module doc)."""

    def __init__(self, sources: Mapping[str, YawSource]) -> None:
        if not sources:
            raise ValueError("FrameYaw needs at least one source")
        self.sources = dict(sources)
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (the sources keep their samples)."""
        self.yaw_rad = 0.0
        self._prev: float | None = None

    def at(self, stamp_s: float) -> FrameYawReading:
        """The yaw of the frame stamped ``stamp_s``: the previous frame's plus the turn
        between them from the first source that covers both stamps (the first frame: the
        first source covering it, no turn yet)."""
        t, prev = float(stamp_s), self._prev
        self._prev = t
        if prev is not None and not t > prev:
            return FrameYawReading(self.yaw_rad, None)   # a repeated or backward stamp
        for name, src in self.sources.items():
            now = src.at(t)
            if not now.fresh:
                continue
            if prev is not None:
                before = src.at(prev)
                if not before.fresh:
                    continue
                self.yaw_rad += now.yaw_rad - before.yaw_rad
            return FrameYawReading(self.yaw_rad, name)
        return FrameYawReading(self.yaw_rad, None)

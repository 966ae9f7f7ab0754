"""The avoidance benchmark's robot: a planar unicycle with acceleration limits."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ttimpact_ros.sim.motion import Pose2D

__all__ = ["Unicycle"]


@dataclass
class Unicycle:
    """Planar unicycle: pose (mm, rad), forward speed (m/s) and yaw rate (rad/s).

    :meth:`step` moves the commands towards the requested ones within the acceleration
    limits, then integrates the arc exactly over ``dt`` with the new speed and yaw rate.
    Negative speed commands are clamped to 0 (the benchmark's robot does not reverse).
    """

    x_mm: float = 0.0
    y_mm: float = 0.0
    heading_rad: float = 0.0
    v_m_s: float = 0.0
    w_rad_s: float = 0.0
    max_accel_m_s2: float = math.inf
    max_yaw_accel_rad_s2: float = math.inf

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x_mm, self.y_mm, self.heading_rad)

    def step(self, v_cmd_m_s: float, w_cmd_rad_s: float, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt must be > 0, got {dt_s}")
        if not (math.isfinite(v_cmd_m_s) and math.isfinite(w_cmd_rad_s)):
            raise ValueError(f"commands must be finite, got {v_cmd_m_s}, {w_cmd_rad_s}")
        dv = max(0.0, v_cmd_m_s) - self.v_m_s
        lim = self.max_accel_m_s2 * dt_s
        self.v_m_s += max(-lim, min(lim, dv))
        dw = w_cmd_rad_s - self.w_rad_s
        lim = self.max_yaw_accel_rad_s2 * dt_s
        self.w_rad_s += max(-lim, min(lim, dw))
        v_mm = self.v_m_s * 1000.0
        h0, w = self.heading_rad, self.w_rad_s
        h1 = h0 + w * dt_s
        if abs(w) < 1e-9:
            self.x_mm += v_mm * dt_s * math.cos(h0)
            self.y_mm += v_mm * dt_s * math.sin(h0)
        else:
            self.x_mm += v_mm / w * (math.sin(h1) - math.sin(h0))
            self.y_mm -= v_mm / w * (math.cos(h1) - math.cos(h0))
        self.heading_rad = math.atan2(math.sin(h1), math.cos(h1))

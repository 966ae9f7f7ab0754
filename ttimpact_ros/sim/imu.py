"""A simulated MEMS gyro: the body's angular velocity as a cheap IMU reports it.

The model is the usual one of IMU integrators (the IEEE Std 952 rate gyro terms as Kalibr
and most visual-inertial pipelines state them), per axis and sample of period ``dt``::

    omega_meas = R^T omega_body + b + n_w * sigma_w / sqrt(dt)
    b         <- b + n_b * sigma_b * sqrt(dt)                  (the bias's random walk)

with ``n_w``, ``n_b`` independent standard normal draws, ``sigma_w`` the white-noise density
(rad/s/sqrt(Hz), the angle random walk) and ``sigma_b`` the bias instability's random walk
(rad/s^2/sqrt(Hz), 0: a constant bias). ``R`` is the IMU's orientation in the body (camera)
frame (:func:`rpy_matrix`: fixed-axis roll, pitch, yaw), so the reading is in the IMU's own
frame, as ``sensor_msgs/Imu`` carries it.

The defaults are a cheap gyro, on the pessimistic side: 0.5 deg/s of bias on the yaw axis
(a consumer MEMS part's zero-rate offset after soldering is of that order, up to a few deg/s),
0.005 rad/s/sqrt(Hz) white noise (0.29 deg/s/sqrt(Hz): 20-60 x the datasheet noise densities
of consumer MEMS gyros, 0.005-0.014 deg/s/sqrt(Hz), leaving room for vibration and a poor
mounting), no bias walk. The other axes' biases are smaller and of other signs, so that a
tilted mount mixes different biases into the camera's yaw rate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from .motion import Trajectory

__all__ = ["GyroSpec", "SimGyro", "gyro_samples", "rpy_matrix"]


def rpy_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``Rz(yaw) @ Ry(pitch) @ Rx(roll)``: fixed-axis roll, then pitch, then yaw (URDF
    ``<origin rpy>``, tf2 ``setRPY``); maps a vector in the rotated frame into the
    reference frame."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True)
class GyroSpec:
    """A gyro's error terms (module doc) and its mounting and sample rate."""

    bias_rad_s: tuple[float, float, float] = (math.radians(-0.3), math.radians(0.2),
                                              math.radians(0.5))
    noise_density: float = 0.005          # rad/s/sqrt(Hz)
    bias_walk: float = 0.0                # rad/s^2/sqrt(Hz)
    rate_hz: float = 200.0
    mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        values = (*self.bias_rad_s, self.noise_density, self.bias_walk, self.rate_hz,
                  *self.mount_rpy_rad)
        if len(self.bias_rad_s) != 3 or len(self.mount_rpy_rad) != 3 or \
                not all(math.isfinite(v) for v in values):
            raise ValueError(f"gyro spec must hold finite 3-vectors and numbers: {self!r}")
        if self.noise_density < 0 or self.bias_walk < 0 or not self.rate_hz > 0:
            raise ValueError(f"gyro noise terms must be >= 0 and rate_hz > 0: {self!r}")

    def to_dict(self) -> dict[str, object]:
        return {"bias_rad_s": list(self.bias_rad_s), "noise_density_rad_s_sqrt_hz":
                self.noise_density, "bias_walk_rad_s2_sqrt_hz": self.bias_walk,
                "rate_hz": self.rate_hz, "mount_rpy_rad": list(self.mount_rpy_rad)}


class SimGyro:
    """A gyro of ``spec`` with its own noise stream (``seed``)."""

    def __init__(self, spec: GyroSpec | None = None, seed: int = 0) -> None:
        self.spec = spec if spec is not None else GyroSpec()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6779726F]))
        self._r_t = rpy_matrix(*self.spec.mount_rpy_rad).T      # body -> IMU frame
        self.bias = np.asarray(self.spec.bias_rad_s, dtype=float).copy()

    def measure(self, omega_body: np.ndarray | tuple[float, float, float],
                dt_s: float) -> np.ndarray:
        """The reading (rad/s, IMU frame) of a sample averaging ``omega_body`` (rad/s, body
        frame) over ``dt_s``; the bias walks on by ``dt_s``."""
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        s = self.spec
        noise = self._rng.standard_normal(3) * (s.noise_density / math.sqrt(dt_s))
        out = self._r_t @ np.asarray(omega_body, dtype=float) + self.bias + noise
        if s.bias_walk:
            self.bias = self.bias + self._rng.standard_normal(3) * s.bias_walk * math.sqrt(dt_s)
        return out


def gyro_samples(traj: Trajectory, gyro: SimGyro, t_end_s: float, *,
                 t_start_s: float = 0.0) -> Iterator[tuple[float, np.ndarray]]:
    """``(stamp, reading)`` of ``gyro`` riding on ``traj`` at the gyro's rate, for stamps in
    ``(t_start_s, t_end_s]``: each sample averages the body's yaw rate over its period (the
    heading change over it; a planar trajectory turns about z only)."""
    dt = 1.0 / gyro.spec.rate_hz
    j = math.floor(t_start_s * gyro.spec.rate_hz + 1e-9) + 1
    while j * dt <= t_end_s + 1e-12:
        t = j * dt
        h0, h1 = traj.pose(max(0.0, t - dt)).heading_rad, traj.pose(t).heading_rad
        w = math.atan2(math.sin(h1 - h0), math.cos(h1 - h0)) / dt
        yield t, gyro.measure((0.0, 0.0, w), dt)
        j += 1

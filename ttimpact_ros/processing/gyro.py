"""A gyro's angular velocity -> the camera's yaw at each image stamp (no rclpy), for the
pipeline's rotation compensation (:mod:`ttimpact_ros.core.derotation`).

Three steps, each a class here:

1. **Mount** (:class:`GyroMount`): ``sensor_msgs/Imu`` gives the angular velocity in the
   IMU's own frame. The mount is the IMU frame's orientation in the camera's body frame
   (REP-103: x forward, y left, z up, z along the annular lens's axis) as fixed-axis roll,
   pitch, yaw: ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (:func:`ttimpact_ros.sim.imu.rpy_matrix`,
   which the simulated gyro shares), the convention of a URDF joint's ``<origin rpy="...">``
   and of ``tf2``'s ``setRPY``, i.e. what
   ``ros2 run tf2_ros static_transform_publisher --frame-id camera --child-frame-id imu
   --roll R --pitch P --yaw Y`` publishes. The yaw rate the derotation needs is the camera
   z component of ``R @ omega_imu``. An IMU mounted upside down is ``roll = pi`` (its z rate
   changes sign); the mount's yaw alone leaves the z rate unchanged.
2. **Bias** (:class:`GyroBias`): a MEMS gyro reads a rate of a fraction of a degree per
   second (up to a few) when nothing turns, and that bias drifts with temperature. It is
   estimated while the camera is still, decided from the gyro itself: over the last
   ``window_s`` of samples the rate's mean lies within ``max_bias_rad_s`` of zero and its
   standard deviation is below ``still_std_rad_s`` (white noise only, no changing turn). The
   pipeline's own image cannot decide it: with compensation on its images are already
   derotated by this very gyro, so a turn the gyro reads correctly looks still to it. While
   still, the bias is the mean of the still samples (each within 3 standard deviations of its
   window's mean, judged when it reaches the window's middle, so that half a window of still
   samples lies on either side: the edges of a turn are left out) weighted by
   ``exp(-age / tau_s)``: every still sample counts at start-up, and a drifting bias is
   followed over ``tau_s``. A steady
   turn slower than ``max_bias_rad_s`` cannot be told from bias by a gyro alone: such a turn
   held for longer than ``window_s`` is partly taken as bias (at most ``max_bias_rad_s``),
   and given back once the camera is still again.
3. **Integration** (:class:`~.yaw.YawIntegrator`): the camera z rate minus the bias is
   integrated to the yaw at any recent stamp, with its rules for gaps, stale data, stamps
   out of order and clock jumps. A stamp more than ``max_age_s`` after the newest sample is
   stale (:attr:`~.yaw.YawReading.fresh` false).

:class:`GyroYaw` chains the three.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping, Sequence

from ttimpact_ros.sim.imu import rpy_matrix

from .yaw import YawIntegrator, YawReading

#: The processor parameters the gyro path reads (:meth:`GyroYaw.from_values`).
GYRO_PARAMETERS: tuple[str, ...] = (
    "imu_mount_roll_deg", "imu_mount_pitch_deg", "imu_mount_yaw_deg", "gyro_still_window_s",
    "gyro_still_std_rad_s", "gyro_max_bias_rad_s", "gyro_bias_tau_s", "max_imu_age_s")


class GyroMount:
    """The IMU's orientation in the camera frame (module doc, step 1)."""

    def __init__(self, roll_rad: float = 0.0, pitch_rad: float = 0.0,
                 yaw_rad: float = 0.0) -> None:
        angles = (float(roll_rad), float(pitch_rad), float(yaw_rad))
        if not all(math.isfinite(a) for a in angles):
            raise ValueError(f"mount angles must be finite, got {angles!r}")
        self.rpy_rad = angles
        # only the camera z row is needed: yaw rate = R[2] . omega_imu
        self._z_row = rpy_matrix(*angles)[2].copy()

    def yaw_rate(self, omega_imu: Sequence[float]) -> float:
        """The camera's yaw rate (rad/s, REP-103) from the IMU-frame angular velocity."""
        wx, wy, wz = (float(v) for v in omega_imu)
        r = self._z_row
        return float(r[0] * wx + r[1] * wy + r[2] * wz)


class GyroBias:
    """The gyro's yaw-rate bias, learnt while the camera is still (module doc, step 2).

    Parameters
    ----------
    window_s : float
        Span of recent samples whose statistics decide stillness.
    still_std_rad_s : float
        Largest standard deviation of the rate over the window that counts as still: above
        the gyro's white noise per sample (noise density x sqrt(sample rate)), below a
        changing turn.
    max_bias_rad_s : float
        Largest window mean that can be bias; a faster mean is a turn.
    tau_s : float
        Time constant of the bias's forgetting (still time, s).
    """

    def __init__(self, *, window_s: float = 1.0, still_std_rad_s: float = 0.1,
                 max_bias_rad_s: float = 0.035, tau_s: float = 60.0) -> None:
        for name, v in (("window_s", window_s), ("still_std_rad_s", still_std_rad_s),
                        ("max_bias_rad_s", max_bias_rad_s), ("tau_s", tau_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        self.window_s, self.still_std_rad_s = float(window_s), float(still_std_rad_s)
        self.max_bias_rad_s, self.tau_s = float(max_bias_rad_s), float(tau_s)
        self.reset()

    def reset(self) -> None:
        """Forget the samples and the bias (0 until the camera is still)."""
        self._win: deque[tuple[float, float]] = deque()
        self._pending: deque[tuple[float, float, float]] = deque()   # (t, rate, dt) to judge
        self._sum = self._sum2 = 0.0
        self._w_sum = self._w = 0.0      # the forgetting mean's weighted sum and weight
        self._last_t: float | None = None
        #: the bias in use (rad/s)
        self.bias_rad_s = 0.0
        #: whether the window ending at the newest sample was still
        self.still = False
        #: still time the bias was learnt from (s, not forgotten)
        self.still_s = 0.0

    def add(self, stamp_s: float, rate_rad_s: float) -> float:
        """One yaw-rate sample (stamps increasing); returns the bias in use after it.

        A sample is judged when it reaches the middle of the window: it is learnt if the
        window is still then, i.e. with half a window of still samples on either side (a
        window ending at the sample itself would still look still at the start of a turn
        and take the turn's first samples for bias)."""
        t, w = float(stamp_s), float(rate_rad_s)
        dt = 0.0 if self._last_t is None else t - self._last_t
        if dt < 0.0 or dt > self.window_s:
            self._clear_window()         # a gap or a new stream: stillness starts over
            dt = 0.0
        self._last_t = t
        self._win.append((t, w))
        self._pending.append((t, w, dt))
        self._sum += w
        self._sum2 += w * w
        while self._win[0][0] < t - self.window_s:
            _, old = self._win.popleft()
            self._sum -= old
            self._sum2 -= old * old
        self.still = self._window_still(t)
        while self._pending and self._pending[0][0] <= t - 0.5 * self.window_s:
            _, wp, dtp = self._pending.popleft()
            if self.still and dtp > 0.0 and self._typical(wp):
                keep = math.exp(-dtp / self.tau_s)
                self._w_sum = self._w_sum * keep + wp * dtp
                self._w = self._w * keep + dtp
                self.bias_rad_s = self._w_sum / self._w
                self.still_s += dtp
        return self.bias_rad_s

    def _clear_window(self) -> None:
        self._win.clear()
        self._pending.clear()
        self._sum = self._sum2 = 0.0

    def _typical(self, w: float) -> bool:
        """Whether ``w`` lies within 3 standard deviations of the window's mean (a single
        spike is no bias)."""
        n = len(self._win)
        mean = self._sum / n
        var = max(0.0, self._sum2 / n - mean * mean) * n / (n - 1)
        return abs(w - mean) <= 3.0 * math.sqrt(var) + 1e-9

    def _window_still(self, t: float) -> bool:
        n = len(self._win)
        if n < 3 or t - self._win[0][0] < 0.9 * self.window_s:
            return False                 # too little of the window to judge
        mean = self._sum / n
        var = max(0.0, self._sum2 / n - mean * mean) * n / (n - 1)
        return abs(mean) <= self.max_bias_rad_s and math.sqrt(var) <= self.still_std_rad_s


class GyroYaw:
    """IMU angular velocities -> the camera's yaw at image stamps (module doc): the mount,
    the bias learnt while still, the integral.

    Parameters
    ----------
    mount : GyroMount, optional
        The IMU's orientation in the camera frame (default: aligned).
    bias : GyroBias, optional
        The bias estimator (default :class:`GyroBias` ``()``).
    max_age_s : float
        An image stamp more than this after the newest sample is stale
        (:class:`~.yaw.YawIntegrator`).
    """

    def __init__(self, mount: GyroMount | None = None, bias: GyroBias | None = None, *,
                 max_age_s: float = 0.1, horizon_s: float = 5.0) -> None:
        self.mount = mount if mount is not None else GyroMount()
        self.bias = bias if bias is not None else GyroBias()
        self.integrator = YawIntegrator(max_age_s=max_age_s, horizon_s=horizon_s)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> "GyroYaw":
        """The gyro path the processor's parameters describe (``imu_mount_*_deg``,
        ``gyro_*``, ``max_imu_age_s``: :mod:`.processor_schema`)."""
        mount = GyroMount(*(math.radians(float(values[f"imu_mount_{a}_deg"]))
                            for a in ("roll", "pitch", "yaw")))
        bias = GyroBias(window_s=float(values["gyro_still_window_s"]),
                        still_std_rad_s=float(values["gyro_still_std_rad_s"]),
                        max_bias_rad_s=float(values["gyro_max_bias_rad_s"]),
                        tau_s=float(values["gyro_bias_tau_s"]))
        return cls(mount, bias, max_age_s=float(values["max_imu_age_s"]))

    @property
    def max_age_s(self) -> float:
        return self.integrator.max_age_s

    @max_age_s.setter
    def max_age_s(self, value: float) -> None:
        self.integrator.max_age_s = float(value)

    def add(self, stamp_s: float, omega_imu: Sequence[float]) -> None:
        """One angular-velocity sample (rad/s, the IMU's frame) at ``stamp_s``; non-finite
        values raise ``ValueError`` (nothing is changed)."""
        t = float(stamp_s)
        rate = self.mount.yaw_rate(omega_imu)
        if not (math.isfinite(t) and math.isfinite(rate)):
            raise ValueError(f"gyro sample must be finite, got stamp {stamp_s!r}, "
                             f"angular velocity {tuple(omega_imu)!r}")
        newest = self.integrator.newest_s
        if newest is None or t > newest or t < newest - self.integrator.horizon_s:
            bias = self.bias.add(t, rate)   # (an out-of-order sample teaches nothing)
        else:
            bias = self.bias.bias_rad_s
        self.integrator.add(t, rate - bias)

    def at(self, stamp_s: float) -> YawReading:
        """The yaw at ``stamp_s`` (:meth:`.yaw.YawIntegrator.at`)."""
        return self.integrator.at(stamp_s)

"""Odometry fusion: per-direction times to impact -> ``sensor_msgs/LaserScan`` ranges (no rclpy).

Geometry
--------
The processor's time to impact of a receptive field at azimuth ``phi`` is ``tau = L / v``
(docs interfaces; ``evaluate/closed_loop/runs.py``'s ground truth): ``L`` the horizontal range to the
first surface along ``phi``, ``v`` the camera's forward speed. Its calibration was fitted
under pure forward translation, where the optic flow at ``phi`` is ``v sin(phi) / L`` and the
optical scaling (eq. 6-9) divides out the ``sin(phi)``. Hence, with ``v`` from odometry,

    range(phi) = v * tau(phi)                                                     (1)

- ``v`` is the camera's forward speed: the odometry twist (``nav_msgs/Odometry.twist``, in
  the ``child_frame_id`` body frame, REP-105) projected onto the camera's heading,
  ``v = vx cos(yaw) + vy sin(yaw)``, ``yaw`` the camera's mounting yaw in the body frame
  (``camera_yaw_deg``; 0 = the camera's azimuth 0 looks along the body's +x). The lever arm
  of a camera off the rotation centre is neglected (it adds ``omega x r`` to the camera's
  velocity; small while the rotation gate below holds).
- Lateral speed (``u = -vx sin(yaw) + vy cos(yaw)``) turns the direction of travel by
  ``beta = atan2(u, v)``: the flow at ``phi`` becomes ``|V| sin(phi - beta) / L`` and (1) is
  wrong by ``sin(phi - beta) / sin(phi)`` -- without bound near the heading. Beyond
  ``max_sideslip_deg`` every beam is NaN (the forward-translation calibration does not
  apply; a holonomic base moving sideways needs its own calibration).
- Rotation at yaw rate ``omega`` adds a flow ``omega`` at every azimuth, which the
  forward-translation calibration reads as approach (or, on the other side, cancels). The
  ratio of rotational to translational flow at ``phi`` is ``|omega| L / (v |sin phi|) =
  |omega| tau / |sin phi|``; a beam whose ratio exceeds ``max_rotation_flow_ratio`` is NaN
  (for a ``+inf`` estimate the ratio is taken at ``max_tti_s``, the longest time that could
  have been measured). Turning in place therefore gives NaN ranges, not numbers.
- Reversing (``v < 0``) or creeping (``|v| < min_speed_m_s``): NaN everywhere -- ``tau`` is
  defined for forward motion, and at low speed the flow vanishes and ``v * tau`` is noise.

Beams (LaserScan needs a regular ``angle_increment``)
------------------------------------------------------
A regular grid over the full circle in the camera frame, REP-103 (counter-clockwise from the
heading, +90 deg = left): ``angle_min = -180 deg``, ``angle_increment = angle_increment_deg``
(default 22.5 deg, the ring's spacing), ``n = 360 / angle_increment_deg`` beams,
``angle_max = angle_min + (n - 1) * increment``. Each receptive field goes to the beam
nearest its azimuth (fields farther than half an increment from every beam, which cannot
happen on a regular grid covering the circle, or above ``max_elevation_deg`` are left out);
two fields on one beam give the shorter range (the conservative one). Ranges are *not*
interpolated between fields: that would invent surfaces between two posts.

Values (REP-117)
----------------
``range_max`` is a constant (``range_max_m``), not the speed times the calibrated time: a
consumer keys a sensor by its range (PX4 identifies a sensor by its ``max_distance`` and
keeps a bin's reading unless the new one comes from a sensor of the same or shorter range;
Nav2 projects ``+inf`` to ``range_max``), so a range that moved with the speed would read as
a new sensor at every speed change. ``range_min`` is 0: consumers drop readings below it, and
a short time to impact is the reading that must never be dropped. Speed enters the values
only, through (1):

- finite ``tau`` with ``v * tau <= range_max`` -> ``v * tau``; ``v * tau > range_max`` ->
  ``+inf`` (clipped: nothing within ``range_max``);
- ``tau = +inf`` or ``tau > max_tti_s`` (nothing approaching within the calibrated range)
  certifies the beam clear to ``v * max_tti_s`` only: ``+inf`` while ``v * max_tti_s >=
  range_max``, NaN below that speed (the stretch between ``v * max_tti_s`` and ``range_max``
  is not measured, and ``+inf`` would clear it in a costmap);
- ``tau < min_tti_s`` -> ``-inf`` (too close to measure; with the default ``min_tti_s = 0``
  never). Estimates below the fitted ``tti_range`` are the curve extrapolated, less accurate,
  still reported;
- NaN (unknown estimate, confidence below ``min_confidence``, a beam without a field, no /
  stale odometry, speed below ``min_speed_m_s``, sideslip, rotation) -> NaN -- never a stale
  or made-up number. A robot standing still (or slower than ``min_speed_m_s``) therefore
  publishes scans of NaN beams: no flow, no range.

``max_tti_s`` should equal the processor's calibrated range, ``min(calibration.max_tti_s, the
file's tti_range[1])``; every finite estimate is at or below it. Choose ``range_max_m <=
v_cruise * max_tti_s`` so that at the cruise speed a clear beam is ``+inf``. ``intensities``
carry each beam's confidence (0 for NaN beams).

MAVROS / PX4 layout (:func:`to_mavros`)
---------------------------------------
MAVROS's ``obstacle_distance`` plugin copies a LaserScan into MAVLink ``OBSTACLE_DISTANCE``
as it is: ``distances[i] = uint16(ranges[i] * 100)`` (cm) with NaN, negative and values
``>= UINT16_MAX`` cm -- ``+inf`` included -- sent as ``UINT16_MAX`` (unknown),
``increment_f = angle_increment`` in degrees, ``angle_offset = angle_min`` in degrees and
``max_distance = uint16(range_max * 100)``; it assumes the scan is in an FRD frame (angles
clockwise). PX4's collision prevention gives its internal bin at ``a`` degrees clockwise from
the front the element ``ceil(wrap_360(a - angle_offset) / increment)``, reads
``max_distance + 1`` (any reading ``>= max_distance``) as "no obstacle" and ``UINT16_MAX`` as
"unknown". A REP-103 scan would come out mirrored (left and right swapped), shifted by up to
one increment (the ``ceil``), and "nothing within range" would become "unknown".
:func:`to_mavros` therefore

- reorders the beams clockwise (FRD beam ``j`` at ``-180 + j * increment`` degrees: the rear,
  then the right side);
- sets ``angle_min`` half an increment past ``-180`` and repeats beam 0 at the end, so that
  the ``ceil`` gives every PX4 bin the beam nearest its direction (``n + 1`` elements, at
  most 72);
- writes ``+inf`` as ``range_max + 1 cm``, with ``range_max`` half a centimetre above a whole
  centimetre so that MAVROS's truncation gives exactly ``max_distance + 1`` however float32
  rounds.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

#: Why a scan's beams are all NaN ("ok" when the speed is valid).
SCAN_STATUS = ("ok", "no odometry", "odometry stale", "speed below threshold", "sideslip")


@dataclass(frozen=True)
class ScanConfig:
    """The scan node's settings (SI units, degrees); ``nodes/node_params.py: SCAN_PARAMS``
    mirrors them."""

    angle_increment_deg: float = 22.5
    max_odom_age_s: float = 0.5
    min_speed_m_s: float = 0.05
    max_tti_s: float = 10.0
    min_tti_s: float = 0.0
    max_sideslip_deg: float = 10.0
    max_rotation_flow_ratio: float = 0.5
    max_elevation_deg: float = 30.0
    min_confidence: float = 0.0
    camera_yaw_deg: float = 0.0
    range_max_m: float = 2.5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"ScanConfig.{f.name} must be a finite number, got {v!r}")
        inc = self.angle_increment_deg
        n = round(360.0 / inc) if inc > 0 else 0
        if not (0.0 < inc <= 180.0) or abs(n * inc - 360.0) > 1e-6:
            raise ValueError("ScanConfig.angle_increment_deg must divide 360 deg (e.g. 22.5, "
                             f"5, 1), got {inc!r}")
        checks = (("max_odom_age_s", self.max_odom_age_s > 0, "> 0"),
                  ("min_speed_m_s", self.min_speed_m_s > 0, "> 0"),
                  ("max_tti_s", self.max_tti_s > 0, "> 0"),
                  ("min_tti_s", 0 <= self.min_tti_s < self.max_tti_s, ">= 0 and < max_tti_s"),
                  ("max_sideslip_deg", 0 <= self.max_sideslip_deg <= 90, "in [0, 90]"),
                  ("max_rotation_flow_ratio", self.max_rotation_flow_ratio >= 0, ">= 0"),
                  ("max_elevation_deg", 0 <= self.max_elevation_deg <= 90, "in [0, 90]"),
                  ("min_confidence", 0 <= self.min_confidence <= 1, "in [0, 1]"),
                  ("range_max_m", self.range_max_m > 0, "> 0"))
        for name, ok, what in checks:
            if not ok:
                raise ValueError(f"ScanConfig.{name} must be {what}, got {getattr(self, name)!r}")

    @property
    def n_beams(self) -> int:
        return int(round(360.0 / self.angle_increment_deg))


@dataclass(frozen=True)
class Motion:
    """One odometry twist sample: body-frame velocity (REP-103/105) at ``stamp_s``."""

    stamp_s: float
    linear_x_m_s: float
    linear_y_m_s: float = 0.0
    angular_z_rad_s: float = 0.0


class MotionBuffer:
    """The last ``horizon_s`` of odometry; :meth:`at` picks the sample nearest a stamp (the
    image's), so an estimate is scaled by the speed when its image was taken, not the
    newest."""

    def __init__(self, horizon_s: float = 2.0) -> None:
        self.horizon_s = float(horizon_s)
        self._samples: deque[Motion] = deque()

    def add(self, m: Motion) -> None:
        if not all(math.isfinite(v) for v in (m.stamp_s, m.linear_x_m_s, m.linear_y_m_s,
                                              m.angular_z_rad_s)):
            raise ValueError(f"odometry sample must be finite, got {m}")
        if self._samples and m.stamp_s < self._samples[-1].stamp_s - self.horizon_s:
            self._samples.clear()           # the clock jumped back (bag loop, sim restart)
        self._samples.append(m)
        newest = max(s.stamp_s for s in self._samples)
        while self._samples[0].stamp_s < newest - self.horizon_s:
            self._samples.popleft()

    def at(self, stamp_s: float) -> Motion | None:
        if not self._samples:
            return None
        return min(self._samples, key=lambda s: abs(s.stamp_s - stamp_s))

    def __len__(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()


@dataclass(frozen=True)
class Scan:
    """A LaserScan's content (radians, metres; ``ranges``/``intensities`` float32)."""

    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    intensities: np.ndarray
    speed_m_s: float       # the forward speed used (NaN when none is valid)
    status: str            # one of SCAN_STATUS
    beam_of_field: np.ndarray   # beam index per input field (-1: left out)


#: ``OBSTACLE_DISTANCE.distances``: the elements a MAVROS scan may fill without merging.
MAVLINK_OBSTACLE_BINS = 72


def to_mavros(scan: Scan) -> Scan:
    """The scan in the layout MAVROS's ``obstacle_distance`` plugin passes to PX4 unchanged
    (module doc): beams clockwise (FRD) from half an increment past the rear, beam 0 repeated
    at the end, ``+inf`` as ``range_max + 1 cm``. Not a REP-103 scan: publish it only to
    MAVROS (``/mavros/obstacle/send``), in an FRD frame."""
    n = scan.ranges.size
    if n + 1 > MAVLINK_OBSTACLE_BINS:
        raise ValueError(f"the MAVROS layout takes at most {MAVLINK_OBSTACLE_BINS - 1} beams "
                         f"(OBSTACLE_DISTANCE has {MAVLINK_OBSTACLE_BINS} elements), got {n}: "
                         "raise angle_increment_deg")
    order = (n - np.arange(n + 1)) % n      # FRD beam j looks where REP-103 beam n - j does
    ranges = scan.ranges.astype(np.float64)[order]
    intens = scan.intensities[order]
    max_cm = math.floor(scan.range_max * 100.0)
    rmax = (max_cm + 0.5) / 100.0
    ranges = np.where(np.isposinf(ranges), (max_cm + 1.5) / 100.0, np.minimum(ranges, rmax))
    beam_of_field = np.where(scan.beam_of_field >= 0, (n - scan.beam_of_field) % n, -1)
    angle_min = scan.angle_min + 0.5 * scan.angle_increment
    return Scan(angle_min=angle_min, angle_max=angle_min + n * scan.angle_increment,
                angle_increment=scan.angle_increment, range_min=scan.range_min,
                range_max=float(rmax), ranges=ranges.astype(np.float32),
                intensities=intens.astype(np.float32), speed_m_s=scan.speed_m_s,
                status=scan.status, beam_of_field=beam_of_field)


def beam_angles(config: ScanConfig) -> np.ndarray:
    """The beams' angles [rad], ``-pi`` upwards by ``angle_increment_deg``."""
    return np.deg2rad(-180.0 + config.angle_increment_deg * np.arange(config.n_beams))


def forward_speed(motion: Motion, camera_yaw_deg: float = 0.0) -> tuple[float, float]:
    """``(v, u)``: the camera's forward and lateral (left) speed from the body twist."""
    y = math.radians(camera_yaw_deg)
    v = motion.linear_x_m_s * math.cos(y) + motion.linear_y_m_s * math.sin(y)
    u = -motion.linear_x_m_s * math.sin(y) + motion.linear_y_m_s * math.cos(y)
    return v, u


def speed_status(motion: Motion | None, stamp_s: float, config: ScanConfig
                 ) -> tuple[float, str]:
    """``(v, status)``: the forward speed valid for an image at ``stamp_s``, or NaN and why."""
    if motion is None:
        return math.nan, "no odometry"
    if not abs(motion.stamp_s - stamp_s) <= config.max_odom_age_s:
        return math.nan, "odometry stale"
    v, u = forward_speed(motion, config.camera_yaw_deg)
    if not v >= config.min_speed_m_s:
        return math.nan, "speed below threshold"
    if math.degrees(math.atan2(abs(u), v)) > config.max_sideslip_deg:
        return math.nan, "sideslip"
    return v, "ok"


def estimates_to_scan(stamp_s: float, azimuth_deg: np.ndarray, elevation_deg: np.ndarray,
                      time_to_impact_s: np.ndarray, confidence: np.ndarray,
                      motion: Motion | None, config: ScanConfig | None = None) -> Scan:
    """One LaserScan from one estimate set (module doc: geometry, beams, values).

    ``stamp_s`` is the estimates' (the image's) stamp; ``motion`` the odometry sample for it
    (:meth:`MotionBuffer.at`), ``None`` without odometry.
    """
    cfg = config if config is not None else ScanConfig()
    az = np.asarray(azimuth_deg, dtype=np.float64).ravel()
    el = np.asarray(elevation_deg, dtype=np.float64).ravel()
    tau = np.asarray(time_to_impact_s, dtype=np.float64).ravel()
    conf = np.asarray(confidence, dtype=np.float64).ravel()
    if not (az.shape == el.shape == tau.shape == conf.shape):
        raise ValueError(f"estimate arrays differ in length: azimuth {az.size}, elevation "
                         f"{el.size}, time {tau.size}, confidence {conf.size}")
    if not (np.isfinite(az).all() and np.isfinite(el).all()):
        raise ValueError("estimate azimuths and elevations must be finite")
    n = cfg.n_beams
    inc = cfg.angle_increment_deg
    v, status = speed_status(motion, stamp_s, cfg)

    # nearest beam: beam k at -180 + k inc; azimuth wrapped into [-180, 180)
    wrapped = (az + 180.0) % 360.0
    beam = np.rint(wrapped / inc).astype(np.int64) % n
    use = np.abs(el) <= cfg.max_elevation_deg
    beam_of_field = np.where(use, beam, -1)

    # per-field range (REP-117), then the shortest per beam
    with np.errstate(invalid="ignore"):
        ok = use & ~np.isnan(tau) & (conf >= cfg.min_confidence) & (tau >= 0)
        rng = np.full(az.shape, np.nan)
        if status == "ok":
            omega = abs(motion.angular_z_rad_s) if motion is not None else 0.0
            sin_phi = np.abs(np.sin(np.deg2rad(az)))
            tau_eff = np.minimum(tau, cfg.max_tti_s)
            rot_ratio = np.where(sin_phi > 0, omega * tau_eff / np.maximum(sin_phi, 1e-12),
                                 np.where(omega > 0, np.inf, 0.0))
            ok &= rot_ratio <= cfg.max_rotation_flow_ratio
            far = np.inf if v * cfg.max_tti_s >= cfg.range_max_m else np.nan
            rng = np.where(tau > cfg.max_tti_s, far,
                           np.where(tau < cfg.min_tti_s, -np.inf, v * tau))
            rng = np.where(ok, np.where(rng > cfg.range_max_m, np.inf, rng), np.nan)
    ranges = np.full(n, np.nan)
    intens = np.zeros(n)
    order = np.argsort(np.where(np.isnan(rng), np.inf, rng), kind="stable")[::-1]
    for i in order:               # longest first: the shortest valid range is written last
        b = beam_of_field[i]
        if b < 0 or np.isnan(rng[i]):
            continue
        ranges[b], intens[b] = rng[i], conf[i]
    inc_rad = math.radians(inc)
    return Scan(angle_min=-math.pi, angle_max=-math.pi + (n - 1) * inc_rad,
                angle_increment=inc_rad, range_min=0.0, range_max=float(cfg.range_max_m),
                ranges=ranges.astype(np.float32), intensities=intens.astype(np.float32),
                speed_m_s=float(v), status=status, beam_of_field=beam_of_field)

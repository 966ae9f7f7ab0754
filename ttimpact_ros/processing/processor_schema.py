"""The processor's parameter schema (no rclpy import): the core schema plus what the
processor adds (input handling, calibration, alert levels), its defaults per algorithm, its
cross-parameter rules and the reading of ROS parameter files.

The pipeline parameters are the core schema (:data:`ttimpact_ros.core.schema.SCHEMA`); the
entries here are what the processor adds. Both go through
:mod:`ttimpact_ros.nodes.param_bridge` into ROS parameter descriptors, and through
``ttimpact params --yaml`` into ``config/algorithm{1..4}.yaml``, so there is one definition of
every parameter's name, default, range and description. The camera and replay nodes' own
entries (:mod:`ttimpact_ros.nodes.node_params`) are built with the same :class:`NodeParam`.

:class:`NodeParam` adds the kinds ``"string"`` and ``"string_array"`` to the schema's
``float | int | bool | choice``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from ttimpact_ros.core.interpolation import SIGNALS
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM, PAPER_ALGORITHMS
from ttimpact_ros.core.receptive_field import (default_receptive_field_specs,
                                               energy_receptive_field_specs,
                                               parse_receptive_fields)
from ttimpact_ros.core.schema import (ALGORITHMS, SCHEMA, SCHEMA_BY_NAME, Param, preset,
                                     unknown_names, validate)
from ttimpact_ros.io.topics import IMU_TOPIC
from ttimpact_ros.processing.estimation import (AUTO_CALIBRATION, check_level_order, estimators_for,
                                                parameter_calibration)
from ttimpact_ros.processing.readouts import READOUTS


@dataclass(frozen=True)
class NodeParam(Param):
    """A node parameter: :class:`Param` plus the kinds ``string`` and ``string_array``."""

    def validate(self, value: Any) -> Any:
        if self.kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"parameter '{self.name}' must be a string, got {value!r}")
            return value
        if self.kind == "string_array":
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise ValueError(
                    f"parameter '{self.name}' must be a list of strings, got {value!r}")
            return list(value)
        return super().validate(value)


def float_param(name: str, default: float, low: float, high: float, unit: str,
                description: str, *, read_only: bool = False, log: bool = False) -> NodeParam:
    return NodeParam(name, float(default), "float", "node", unit, description, low=low,
                     high=high, log=log, tunable=False, read_only=read_only, source="design")


def int_param(name: str, default: int, low: int, high: int, unit: str, description: str, *,
              read_only: bool = False) -> NodeParam:
    return NodeParam(name, int(default), "int", "node", unit, description, low=low, high=high,
                     tunable=False, read_only=read_only, source="design")


def bool_param(name: str, default: bool, description: str, *,
               read_only: bool = False) -> NodeParam:
    return NodeParam(name, default, "bool", "node", "", description, tunable=False,
                     read_only=read_only, source="design")


def choice_param(name: str, default: Any, choices: tuple[Any, ...], description: str, *,
                 read_only: bool = False) -> NodeParam:
    return NodeParam(name, default, "choice", "node", "", description, choices=choices,
                     tunable=False, read_only=read_only, source="design")


def string_param(name: str, default: str, description: str, *,
                 read_only: bool = False) -> NodeParam:
    return NodeParam(name, default, "string", "node", "", description, tunable=False,
                     read_only=read_only, source="design")


def string_array_param(name: str, default: list[str], description: str, *,
                       read_only: bool = False) -> NodeParam:
    return NodeParam(name, tuple(default), "string_array", "node", "", description,
                     tunable=False, read_only=read_only, source="design")


#: Default of ``min_flow_angle_deg`` for the interpolation readout: it blanks only the
#: ring's ``front`` and ``rear`` fields (any value in (0, 22.5) does the same on the default
#: ring). Translational flow falls with sin(angle from the line of travel), 0.38 of the
#: perpendicular's at 22.5 deg, but the readout's t gate already turns a flow it cannot
#: tell from noise into "no approach": on the design drives the 22.5 and 157.5 deg fields
#: read no false alarm and a still camera CLEAR on every frame, and in closed loop (design
#: seeds 0 and 1) reading them took the collisions from 32 to 19 of 100 worlds
#: (docs/results/closed_loop.md, "The 22.5 deg fields read"). Where flow vanishes the
#: field stays silent rather than wrong.
MIN_FLOW_ANGLE_DEG: float = 20.0
#: The energy readout's gap (:data:`PAPER_READOUT`, ``config/processor_energy.yaml``): its
#: curves come from the ring's closed-loop calibration (``ttimpact calibrate
#: --closed-loop``), where of the four fields 22.5 deg from the heading or the tail one kept
#: 0.24 s of calibrated range above 1.5x its no-motion energy and the others none (the
#: optical scaling divides by no less than its offset ``os_offset``; docs/accuracy.md, "The
#: ring"), while a 45 deg field kept 2.46-4.54 s. 30 deg lies between.
ENERGY_MIN_FLOW_ANGLE_DEG: float = 30.0

#: Default of ``blank_contrast``: the RMS contrast of the looming window below which the view
#: ahead counts as blank. Rendered head-on at 0.45-4 m from the walls of the benchmark's
#: design worlds (seeds 0-2, `docs/results/closed_loop.md`, "A blank wall ahead"): uniform
#: walls read 0.016-0.032 within 1 m and the paper's cloth 0.011-0.074, while bark and
#: photographs read 0.036 and above at every distance and every surface 0.065 and above at
#: 4 m.
BLANK_CONTRAST: float = 0.035

#: Defaults of ``blank_ring_deg`` / ``blank_ring_contrast``: the ring fields the controller
#: considers (+/-22.5 and +/-45 deg) read blank too, below a lower threshold than the looming
#: window's. Their 6 x 12 px windows, rendered with the field's ray square to the partitions
#: of the design worlds (seeds 0-2, 0.45-4 m along the ray; `docs/results/closed_loop.md`,
#: "A blank wall beside the heading"): uniform walls 0.023-0.030 within 1 m and
#: 0.030-0.036 at 1.5 m, the cloth 0.011-0.084 within 1 m (median 0.021-0.037), bark and
#: photographs 0.039 and above everywhere; 0.028 takes a plain wall at about 1 m (4 s at the
#: cruise speed), not at 1.5 m as 0.035 did.
BLANK_RING_DEG: float = 45.0
BLANK_RING_CONTRAST: float = 0.028

#: ``rotation_source`` values; :func:`rotation_sources` says which sources each one reads.
ROTATION_SOURCES: tuple[str, ...] = ("none", "odom", "imu", "auto")

#: The processor's readout defaults for the paper's algorithms (:func:`processor_defaults`).
PAPER_READOUT: dict[str, Any] = {"readout": "energy",
                                 "receptive_fields": energy_receptive_field_specs(),
                                 "min_flow_angle_deg": ENERGY_MIN_FLOW_ANGLE_DEG}

#: Short names for the tables below (and the camera and replay nodes' tables).
_f, _i, _b, _c, _s, _sa = (float_param, int_param, bool_param, choice_param, string_param,
                           string_array_param)

PROCESSOR_PARAMS: tuple[NodeParam, ...] = (
    _c("algorithm", DEFAULT_ALGORITHM, ALGORITHMS,
       "the algorithm whose preset supplies the pipeline defaults: the paper's #1-#4 "
       "(docs/algorithm.md section 3) or our #5 (#4 with the opponent output; core/presets.py)",
       read_only=True),
    _sa("receptive_fields", default_receptive_field_specs(),
        "receptive fields '[kind/]name:azimuth_deg:elevation_deg:width_px:height_px' "
        "(REP-103 azimuth, 36 x 180 working-image pixels); one estimate each. Default: the "
        "ring of 16 6 x 12 windows on the horizon every 22.5 deg, read by the interpolation "
        "readout, and the frontal looming field looming/ahead:0:0:16:8; the energy readout's "
        "calibration holds the paper's 2 x 8 windows (left:90:0:2:8; "
        "config/processor_energy.yaml)"),
    _f("min_flow_angle_deg", MIN_FLOW_ANGLE_DEG, 0.0, 90.0, "deg",
       "fields whose azimuth lies within this angle of the heading (0) or the tail (180) "
       "report NaN / UNKNOWN / confidence 0: translational flow ~ sin(angle) vanishes there. "
       "20 (#5's interpolation readout): only the ring's front and rear; the paper's #1-#4 "
       "and the energy readout (config/processor_energy.yaml) keep 30, where their curves "
       "lose the range to the optical scaling's offset os_offset"),
    _c("input_mode", "auto", ("auto", "panoramic", "annular"),
       "input image kind: 'annular' full sensor frames are unwrapped with the lens "
       "calibration; 'panoramic' frames are resampled to 36 x 180; 'auto' picks annular when "
       "the size matches the lens calibration"),
    _s("lens_file", "", "lens calibration YAML for annular input ('' = config/lens.yaml)",
       read_only=True),
    _c("image_transport", "raw", ("raw", "compressed"),
       "image_transport name of the input: 'raw' = sensor_msgs/Image on camera/image_raw; "
       "'compressed' = sensor_msgs/CompressedImage (JPEG, PNG) on camera/image_raw/compressed",
       read_only=True),
    _i("mono16_bits", 12, 8, 16, "bit",
       "significant bits of 16-bit input (mono16, rgb16, bayer_*16, 16-bit PNG, ...; 12: data "
       "in 0..4095, as the paper's sensor)"),
    _f("nominal_rate_hz", 100.0, 1.0, 10000.0, "Hz",
       "frame rate assumed for the first frame after a (re)start, when no interval is known"),
    _f("max_frame_gap_s", 0.5, 0.01, 10.0, "s",
       "a stamp jump forward longer than this (or backwards by more than this) restarts the "
       "pipeline; a smaller backwards step or a repeated stamp rejects the frame"),
    _f("field_tau_s", 0.0, 0.0, 5.0, "s",
       "time constant of each receptive field's temporal integration before the calibration "
       "(first-order low-pass; 0 = off; ours, not the paper's): averages the sensor noise out "
       "of the energy so that longer times can be told from none; a calibration holds only "
       "for the value it was fitted with (the shipped files: 0; "
       "config/calibration_algorithm5_tau02.yaml: 0.2)"),
    _c("readout", "interpolation", tuple(READOUTS),
       "how a receptive field's seconds are read: 'interpolation' (the default; ours) = the "
       "image speed by gradient interpolation on the log intensity (interp_signal), seconds = "
       "|sin(azimuth)| / speed from the geometry, no fitted curve (core/interpolation.py; "
       "looming fields keep the energy and their curve); 'energy' = the pipeline's motion "
       "energy through the calibration curve for every field (eq. 18/19; the paper's, and "
       "the default of the paper's algorithms #1-#4, with the 2 x 8 ring)"),
    _i("interp_gap_frames", 5, 1, 100, "frame",
       "readout 'interpolation': frames between the two images compared"),
    _f("interp_tau_s", 0.2, 0.0, 5.0, "s",
       "readout 'interpolation': time constant of the low-pass of the least-squares "
       "products, per pixel of the (world-fixed, when derotating) image (0 = off)"),
    _f("interp_blur_px", 0.5, 0.0, 5.0, "px",
       "readout 'interpolation': standard deviation of the Gaussian blur before the "
       "gradients (0 = none; the matched filters smooth as well, and 1 px cost the design "
       "drives 0.13 of their frames within 25 %: docs/bias.md)"),
    _c("interp_derivative", "matched", ("central", "matched"),
       "readout 'interpolation': the spatial derivative pair. 'matched' (the default) = "
       "Farid & Simoncelli's matched 5-tap filters with the two-frame difference's sampling "
       "error undone: unbiased on a texture of known speed (within 2 %; the rail families "
       "within 3 %); 'central' = the central difference on I_x, no prefilter on I_t: it "
       "overstates the speed of fine texture (the rail families read 12-20 % short), the "
       "default until the parts and the log intensity (docs/bias.md)"),
    _c("interp_signal", "log_intensity", SIGNALS,
       "readout 'interpolation': the image compared. 'log_intensity' (the default) = the "
       "log of the photoreceptor's input, less the image's mean, on which brightness "
       "constancy holds (a still texture reads still, a change of illumination is an offset "
       "the mean removes); 'photoreceptor' = the photoreceptor's output, whose adaptation "
       "leaves a texture that moved and stopped decaying in place, which reads as motion "
       "for about a second (docs/bias.md)"),
    _i("interp_subwindows", 2, 1, 16, "",
       "readout 'interpolation': each window's columns split into this many parts, each "
       "solved alone beside the whole window; the field reports the fastest approach among "
       "those that pass interp_min_t, so a window that mixes a near surface with the "
       "background behind it reads the near one rather than a mean of both (1 = the whole "
       "window only; docs/bias.md)"),
    _f("interp_part_t_factor", 1.0, 1.0, 10.0, "",
       "readout 'interpolation': a window's part (interp_subwindows) counts only from this "
       "times interp_min_t (the fastest of several estimates is more often noise than one "
       "is; 1 = the same gate as the whole window)"),
    _b("interp_skip_horizontal_edges", True,
       "readout 'interpolation': leave out the pixels whose gradient lies within about 18 "
       "deg of the vertical (|I_x| < |I_y| / 3): the readout models horizontal motion only, "
       "and a near-horizontal edge that moves vertically (a wall's base line on the floor "
       "as the camera approaches) reads as a fast horizontal motion (the aperture problem; "
       "docs/bias.md)"),
    _f("interp_release_tau_s", 0.05, 0.0, 5.0, "s",
       "readout 'interpolation': the low-pass's time constant at a pixel whose gradient has "
       "left (its largest I_x^2 within two columns below interp_release_ratio times its "
       "low-passed I_x^2), so that a near edge that swept through a window of plain surface "
       "stops outweighing the surface's own faint gradients (0 = off: interp_tau_s "
       "everywhere; docs/results/closed_loop.md, 'A gradient that has left')"),
    _f("interp_release_ratio", 0.1, 0.0, 1.0, "",
       "readout 'interpolation', with interp_release_tau_s > 0: a pixel's gradient counts as "
       "gone when its neighbourhood's I_x^2 falls below this share of its low-passed I_x^2"),
    _f("interp_min_t", 1.0, 0.0, 100.0, "",
       "readout 'interpolation': smallest t statistic |speed| / standard error for a field "
       "to report motion; below it the field reads +inf (no evidence of an approach). The "
       "standard error counts each of the window's pixels once, not the low-pass's frames: "
       "it says how consistently the window moves more than how well its speed is known "
       "(an oblique or distant surface reads its speed well at t 0.5-2); 1 keeps a still, "
       "dark, noisy camera CLEAR (docs/results/closed_loop.md, 'The t gate')"),
    _c("frontal_readout", "energy", ("energy", "expansion"),
       "how looming fields read their seconds: 'energy' = their motion energy through the "
       "calibration curve; 'expansion' (ours) = the image's scaling about the heading over "
       "0.1-0.4 s on the photoreceptor's input, seconds = baseline / (scale - 1), UNKNOWN "
       "where the window's texture is near the noise or too weak to see an approach at "
       "level_warning_s (processing/frontal.py)"),
    _f("frontal_min_t", 4.0, 0.0, 100.0, "",
       "frontal_readout 'expansion': smallest t statistic rate / standard error for an "
       "approach; below it the field reads +inf, or UNKNOWN where even a warning-level "
       "approach would not have passed"),
    _f("frontal_tau_s", 0.2, 0.0, 5.0, "s",
       "frontal_readout 'expansion': time constant of the low-pass of each looming field's "
       "rate (0 = off)"),
    _b("frontal_halves", False,
       "frontal_readout 'expansion': also fit the left and right halves of each looming "
       "window and report the fastest approach a part claims (a thin near obstacle is not "
       "averaged with the far background)"),
    _f("blank_contrast", BLANK_CONTRAST, 0.0, 1.0, "",
       "a looming field whose window's RMS contrast (standard deviation / mean of the input "
       "image there) falls below this reads WARNING with NaN seconds: a surface without "
       "texture fills the view ahead and no motion can be measured on it (0 = off)"),
    _f("blank_ring_deg", BLANK_RING_DEG, 0.0, 180.0, "deg",
       "ring fields within this angle of the heading also read WARNING with NaN seconds "
       "while their window's RMS contrast is below blank_ring_contrast (0 = the looming field "
       "only)"),
    _f("blank_ring_contrast", BLANK_RING_CONTRAST, 0.0, 1.0, "",
       "the contrast below which those ring fields read blank (0 = blank_contrast); their "
       "6 x 12 px windows reach a plain wall's contrast nearer than the looming window does"),
    _b("blank_to_floor", False,
       "the blank-view rules measure the contrast from the top of each window down to the "
       "image's lowest row: a plain wall covers those rows only once it is nearer than the "
       "floor line the lowest row sees (camera height / tan(15 deg), 1.3 m at 350 mm), while "
       "the window alone is covered from much farther (3.3 m for the looming window)"),
    _b("blank_needs_motion", False,
       "a blank view reads MONITOR instead of WARNING while the camera is still: the "
       "interpolation readout sees texture in some read window and motion in none (every t "
       "below interp_min_t) and the yaw (when given) turned by at most 1 deg/s over the "
       "last 0.5 s. A still camera cannot hit the wall; moving, the rule warns again as "
       "soon as the readout sees the motion"),
    _f("warmup_s", 2.0, 0.0, 600.0, "s",
       "time after a (re)start over which confidence ramps from 0 to 1 (adaptation settles)"),
    _f("level_alert_s", 1.0, 0.0, 1000.0, "s", "time to impact at or below which level = ALERT"),
    _f("level_warning_s", 2.0, 0.0, 1000.0, "s",
       "time to impact at or below which level = WARNING (>= level_alert_s)"),
    _f("level_monitor_s", 5.0, 0.0, 1000.0, "s",
       "time to impact at or below which level = MONITOR (>= level_warning_s)"),
    _f("level_confirm_s", 0.04, 0.0, 1.0, "s",
       "a field reads WARNING or ALERT only once its raw level has stayed at WARNING or "
       "above this long (until then MONITOR, its seconds as measured): flickers of a few "
       "frames do not turn the robot (0 = off, every raw level passes; "
       "processing/estimation.py LevelConfirmation)"),
    _s("calibration_file", AUTO_CALIBRATION,
       "energy -> time calibration: 'auto' = the fitted file shipped for the algorithm "
       "(config/calibration_algorithm<N>.yaml), a path = that calibration YAML, '' = the "
       "calibration.* parameters (a placeholder unless set to a fit); receptive fields the "
       "file does not name report UNKNOWN"),
    # The calibration curve (docs/algorithm.md section 4, eq. 18/19):
    # E = A + (K - A) / (C + Q * t^-B)^(1/V). The defaults are a placeholder curve (energy
    # falling with time to impact, mid-curve at 3 s) until calibration_file or fitted values
    # are given; they are *not* a fit of any algorithm.
    _f("calibration.A", 0.0, -1e6, 1e6, "energy", "eq. 18 lower asymptote A"),
    _f("calibration.K", 1.0, -1e6, 1e6, "energy", "eq. 18 upper asymptote K"),
    _f("calibration.B", -1.5, -100.0, 100.0, "", "eq. 18 growth rate B (negative: energy falls "
       "with time to impact)"),
    _f("calibration.C", 1.0, 0.0, 1e6, "", "eq. 18 constant C (>= 0)"),
    _f("calibration.Q", 0.19245, 1e-12, 1e12, "", "eq. 18 scale Q", log=True),
    _f("calibration.V", 1.0, 1e-6, 1e3, "", "eq. 18 asymmetry V", log=True),
    _f("calibration.max_tti_s", 10.0, 0.01, 1e4, "s",
       "longest calibrated time to impact: longer estimates, and energies below the curve "
       "there, are reported as +inf (nothing approaching)"),
    _c("rotation_source", "none", ROTATION_SOURCES,
       "remove the camera's own rotation from the flow (core/derotation.py) with a measured "
       "yaw rate (the camera's axis vertical): a turn then no longer reads as an approach on "
       "one side. 'odom' = nav_msgs/Odometry twist.angular.z on odom_topic; 'imu' = "
       "sensor_msgs/Imu angular_velocity on imu_topic, through the imu_mount_* rotation, its "
       "bias learnt while still (processing/gyro.py); 'auto' = both, each frame's turn from "
       "the IMU while it is fresh, else the odometry; 'none' = no compensation",
       read_only=True),
    _b("yaw_compensation", False,
       "the former spelling of rotation_source 'odom' (true with rotation_source 'none' "
       "compensates from odometry, with a warning); set rotation_source instead",
       read_only=True),
    _s("odom_topic", "/odom",
       "nav_msgs/Odometry whose twist.angular.z gives the yaw rate (rotation_source 'odom', "
       "'auto')", read_only=True),
    _f("max_odom_age_s", 0.2, 0.0, 10.0, "s",
       "rotation from odometry: an image stamp this long after the newest odometry sample is "
       "not covered by it (no compensation for that frame, counted as "
       "frames_uncompensated, unless the IMU covers it)"),
    _s("imu_topic", IMU_TOPIC,
       "sensor_msgs/Imu whose angular_velocity gives the yaw rate (rotation_source 'imu', "
       "'auto')", read_only=True),
    _f("max_imu_age_s", 0.1, 0.0, 10.0, "s",
       "rotation from the IMU: an image stamp this long after the newest IMU sample is not "
       "covered by it (as max_odom_age_s)"),
    _f("imu_mount_roll_deg", 0.0, -180.0, 180.0, "deg",
       "the IMU frame's orientation in the camera frame (REP-103 body axes, z along the "
       "lens axis) as fixed-axis roll, pitch, yaw (URDF <origin rpy>, tf2 setRPY; the "
       "transform camera -> imu): roll about x (180 = mounted upside down)", read_only=True),
    _f("imu_mount_pitch_deg", 0.0, -90.0, 90.0, "deg",
       "the IMU mounting's pitch about the camera's y axis (see imu_mount_roll_deg)",
       read_only=True),
    _f("imu_mount_yaw_deg", 0.0, -180.0, 180.0, "deg",
       "the IMU mounting's yaw about the camera's z axis (see imu_mount_roll_deg; alone it "
       "does not change the yaw rate)", read_only=True),
    _f("gyro_still_window_s", 1.0, 0.05, 60.0, "s",
       "rotation from the IMU: span of recent samples that decides whether the camera is "
       "still (the gyro bias is learnt only then)", read_only=True),
    _f("gyro_still_std_rad_s", 0.15, 1e-4, 10.0, "rad/s",
       "the rate's largest standard deviation over gyro_still_window_s that counts as still: "
       "above the gyro's white noise per sample (noise density x sqrt(sample rate): 0.07 "
       "rad/s for 0.005 rad/s/sqrt(Hz) at 200 Hz), below a changing turn", read_only=True),
    _f("gyro_max_bias_rad_s", 0.035, 1e-4, 1.0, "rad/s",
       "the largest mean rate over gyro_still_window_s that can be bias (0.035 = 2 deg/s); a "
       "faster one is a turn. A steady turn slower than this, held longer than the window, "
       "cannot be told from bias by a gyro alone", read_only=True),
    _f("gyro_bias_tau_s", 60.0, 0.1, 1e5, "s",
       "time constant (of still time) over which older still samples are forgotten in the "
       "bias estimate: follows a bias drifting with temperature", read_only=True),
    _b("publish_lptc", True, "publish the LPTC map on tti/lptc (32FC1)"),
    _b("publish_stages", False,
       "publish every pipeline stage on tti/stages/<stage> (32FC1, debugging)"),
    _f("diagnostics_period_s", 1.0, 0.1, 60.0, "s", "period of /diagnostics", read_only=True),
)

def param_defaults(params: tuple[Param, ...]) -> dict[str, Any]:
    return {p.name: (list(p.default) if p.kind == "string_array" else p.default) for p in params}


def processor_defaults(algorithm: int = DEFAULT_ALGORITHM) -> dict[str, Any]:
    """Every processor parameter (pipeline schema + node) at its default for ``algorithm``.

    The paper's algorithms (#1-#4) keep the paper's readout, the motion energy through a
    calibration curve, on the ring of its 2 x 8 windows (:data:`PAPER_READOUT`); our #5
    reads the ring by interpolation (the schema's defaults)."""
    values = param_defaults(PROCESSOR_PARAMS)
    values["algorithm"] = int(algorithm)
    values.update(preset(algorithm))
    if int(algorithm) in PAPER_ALGORITHMS:
        values.update(PAPER_READOUT)
    return values


def rotation_sources(values: Mapping[str, Any]) -> tuple[str, ...]:
    """The yaw-rate sources the processor reads, the preferred first: ``rotation_source``
    ('auto': the IMU, then the odometry), or ``("odom",)`` for the former spelling
    ``yaw_compensation: true``; ``ValueError`` when both spellings ask for different things."""
    source = values.get("rotation_source", "none")
    if source not in ROTATION_SOURCES:
        raise ValueError(f"rotation_source must be one of {', '.join(ROTATION_SOURCES)}, "
                         f"got {source!r}")
    if values.get("yaw_compensation", False):
        if source not in ("none", "odom"):
            raise ValueError(f"yaw_compensation (the former spelling of rotation_source "
                             f"'odom') contradicts rotation_source '{source}': set "
                             "rotation_source only")
        source = "odom"
    return {"none": (), "odom": ("odom",), "imu": ("imu",), "auto": ("imu", "odom")}[source]


def check_processor_consistency(values: Mapping[str, Any]) -> None:
    """Cross-parameter rules of the processor; raise ``ValueError`` naming the rule.

    Also parses the receptive fields and builds the calibration (file or parameters), so a
    value that would fail when applied is rejected when set.
    """
    check_level_order(values["level_alert_s"], values["level_warning_s"],
                      values["level_monitor_s"])
    rotation_sources(values)
    # the calibration.* curve is checked even while a file is used: switching to it later
    # (calibration_file '') must not reach a curve that cannot be inverted
    parameter_calibration(values)
    rfs = parse_receptive_fields(values["receptive_fields"])
    estimators_for(values, [rf.name for rf in rfs])


#: Every processor parameter, node entries (``algorithm`` first) then the pipeline schema.
PROCESSOR_SCHEMA: tuple[Param, ...] = tuple(PROCESSOR_PARAMS) + tuple(SCHEMA)


#: Parameter-file keys that configure ROS itself, not the processor (ignored offline).
_ROS_ONLY_PREFIXES = ("qos_overrides.", "use_sim_time", "start_type_description_service")


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def read_parameter_file(path: str | os.PathLike[str], node: str = "processor_node"
                        ) -> dict[str, Any]:
    """Parameters from a ROS 2 parameter file (``node: ros__parameters: ...``, also ``/**``
    and namespaced keys; nested mappings become dotted names) or a flat YAML mapping of
    parameter names. ROS-level keys (``qos_overrides.*``, ``use_sim_time``) are dropped."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ValueError(f"{p}: expected a mapping of parameters, got {type(doc).__name__}")
    sections = {k: v for k, v in doc.items()
                if isinstance(v, Mapping) and "ros__parameters" in v}
    if sections:
        values: dict[str, Any] = {}
        wanted = [k for k in sections if str(k).strip("/").split("/")[-1] in ("**", node)]
        if not wanted:
            raise ValueError(f"{p}: no parameters for node {node!r} (sections: "
                             f"{', '.join(map(str, sections))})")
        for k in wanted:      # "/**" first, the node's own section wins
            values.update(_flatten(sections[k]["ros__parameters"]))
    else:
        values = _flatten(doc)
    return {k: v for k, v in values.items() if not k.startswith(_ROS_ONLY_PREFIXES)}


def check_algorithm_agrees(in_values: Any, asked: int | None) -> None:
    """A parameter file's ``algorithm`` entry must agree with the algorithm asked for (on the
    command line); ``None`` on either side agrees with anything."""
    if in_values is not None and asked is not None and int(in_values) != int(asked):
        raise ValueError(f"the parameters are for algorithm {in_values}, but {asked} was "
                         "asked for")


def processor_values(overrides: Mapping[str, Any] | None = None, *,
                     algorithm: int | None = None) -> dict[str, Any]:
    """Every processor parameter: the node's defaults for the algorithm, then ``overrides``
    (validated by the schema; unknown names raise ``ValueError``), then its consistency
    rules (:func:`check_processor_consistency`)."""
    schema = {p.name: p for p in PROCESSOR_SCHEMA}
    ov = dict(overrides or {})
    algo = ov.pop("algorithm", None)
    check_algorithm_agrees(algo, algorithm)
    if algorithm is not None:
        algo = algorithm
    algo = schema["algorithm"].validate(DEFAULT_ALGORITHM if algo is None else algo)
    values = processor_defaults(algo)
    unknown = sorted(set(ov) - set(schema))
    if unknown:
        raise ValueError(f"unknown processor parameter(s): {unknown_names(unknown, schema)}")
    for k, v in ov.items():
        values[k] = schema[k].validate(v)
    check_processor_consistency(values)
    return values


def pipeline_parameters(values: Mapping[str, Any], *, algorithm: int | None = None
                        ) -> dict[str, Any]:
    """The pipeline (core schema) entries of a processor parameter mapping, validated; the
    node's own parameters are dropped, unknown names raise ``ValueError``, and an
    ``algorithm`` entry must agree with ``algorithm``."""
    node = {p.name for p in PROCESSOR_PARAMS}
    check_algorithm_agrees(values.get("algorithm"), algorithm)
    unknown = sorted(k for k in values if k not in SCHEMA_BY_NAME and k not in node)
    if unknown:
        known = [*SCHEMA_BY_NAME, *node]
        raise ValueError(f"unknown parameter(s): {unknown_names(unknown, known)}")
    return validate({k: v for k, v in values.items() if k in SCHEMA_BY_NAME})


def yaml_value(value: Any) -> str:
    """A YAML scalar that PyYAML and ROS (``-p name:=value``, ``--params-file``) read back
    with its type: floats always carry a '.', strings are quoted, lists are flow lists."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"non-finite parameter value {value!r}")
        text = repr(value)
        if "e" in text:
            mant, exp = text.split("e")
            if "." not in mant:
                mant += ".0"
            if exp[0] not in "+-":
                exp = "+" + exp
            text = f"{mant}e{exp}"
        return text
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(yaml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a parameter value")

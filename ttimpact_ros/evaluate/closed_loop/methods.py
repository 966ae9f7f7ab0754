"""The avoidance benchmark's methods (:mod:`.benchmark`; docs/results/closed_loop.md, "Methods"), one
class each behind one table, :data:`METHODS` (name -> class).

Every method keeps the same small interface: it is built once per episode as
``cls(values, world, dis_calibrations=..., dis_flow=..., dis_preset=...)`` (the processor's
parameters, the :class:`~ttimpact_ros.sim.courses.AvoidWorld`, and what the ``dis`` method
needs; the others ignore what they do not use); ``rendered`` says whether it needs the
camera's frame, ``avoids`` whether it feeds the controller at all;
``estimates(t_s, raw, yaw_rad, robot)`` gives one
:class:`~ttimpact_ros.processing.avoidance.DirectionEstimate` per field (or None: a rejected
frame, the controller keeps its last estimates); ``seconds`` and ``rejected`` count its
time and rejected frames. Adding a method is one class and one entry.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any, ClassVar, Mapping

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.derotation import YawSteps
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.receptive_field import BaseReceptiveField, parse_receptive_fields
from ttimpact_ros.processing.avoidance import DirectionEstimate, level_of
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, Estimator, LevelConfirmation,
                                                estimator_for, field_in_flow_gap,
                                                level_thresholds)
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import AvoidWorld

from ..dis import DisFlow, DisSettings
from .robot import Unicycle

__all__ = ["ALL_METHODS", "DisGeometryMethod", "DisMethod", "LateralOracleMethod", "METHODS", "Method",
           "NoAvoidance", "OracleMethod", "TtiMethod", "dis_transfer", "min_flow_angle",
           "ring_fields"]


def ring_fields(values: Mapping[str, Any]) -> list[BaseReceptiveField]:
    """The processor's receptive fields (``values["receptive_fields"]``)."""
    return parse_receptive_fields(values["receptive_fields"])


def min_flow_angle(values: Mapping[str, Any]) -> float:
    """The heading/tail exclusion (deg): the processor's ``min_flow_angle_deg``."""
    return float(values["min_flow_angle_deg"])


def dis_transfer(flow: float, azimuth_deg: float, floor: float) -> float:
    """A DIS response at ``azimuth_deg`` as the perpendicular's for the same time to impact:
    ``floor + (flow - floor) / |sin phi|``. For the same time to impact ``d / v`` the flow of
    forward translation at azimuth ``phi`` is ``|sin phi|`` times the perpendicular's; the
    transfer applies above DIS's no-motion ``floor`` (the curve's long-TTI asymptote: the flow
    noise alone gives), as the pipeline's optical scaling (eq. 6-9) does for its energy
    (docs/results/closed_loop.md, "Methods")."""
    s = abs(math.sin(math.radians(azimuth_deg)))
    if s >= 1.0 - 1e-12:
        return float(flow)
    return float(floor + (flow - floor) / s)


class Method:
    """The interface every method keeps (module docstring); the base does nothing."""

    rendered: ClassVar[bool] = False
    avoids: ClassVar[bool] = True
    #: whether it reads the DIS reference's calibration file (``dis_calibrations``)
    needs_dis: ClassVar[bool] = False
    #: whether its seconds are low-passed like the interpolation readout's
    #: (:meth:`speed_lag_s`)
    smoothed: ClassVar[bool] = False

    @classmethod
    def speed_lag_s(cls, values: Mapping[str, Any], fps: float) -> float:
        """How late its seconds follow the truth (s): the readout's low-pass plus half its
        frame gap for a smoothed method, else 0 -- what the obstacle memory lags the speed by
        (:class:`~ttimpact_ros.processing.obstacle_memory.SpeedLag`)."""
        if not cls.smoothed:
            return 0.0
        return float(values["interp_tau_s"]) + 0.5 * float(values["interp_gap_frames"]) / fps

    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, *,
                 dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                 dis_flow: DisSettings | None = None, dis_preset: str = "medium") -> None:
        self.seconds = 0.0
        self.rejected = 0

    def estimates(self, t_s: float, raw: np.ndarray | None, yaw_rad: float | None,
                  robot: Unicycle) -> list[DirectionEstimate] | None:
        """The fields' estimates at step time ``t_s``: ``raw`` the frame (``rendered``
        methods), ``yaw_rad`` the heading when rotation is compensated, ``robot`` its state."""
        return None


class TtiMethod(Method):
    """``tti``: this package -- each frame through the processor (its defaults)."""

    rendered = True
    smoothed = True

    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, **kw: Any) -> None:
        super().__init__(values, world)
        self.proc = FrameProcessor(values)
        self.proc.warm_up()

    def estimates(self, t_s: float, raw: np.ndarray | None, yaw_rad: float | None,
                  robot: Unicycle) -> list[DirectionEstimate] | None:
        t0 = time.perf_counter()
        try:
            res = self.proc.process(t_s, raw, yaw_rad=yaw_rad)
        except FrameRejected:         # counted; the controller keeps (then fails safe on)
            self.rejected += 1        # the last estimates
            return None
        finally:
            self.seconds += time.perf_counter() - t0
        return [DirectionEstimate(e["azimuth_deg"], e["time_to_impact_s"], e["level"],
                                  e["confidence"]) for e in res.estimates]


class DisMethod(Method):
    """``dis``: the DIS reference of ``ttimpact accuracy`` through a DIS calibration file's
    curves, a field the file does not name through the ``left`` curve and the sine geometry
    (:func:`dis_transfer`)."""

    rendered = True
    needs_dis = True

    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, *,
                 dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                 dis_flow: DisSettings | None = None, dis_preset: str = "medium") -> None:
        super().__init__(values, world)
        if dis_calibrations is None:
            raise ValueError("the 'dis' method needs dis_calibrations")
        calibrations = dis_calibrations
        self.fields = ring_fields(values)
        self.dis = DisFlow(dis_flow if dis_flow is not None else DisSettings(dis_preset))
        self.scale = intensity_scale(np.uint16, mono16_bits=int(values["mono16_bits"]))
        base = calibrations.get("left") or next(iter(calibrations.values()))
        min_angle = min_flow_angle(values)
        self.plan: list[tuple[BaseReceptiveField, Estimator | None, float | None]] = []
        for rf in self.fields:
            cal = calibrations.get(rf.name)
            floor: float | None = None
            # the processor's rule: a looming field measures at the heading (expansion)
            if field_in_flow_gap(rf, min_angle):
                cal = None
            elif cal is None and rf.needs_translational_flow:
                # a looming field the file does not name stays UNKNOWN: the sine transfer of a
                # translation's flow means nothing for an expansion at the heading
                cal, floor = base, float(base.energy_asymptotes[0])
            est = None if cal is None else estimator_for(values, cal)
            self.plan.append((rf, est, floor))
        self._yaw_steps = YawSteps()
        # the processor's level rule, so that the comparison is between front ends
        self.confirmation = LevelConfirmation(float(values["level_confirm_s"]))

    def estimates(self, t_s: float, raw: np.ndarray | None, yaw_rad: float | None,
                  robot: Unicycle) -> list[DirectionEstimate] | None:
        t0 = time.perf_counter()
        # compensated: the image shift of the yaw since the last frame
        shift = 0.0 if yaw_rad is None else self._yaw_steps.step(yaw_rad, raw.shape[-1])
        out = self._read(raw, shift, t_s)
        for j, e in enumerate(out):
            level = self.confirmation(j, t_s, e.level)
            if level != e.level:
                out[j] = replace(e, level=level)
        self.seconds += time.perf_counter() - t0
        return out

    def _read(self, raw: np.ndarray, shift: float, t_s: float) -> list[DirectionEstimate]:
        """Every field through the file's curves."""
        return self._curves(self.dis.step(raw, scale=self.scale, shift_cols=shift), t_s)

    def _curves(self, mag: np.ndarray, t_s: float) -> list[DirectionEstimate]:
        """Every field of the plan through its curve, from this frame's flow map ``mag``."""
        out = []
        for rf, est, floor in self.plan:
            if est is None:
                out.append(DirectionEstimate(rf.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0))
                continue
            flow = float(rf.mean(mag))
            if floor is not None:
                flow = dis_transfer(flow, rf.azimuth_deg, floor)
            e = est(flow, t_s)
            out.append(DirectionEstimate(rf.azimuth_deg, e.time_to_impact_s, e.level,
                                         e.confidence))
        return out


class DisGeometryMethod(DisMethod):
    """``dis_geometry``: the fair DIS reference -- DIS flow through the processor's own
    geometric readout, so that ``tti`` against it compares front ends, not readouts.

    Each ring field takes DIS's horizontal flow (the DIS file's gap, signed along forward
    translation, wrapped, rotation compensated like ``dis``) and reads it exactly as the
    interpolation readout reads its gradient estimate: the window's mean and mean square,
    low-passed with ``interp_tau_s``, gated by the t statistic ``|mean| / se >= interp_min_t``
    (below it +inf, nothing approaching), then ``|sin azimuth| / omega`` seconds. A looming
    field keeps the DIS file's curve, as the processor's keeps its energy curve.
    """

    smoothed = True   # the interpolation readout's low-pass, so its lag

    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, *,
                 dis_calibrations: Mapping[str, LogisticCalibration] | None = None,
                 dis_flow: DisSettings | None = None, dis_preset: str = "medium") -> None:
        super().__init__(values, world, dis_calibrations=dis_calibrations, dis_flow=dis_flow,
                         dis_preset=dis_preset)
        st = self.dis.settings
        # one DIS run per frame when the file's flow is already the signed, wrapped one
        self.geo_dis = (self.dis if st.flow_projection == "signed" and st.wrap else
                        DisFlow(replace(st, flow_projection="signed", wrap=True)))
        self.tau_s = float(values["interp_tau_s"])
        self.min_t = float(values["interp_min_t"])
        self.levels = level_thresholds(values)
        angle = min_flow_angle(values)
        self.geometric = [rf.needs_translational_flow and not field_in_flow_gap(rf, angle)
                          for rf in self.fields]
        # the geometric fields leave the curve plan: their curve is not read at all
        self.plan = [(rf, None if g else est, floor)
                     for (rf, est, floor), g in zip(self.plan, self.geometric)]
        n = len(self.fields)
        self._mean, self._square = np.zeros(n), np.zeros(n)
        self._index: list[np.ndarray | None] | None = None
        self._last_t: float | None = None

    def _read(self, raw: np.ndarray, shift: float, t_s: float) -> list[DirectionEstimate]:
        mag = self.dis.step(raw, scale=self.scale, shift_cols=shift)
        out = self._curves(mag, t_s)
        flow = (mag if self.geo_dis is self.dis else
                self.geo_dis.step(raw, scale=self.scale, shift_cols=shift))
        dt = None if self._last_t is None else t_s - self._last_t
        self._last_t = t_s
        if dt is None or dt <= 0:
            self._mean[:], self._square[:] = 0.0, 0.0
        if self._index is None:
            rows, cols = flow.shape
            self._index = [rf.flat_indices(rows, cols) if g else None
                           for rf, g in zip(self.fields, self.geometric)]
        a = 1.0 if not dt or dt <= 0 or self.tau_s <= 0 else 1.0 - math.exp(-dt / self.tau_s)
        flat = flow.ravel()
        for j, idx in enumerate(self._index):
            if idx is not None:
                out[j] = self._geometric(j, flat[idx], a, dt, flow.shape[1])
        return out

    def _geometric(self, j: int, u: np.ndarray, a: float, dt: float | None,
                   n_cols: int) -> DirectionEstimate:
        """Field ``j``'s estimate from its pixels' flows ``u`` (px/frame, + = approach)."""
        self._mean[j] += a * (float(u.mean()) - self._mean[j])
        self._square[j] += a * (float(np.mean(u * u)) - self._square[j])
        m = self._mean[j]
        se = math.sqrt(max(self._square[j] - m * m, 0.0) / u.size)
        t_stat = abs(m) / se if se > 0 else (math.inf if m else 0.0)
        rf = self.fields[j]
        tau = math.inf
        if dt and dt > 0 and t_stat >= self.min_t and m > 0:
            omega = m * (2.0 * math.pi / n_cols) / dt                   # rad/s
            tau = abs(math.sin(math.radians(rf.azimuth_deg))) / omega
        return DirectionEstimate(rf.azimuth_deg, tau, level_of(tau, *self.levels),
                                 min(1.0, t_stat / (2.0 * self.min_t)))


class OracleMethod(Method):
    """``oracle``: the true ``tau = L / v`` of every field of the ring (the upper bound)."""

    #: blank the heading and tail fields, as a flow method must
    lateral: ClassVar[bool] = False

    def __init__(self, values: Mapping[str, Any], world: AvoidWorld, **kw: Any) -> None:
        super().__init__(values, world)
        self.scene = world.scene
        self.fields = ring_fields(values)
        self.levels = level_thresholds(values)
        angle = min_flow_angle(values)
        # the processor's rule: a ring field in the heading/tail gap has no translational
        # flow to measure, a looming field measures expansion there and keeps its truth
        self.blind = [self.lateral and field_in_flow_gap(rf, angle) for rf in self.fields]
        self.height_mm = float(PanoramicCamera().height_mm)

    def estimates(self, t_s: float, raw: np.ndarray | None, yaw_rad: float | None,
                  robot: Unicycle) -> list[DirectionEstimate] | None:
        t0 = time.perf_counter()
        v = robot.v_m_s * 1000.0
        head = math.degrees(robot.heading_rad)
        out = []
        for rf, blind in zip(self.fields, self.blind):
            if blind:
                out.append(DirectionEstimate(rf.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0))
                continue
            if v > 0:
                tau = self.scene.range_at(robot.x_mm, robot.y_mm, head + rf.azimuth_deg,
                                          self.height_mm) / v
            else:
                tau = math.inf
            out.append(DirectionEstimate(rf.azimuth_deg, tau, level_of(tau, *self.levels), 1.0))
        self.seconds += time.perf_counter() - t0
        return out


class LateralOracleMethod(OracleMethod):
    """``oracle_lateral``: the oracle in the fields a flow method reads -- the ring fields
    at the heading and the tail blanked (NaN), as the processor blanks them; the looming
    field keeps its truth."""

    lateral = True


class NoAvoidance(Method):
    """``none``: no avoidance -- cruise speed and goal seeking only."""

    avoids = False


#: Method name -> class, in the order the reports and figures list them.
METHODS: dict[str, type[Method]] = {
    "tti": TtiMethod, "dis": DisMethod, "dis_geometry": DisGeometryMethod,
    "oracle": OracleMethod,
    "oracle_lateral": LateralOracleMethod, "none": NoAvoidance,
}
#: The method names, in table order.
ALL_METHODS: tuple[str, ...] = tuple(METHODS)

"""Readouts: how a receptive field's seconds are read from a pipeline step (the processor
parameter ``readout``). One table, :data:`READOUTS` (name -> class); the processor builds its
readout once from it, as it picks the pipeline backend, and feeds it each step's result.

A readout keeps this contract (tested over every entry of the table):

* ``Readout(values, receptive_fields)`` from the complete processor parameter values;
* :meth:`Readout.reset` forgets its temporal state (a stream restart);
* :meth:`Readout.step` reads one :class:`~ttimpact_ros.core.pipeline.PipelineOutput`;
* :meth:`Readout.value` is what field ``j`` reports as ``motion_energy`` after the step;
* :meth:`Readout.estimate` is its seconds, confidence and level; :meth:`Readout.estimates`
  the same for every field at once, as arrays (what the processor calls per frame: a
  readout may vectorise it, and must give exactly what :meth:`~Readout.estimate` gives);
* :meth:`Readout.prepared` / :meth:`Readout.adopt` make a live parameter change in two
  halves (built aside, swapped in at a frame boundary), keeping the state the change keeps.

The readouts:

* ``energy`` (the paper's, eq. 18/19): each field's motion energy ``E_m``, optionally
  low-passed (``field_tau_s``), through its calibration curve;
* ``interpolation`` (ours, :mod:`ttimpact_ros.core.interpolation`): the ring's seconds from
  the image speed and the geometry, no fitted curve; a looming field keeps the energy and its
  curve.

Which curve each field uses, and which fields need none, follows from the readout too:
:func:`calibration_for`.
"""
from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.derotation import shift_columns, shift_columns_linear
from ttimpact_ros.core.interpolation import (GradientFlow, InterpolationSettings, log_intensity,
                                             rate_to_tti)
from ttimpact_ros.core.pipeline import PipelineOutput
from ttimpact_ros.core.receptive_field import BaseReceptiveField
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, CalibrationChoice, Estimate,
                                                Estimator, FieldIntegrator, estimators_for,
                                                field_in_flow_gap, level_of, level_thresholds,
                                                levels_of,
                                                resolve_calibration, warmup_factor)

__all__ = ["READOUTS", "EnergyReadout", "InterpolationReadout", "Readout", "calibration_for",
           "readout_class"]


def _rebuilds_estimators(changes: Mapping[str, Any]) -> bool:
    """Whether parameter ``changes`` give the energy -> time curves or their levels anew."""
    return any(k.startswith(("calibration", "level_")) or k in ("warmup_s", "receptive_fields")
               for k in changes)


class Readout(ABC):
    """The base of every readout (module docstring: the contract).

    Parameters
    ----------
    values : the complete processor parameter values.
    receptive_fields : the fields read, in the pipeline's order.
    integrator, estimators : state to carry over from the readout this one replaces (see
        :meth:`prepared`); built anew when ``None``.
    """

    #: the ``readout`` value that selects this class
    name: ClassVar[str]
    #: the processor parameters this readout alone reads (the schema declares them)
    keys: ClassVar[tuple[str, ...]] = ()
    #: whether the ring's seconds come from the geometry (no energy -> time curve for them)
    by_geometry: ClassVar[bool] = False

    def __init__(self, values: Mapping[str, Any], receptive_fields: Sequence[BaseReceptiveField],
                 *, integrator: FieldIntegrator | None = None,
                 estimators: Mapping[str, Estimator] | None = None) -> None:
        self.receptive_fields = tuple(receptive_fields)
        names = [rf.name for rf in self.receptive_fields]
        self.integrator = integrator if integrator is not None else \
            FieldIntegrator(values["field_tau_s"])
        self.estimators = dict(estimators) if estimators is not None else \
            estimators_for(values, names)
        self._values = np.full(len(names), np.nan)

    @classmethod
    def reads_geometry(cls, rf: BaseReceptiveField) -> bool:
        """Whether field ``rf``'s seconds come from the geometry rather than a curve."""
        return cls.by_geometry and rf.needs_translational_flow

    @abstractmethod
    def reset(self) -> None:
        """Forget the temporal state: the next step starts a new stream."""

    @abstractmethod
    def step(self, out: PipelineOutput, dt: float) -> None:
        """Read one pipeline step taken ``dt`` s after the previous one."""

    def value(self, j: int) -> float:
        """What field ``j`` reports as ``motion_energy`` after the last step (NaN: none)."""
        return float(self._values[j])

    @abstractmethod
    def estimate(self, j: int, running_s: float, agreement: float) -> Estimate:
        """Field ``j``'s estimate after the last step, ``running_s`` s into the stream;
        ``agreement``: the field's flow direction agreement (weights a finite estimate's
        confidence where the readout uses it)."""

    def values(self) -> np.ndarray:
        """Every field's :meth:`value` after the last step (a copy, float64)."""
        return self._values.copy()

    def motion_seen(self) -> bool | None:
        """Whether the last step saw image motion in any field; ``None`` when this readout
        cannot tell (no field with texture to judge by, or no motion statistic at all)."""
        return None

    def estimates(self, running_s: float, agreements: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every field's :meth:`estimate` at once: seconds, confidences (float64) and levels
        (int64), one entry per field; ``agreements[j]`` is field ``j``'s direction agreement.
        Subclasses vectorise it; the results must equal :meth:`estimate`'s exactly."""
        n = len(self.receptive_fields)
        tti, conf, level = np.empty(n), np.empty(n), np.empty(n, np.int64)
        for j in range(n):
            est = self.estimate(j, running_s, float(agreements[j]))
            tti[j], conf[j], level[j] = est.time_to_impact_s, est.confidence, est.level
        return tti, conf, level

    # -- live parameter changes --------------------------------------------------------
    def prepared(self, changes: Mapping[str, Any], values: Mapping[str, Any],
                 receptive_fields: Sequence[BaseReceptiveField]) -> "Readout":
        """The readout for ``values`` (this one's values with ``changes``), built without
        touching this one, which keeps running until :meth:`adopt`. It shares this one's
        state where the change keeps it: the field integrator always (a new time constant or
        a new set of fields applies at :meth:`adopt`), the curves unless calibration, levels,
        warm-up or fields changed."""
        keep = None if _rebuilds_estimators(changes) else self.estimators
        cls = readout_class(values["readout"])
        return cls(values, receptive_fields, integrator=self.integrator, estimators=keep,
                   **cls._kept_state(self, changes))

    @classmethod
    def _kept_state(cls, old: "Readout", changes: Mapping[str, Any]) -> dict[str, Any]:
        """Constructor arguments (beyond the integrator and curves) carried over from the
        readout ``old`` that a readout of this class replaces after ``changes``."""
        return {}

    def adopt(self, changes: Mapping[str, Any]) -> None:
        """Called when this readout goes live after ``changes`` (at a frame boundary)."""
        if "receptive_fields" in changes:
            self.integrator.reset()
        if "field_tau_s" in changes:          # the state carries over: no step
            self.integrator.tau_s = float(changes["field_tau_s"])


class EnergyReadout(Readout):
    """The paper's readout (eq. 18/19): each field's motion energy (low-passed with
    ``field_tau_s``) through its calibration curve; a ring field's confidence is weighted by
    its flow direction agreement, a looming field's (which claims expansion, not one
    direction) is not."""

    name = "energy"

    def reset(self) -> None:
        self.integrator.reset()

    def step(self, out: PipelineOutput, dt: float) -> None:
        for j, rf in enumerate(self.receptive_fields):
            self._values[j] = self.integrator(rf.name, float(out.receptive_fields[rf.name]), dt)

    def estimate(self, j: int, running_s: float, agreement: float) -> Estimate:
        rf = self.receptive_fields[j]
        weight = agreement if rf.needs_translational_flow else 1.0
        return self.estimators[rf.name](self._values[j], running_s, weight)


class InterpolationReadout(EnergyReadout):
    """Ours (:mod:`ttimpact_ros.core.interpolation`): a ring field reports its rate (1/s,
    the inverse time to impact) from the image speed on the log of the photoreceptor's input
    (``interp_signal``; or on its output) and the geometry; seconds ``1 / rate`` (``+inf``
    beyond ``calibration.max_tti_s``), the processor's levels, a confidence that ramps over
    ``warmup_s`` and, for a finite time, with the t statistic (1 from twice ``interp_min_t``).
    A looming field keeps the energy and its curve (that module says why).

    ``flow``: the running :class:`GradientFlow` to carry over (see :meth:`prepared`)."""

    name = "interpolation"
    keys = ("interp_gap_frames", "interp_tau_s", "interp_blur_px", "interp_min_t",
            "interp_derivative", "interp_subwindows", "interp_part_t_factor",
            "interp_skip_horizontal_edges", "interp_release_tau_s", "interp_release_ratio")
    by_geometry = True

    def __init__(self, values: Mapping[str, Any], receptive_fields: Sequence[BaseReceptiveField],
                 *, integrator: FieldIntegrator | None = None,
                 estimators: Mapping[str, Estimator] | None = None,
                 flow: GradientFlow | None = None) -> None:
        super().__init__(values, receptive_fields, integrator=integrator,
                         estimators=estimators)
        # the settings are the schema's interp_* parameters, named without the prefix; the
        # matched pair comes with its sampling correction, the central one without (the
        # estimator the study compares it with, docs/bias.md)
        settings = {k.removeprefix("interp_"): values[k] for k in self.keys}
        settings["displacement_correction"] = settings["derivative"] == "matched"
        self.flow = flow if flow is not None else GradientFlow(
            self.receptive_fields, InterpolationSettings(**settings))
        self.signal = str(values["interp_signal"])
        self.max_tti_s = float(values["calibration.max_tti_s"])
        self.warmup_s = float(values["warmup_s"])
        self.thresholds = level_thresholds(values)
        self._geometry = np.array([self.reads_geometry(rf) for rf in self.receptive_fields],
                                  bool)
        self._curve_fields = tuple(int(j) for j in np.flatnonzero(~self._geometry))
        self._t_stat = np.zeros(len(self.receptive_fields))

    @classmethod
    def _kept_state(cls, old: Readout, changes: Mapping[str, Any]) -> dict[str, Any]:
        # a new readout starts empty (NaN for a gap); otherwise its image buffer carries over
        rebuilt = any(k.startswith("interp_") or k in ("readout", "receptive_fields")
                      for k in changes)
        return {} if rebuilt or not isinstance(old, InterpolationReadout) else \
            {"flow": old.flow}

    def reset(self) -> None:
        super().reset()
        self.flow.reset()

    def step(self, out: PipelineOutput, dt: float) -> None:
        img = out.intensity if self.signal == "log_intensity" else out.photoreceptor
        if img is None:
            raise ValueError("the interpolation readout reads one stream's image; a batch "
                             "step has none")
        if self.signal == "log_intensity":
            img = log_intensity(img)
        shift = out.shift_cols
        # the products back to the camera: linearly where edges are left out (sparse maps,
        # on which the Fourier shift rings)
        shift_maps = shift_columns_linear if self.flow.settings.skip_horizontal_edges else \
            shift_columns
        back = (lambda m: shift_maps(m, -shift)) if shift else None
        rate, self._t_stat = self.flow.step(img, dt, to_camera=back, shift_cols=shift)
        np.copyto(self._values, rate, where=self._geometry)
        for j in self._curve_fields:
            name = self.receptive_fields[j].name
            self._values[j] = self.integrator(name, float(out.receptive_fields[name]), dt)

    def motion_seen(self) -> bool | None:
        # a read window with texture has a finite rate (0 where its t failed the gate); its
        # t is the evidence of motion, the same gate the rates pass (interp_min_t): on the
        # rendered wall drives a still camera's largest t over the ring stayed below 0.5,
        # a driving one's above 1.4 in 99 % of the frames
        rate, t = self._values[self._geometry], self._t_stat[self._geometry]
        if not np.isfinite(rate).any():
            return None
        return bool((t >= self.flow.settings.min_t).any())

    def estimate(self, j: int, running_s: float, agreement: float) -> Estimate:
        if not self._geometry[j]:
            return super().estimate(j, running_s, agreement)
        tti = rate_to_tti(self._values[j], self.max_tti_s)
        if math.isnan(tti):
            return Estimate(tti, 0.0, LEVEL_UNKNOWN)
        conf = warmup_factor(running_s, self.warmup_s)
        if math.isfinite(tti):
            need = 2.0 * self.flow.settings.min_t
            conf *= 1.0 if need <= 0 else min(1.0, float(self._t_stat[j]) / need)
        return Estimate(tti, conf, level_of(tti, *self.thresholds))

    def estimates(self, running_s: float, agreements: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # the ring in array operations (17 fields' Python calls cost ~0.04 ms a frame); the
        # operations are float64 as in estimate(), so the figures are the same to the bit
        rate = self._values
        tti = np.full(rate.shape, math.inf)
        np.divide(1.0, rate, out=tti, where=rate > 0.0)      # <= 0: nothing approaching
        tti[tti > self.max_tti_s] = math.inf
        unknown = np.isnan(rate)
        tti[unknown] = math.nan
        conf = np.full(rate.shape, warmup_factor(running_s, self.warmup_s))
        conf[unknown] = 0.0
        need = 2.0 * self.flow.settings.min_t
        if need > 0:
            # fmin: a NaN t gives 1, as min(1.0, nan) does in estimate(); an infinite time
            # keeps the warm-up's confidence
            gate = np.fmin(1.0, self._t_stat / need)
            np.multiply(conf, gate, out=conf, where=np.isfinite(tti))
        level = levels_of(tti, *self.thresholds)
        for j in self._curve_fields:                     # the looming field: its curve
            est = super().estimate(j, running_s, float(agreements[j]))
            tti[j], conf[j], level[j] = est.time_to_impact_s, est.confidence, est.level
        return tti, conf, level


#: The readouts by their ``readout`` value: a new one is a :class:`Readout` subclass and one
#: entry here (the schema's choices, the CLI's and the docs follow).
READOUTS: dict[str, type[Readout]] = {cls.name: cls for cls in (EnergyReadout,
                                                                 InterpolationReadout)}


def readout_class(name: str) -> type[Readout]:
    """The readout class ``name`` selects; ``ValueError`` naming the choices otherwise."""
    try:
        return READOUTS[name]
    except KeyError:
        raise ValueError(f"unknown readout {name!r} (choices: {', '.join(READOUTS)})") from None


def calibration_for(values: Mapping[str, Any],
                    receptive_fields: Sequence[BaseReceptiveField]) -> CalibrationChoice:
    """:func:`~ttimpact_ros.processing.estimation.resolve_calibration` for receptive-field
    objects and the readout of ``values``: the fields at the heading or the tail
    (``min_flow_angle_deg``) are left out of the curves and listed as ``no_flow``, those the
    readout reads from the geometry as ``geometry``, the looming fields read by expansion
    (``frontal_readout: expansion``) as ``expansion`` -- what the processor reports in its logs
    and diagnostics."""
    rfs = list(receptive_fields)
    gap = float(values["min_flow_angle_deg"])
    no_flow = tuple(rf.name for rf in rfs if field_in_flow_gap(rf, gap))
    cls = readout_class(values["readout"])
    geometry = tuple(rf.name for rf in rfs if rf.name not in no_flow and cls.reads_geometry(rf))
    # the looming fields read by the image's expansion (processing/frontal.py) use no curve
    expansion = tuple(rf.name for rf in rfs if not rf.needs_translational_flow) \
        if values.get("frontal_readout") == "expansion" else ()
    choice = resolve_calibration(values, [rf.name for rf in rfs if rf.name not in
                                          (*no_flow, *geometry, *expansion)])
    return dataclasses.replace(choice, no_flow=no_flow, geometry=geometry, expansion=expansion)

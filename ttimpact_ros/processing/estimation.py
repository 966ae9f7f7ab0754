"""Motion energy -> time to impact, alert level and confidence (no rclpy).

The calibration is the generalised logistic of ALGORITHM.md section 4 (eq. 18/19),
:class:`ttimpact_ros.core.calibration.LogisticCalibration`, one per receptive field: from the
processor's ``calibration_file`` (keyed by receptive-field name) or, for receptive fields the
file does not name and when no file is given, from the ``calibration.*`` parameters.

Rules (documented in ``TimeToImpact.msg``):

- energy NaN, or at/beyond the curve's short-TTI asymptote: ``NaN`` (no estimate, never a
  made-up number);
- energy at/beyond the long-TTI asymptote, or an estimate longer than the calibrated range
  (``min(calibration.max_tti_s, tti_max of the file)``): ``+inf`` (nothing approaching);
- ``level`` from thresholds in seconds; ``LEVEL_UNKNOWN`` for NaN;
- ``confidence``: 0 for NaN; otherwise the warm-up factor (time since the pipeline started /
  ``warmup_s``, capped at 1), times, for finite estimates, the conditioning ``4 y (1 - y)`` of
  the inverse, ``y`` the energy's position between the curve's long- and short-TTI asymptotes
  (1 mid-curve; towards 0 near an asymptote, where a small change in energy is a large change
  in seconds).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from ttimpact_ros.core.calibration import LogisticCalibration, load_calibrations

#: Level constants; equal to ``ttimpact_msgs/msg/TimeToImpact.LEVEL_*`` (tested).
LEVEL_UNKNOWN, LEVEL_CLEAR, LEVEL_MONITOR, LEVEL_WARNING, LEVEL_ALERT = 0, 1, 2, 3, 4
LEVEL_NAMES = {LEVEL_UNKNOWN: "UNKNOWN", LEVEL_CLEAR: "CLEAR", LEVEL_MONITOR: "MONITOR",
               LEVEL_WARNING: "WARNING", LEVEL_ALERT: "ALERT"}


def check_level_order(alert_s: float, warning_s: float, monitor_s: float) -> None:
    """The level thresholds must nest: ``alert <= warning <= monitor`` (s); ``ValueError``
    naming the parameters otherwise."""
    if not (alert_s <= warning_s <= monitor_s):
        raise ValueError(f"level thresholds must satisfy level_alert_s <= level_warning_s <= "
                         f"level_monitor_s, got {alert_s:g}, {warning_s:g}, {monitor_s:g}")


def parameter_calibration(values: Mapping[str, Any]) -> LogisticCalibration:
    """The curve of the ``calibration.{A,K,B,C,Q,V}`` parameters (``ValueError`` if invalid)."""
    coeffs = {k: float(values[f"calibration.{k}"]) for k in ("A", "K", "B", "C", "Q", "V")}
    return LogisticCalibration(**coeffs, tti_min=0.0,
                               tti_max=float(values["calibration.max_tti_s"]))


def calibrations_for(values: Mapping[str, Any], names: Iterable[str]
                     ) -> dict[str, LogisticCalibration]:
    """Receptive-field name -> calibration for the processor parameters ``values``."""
    fallback = parameter_calibration(values)
    path = values.get("calibration_file") or ""
    from_file: dict[str, LogisticCalibration] = {}
    if path:
        try:
            from_file = load_calibrations(path)
        except OSError as exc:
            raise ValueError(f"calibration_file '{path}': {exc.strerror or exc}") from None
    return {n: from_file.get(n, fallback) for n in names}


@dataclass(frozen=True)
class Estimate:
    time_to_impact_s: float
    confidence: float
    level: int


class Estimator:
    """Turns one receptive field's motion energy into an :class:`Estimate`."""

    def __init__(self, calibration: LogisticCalibration, *, max_tti_s: float = math.inf,
                 level_alert_s: float = 1.0, level_warning_s: float = 2.0,
                 level_monitor_s: float = 5.0, warmup_s: float = 2.0) -> None:
        check_level_order(level_alert_s, level_warning_s, level_monitor_s)
        self.calibration = calibration
        self.max_tti_s = min(float(max_tti_s), float(calibration.tti_max))
        self.thresholds = (float(level_alert_s), float(level_warning_s), float(level_monitor_s))
        self.warmup_s = float(warmup_s)
        self._long, short = calibration.energy_asymptotes
        self._span = short - self._long

    def tti(self, energy: float) -> float:
        """Seconds to impact for ``energy`` (``+inf``/``NaN`` as in the module doc)."""
        e = float(energy)
        if math.isnan(e):
            return math.nan
        t = float(self.calibration.energy_to_tti(e))
        return math.inf if t > self.max_tti_s else t

    def level(self, tti: float) -> int:
        if math.isnan(tti):
            return LEVEL_UNKNOWN
        alert, warning, monitor = self.thresholds
        if tti <= alert:
            return LEVEL_ALERT
        if tti <= warning:
            return LEVEL_WARNING
        if tti <= monitor:
            return LEVEL_MONITOR
        return LEVEL_CLEAR

    def __call__(self, energy: float, running_s: float = math.inf) -> Estimate:
        t = self.tti(energy)
        if math.isnan(t):
            return Estimate(t, 0.0, LEVEL_UNKNOWN)
        warm = 1.0 if self.warmup_s <= 0 else min(1.0, max(0.0, running_s / self.warmup_s))
        conf = warm
        if math.isfinite(t) and math.isfinite(self._span) and self._span != 0:
            y = (float(energy) - self._long) / self._span
            conf *= min(1.0, max(0.0, 4.0 * y * (1.0 - y)))
        return Estimate(t, conf, self.level(t))


def estimators_for(values: Mapping[str, Any], names: Iterable[str]) -> dict[str, Estimator]:
    """One :class:`Estimator` per receptive-field name for the processor parameters."""
    names = list(names)
    return {n: Estimator(c, max_tti_s=values["calibration.max_tti_s"],
                         level_alert_s=values["level_alert_s"],
                         level_warning_s=values["level_warning_s"],
                         level_monitor_s=values["level_monitor_s"],
                         warmup_s=values["warmup_s"])
            for n, c in calibrations_for(values, names).items()}

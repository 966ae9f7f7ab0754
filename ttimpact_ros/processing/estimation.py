"""Motion energy -> time to impact, alert level and confidence (no rclpy).

The calibration is the generalised logistic of docs/algorithm.md section 4 (eq. 18/19),
:class:`ttimpact_ros.core.calibration.LogisticCalibration`, one per receptive field, chosen by
the processor's ``calibration_file`` (:func:`resolve_calibration`):

- ``"auto"`` (the default): the fitted calibration shipped for the algorithm
  (``config/calibration_algorithm<N>.yaml``); an algorithm without one has no fitted seconds;
- a path: that calibration file (keyed by receptive-field name); a relative path that does not
  exist from the working directory is looked up by its file name among the shipped config
  files (so ``config/calibration_algorithm5_tau02.yaml`` works from anywhere);
- ``""``: the ``calibration.*`` parameters for every receptive field -- a placeholder curve
  unless they are set to a fit; only when asked for, and the diagnostics say so.

A receptive field the chosen file does not name is *uncalibrated*: its estimates are ``NaN``
(``LEVEL_UNKNOWN``, confidence 0), never seconds from a curve fitted for another field.

Geometry: under forward translation the optic flow at azimuth ``phi`` from the heading is
``v sin(phi) / d`` (d the range along that direction), so the same time ``d / v`` gives less
flow away from the perpendicular. The optical scaling of eq. 6-9 divides the horizontal EMD
output by ``C + (1 - C) |cos(quadrant angle)|``, i.e. about ``|sin(phi)|``, which makes the
energy a function of ``d / v`` alone up to the offset ``C`` (``os_offset``) near the heading
and the tail. A curve is still fitted per receptive field, because the EMD's response is not
linear in image speed and the offset matters towards FRONT and REAR: #5's shipped file
(``config/calibration_algorithm5.yaml``) holds one closed-loop fit per ring field
(``ttimpact calibrate --closed-loop``: per-frame energy against per-frame ``L / v`` along the
field's azimuth in simulated drives); a field whose own fit failed takes the curve of its
mirror about the perpendicular (azimuth ``180 - az``: the same ``sin``, the same scaling).
The previous rail-grid fit of the paper's left field (mirrored for the right) is kept as
``config/calibration_algorithm5_rail.yaml``.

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
  in seconds), and ``max(0, direction agreement)`` (below).

Direction: each field also reports the direction of its mean local motion
(:func:`~ttimpact_ros.core.receptive_field.flow_direction_deg` of the pipeline's
``PipelineOutput.flow``) and its *agreement* with the direction forward translation gives at
the field (:func:`~ttimpact_ros.core.receptive_field.translation_flow_direction_deg`): the
cosine of the angle between them, in [-1, 1]. Seconds claimed from motion that does not run
the way a translation's does (a rotation, an object crossing the other way, noise) get
proportionally less confidence; a +inf ("nothing approaching") estimate keeps the warm-up
factor alone, because it claims no motion.

Heading and tail (:func:`in_flow_gap`, parameter ``min_flow_angle_deg``): translational flow
at an angle ``phi`` from the line of travel is ``v sin(phi) / d``; it vanishes towards the
heading and the tail, while the optical scaling (eq. 6-9) only divides by its floor ``C``
(``os_offset``) there, so the energy no longer measures ``d / v``. A field within
``min_flow_angle_deg`` of the heading or the tail reports NaN / UNKNOWN / confidence 0, and
NaN agreement, whatever its energy -- except a field of a kind that does not measure
translational flow (:func:`field_in_flow_gap`; the experimental ``looming`` kind, which reads
the expansion of the image ahead and whose confidence is not weighted by the agreement).

Temporal integration (:class:`FieldIntegrator`, processor parameter ``field_tau_s``; ours, not
the paper's): before the curve, each field's energy passes a first-order low-pass with time
constant ``field_tau_s`` (``a = 1 - exp(-dt / tau)``, the actual frame interval; restarted
with the pipeline, starting at the first energy). The LPTC's own low-pass (``lptc_cutoff_hz``,
about 33 ms for #5) leaves the per-frame energy of a 2 x 8 field noisy enough that its
no-motion 99th percentile, which bounds the calibrated range, lies at the energy of a
3-4 s approach; 0.2 s of integration halves that percentile and about doubles the energy of
a 2-3 s approach over it (head-on drives, docs/results/closed_loop.md), at the price of about 0.2 s of lag,
which the closed-loop fit (done on integrated energies) partly absorbs. Off by default (the
shipped calibrations are fitted without it); ``config/calibration_algorithm5_tau02.yaml`` is
#5's fit for 0.2 s (docs/accuracy.md: what it trades). A calibration holds only for the
``field_tau_s`` it was fitted with (``metadata.field_tau_s``; a file without it: 0); a
mismatch is named in :meth:`CalibrationChoice.describe` (diagnostics, the node's start-up
warning).

Provenance: a curve maps the energies of one pipeline -- change a time constant or a gain and
the same approach gives another energy, so the file's seconds are off. A calibration file
written by ``ttimpact calibrate`` or ``ttimpact calibrate-looming`` records the
algorithm and every pipeline parameter its energies were computed with
(``metadata.pipeline``, :func:`pipeline_provenance`); the processor compares them with its
running values (:attr:`CalibrationChoice.pipeline_mismatch`) and names each difference in
:meth:`CalibrationChoice.describe`, in its diagnostics (level WARN) and in a warning when it
starts or a parameter change causes one. A file without ``metadata.pipeline`` (written before
it existed, or by hand) is not checked.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType
from typing import Any, Iterable, Mapping

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration, load_calibration_file
from ttimpact_ros.core.config_files import calibration_file_name, find_config
from ttimpact_ros.core.receptive_field import (BaseReceptiveField, angle_from_axis_deg,
                                              parse_receptive_fields)
from ttimpact_ros.core.schema import SCHEMA_BY_NAME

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


def level_thresholds(values: Mapping[str, Any]) -> tuple[float, float, float]:
    """``(alert, warning, monitor)`` seconds of the processor parameters ``level_*_s``, in the
    order :func:`level_of` takes them."""
    return (float(values["level_alert_s"]), float(values["level_warning_s"]),
            float(values["level_monitor_s"]))


def level_of(tti: float, alert_s: float, warning_s: float, monitor_s: float) -> int:
    """The level of a time to impact (s) for thresholds already in order
    (:func:`check_level_order`): NaN -> UNKNOWN, ``<= alert_s`` -> ALERT, ``<= warning_s`` ->
    WARNING, ``<= monitor_s`` -> MONITOR, else (``+inf`` included) CLEAR."""
    if math.isnan(tti):
        return LEVEL_UNKNOWN
    if tti <= alert_s:
        return LEVEL_ALERT
    if tti <= warning_s:
        return LEVEL_WARNING
    if tti <= monitor_s:
        return LEVEL_MONITOR
    return LEVEL_CLEAR


def levels_of(tti: np.ndarray, alert_s: float, warning_s: float, monitor_s: float
              ) -> np.ndarray:
    """:func:`level_of` of every entry of ``tti`` (int64 levels, the same rule)."""
    t = np.asarray(tti, np.float64)
    if alert_s <= warning_s <= monitor_s:
        # ordered thresholds: the level is how many of them lie below t, from ALERT down
        # (one search instead of four masked writes; a NaN sorts past every threshold)
        level = np.asarray(LEVEL_ALERT - np.searchsorted((alert_s, warning_s, monitor_s), t),
                           np.int64)
        level[np.isnan(t)] = LEVEL_UNKNOWN
        return level
    level = np.full(t.shape, LEVEL_CLEAR, np.int64)
    level[t <= monitor_s] = LEVEL_MONITOR
    level[t <= warning_s] = LEVEL_WARNING
    level[t <= alert_s] = LEVEL_ALERT
    level[np.isnan(t)] = LEVEL_UNKNOWN
    return level


class LevelConfirmation:
    """A field's WARNING or ALERT only once its raw level has stayed at WARNING or above
    for ``confirm_s`` seconds of stamps (``level_confirm_s``; 0 = every raw level passes).

    Why: in closed loop most false warnings are one- or two-frame flickers (on the design
    worlds' timeouts the median false burst lasted 2 frames and 79 % at most 3),
    while a real approach warns for seconds; a controller that turns for half a second on
    every flicker loops in front of walls it could have followed. Until confirmed the field
    reads MONITOR; its seconds are left as measured, so a consumer of the seconds alone
    (``/tti/scan``, an obstacle memory) is not delayed. Falling below WARNING ends the
    confirmation at once: releasing is the controller's business (its hold), not this
    rule's.

    State is per field key; :meth:`reset` on a stream restart. A stamp that does not
    advance (or goes back) restarts a pending confirmation at that stamp.
    """

    def __init__(self, confirm_s: float) -> None:
        c = float(confirm_s)
        if not (math.isfinite(c) and c >= 0.0):
            raise ValueError(f"level_confirm_s must be finite and >= 0, got {confirm_s!r}")
        self.confirm_s = c
        self.held = 0          # field-frames a raw WARNING / ALERT was reported as MONITOR
        self.reset()

    def reset(self) -> None:
        """Forget every pending and confirmed warning (the count is kept)."""
        self._since: dict[Any, float] = {}

    def __call__(self, key: Any, stamp_s: float, level: int) -> int:
        """The level to report for field ``key`` whose raw level at ``stamp_s`` is ``level``."""
        if level < LEVEL_WARNING:
            self._since.pop(key, None)
            return level
        if self.confirm_s <= 0.0:
            return level
        t = float(stamp_s)
        since = self._since.get(key)
        if since is None or not t >= since:
            self._since[key] = since = t
        # a hair of slack so that k frames at 1 / fps confirm k / fps (float stamps)
        if t - since >= self.confirm_s - 1e-6:
            return level
        self.held += 1
        return LEVEL_MONITOR

    def levels(self, stamp_s: float, level: np.ndarray) -> np.ndarray:
        """:meth:`__call__` for every entry of ``level`` at once, entry ``j`` keyed ``j``
        (in place; returned): only the fields at WARNING or above, and those pending or
        confirmed, take a Python call (all 17 cost ~0.02 ms a frame)."""
        if self.confirm_s <= 0.0:
            return level
        high = np.flatnonzero(level >= LEVEL_WARNING).tolist()
        for j in [k for k in self._since if k not in high]:
            self._since.pop(j)                 # fell below WARNING: the confirmation ends
        for j in high:
            level[j] = self(j, stamp_s, int(level[j]))
        return level


def parameter_calibration(values: Mapping[str, Any]) -> LogisticCalibration:
    """The curve of the ``calibration.{A,K,B,C,Q,V}`` parameters (``ValueError`` if invalid)."""
    coeffs = {k: float(values[f"calibration.{k}"]) for k in ("A", "K", "B", "C", "Q", "V")}
    return LogisticCalibration(**coeffs, tti_min=0.0,
                               tti_max=float(values["calibration.max_tti_s"]))


#: ``calibration_file`` value selecting the calibration shipped for the algorithm.
AUTO_CALIBRATION = "auto"


@dataclass(frozen=True)
class CalibrationChoice:
    """Which energy -> time curves the processor uses (for estimation and diagnostics).

    ``source``: ``"file"`` (a fitted calibration file: ``path``), ``"parameters"`` (the
    ``calibration.*`` parameters, asked for with ``calibration_file: ''``) or ``"none"`` (no
    calibration is shipped for the algorithm); ``curves``: receptive-field name -> curve, or
    ``None`` for an uncalibrated field."""

    source: str
    path: str
    curves: Mapping[str, LogisticCalibration | None]
    #: fields within ``min_flow_angle_deg`` of the heading or the tail: no estimate whatever
    #: the calibration (:func:`in_flow_gap`), so not in ``curves``
    no_flow: tuple[str, ...] = ()
    #: the ``field_tau_s`` the file's energies were integrated with, and the running one
    fitted_field_tau_s: float | None = None
    field_tau_s: float | None = None
    #: the algorithm and pipeline parameters the file's energies were computed with
    #: (``metadata.pipeline``; ``None``: not recorded, not checked), and the running ones
    fitted_pipeline: Mapping[str, Any] | None = None
    pipeline: Mapping[str, Any] | None = None
    #: the window spec each curve was fitted on (``metadata.receptive_fields``; ``None``: not
    #: recorded), and the running fields' specs, by name
    fitted_windows: Mapping[str, str] | None = None
    windows: Mapping[str, str] | None = None
    #: fields whose seconds come from the geometry (readout ``interpolation``,
    #: :mod:`ttimpact_ros.core.interpolation`): no curve, so not in ``curves``
    geometry: tuple[str, ...] = ()
    #: looming fields whose seconds come from the image's expansion (``frontal_readout:
    #: expansion``, :mod:`ttimpact_ros.processing.frontal`): no curve, so not in ``curves``
    expansion: tuple[str, ...] = ()

    @property
    def uncalibrated(self) -> list[str]:
        return [n for n, c in self.curves.items() if c is None]

    @property
    def in_use(self) -> bool:
        """Some field maps its energy through one of the curves: only then can the energies
        the file was fitted on differ from the running ones (fields read from the geometry
        or in the heading/tail gap use none)."""
        return any(c is not None for c in self.curves.values())

    @property
    def pipeline_mismatch(self) -> tuple[tuple[str, Any, Any], ...]:
        """``(name, fitted, running)`` of each recorded pipeline parameter (and the
        algorithm) whose running value differs from the one the file was fitted with."""
        if self.fitted_pipeline is None or self.pipeline is None or not self.in_use:
            return ()
        fitted = as_fitted(self.fitted_pipeline)
        return tuple((k, fitted[k], self.pipeline[k])
                     for k in differing_parameters(fitted, self.pipeline))

    @property
    def window_mismatch(self) -> tuple[tuple[str, str, str], ...]:
        """``(name, fitted spec, running spec)`` of each running field whose curve was fitted
        on another window (a wider window averages more texture and noise: other energies)."""
        if self.fitted_windows is None or self.windows is None:
            return ()
        return tuple((n, self.fitted_windows[n], spec) for n, spec in self.windows.items()
                     if n in self.fitted_windows and self.curves.get(n) is not None
                     and not _same_window(self.fitted_windows[n], spec))

    @property
    def mismatch(self) -> bool:
        """The seconds are off: the file was fitted on other energies than the running ones
        (another integration, another pipeline or other windows)."""
        return (self.integration_mismatch or bool(self.pipeline_mismatch)
                or bool(self.window_mismatch))

    @property
    def mismatched(self) -> list[str]:
        """What differs, for diagnostics: pipeline parameter names, ``field_tau_s``, and
        ``receptive_fields:<name>`` per field fitted on another window."""
        return ([k for k, _, _ in self.pipeline_mismatch]
                + (["field_tau_s"] if self.integration_mismatch else [])
                + [f"receptive_fields:{n}" for n, _, _ in self.window_mismatch])

    @property
    def integration_mismatch(self) -> bool:
        """The file was fitted on energies integrated otherwise than they are now: its
        seconds are off (a long time constant lowers and delays every peak)."""
        if self.fitted_field_tau_s is None or self.field_tau_s is None or not self.in_use:
            return False
        return not math.isclose(self.fitted_field_tau_s, self.field_tau_s, abs_tol=1e-9)

    def describe(self) -> str:
        """One line for logs and diagnostics."""
        what = {"file": f"fitted, {self.path}",
                "parameters": "the calibration.* parameters (placeholder unless set to a fit)",
                "none": f"none shipped for this algorithm ({self.path} not found)"}[self.source]
        missing = self.uncalibrated
        out = what + (f"; uncalibrated (UNKNOWN): {', '.join(missing)}" if missing else "")
        if self.geometry:
            n = len(self.geometry)
            out = (f"{n} ring field{'s' if n != 1 else ''} from the geometry (readout "
                   f"'interpolation': 1 / measured rate, no fitted curve); the other fields: "
                   + (out if self.curves else "none"))
        if self.expansion:
            out += (f"; by the image's expansion (frontal_readout 'expansion', no curve): "
                    f"{', '.join(self.expansion)}")
        if self.no_flow:
            out += f"; heading/tail (UNKNOWN, no translational flow): {', '.join(self.no_flow)}"
        if self.integration_mismatch:
            out += (f"; MISMATCH: fitted with field_tau_s {self.fitted_field_tau_s:g} s, running "
                    f"with {self.field_tau_s:g} s (seconds off)")
        diff = self.pipeline_mismatch
        if diff:
            shown = ", ".join(f"{k} {_show(f)} (running {_show(r)})" for k, f, r in diff[:4])
            more = f" and {len(diff) - 4} more" if len(diff) > 4 else ""
            out += f"; MISMATCH: fitted with another pipeline: {shown}{more} (seconds off)"
        wins = self.window_mismatch
        if wins:
            shown = ", ".join(f"{n} (fitted {f}, running {r})" for n, f, r in wins[:3])
            more = f" and {len(wins) - 3} more" if len(wins) > 3 else ""
            out += f"; MISMATCH: fitted on other windows: {shown}{more} (seconds off)"
        return out


def _same_window(a: str, b: str) -> bool:
    """Two receptive-field specs describe the same window (kind, direction, size)."""
    try:
        fa, fb = parse_receptive_fields([a])[0], parse_receptive_fields([b])[0]
    except ValueError:
        return a == b
    return fa.spec() == fb.spec() and type(fa) is type(fb)


def same_parameter_value(a: Any, b: Any) -> bool:
    """Two parameter values are the same (floats to 1e-9 relative: a YAML round trip)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return bool(a == b)


#: Pipeline parameters added after calibration files recorded their pipeline, each with the
#: value that reproduces the pipeline from before it: a file that does not record one was
#: fitted with that value (so running another value is a mismatch, not an unknown).
PARAMETERS_ADDED_LATER: Mapping[str, Any] = MappingProxyType({"pr_pool_fwhm_px": 0.0})


def as_fitted(fitted: Mapping[str, Any]) -> dict[str, Any]:
    """A file's recorded pipeline with each parameter of :data:`PARAMETERS_ADDED_LATER` it
    does not record at its old value (after the recorded ones, in their order)."""
    return {**fitted, **{k: v for k, v in PARAMETERS_ADDED_LATER.items() if k not in fitted}}


def differing_parameters(fitted: Mapping[str, Any], running: Mapping[str, Any]) -> list[str]:
    """The names in both provenance mappings (:func:`pipeline_provenance`) whose values differ
    (:func:`same_parameter_value`), in ``fitted``'s order; ``fitted`` is read
    :func:`as_fitted` (a parameter added later counts with its old value)."""
    fitted = as_fitted(fitted)
    return [k for k, f in fitted.items() if k in running
            and not same_parameter_value(f, running[k])]


def _show(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def pipeline_provenance(values: Mapping[str, Any]) -> dict[str, Any]:
    """What a calibration file records as ``metadata.pipeline``: the algorithm and every
    pipeline (core schema) parameter of complete processor values (``processor_values``)."""
    out: dict[str, Any] = {"algorithm": int(values["algorithm"])}
    for name in SCHEMA_BY_NAME:
        v = values[name]
        out[name] = list(v) if isinstance(v, tuple) else v
    return out


@dataclass(frozen=True)
class _FittedFile:
    """What a calibration file says about its curves: the curves, the ``field_tau_s`` they were
    fitted with (``metadata.field_tau_s``; a file without it predates the integration: 0), and
    -- ``None`` when not recorded, then not checked -- the pipeline (``metadata.pipeline``) and
    each curve's window (``metadata.receptive_fields``)."""

    curves: Mapping[str, LogisticCalibration]
    field_tau_s: float
    pipeline: Mapping[str, Any] | None
    windows: Mapping[str, str] | None


def _load_calibrations_cached(path: str) -> _FittedFile:
    """:class:`_FittedFile` of ``path``, re-read only when the file changes: every parameter
    request (and each diagnostics period) resolves the calibration, and a YAML parse costs
    ~8 ms. Read-only views: the cached object is shared."""
    st = os.stat(path)
    return _load_by_version(path, st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=8)
def _load_by_version(path: str, mtime_ns: int, size: int) -> _FittedFile:
    curves, meta = load_calibration_file(path)
    try:
        tau = float(meta.get("field_tau_s", 0.0))
    except (TypeError, ValueError):
        tau = 0.0
    pipeline = meta.get("pipeline")
    windows = meta.get("receptive_fields")
    return _FittedFile(
        MappingProxyType(dict(curves)), tau,
        MappingProxyType(dict(pipeline)) if isinstance(pipeline, Mapping) else None,
        MappingProxyType({str(k): str(v) for k, v in windows.items()})
        if isinstance(windows, Mapping) else None)


def resolve_calibration(values: Mapping[str, Any], names: Iterable[str]) -> CalibrationChoice:
    """The calibration of each receptive field in ``names`` for the processor parameters
    ``values`` (module docstring); ``ValueError`` for an unreadable or invalid file."""
    names = list(names)
    setting = str(values.get("calibration_file", AUTO_CALIBRATION))
    if setting == "":
        curve = parameter_calibration(values)
        return CalibrationChoice("parameters", "", {n: curve for n in names})
    if setting == AUTO_CALIBRATION:
        wanted = calibration_file_name(int(values["algorithm"]))
        found = find_config(wanted)
        if found is None:
            return CalibrationChoice("none", wanted, {n: None for n in names})
        setting = str(found)
    elif not os.path.isabs(setting) and not os.path.exists(setting):
        # a shipped alternative named as in the docs (config/<file>) from another directory
        found = find_config(os.path.basename(setting))
        if found is not None:
            setting = str(found)
    try:
        fitted = _load_calibrations_cached(setting)
    except OSError as exc:
        raise ValueError(f"calibration_file '{setting}': {exc.strerror or exc}") from None
    running = None
    if fitted.pipeline is not None and "algorithm" in values and all(
            k in values for k in SCHEMA_BY_NAME):
        running = pipeline_provenance(values)
    windows = None
    if fitted.windows is not None and "receptive_fields" in values:
        windows = {rf.name: rf.spec() for rf in parse_receptive_fields(values["receptive_fields"])
                   if rf.name in names}
    return CalibrationChoice("file", setting, {n: fitted.curves.get(n) for n in names},
                             fitted_field_tau_s=fitted.field_tau_s,
                             field_tau_s=float(values.get("field_tau_s", 0.0)),
                             # plain copies: a choice may be pickled (worker processes)
                             fitted_pipeline=None if fitted.pipeline is None
                             else dict(fitted.pipeline), pipeline=running,
                             fitted_windows=None if fitted.windows is None
                             else dict(fitted.windows), windows=windows)


@dataclass(frozen=True)
class Estimate:
    time_to_impact_s: float
    confidence: float
    level: int


def warmup_factor(running_s: float, warmup_s: float) -> float:
    """The confidence factor of a stream ``running_s`` s after its (re)start: ramps from 0 to
    1 over ``warmup_s`` (the adaptation states settle); 1 without a warm-up."""
    return 1.0 if warmup_s <= 0 else min(1.0, max(0.0, running_s / warmup_s))


class Estimator:
    """Turns one receptive field's motion energy into an :class:`Estimate`; with
    ``calibration=None`` (an uncalibrated field) every estimate is ``NaN`` / UNKNOWN."""

    def __init__(self, calibration: LogisticCalibration | None, *, max_tti_s: float = math.inf,
                 level_alert_s: float = 1.0, level_warning_s: float = 2.0,
                 level_monitor_s: float = 5.0, warmup_s: float = 2.0) -> None:
        check_level_order(level_alert_s, level_warning_s, level_monitor_s)
        self.calibration = calibration
        self.thresholds = (float(level_alert_s), float(level_warning_s), float(level_monitor_s))
        self.warmup_s = float(warmup_s)
        if calibration is None:
            self.max_tti_s, self._long, self._span = math.nan, math.nan, math.nan
            return
        self.max_tti_s = min(float(max_tti_s), float(calibration.tti_max))
        self._long, short = calibration.energy_asymptotes
        self._span = short - self._long
        self._short = short
        self._sign = 1.0 if short > self._long else -1.0
        c = calibration
        self._p = (c.A, c.K, c.B, c.C, c.Q, c.V)

    def tti(self, energy: float) -> float:
        """Seconds to impact for ``energy`` (``+inf``/``NaN`` as in the module doc): eq. 19
        as :func:`~ttimpact_ros.core.calibration.inverse_generalised_logistic` computes it,
        in scalar ``math`` (a ring of 16 fields inverts 16 curves per frame; the numpy
        version costs ~0.15 ms each)."""
        e = float(energy)
        if math.isnan(e) or self.calibration is None:
            return math.nan
        if (e - self._long) * self._sign <= 0:
            return math.inf                                  # at/beyond the long asymptote
        if (self._short - e) * self._sign <= 0:
            return math.nan                                  # at/beyond the short asymptote
        A, K, B, C, Q, V = self._p
        try:
            u = (math.pow((K - A) / (e - A), V) - C) / Q
        except (OverflowError, ZeroDivisionError):
            u = math.inf
        if not u > 0 or math.isinf(u):
            # rounded onto an asymptote: the limit there (as the array version)
            t = (math.inf if B > 0 else math.nan) if not u > 0 else float(
                self.calibration.energy_to_tti(e))
        else:
            try:
                t = math.exp(math.log(u) / (-B))
            except OverflowError:       # numpy's exp gives +inf there
                t = math.inf
        return math.inf if t > self.max_tti_s else t

    def level(self, tti: float) -> int:
        return level_of(tti, *self.thresholds)

    def __call__(self, energy: float, running_s: float = math.inf,
                 agreement: float = 1.0) -> Estimate:
        """The estimate for ``energy`` after ``running_s`` s of the stream; a finite
        estimate's confidence is also multiplied by ``max(0, agreement)`` (the direction
        agreement; NaN counts as 0)."""
        t = self.tti(energy)
        if math.isnan(t):
            return Estimate(t, 0.0, LEVEL_UNKNOWN)
        conf = warmup_factor(running_s, self.warmup_s)
        if math.isfinite(t):
            if math.isfinite(self._span) and self._span != 0:
                y = (float(energy) - self._long) / self._span
                conf *= min(1.0, max(0.0, 4.0 * y * (1.0 - y)))
            a = float(agreement)
            conf *= max(0.0, a) if not math.isnan(a) else 0.0
        return Estimate(t, conf, self.level(t))


class FieldIntegrator:
    """First-order temporal low-pass of each receptive field's energy (module docstring,
    "Temporal integration"); ``tau_s = 0`` passes energies through unchanged."""

    def __init__(self, tau_s: float = 0.0) -> None:
        self.tau_s = float(tau_s)
        if not (self.tau_s >= 0.0 and math.isfinite(self.tau_s)):
            raise ValueError(f"field integration time constant must be finite and >= 0 s, "
                             f"got {tau_s!r}")
        self._state: dict[str, float] = {}

    def reset(self) -> None:
        """Forget every field's state (a pipeline restart)."""
        self._state.clear()

    def __call__(self, name: str, energy: float, dt_s: float) -> float:
        """The integrated energy of field ``name`` after a frame ``dt_s`` s after the last;
        a NaN energy is passed through and leaves the state as it was."""
        e = float(energy)
        if self.tau_s == 0.0 or math.isnan(e):
            return e
        prev = self._state.get(name)
        if prev is None:
            y = e                                   # start at the first energy: no ramp
        else:
            y = prev + (1.0 - math.exp(-float(dt_s) / self.tau_s)) * (e - prev)
        self._state[name] = y
        return y


def in_flow_gap(azimuth_deg: float, min_flow_angle_deg: float) -> bool:
    """Whether a field at ``azimuth_deg`` lies within ``min_flow_angle_deg`` of the heading or
    the tail, where it reports no estimate (module docstring)."""
    return angle_from_axis_deg(azimuth_deg) < float(min_flow_angle_deg)


def field_in_flow_gap(rf: BaseReceptiveField, min_flow_angle_deg: float) -> bool:
    """:func:`in_flow_gap` for a receptive field: never for a kind that does not measure
    translational flow (``needs_translational_flow`` false, e.g. ``looming``)."""
    if not rf.needs_translational_flow:
        return False
    return in_flow_gap(rf.azimuth_deg, min_flow_angle_deg)


def direction_agreement(measured_deg: float, expected_deg: float) -> float:
    """Cosine of the angle between the measured and the expected flow direction (deg), in
    [-1, 1]; NaN when either is NaN (no motion, or no flow expected)."""
    m, e = float(measured_deg), float(expected_deg)
    if math.isnan(m) or math.isnan(e):
        return math.nan
    return max(-1.0, min(1.0, math.cos(math.radians(m - e))))


def direction_agreements(measured_deg: np.ndarray, expected_deg: np.ndarray) -> np.ndarray:
    """:func:`direction_agreement` of arrays, entry by entry (NaN propagates as there)."""
    d = np.radians(np.asarray(measured_deg, np.float64) - np.asarray(expected_deg, np.float64))
    c = np.cos(d)
    return np.maximum(np.minimum(c, 1.0, out=c), -1.0, out=c)   # np.clip costs 4x as much


def estimator_for(values: Mapping[str, Any], calibration: LogisticCalibration | None
                  ) -> Estimator:
    """An :class:`Estimator` of ``calibration`` (None: an uncalibrated field, its estimates
    NaN) with the processor's range limit, levels and warm-up from its parameters
    ``values``."""
    alert, warning, monitor = level_thresholds(values)
    return Estimator(calibration, max_tti_s=values["calibration.max_tti_s"],
                     level_alert_s=alert, level_warning_s=warning, level_monitor_s=monitor,
                     warmup_s=values["warmup_s"])


def estimators_for(values: Mapping[str, Any], names: Iterable[str]) -> dict[str, Estimator]:
    """One :class:`Estimator` per receptive-field name for the processor parameters (the
    curves of :func:`resolve_calibration`)."""
    return {n: estimator_for(values, c)
            for n, c in resolve_calibration(values, names).curves.items()}

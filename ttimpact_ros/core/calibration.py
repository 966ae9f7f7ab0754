"""Motion energy <-> time to impact: the generalised logistic of the paper (section 3.6,
eq. 18/19), its fit (section 4.4) and the calibration file the processor node loads.

Pure numpy/scipy/PyYAML; no ROS import.

The curve (eq. 18), with ``u = exp(-B ln t) = t^-B``::

    E(t) = A + (K - A) / (C + Q u)^(1/V),        t > 0;  C >= 0, Q > 0, V > 0, B != 0

As ``u`` runs over (0, inf), ``E`` runs over the open interval between ``A`` (u -> inf) and
``E_C = A + (K - A) C^(-1/V)`` (u -> 0; ``= K`` for the usual C = 1). Which end is the
*long-TTI asymptote* depends on the sign of B: for ``B < 0`` u -> inf as t -> inf, so
``E(inf) = A`` and ``E(0+) = E_C``; for ``B > 0`` the other way round. ``dE/dt`` has the sign
of ``(K - A) * B``. Insect-style motion energy *falls* with TTI, so a physical calibration has
``(K - A) * B < 0``; :func:`fit_logistic` uses the paper's naming (A the lower asymptote, K the
carrying capacity, A < K, C = 1) and hence ``B < 0`` for a falling response.

Inverse (eq. 19) and what it returns outside the curve's range -- never a made-up value:

* ``E`` strictly between the asymptotes: the unique ``t`` in (0, inf).
* ``E`` at or beyond the **long-TTI asymptote** (energy no larger than what an infinitely
  distant target gives, e.g. no motion): ``+inf`` -- "nothing approaching".
* ``E`` at or beyond the **short-TTI asymptote** (more energy than the curve can produce at
  any t > 0), or ``E`` NaN: ``NaN`` -- "no estimate". (``t = 0`` is the limit at the
  asymptote itself but is never attained, so it is not returned for it; an energy within
  rounding of that asymptote may still underflow to ``0.0``.)

The paper's Table 4 prints NaN on both sides for algorithm #1 (eq. 19 taken literally gives
the log of a negative number below ``A``); we keep NaN for the short side and use ``+inf`` for
the long side because a reading below the no-target level is information, not a failure.

Calibration file layout (``ttimpact calibrate`` writes it, the processor loads it)::

    format: ttimpact_calibration
    version: 1
    model: generalised_logistic        # eq. 18
    receptive_fields:                  # one entry per receptive field, keyed by its name
      left:
        A: 0.01                        # eq. 18 parameters (floats)
        K: 0.9
        B: -2.5
        C: 1.0
        Q: 0.02
        V: 1.0
        tti_range: [1.563, 9.376]      # calibrated ground-truth TTI range [s]
      front: {...}
    metadata: {...}                    # optional, free-form (algorithm, grid, residuals)
"""
from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from .statistics import group_by_tti

__all__ = [
    "CALIBRATION_FORMAT", "CALIBRATION_VERSION", "PARAM_NAMES", "LogisticCalibration",
    "LogisticFit", "Table4Row", "fit_logistic", "generalised_logistic",
    "inverse_generalised_logistic", "load_calibrations", "save_calibrations",
]

CALIBRATION_FORMAT = "ttimpact_calibration"
CALIBRATION_VERSION = 1
#: eq. 18 parameter names, in signature order.
PARAM_NAMES: tuple[str, ...] = ("A", "K", "B", "C", "Q", "V")


def _out(x: NDArray[np.float64], scalar: bool) -> Any:
    return float(x) if scalar else x


# --------------------------------------------------------------------------------------------
# the curve
# --------------------------------------------------------------------------------------------
def generalised_logistic(t: ArrayLike, A: float, K: float, B: float, C: float, Q: float,
                         V: float) -> Any:
    """Motion energy at time to impact ``t`` (eq. 18).

    ``E = A + (K - A) / (C + Q * exp(-B * ln t))^(1/V)``.

    Parameters
    ----------
    t : float or array_like
        Time to impact [s], > 0. ``t = 0`` gives the short-TTI limit; ``t < 0`` gives NaN.
    A, K, B, C, Q, V : float
        Curve parameters (module docstring).

    Returns
    -------
    float or ndarray
        Motion energy, in the receptive field's units; a float for scalar ``t``.
    """
    scalar = np.ndim(t) == 0
    tt = np.asarray(t, dtype=float)
    # overflow of u to inf is the correct limit (E -> A), so silence it rather than clip
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        u = np.exp(-B * np.log(tt))
        e = A + (K - A) * np.power(C + Q * u, -1.0 / V)
    return _out(e, scalar)


def _check_params(A: float, K: float, B: float, C: float, Q: float, V: float) -> None:
    vals = dict(A=A, K=K, B=B, C=C, Q=Q, V=V)
    for name, v in vals.items():
        if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) \
                or not math.isfinite(float(v)):
            raise ValueError(f"logistic parameter {name} must be a finite number, got {v!r}")
    if Q <= 0:
        raise ValueError(f"logistic parameter Q must be > 0, got {Q}")
    if V <= 0:
        raise ValueError(f"logistic parameter V must be > 0, got {V}")
    if C < 0:
        raise ValueError(f"logistic parameter C must be >= 0, got {C}")
    if B == 0:
        raise ValueError("logistic parameter B must be non-zero (B = 0 is a constant curve)")
    if K == A:
        raise ValueError(f"logistic parameters K and A must differ, both are {A}")


def _asymptotes(A: float, K: float, B: float, C: float, V: float) -> tuple[float, float]:
    """(long-TTI asymptote, short-TTI asymptote) of eq. 18."""
    with np.errstate(divide="ignore", over="ignore"):
        e_c = float(A + (K - A) * np.power(float(C), -1.0 / V))   # +/-inf when C == 0
    return (A, e_c) if B < 0 else (e_c, A)


def inverse_generalised_logistic(e: ArrayLike, A: float, K: float, B: float, C: float,
                                 Q: float, V: float) -> Any:
    """Time to impact for motion energy ``e`` (eq. 19), NaN/+inf outside the curve's range.

    ``t = exp( ln( (((K - A) / (E - A))^V - C) / Q ) / (-B) )``.

    Parameters
    ----------
    e : float or array_like
        Motion energy.
    A, K, B, C, Q, V : float
        Curve parameters; ``Q > 0``, ``V > 0``, ``C >= 0``, ``B != 0``, ``K != A``.

    Returns
    -------
    float or ndarray
        TTI [s]. ``+inf`` where ``e`` is at or beyond the long-TTI asymptote ("nothing
        approaching"); NaN where ``e`` is at or beyond the short-TTI asymptote or NaN
        (module docstring).

    Raises
    ------
    ValueError
        Parameters outside the domain above.
    """
    _check_params(A, K, B, C, Q, V)
    scalar = np.ndim(e) == 0
    ee = np.asarray(e, dtype=float)
    e_long, e_short = _asymptotes(A, K, B, C, V)
    s = 1.0 if e_short > e_long else -1.0          # +1: energy falls as TTI grows
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        beyond_long = (ee - e_long) * s <= 0
        beyond_short = (e_short - ee) * s <= 0
        r = (K - A) / (ee - A)
        u = (np.power(r, V) - C) / Q
        t = np.exp(np.log(u) / (-B))
    t = np.where(beyond_long, np.inf, t)
    t = np.where(beyond_short | np.isnan(ee), np.nan, t)
    # inside the range but rounded onto an asymptote (u <= 0 or u = inf): the limit there
    inside = ~(beyond_long | beyond_short | np.isnan(ee))
    bad = inside & ~(u > 0)
    if np.any(bad):
        # u -> 0 is the E_C end: +inf if that is the long end, else never attained -> NaN
        t = np.where(bad, np.inf if B > 0 else np.nan, t)
    return _out(t, scalar)


# --------------------------------------------------------------------------------------------
# the calibration object and its file
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LogisticCalibration:
    """Calibration of one receptive field: eq. 18 parameters and the calibrated TTI range.

    Attributes
    ----------
    A, K, B, C, Q, V : float
        eq. 18 parameters (validated: ``Q > 0``, ``V > 0``, ``C >= 0``, ``B != 0``, ``K != A``).
    tti_min, tti_max : float
        Ground-truth TTI range the curve was fitted over [s], ``0 < tti_min < tti_max``.
    name : str or None
        Receptive-field name (the key in the calibration file).
    """

    A: float
    K: float
    B: float
    C: float = 1.0
    Q: float = 1.0
    V: float = 1.0
    tti_min: float = 0.0
    tti_max: float = math.inf
    name: str | None = None

    def __post_init__(self) -> None:
        _check_params(self.A, self.K, self.B, self.C, self.Q, self.V)
        for p in PARAM_NAMES:   # ints and numpy scalars -> float, so files and reprs are plain
            object.__setattr__(self, p, float(getattr(self, p)))
        lo, hi = self.tti_min, self.tti_max
        num = (int, float, np.floating, np.integer)
        if isinstance(lo, bool) or isinstance(hi, bool) \
                or not isinstance(lo, num) or not isinstance(hi, num):
            raise ValueError(f"tti range must be numbers, got [{lo!r}, {hi!r}]")
        if not (0.0 <= lo < hi) or math.isnan(lo) or math.isnan(hi):
            raise ValueError(f"tti range must satisfy 0 <= tti_min < tti_max, got [{lo}, {hi}]")
        object.__setattr__(self, "tti_min", float(lo))
        object.__setattr__(self, "tti_max", float(hi))
        if self.name is not None and (not isinstance(self.name, str) or not self.name):
            raise ValueError(f"receptive-field name must be a non-empty string, "
                             f"got {self.name!r}")

    # -- the curve -------------------------------------------------------------------------
    @property
    def params(self) -> dict[str, float]:
        """eq. 18 parameters as a dict."""
        return {p: getattr(self, p) for p in PARAM_NAMES}

    @property
    def tti_range(self) -> tuple[float, float]:
        return (self.tti_min, self.tti_max)

    @property
    def energy_asymptotes(self) -> tuple[float, float]:
        """(long-TTI asymptote, short-TTI asymptote) of the motion energy."""
        return _asymptotes(self.A, self.K, self.B, self.C, self.V)

    @property
    def decreasing(self) -> bool:
        """True when the energy falls as TTI grows (the physical direction)."""
        e_long, e_short = self.energy_asymptotes
        return e_short > e_long

    def tti_to_energy(self, t: ArrayLike) -> Any:
        """Motion energy at TTI ``t`` [s] (eq. 18); float for scalar input."""
        return generalised_logistic(t, *self.params.values())

    def energy_to_tti(self, e: ArrayLike, *, extrapolate: bool = True) -> Any:
        """TTI [s] for motion energy ``e`` (eq. 19); float for scalar input.

        NaN / ``+inf`` outside the curve's range as in
        :func:`inverse_generalised_logistic`. With ``extrapolate=False`` estimates are also
        limited to the calibrated range: above ``tti_max`` -> ``+inf`` ("nothing approaching
        within the calibrated range"), below ``tti_min`` -> NaN (no supported estimate).
        """
        t = inverse_generalised_logistic(e, *self.params.values())
        if extrapolate:
            return t
        scalar = np.ndim(t) == 0
        ta = np.asarray(t, dtype=float)
        with np.errstate(invalid="ignore"):
            ta = np.where(ta > self.tti_max, np.inf, ta)
            ta = np.where(ta < self.tti_min, np.nan, ta)
        return _out(ta, scalar)

    # -- files -----------------------------------------------------------------------------
    def to_mapping(self) -> dict[str, Any]:
        """The per-receptive-field entry of the calibration file."""
        d: dict[str, Any] = {p: float(getattr(self, p)) for p in PARAM_NAMES}
        d["tti_range"] = [float(self.tti_min), float(self.tti_max)]
        return d

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any], *, name: str | None = None,
                     where: str = "calibration") -> "LogisticCalibration":
        """Build from a file entry; ``ValueError`` naming ``where`` and the bad key."""
        if not isinstance(m, Mapping):
            raise ValueError(f"{where}: expected a mapping of parameters, got "
                             f"{type(m).__name__}")
        allowed = set(PARAM_NAMES) | {"tti_range"}
        unknown = sorted(set(m) - allowed)
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: "
                             f"{sorted(allowed)}")
        missing = [p for p in PARAM_NAMES if p not in m]
        if missing:
            raise ValueError(f"{where}: missing parameter(s) {missing}")
        vals: dict[str, float] = {}
        for p in PARAM_NAMES:
            v = m[p]
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{where}: parameter {p} must be a number, got {v!r}")
            vals[p] = float(v)
        rng = m.get("tti_range", [0.0, math.inf])
        if (not isinstance(rng, (list, tuple)) or len(rng) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in rng)):
            raise ValueError(f"{where}: tti_range must be a list of two numbers [min, max], "
                             f"got {rng!r}")
        try:
            return cls(**vals, tti_min=float(rng[0]), tti_max=float(rng[1]), name=name)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def to_yaml(self, path: str | PathLike[str], *, name: str | None = None,
                merge: bool = False, metadata: Mapping[str, Any] | None = None) -> Path:
        """Write this calibration to a calibration file under ``name`` (or ``self.name``).

        With ``merge=True`` an existing file's other receptive fields are kept (this one
        replaces an entry of the same name).
        """
        key = name or self.name
        if not key:
            raise ValueError("a calibration needs a receptive-field name to be saved "
                             "(pass name=...)")
        cals: dict[str, LogisticCalibration] = {}
        p = Path(path)
        if merge and p.exists():
            cals = load_calibrations(p)
        cals[key] = self
        return save_calibrations(p, cals, metadata=metadata)

    @classmethod
    def from_yaml(cls, path: str | PathLike[str], name: str | None = None
                  ) -> "LogisticCalibration":
        """Load one receptive field's calibration; ``name`` may be omitted when the file
        holds exactly one."""
        cals = load_calibrations(path)
        if name is None:
            if len(cals) != 1:
                raise ValueError(f"{path}: holds receptive fields {sorted(cals)}; "
                                 "pass the name of one")
            return next(iter(cals.values()))
        if name not in cals:
            raise ValueError(f"{path}: no calibration for receptive field {name!r} "
                             f"(has {sorted(cals)})")
        return cals[name]


def save_calibrations(path: str | PathLike[str], calibrations: Mapping[str, LogisticCalibration],
                      *, metadata: Mapping[str, Any] | None = None) -> Path:
    """Write a calibration file (layout in the module docstring) holding every entry of
    ``calibrations`` (receptive-field name -> calibration). Returns the path."""
    if not calibrations:
        raise ValueError("no calibrations to save")
    doc: dict[str, Any] = {
        "format": CALIBRATION_FORMAT, "version": CALIBRATION_VERSION,
        "model": "generalised_logistic",
        "receptive_fields": {str(k): c.to_mapping() for k, c in calibrations.items()},
    }
    if metadata:
        doc["metadata"] = _plain(dict(metadata))
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    header = ("# ttimpact calibration: generalised logistic E = A + (K-A)/(C + Q t^-B)^(1/V)\n"
              "# (Skelton et al. 2022, eq. 18) per receptive field; TTI in seconds.\n")
    p.write_text(header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return p


def load_calibrations(path: str | PathLike[str]) -> dict[str, LogisticCalibration]:
    """Read a calibration file: receptive-field name -> :class:`LogisticCalibration`.

    Raises ``OSError`` when the file cannot be read and ``ValueError`` (naming the file and
    the offending entry) when its content is not a valid calibration.
    """
    return load_calibration_file(path)[0]


def load_calibration_file(path: str | PathLike[str]
                          ) -> tuple[dict[str, LogisticCalibration], dict[str, Any]]:
    """:func:`load_calibrations` and the file's free-form ``metadata`` (``{}`` without one)
    from one read and parse."""
    p = Path(path)
    text = p.read_text()
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{p}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, Mapping):
        raise ValueError(f"{p}: expected a mapping with 'receptive_fields', got "
                         f"{type(doc).__name__}")
    fmt = doc.get("format", CALIBRATION_FORMAT)
    if fmt != CALIBRATION_FORMAT:
        raise ValueError(f"{p}: format is {fmt!r}, expected {CALIBRATION_FORMAT!r}")
    ver = doc.get("version", CALIBRATION_VERSION)
    if ver != CALIBRATION_VERSION:
        raise ValueError(f"{p}: unsupported calibration version {ver!r} "
                         f"(this build reads {CALIBRATION_VERSION})")
    model = doc.get("model", "generalised_logistic")
    if model != "generalised_logistic":
        raise ValueError(f"{p}: unsupported model {model!r}")
    rfs = doc.get("receptive_fields")
    if not isinstance(rfs, Mapping) or not rfs:
        raise ValueError(f"{p}: 'receptive_fields' must be a non-empty mapping of "
                         "receptive-field name -> parameters")
    out: dict[str, LogisticCalibration] = {}
    for key, entry in rfs.items():
        if not isinstance(key, str) or not key:
            raise ValueError(f"{p}: receptive-field names must be non-empty strings, "
                             f"got {key!r}")
        out[key] = LogisticCalibration.from_mapping(
            entry, name=key, where=f"{p}: receptive field {key!r}")
    meta = doc.get("metadata")
    return out, dict(meta) if isinstance(meta, Mapping) else {}


def _plain(x: Any) -> Any:
    """numpy scalars/arrays -> plain Python for yaml.safe_dump."""
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x


# --------------------------------------------------------------------------------------------
# fitting (section 4.4)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Table4Row:
    """One TTI of the paper's Table 4: the estimate at the mean response and at mean +/- sigma.

    ``estimate_plus_sigma`` is the TTI for energy ``mean + sigma`` (shorter, as in the paper),
    ``estimate_minus_sigma`` for ``mean - sigma``; NaN/+inf per eq. 19's range rules.
    """

    tti: float
    n: int
    energy_mean: float
    energy_sigma: float
    estimate_plus_sigma: float
    estimate_mean: float
    estimate_minus_sigma: float

    @property
    def relative_error(self) -> float:
        """``(estimate_mean - tti) / tti``."""
        return (self.estimate_mean - self.tti) / self.tti

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["relative_error"] = self.relative_error
        return d


@dataclass(frozen=True)
class LogisticFit:
    """Result of :func:`fit_logistic`.

    Attributes
    ----------
    calibration : the fitted curve.
    tti, mean, sigma, n : per TTI group, increasing TTI: ground truth [s], mean response,
        the deviation used as the weight, and sample count.
    fitted : the curve at ``tti``.
    residuals : ``mean - fitted``.
    chi2 : ``sum((residuals / sigma)^2)`` (the weighted cost; unweighted when no sigma).
    free : names of the fitted (not fixed) parameters.
    table4 : one :class:`Table4Row` per TTI.
    """

    calibration: LogisticCalibration
    tti: NDArray[np.float64]
    mean: NDArray[np.float64]
    sigma: NDArray[np.float64]
    n: NDArray[np.int64]
    fitted: NDArray[np.float64]
    residuals: NDArray[np.float64]
    chi2: float
    free: tuple[str, ...]
    table4: list[Table4Row] = field(default_factory=list)

    @property
    def rms_residual(self) -> float:
        return float(np.sqrt(np.mean(self.residuals ** 2)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.calibration.params,
            "tti_range": list(self.calibration.tti_range),
            "free": list(self.free),
            "tti": self.tti.tolist(), "mean": self.mean.tolist(), "sigma": self.sigma.tolist(),
            "n": self.n.tolist(), "fitted": self.fitted.tolist(),
            "residuals": self.residuals.tolist(), "rms_residual": self.rms_residual,
            "chi2": self.chi2, "table4": [r.to_dict() for r in self.table4],
        }


def _group_sigma(groups: Sequence[NDArray[np.float64]]) -> NDArray[np.float64] | None:
    """Per-group standard deviation (ddof=1); groups where it is undefined or zero take the
    median of the others, so one singleton group cannot get infinite weight. None (unweighted)
    when no group has a usable deviation."""
    sd = np.array([np.std(g, ddof=1) if g.size > 1 else np.nan for g in groups])
    ok = np.isfinite(sd) & (sd > 0)
    if not np.any(ok):
        return None
    return np.where(ok, sd, np.median(sd[ok]))


def _check_fixed(fixed: Mapping[str, float] | None) -> dict[str, float]:
    """The fixed parameters (default ``{"C": 1.0}``), rejecting names eq. 18 does not have."""
    fixed = dict({"C": 1.0} if fixed is None else fixed)
    unknown = sorted(set(fixed) - set(PARAM_NAMES))
    if unknown:
        raise ValueError(f"unknown fixed parameter(s) {unknown}; choose from {PARAM_NAMES}")
    return fixed


def _grouped_responses(tti: ArrayLike, responses: ArrayLike, sigma: ArrayLike | None,
                       rtol: float) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                             NDArray[np.int64], NDArray[np.float64] | None]:
    """(TTI per group, mean response, count, deviation or None) per TTI group."""
    t_g, groups = group_by_tti(tti, responses, rtol=rtol)
    for g in groups:
        if not np.all(np.isfinite(g)):
            raise ValueError("responses must be finite")
    mean = np.array([g.mean() for g in groups])
    n = np.array([g.size for g in groups], dtype=np.int64)
    if sigma is None:
        return t_g, mean, n, _group_sigma(groups)
    sig = np.asarray(sigma, dtype=float).ravel()
    if sig.size != t_g.size:
        raise ValueError(f"sigma must have one value per TTI group ({t_g.size}), "
                         f"got {sig.size}")
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ValueError("sigma must be finite and > 0")
    return t_g, mean, n, sig


class _FreeLogistic:
    """Eq. 18 as a function of the free entries of the internal vector
    ``z = (A, K, B, ln t0, ln V, C)``, the others taken from ``fixed`` (``Q = t0^B``)."""

    def __init__(self, free: Sequence[str], fixed: Mapping[str, float]) -> None:
        self.free = list(free)
        self.fixed = fixed

    def unpack(self, zf: Sequence[float]) -> dict[str, float]:
        """The eq. 18 parameters for the free entries ``zf``."""
        fixed = self.fixed
        z = dict(zip(self.free, zf))
        A = z.get("A", fixed.get("A"))
        K = z.get("K", fixed.get("K"))
        B = z.get("B", fixed.get("B"))
        C = z.get("C", fixed.get("C"))
        V = math.exp(z["V"]) if "V" in z else fixed["V"]
        Q = math.exp(B * z["Q"]) if "Q" in z else fixed["Q"]
        return dict(A=float(A), K=float(K), B=float(B), C=float(C), Q=float(Q), V=float(V))

    def __call__(self, xx: NDArray[np.float64], *zf: float) -> NDArray[np.float64]:
        """The curve at ``ln t = xx``; the signature ``curve_fit`` expects."""
        return generalised_logistic(np.exp(xx), **self.unpack(zf))


def _internal_bounds(x: NDArray[np.float64], lo: float, hi: float, scale: float,
                     sgn: float) -> dict[str, tuple[float, float]]:
    """Bounds of each internal parameter (:func:`fit_logistic`'s notes)."""
    return {
        "A": (lo - 10 * scale, lo + 0.49 * scale),
        "K": (hi - 0.49 * scale, hi + 10 * scale),
        "B": (1e-3, 30.0) if sgn > 0 else (-30.0, -1e-3),
        "Q": (float(x.min()) - 5.0, float(x.max()) + 5.0),      # ln t0
        "V": (math.log(0.02), math.log(50.0)),                  # ln V
        "C": (0.05, 20.0),
    }


def _starts(free: Sequence[str], x: NDArray[np.float64], lo: float, hi: float, scale: float,
            slope: float, sgn: float,
            bounds_all: Mapping[str, tuple[float, float]]) -> list[list[float]]:
    """Initial free vectors: asymptotes 10% outside the data, the logistic slope matched to
    the least-squares slope, ``t0`` the geometric mid-range; V and B scaled per start."""
    a0, k0 = lo - 0.1 * scale, hi + 0.1 * scale
    b0 = float(np.clip(abs(4.0 * slope / (k0 - a0)), 0.05, 20.0)) * sgn
    x0 = float(np.mean(x))
    starts = []
    for v0 in (1.0, 0.4, 2.5):
        for bs in (1.0, 3.0):
            z0 = {"A": a0, "K": k0, "B": float(np.clip(b0 * bs, *bounds_all["B"])),
                  "Q": x0, "V": math.log(v0), "C": 1.0}
            starts.append([z0[p] for p in free])
    return starts


def _best_fit(model: _FreeLogistic, x: NDArray[np.float64], mean: NDArray[np.float64],
              sig: NDArray[np.float64] | None, starts: Sequence[Sequence[float]],
              lb: Sequence[float], ub: Sequence[float],
              max_nfev: int) -> tuple[float, NDArray[np.float64]]:
    """(weighted cost, free vector) of the best converged start."""
    # lazy: start-up time -- scipy.optimize costs ~0.4 s, and only fitting needs it (the live
    # node evaluates the curve with numpy)
    from scipy.optimize import OptimizeWarning, curve_fit

    best: tuple[float, NDArray[np.float64]] | None = None
    last_err: Exception | None = None
    for z0 in starts:
        z0 = np.clip(z0, np.nextafter(lb, np.inf), np.nextafter(ub, -np.inf))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OptimizeWarning)
                warnings.simplefilter("ignore", RuntimeWarning)
                zf, _ = curve_fit(model, x, mean, p0=z0, sigma=sig, bounds=(lb, ub),
                                  method="trf", max_nfev=max_nfev)
        except (RuntimeError, ValueError) as exc:   # a start that does not converge
            last_err = exc
            continue
        res = (mean - model(x, *zf)) / (sig if sig is not None else 1.0)
        cost = float(np.sum(res ** 2))
        if math.isfinite(cost) and (best is None or cost < best[0]):
            best = (cost, zf)
    if best is None:
        raise ValueError(f"the logistic fit did not converge ({last_err})")
    return best


def _table4(cal: LogisticCalibration, t_g: NDArray[np.float64], mean: NDArray[np.float64],
            n: NDArray[np.int64], sd_rows: NDArray[np.float64]) -> list[Table4Row]:
    """One Table 4 row per TTI group: the estimates at mean + sigma, mean, mean - sigma."""
    rows = []
    for k in range(t_g.size):
        est = np.asarray(cal.energy_to_tti(np.array([mean[k] + sd_rows[k], mean[k],
                                                     mean[k] - sd_rows[k]])), dtype=float)
        rows.append(Table4Row(tti=float(t_g[k]), n=int(n[k]), energy_mean=float(mean[k]),
                              energy_sigma=float(sd_rows[k]),
                              estimate_plus_sigma=float(est[0]),
                              estimate_mean=float(est[1]), estimate_minus_sigma=float(est[2])))
    return rows


def fit_logistic(tti: ArrayLike, responses: ArrayLike, sigma: ArrayLike | None = None, *,
                 fixed: Mapping[str, float] | None = None, name: str | None = None,
                 rtol: float = 0.005, max_nfev: int = 20000) -> LogisticFit:
    """Fit eq. 18 to the mean response per TTI, weighted by the responses' deviation (4.4).

    Parameters
    ----------
    tti : array_like, shape (N,)
        Ground-truth TTI per recording [s] (grouped with
        :func:`~ttimpact_ros.core.statistics.group_by_tti`, relative tolerance ``rtol``).
    responses : array_like, shape (N,)
        Response per recording (e.g. the peak target response).
    sigma : array_like, shape (G,), optional
        Deviation per TTI group (increasing TTI) used as the ``curve_fit`` sigma. Default: the
        groups' standard deviations (ddof=1); groups without one take the median of the others;
        unweighted if no group has one (e.g. one response per TTI).
    fixed : mapping, optional
        Parameters held fixed, e.g. ``{"C": 1.0, "V": 1.0}``. Default ``{"C": 1.0}``: C only
        sets the second asymptote jointly with K, so with C free the six parameters are not
        identifiable ("C ... is typically 1.0", section 3.6). Fix V as well when there are
        fewer than 5 TTI groups or only the curve matters.
    name : str, optional
        Receptive-field name stored in the calibration.
    rtol : float
        TTI grouping tolerance.
    max_nfev : int
        Function-evaluation limit per start.

    Returns
    -------
    LogisticFit

    Notes
    -----
    Wraps ``scipy.optimize.curve_fit`` (method "trf", bounded). The fit runs on
    ``(A, K, B, ln t0, ln V[, C])`` with ``Q = t0^B`` (t0 the curve's location on the TTI
    axis), which keeps the parameters on comparable scales. Bounds, with ``lo``/``hi`` the
    extreme group means and ``r = hi - lo``: ``A`` in ``[lo - 10r, lo + 0.49r]`` (lower
    asymptote), ``K`` in ``[hi - 0.49r, hi + 10r]``, ``|B|`` in ``[1e-3, 30]`` with the sign
    of the data's trend against ``ln t``, ``t0`` within ``e^5`` of the TTI range, ``V`` in
    ``[0.02, 50]``, ``C`` in ``[0.05, 20]``. Initial values: asymptotes 10% outside the data,
    logistic slope matched to the least-squares slope of mean vs ln t, ``t0`` the geometric
    mid-range; several starts (V and B scaled) are tried and the lowest weighted cost kept.
    """
    fixed = _check_fixed(fixed)
    t_g, mean, n, sig = _grouped_responses(tti, responses, sigma, rtol)
    free = [p for p in ("A", "K", "B", "Q", "V", "C") if p not in fixed]
    if t_g.size < len(free):
        raise ValueError(f"{t_g.size} TTI groups cannot determine {len(free)} free parameters "
                         f"({', '.join(free)}); fix more (e.g. fixed={{'C': 1, 'V': 1}})")
    x = np.log(t_g)
    lo, hi = float(mean.min()), float(mean.max())
    r = hi - lo
    slope = float(np.polyfit(x, mean, 1)[0]) if t_g.size >= 2 else 0.0
    if r <= 0 or slope == 0:
        raise ValueError("the mean response does not vary with TTI; nothing to fit")
    sgn = 1.0 if slope > 0 else -1.0
    scale = r if r > 0 else 1.0
    bounds_all = _internal_bounds(x, lo, hi, scale, sgn)
    model = _FreeLogistic(free, fixed)
    starts = _starts(free, x, lo, hi, scale, slope, sgn, bounds_all)
    lb = [bounds_all[p][0] for p in free]
    ub = [bounds_all[p][1] for p in free]
    chi2, zf = _best_fit(model, x, mean, sig, starts, lb, ub, max_nfev)
    cal = LogisticCalibration(**model.unpack(zf), tti_min=float(t_g.min()),
                              tti_max=float(t_g.max()), name=name)
    fitted = np.asarray(cal.tti_to_energy(t_g), dtype=float)
    resid = mean - fitted
    sd_rows = sig if sig is not None else np.zeros_like(mean)
    return LogisticFit(calibration=cal, tti=t_g, mean=mean,
                       sigma=sig if sig is not None else np.ones_like(mean), n=n,
                       fitted=fitted, residuals=resid, chi2=chi2, free=tuple(free),
                       table4=_table4(cal, t_g, mean, n, sd_rows))

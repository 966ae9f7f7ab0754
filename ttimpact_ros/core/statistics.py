"""Evaluation statistics of the paper (sections 3.7, 3.8): the adjusted geometric score
``G_adj`` (eq. 20-23), the 5th-95th percentile overlap check (section 4.5) and Spearman's rank
correlation against background intensity (eq. 24-25).

Pure numpy/scipy; no ROS import.

Conventions
-----------
A *group* is the 1-D sample of responses (one value per recording) at one ground-truth time to
impact. Groups are passed with their TTIs; functions sort them by increasing TTI, so the
expected response *decreases* from one group to the next (the paper's rearranged metric).

Reading of the paper where it is silent (also in docs/algorithm.md section 5)
---------------------------------------------------------------------------
* **G_U / G_L** (eq. 23): "the upper (95%) and lower (5%) geometric confidence intervals"
  computed "using a natural logarithm transform". We read these as the one-sided 95% and 5%
  confidence limits of the *geometric mean*: with ``y_i = ln D_i`` (``n = Nv - 1`` values),
  ``G_U, G_L = exp(mean(y) +/- t_{0.95, n-1} * sd(y) / sqrt(n))`` -- i.e. a two-sided 90%
  Student-t interval of the mean log, back-transformed. (The other possible reading, the 5th
  and 95th percentiles of a log-normal fitted to the D_i, i.e. without the ``1/sqrt(n)``,
  penalises spread far more; ``confidence`` selects the level, the form is fixed.)
* **Non-positive D_i**: ``D_i <= 0`` whenever the medians of consecutive groups are tied or
  inverted, and ``ln D_i`` is then undefined. Because ``ln D -> -inf`` as ``D -> 0+``, *any*
  strictly monotone, finite replacement must depart from ``ln`` on some interval
  ``(0, knee]``. We use the C1 linear extension of ``ln`` below a knee ``d0`` (default 0.1):
  ``f(D) = ln D`` for ``D >= d0`` and ``f(D) = ln d0 + (D - d0) / d0`` below it. ``f`` is
  strictly increasing and continuous over all reals, identical to the paper for every
  ``D >= d0`` (the paper's reported scores imply D well above 0.1), and it makes a tie
  (``D = 0``, ``f = ln d0 - 1``) score below every ordered pair with ``D >= d0/e`` and an
  inversion score lower still, in proportion to how far the medians are inverted. ``G_raw`` is
  then strictly increasing in every ``D_i``. (``G_adj`` itself is deliberately not monotone in
  each ``D_i``: raising one already-large ``D_i`` widens the confidence range -- the paper's
  consistency penalty.)
* **Zero spread**: if a pair's spread denominator is 0 (constant groups), ``D_i`` is ``+/-`` a
  large cap (``D_CAP``) by the sign of the median difference, or 0 when the medians are equal,
  so the score stays defined.
* **Spearman CI** (eq. 25): mean over configurations +/- the half-width of the two-sided 95%
  Student-t interval of the mean (``method="t"``, the default); ``method="bootstrap"`` gives a
  BCa bootstrap interval (scipy.stats.bootstrap) instead.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Hashable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "D_CAP", "DEFAULT_KNEE", "GeometricScore", "MeanCI", "SpearmanSummary",
    "distinctiveness", "extended_log", "geometric_score", "group_by_tti", "group_percentiles",
    "mean_confidence_interval", "overlap_free", "percentile_overlaps", "points_per_decade",
    "mcnemar_exact", "spearman_by_configuration", "spearman_summary", "wilson_interval",
]

#: Default knee ``d0`` of the extended logarithm used for non-positive D_i (module docstring).
DEFAULT_KNEE: float = 0.1
#: Magnitude cap for D_i when a pair's percentile spread is exactly zero.
D_CAP: float = 1e12


# --------------------------------------------------------------------------------------------
# grouping
# --------------------------------------------------------------------------------------------

def _scipy_stats() -> Any:
    """``scipy.stats``, imported on first use: it costs ~0.5 s, which every processor node
    and every ``ttimpact`` command would otherwise pay at start-up for nothing."""
    from scipy import stats  # lazy: start-up time (see above)

    return stats

def group_by_tti(tti: ArrayLike, values: ArrayLike, *, rtol: float = 0.005
                 ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Group per-recording values by ground-truth TTI.

    The paper's TTIs are equal only to about 3 decimals (e.g. 200/127.98 = 1.56274 s and
    300/191.98 = 1.56266 s are both "1.563 s", Table 3), so exact equality would split groups.
    TTIs are sorted and a new group starts where a TTI exceeds the group's first member by more
    than ``rtol`` (relative); the paper's closest TTIs differ by 20%.

    Parameters
    ----------
    tti : array_like, shape (N,)
        Ground-truth time to impact per recording [s], ``t_I = L / v`` (eq. 15).
    values : array_like, shape (N,)
        One response per recording.
    rtol : float
        Relative tolerance within a group.

    Returns
    -------
    group_tti : ndarray, shape (G,)
        Median TTI of each group, increasing.
    groups : list of ndarray
        The values of each group, in the same order.
    """
    t = np.asarray(tti, dtype=float).ravel()
    v = np.asarray(values, dtype=float).ravel()
    if t.shape != v.shape:
        raise ValueError(f"tti and values must have the same length, got {t.size} and {v.size}")
    if t.size == 0:
        raise ValueError("no samples to group")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("every TTI must be finite and > 0 s")
    if rtol < 0:
        raise ValueError(f"rtol must be >= 0, got {rtol}")
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    starts = [0]
    for k in range(1, t.size):
        if t[k] > t[starts[-1]] * (1.0 + rtol):
            starts.append(k)
    bounds = starts + [t.size]
    group_tti = np.array([np.median(t[a:b]) for a, b in zip(bounds[:-1], bounds[1:])])
    groups = [v[a:b].copy() for a, b in zip(bounds[:-1], bounds[1:])]
    return group_tti, groups


def _sorted_groups(groups: Sequence[ArrayLike], tti: ArrayLike
                   ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    t = np.asarray(tti, dtype=float).ravel()
    if len(groups) != t.size:
        raise ValueError(f"got {len(groups)} groups but {t.size} TTIs")
    if t.size < 2:
        raise ValueError(f"need at least 2 TTI groups, got {t.size}")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError("every TTI must be finite and > 0 s")
    order = np.argsort(t, kind="stable")
    t = t[order]
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"TTIs must be distinct, got {t.tolist()}")
    out = []
    for k in order:
        g = np.asarray(groups[k], dtype=float).ravel()
        if g.size == 0:
            raise ValueError(f"the group at TTI {float(np.asarray(tti).ravel()[k])} s is empty")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"the group at TTI {float(np.asarray(tti).ravel()[k])} s has "
                             "non-finite responses")
        out.append(g)
    return t, out


def group_percentiles(groups: Sequence[ArrayLike], q: Sequence[float] = (5.0, 50.0, 95.0)
                      ) -> NDArray[np.float64]:
    """Percentiles of each group, shape (G, len(q)) (numpy's default linear interpolation)."""
    return np.array([np.percentile(np.asarray(g, dtype=float), q) for g in groups])


# --------------------------------------------------------------------------------------------
# distinctiveness and the geometric score
# --------------------------------------------------------------------------------------------
def points_per_decade(tti: ArrayLike) -> NDArray[np.float64]:
    """``PPD_i = 1 / (log10 t_i - log10 t_{i-1})`` for consecutive TTIs (eq. 21), shape (G-1,).

    ``tti`` must be increasing.
    """
    lt = np.log10(np.asarray(tti, dtype=float))
    return 1.0 / np.diff(lt)


def distinctiveness(groups: Sequence[ArrayLike], tti: ArrayLike) -> NDArray[np.float64]:
    """Distinctiveness ``D_i`` of each consecutive TTI pair (eq. 20-21).

    ``D_i = PPD_i * (P50_{i-1} - P50_i) / ((P50_{i-1} - P5_{i-1}) + (P95_i - P50_i))``,
    ``i = 2..Nv`` over groups sorted by increasing TTI: the median drop from the shorter TTI
    to the longer one, in units of the facing half-spreads, per decade of TTI.

    Parameters
    ----------
    groups : sequence of array_like
        Responses per TTI group (any order; sorted by ``tti``).
    tti : array_like, shape (G,)
        The groups' TTIs [s], distinct and > 0.

    Returns
    -------
    ndarray, shape (G-1,)
        ``D_i`` in order of increasing TTI. Positive when the longer-TTI median is lower.
        A zero spread gives ``+/-D_CAP`` (or 0 for equal medians), see the module notes.
    """
    t, gs = _sorted_groups(groups, tti)
    p = group_percentiles(gs)                      # columns: P5, P50, P95
    num = p[:-1, 1] - p[1:, 1]                     # P50_{i-1} - P50_i
    den = (p[:-1, 1] - p[:-1, 0]) + (p[1:, 2] - p[1:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.sign(num) * D_CAP)
    return np.clip(points_per_decade(t) * ratio, -D_CAP, D_CAP)


def extended_log(d: ArrayLike, *, knee: float = DEFAULT_KNEE) -> NDArray[np.float64]:
    """The project's log transform for eq. 22: ``ln D`` above ``knee``, its tangent below.

    ``f(D) = ln D`` for ``D >= knee``; ``f(D) = ln(knee) + (D - knee) / knee`` otherwise. It is
    continuous, continuously differentiable and strictly increasing over all real D, so tied
    (D = 0) and inverted (D < 0) TTI pairs get finite, ordered, increasingly severe penalties
    (module docstring).
    """
    if not (knee > 0 and math.isfinite(knee)):
        raise ValueError(f"knee must be a finite number > 0, got {knee!r}")
    x = np.asarray(d, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(x >= knee, np.log(np.maximum(x, knee)),
                        math.log(knee) + (x - knee) / knee)


@dataclass(frozen=True)
class GeometricScore:
    """Result of :func:`geometric_score` (eq. 20-23).

    Attributes
    ----------
    tti : TTIs of the groups, increasing [s].
    d : ``D_i`` per consecutive pair (eq. 20), shape (G-1,).
    log_d : the transformed sample ``f(D_i)`` (``ln D_i`` where ``D_i >= knee``).
    g_raw : ``exp(mean(log_d))`` (eq. 22).
    g_upper, g_lower : the upper/lower geometric confidence limits (module docstring); NaN
        when there is only one pair (no spread can be estimated).
    gadj : ``g_raw - (g_upper - g_lower)`` (eq. 23); NaN with a single pair.
    n_non_positive : how many ``D_i <= 0`` (tied or inverted medians).
    knee, confidence : the settings used.
    """

    tti: NDArray[np.float64]
    d: NDArray[np.float64]
    log_d: NDArray[np.float64]
    g_raw: float
    g_upper: float
    g_lower: float
    gadj: float
    n_non_positive: int
    knee: float
    confidence: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (lists of floats)."""
        return {
            "tti": self.tti.tolist(), "d": self.d.tolist(), "log_d": self.log_d.tolist(),
            "g_raw": self.g_raw, "g_upper": self.g_upper, "g_lower": self.g_lower,
            "gadj": self.gadj, "n_non_positive": self.n_non_positive, "knee": self.knee,
            "confidence": self.confidence,
        }


def geometric_score(groups: Sequence[ArrayLike], tti: ArrayLike, *,
                    knee: float = DEFAULT_KNEE, confidence: float = 0.90) -> GeometricScore:
    """The adjusted geometric score ``G_adj`` and its parts (eq. 20-23).

    Parameters
    ----------
    groups : sequence of array_like
        Responses (e.g. peak target responses) per TTI group.
    tti : array_like, shape (G,)
        The groups' TTIs [s]; at least 2 groups (3 for a defined ``G_adj``).
    knee : float
        Knee ``d0`` of :func:`extended_log`, the rule for non-positive ``D_i``.
    confidence : float
        Two-sided level of the geometric confidence limits; 0.90 gives the paper's
        "upper (95%) and lower (5%)" limits.

    Returns
    -------
    GeometricScore
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    t, gs = _sorted_groups(groups, tti)
    d = distinctiveness(gs, t)
    y = extended_log(d, knee=knee)
    n = y.size
    m = float(np.mean(y))
    with np.errstate(over="ignore"):
        g_raw = float(np.exp(m))
        if n >= 2:
            half = float(_scipy_stats().t.ppf(0.5 + confidence / 2.0, n - 1)
                         * np.std(y, ddof=1)
                         / math.sqrt(n))
            g_upper = float(np.exp(m + half))
            g_lower = float(np.exp(m - half))
            gadj = g_raw - (g_upper - g_lower)
        else:
            g_upper = g_lower = gadj = math.nan
    return GeometricScore(tti=t, d=d, log_d=y, g_raw=g_raw, g_upper=g_upper, g_lower=g_lower,
                          gadj=float(gadj), n_non_positive=int(np.sum(d <= 0)), knee=knee,
                          confidence=confidence)


# --------------------------------------------------------------------------------------------
# percentile overlap (section 4.5)
# --------------------------------------------------------------------------------------------
def percentile_overlaps(groups: Sequence[ArrayLike], tti: ArrayLike, *,
                        lower: float = 5.0, upper: float = 95.0,
                        consecutive_only: bool = False) -> list[tuple[float, float]]:
    """TTI pairs whose ``[P_lower, P_upper]`` response ranges intersect (section 4.5).

    The paper reports "no overlap ... between the statistical limits (5th and 95th
    percentiles) of any two time to impact groups" for algorithm #4. Closed intervals are used,
    so touching ranges count as overlapping.

    Returns
    -------
    list of (tti_a, tti_b)
        Each overlapping pair once, ``tti_a < tti_b``; empty when every pair is separated.
        With ``consecutive_only`` only neighbouring TTIs are compared. Separation says nothing
        about ordering; ``G_adj`` covers that.
    """
    if not 0.0 <= lower < upper <= 100.0:
        raise ValueError(f"need 0 <= lower < upper <= 100, got {lower}, {upper}")
    t, gs = _sorted_groups(groups, tti)
    p = group_percentiles(gs, (lower, upper))
    out = []
    for a in range(len(gs)):
        for b in range(a + 1, len(gs) if not consecutive_only else min(a + 2, len(gs))):
            if p[a, 0] <= p[b, 1] and p[b, 0] <= p[a, 1]:
                out.append((float(t[a]), float(t[b])))
    return out


def overlap_free(groups: Sequence[ArrayLike], tti: ArrayLike, *, lower: float = 5.0,
                 upper: float = 95.0) -> bool:
    """True when no two TTI groups' ``[P_lower, P_upper]`` ranges intersect (section 4.5)."""
    return not percentile_overlaps(groups, tti, lower=lower, upper=upper)


# --------------------------------------------------------------------------------------------
# Spearman rank correlation (section 3.8)
# --------------------------------------------------------------------------------------------
def spearman_by_configuration(configuration: Sequence[Hashable], background_rank: ArrayLike,
                              response: ArrayLike) -> dict[Hashable, float]:
    """Spearman's rho (eq. 24, ``scipy.stats.spearmanr``) per experimental configuration.

    Parameters
    ----------
    configuration : sequence of hashable, length N
        The configuration of each recording, e.g. ``(distance_mm, velocity_mm_s)`` (one cell
        of Table 3).
    background_rank : array_like, shape (N,)
        Background intensity rank, ascending: black = 1 ... white = 12 (Table 2 order).
    response : array_like, shape (N,)
        The response to rank (e.g. the peak target response).

    Returns
    -------
    dict
        Configuration -> rho, in first-seen order. NaN where rho is undefined (fewer than 2
        recordings or a constant response).
    """
    cfg = list(configuration)
    r = np.asarray(background_rank, dtype=float).ravel()
    y = np.asarray(response, dtype=float).ravel()
    if not (len(cfg) == r.size == y.size):
        raise ValueError(f"configuration, background_rank and response must have equal "
                         f"lengths, got {len(cfg)}, {r.size}, {y.size}")
    index: dict[Hashable, list[int]] = {}
    for k, c in enumerate(cfg):
        index.setdefault(c, []).append(k)
    out: dict[Hashable, float] = {}
    for c, ks in index.items():
        if len(ks) < 2 or np.ptp(y[ks]) == 0 or np.ptp(r[ks]) == 0:
            out[c] = math.nan     # rho is undefined; spearmanr would warn and return NaN
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[c] = float(_scipy_stats().spearmanr(r[ks], y[ks]).statistic)
    return out


@dataclass(frozen=True)
class MeanCI:
    """A mean with its confidence interval. ``half_width`` is ``(high - low) / 2``."""

    mean: float
    low: float
    high: float
    half_width: float
    n: int
    confidence: float
    method: str

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "low": self.low, "high": self.high,
                "half_width": self.half_width, "n": self.n, "confidence": self.confidence,
                "method": self.method}


def mean_confidence_interval(x: ArrayLike, *, confidence: float = 0.95, method: str = "t",
                             seed: int = 0) -> MeanCI:
    """Mean and two-sided confidence interval of the finite values of ``x`` (eq. 25).

    ``method="t"``: ``mean +/- t_{(1+c)/2, n-1} * sd / sqrt(n)``; ``method="bootstrap"``:
    BCa interval from ``scipy.stats.bootstrap`` (9999 resamples, seeded). NaNs are dropped
    (undefined per-configuration rho); fewer than 2 values give a NaN interval.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if method not in ("t", "bootstrap"):
        raise ValueError(f"method must be 't' or 'bootstrap', got {method!r}")
    v = np.asarray(x, dtype=float).ravel()
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return MeanCI(math.nan, math.nan, math.nan, math.nan, 0, confidence, method)
    mean = float(np.mean(v))
    if n < 2:
        return MeanCI(mean, math.nan, math.nan, math.nan, n, confidence, method)
    if np.ptp(v) == 0:
        return MeanCI(mean, mean, mean, 0.0, n, confidence, method)
    if method == "t":
        half = float(_scipy_stats().t.ppf(0.5 + confidence / 2.0, n - 1)
                     * np.std(v, ddof=1)
                     / math.sqrt(n))
        low, high = mean - half, mean + half
    else:
        res = _scipy_stats().bootstrap((v,), np.mean, confidence_level=confidence,
                                       n_resamples=9999,
                                       method="BCa", rng=np.random.default_rng(seed))
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return MeanCI(mean, low, high, (high - low) / 2.0, n, confidence, method)


@dataclass(frozen=True)
class SpearmanSummary:
    """Per-configuration Spearman rho and their mean +/- CI (eq. 24-25)."""

    rho: dict[Hashable, float]
    summary: MeanCI
    n_undefined: int = field(default=0)

    @property
    def mean(self) -> float:
        return self.summary.mean

    @property
    def ci95(self) -> float:
        """Half-width of the interval (the paper's "+/-")."""
        return self.summary.half_width

    def to_dict(self) -> dict[str, Any]:
        return {"rho": [{"configuration": _jsonable(c), "rho": r} for c, r in self.rho.items()],
                **self.summary.to_dict(), "n_undefined": self.n_undefined}


def _jsonable(c: Hashable) -> Any:
    if isinstance(c, tuple):
        return [_jsonable(x) for x in c]
    if isinstance(c, (np.generic,)):
        return c.item()
    return c


def spearman_summary(configuration: Sequence[Hashable], background_rank: ArrayLike,
                     response: ArrayLike, *, confidence: float = 0.95,
                     method: str = "t") -> SpearmanSummary:
    """Spearman rho per configuration and mean +/- CI over configurations (eq. 24-25)."""
    rho = spearman_by_configuration(configuration, background_rank, response)
    vals = np.array(list(rho.values()), dtype=float)
    return SpearmanSummary(rho=rho, summary=mean_confidence_interval(
        vals, confidence=confidence, method=method), n_undefined=int(np.sum(~np.isfinite(vals))))


# --------------------------------------------------------------------------------------------
# rates over episodes (the closed-loop benchmark, not the paper)
# --------------------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, *, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided Wilson score interval of a binomial rate ``successes / n``.

    Chosen over the normal ("Wald") interval because the benchmark's rates sit near 0 or 1
    over a few dozen worlds, where Wald collapses to a zero width (0 of 50 collisions is not
    a certainty of none); Wilson stays inside [0, 1] and keeps its coverage there. ``n = 0``
    gives ``(nan, nan)``.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    k, n = int(successes), int(n)
    if n < 0 or not 0 <= k <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return math.nan, math.nan
    z = float(_scipy_stats().norm.ppf(0.5 + confidence / 2.0))
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / den
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / den
    # the limits at k = 0 and k = n are exactly 0 and 1 (the two terms cancel; rounding
    # would leave 1e-17)
    return (0.0 if k == 0 else max(0.0, centre - half),
            1.0 if k == n else min(1.0, centre + half))


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value for paired binary outcomes: ``only_a`` pairs where the
    event happened under A alone, ``only_b`` under B alone (the pairs where both or neither
    had it carry no information about the difference). Under the null each discordant pair
    is a fair coin: ``p = min(1, 2 P(X <= min(only_a, only_b)))``, ``X ~ Bin(only_a + only_b,
    1/2)``; 1 when there is no discordant pair."""
    a, b = int(only_a), int(only_b)
    if a < 0 or b < 0:
        raise ValueError(f"counts must be >= 0, got {only_a}, {only_b}")
    n = a + b
    if n == 0:
        return 1.0
    return float(min(1.0, 2.0 * _scipy_stats().binom.cdf(min(a, b), n, 0.5)))

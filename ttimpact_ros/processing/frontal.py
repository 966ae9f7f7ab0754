"""The frontal time to contact by image scaling (ours, not the paper's; no rclpy).

Why: at the heading a translating camera gives no sideways flow, so neither the ring's
readouts nor an EMD measure anything there, while the obstacle the robot is about to hit lies
exactly there. What the heading does show is *expansion*: a surface at depth ``Z`` ahead,
approached at speed ``V``, grows in the image by ``s = Z(t - D) / Z(t) = 1 + D / tau`` over a
baseline of ``D`` seconds, ``tau = Z / V`` the time to contact, and near the heading the
image angular velocity grows as ``omega(phi) ~ phi / tau`` (divergence landers, EV-TTC). So

    tau = D / (s - 1),

exact for a constant speed whatever the baseline (no lag), short (the safe side) while the
robot brakes and long while it accelerates.

:class:`FrontalScale` measures ``s`` per looming field: the field's window of the current
image is matched against the image ``D`` seconds back warped by a horizontal scaling about
the heading (``tan phi_o = (tan phi - c) / s``) plus one offset per row, by Gauss-Newton
least squares on ``(ln s, c, b_row)``:

* ``c`` absorbs a small shift (an uncompensated turn, a heading slightly off the axis); it is
  even in ``tan phi`` where ``ln s`` is odd, so neither takes the other's share;
* the row offsets absorb a global brightness change and what the vertical expansion does to
  a vertical brightness gradient (the light on a wall falls towards the floor); the vertical
  scaling itself is not fitted: on the simulator's frames a 2D scaling fitted worse (its
  renderer looks textures up by the nearest texel vertically);
* each row is weighted by ``1 / max(its contrast, the median row's)``, so one row of high
  contrast (a wall's base line on the floor) cannot steer the fit.

Several baselines are fitted; the estimate is the longest one whose scale is still small
enough for the warp (``s - 1 <= MAX_SCALE_STEP``): a long baseline where the expansion is
slow (a fraction of a pixel per frame at 3 s), a short one close in. The rate is low-passed
over ``tau_s`` (successive fits share no image, so their noise averages out).

The image compared is the *photoreceptor's input* (the working image), as a log intensity
(docs/results/closed_loop.md, "The frontal cone"): brightness constancy ``I(x + u, t + D) = I(x, t)`` holds
for it up to a global gain, which the log turns into an offset. The photoreceptor's output
violates it: its adaptation removes a still texture and leaves mostly its own transients and
a contrast that grows with the image speed.

Evidence and "unknown". A fit counts only where the window has texture above the noise
(:data:`MIN_TEXTURE_RATIO`), and the field claims nothing until its low-pass has averaged
:data:`MATURE_TAUS` ``tau_s`` of fits without a gap. The standard error ``se`` of the rate
``r = (s - 1) / D`` is the larger of the fit's and the scatter of the window's rows (where
the image does not change as one scaling, the rows disagree). Then:

* ``r / se >= min_t`` and ``r > 0``: an approach, ``tau = 1 / r``;
* otherwise, when an approach at the warning level (``r = 1 / level_warning_s``) would have
  passed that test (``min_t * se <= 1 / level_warning_s``): nothing approaching, ``+inf``;
* otherwise, and wherever there is no mature fit (a uniform surface, a dark scene, a texture
  at the noise's level): NaN, UNKNOWN, confidence 0 -- never "far".

The window's column and row coordinates are the camera's; with the camera's yaw the older
image is first turned to the current heading (exact derotation of a vertical-axis turn).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from ttimpact_ros.core.geometry import azimuth_of_column, column_of_azimuth, deg_per_column
from ttimpact_ros.core.receptive_field import BaseReceptiveField
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, Estimate, level_of,
                                                warmup_factor)

__all__ = ["FrontalFit", "FrontalScale", "FrontalSettings"]

#: Largest scale step ``s - 1`` a baseline's fit is used at: beyond it the linearised warp
#: needs more iterations than :data:`GN_ITERATIONS` from a poor start, and a longer baseline
#: than needed mixes in a speed change.
MAX_SCALE_STEP: float = 0.5
#: Gauss-Newton iterations per baseline and frame (each starts from the last frame's scale).
GN_ITERATIONS: int = 4
#: Smallest ratio of the window's variance within its rows to the fit's residual variance for
#: a fit to count. The residual holds the noise of both images (``2 n^2``), the window its
#: texture and one image's noise (``T^2 + n^2``): a uniform surface gives 1/2, and 1.5 asks
#: for a texture of at least twice the noise's variance.
MIN_TEXTURE_RATIO: float = 1.5
#: Continuous fits (in ``tau_s``) the low-pass must have averaged before the field claims
#: anything: one fit alone, or the first after a gap, is not evidence (where the texture is
#: near the noise, its standard error understates the error -- the regressor, the old
#: image's gradient, is noisy too -- and the gaps are where that happens).
MATURE_TAUS: float = 2.0
#: Log-intensity floor: intensities (in [0, 1]) below about one 12-bit step are read as it.
LOG_FLOOR: float = 1.0 / 4096.0


@dataclass(frozen=True)
class FrontalSettings:
    """The frontal readout's parameters (processor parameters ``frontal_*``; module doc)."""

    #: baselines compared (s), shortest first
    baselines_s: tuple[float, ...] = (0.1, 0.2, 0.4)
    #: smallest t statistic ``r / se`` for an approach
    min_t: float = 4.0
    #: standard deviation (px) of the Gaussian blur of the log image before the gradients
    blur_px: float = 1.0
    #: time constant (s) of the low-pass of each field's rate (0: off); successive frames'
    #: fits share no image, so their noise is independent and averages out
    tau_s: float = 0.2
    #: also fit each half of the window (left and right of the heading) and report the
    #: fastest approach a part claims
    halves: bool = False

    def __post_init__(self) -> None:
        b = tuple(float(x) for x in self.baselines_s)
        if not b or any(not (math.isfinite(x) and 0.0 < x <= 5.0) for x in b) or \
                list(b) != sorted(set(b)):
            raise ValueError(f"baselines_s must be increasing, distinct, in (0, 5] s, got "
                             f"{self.baselines_s!r}")
        for name in ("min_t", "blur_px", "tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class FrontalFit:
    """One field's measurement after a frame (low-passed): the rate ``r = (s - 1) / D`` (1/s;
    NaN: no fit), its standard error and the baseline ``D`` (s) of the last fit."""

    rate: float = math.nan
    se: float = math.inf
    baseline_s: float = math.nan
    #: the low-passed variance of one frame's fit (:meth:`FrontalScale._smoothed`)
    var1: float = math.inf
    #: how long (s) the fits have run without a gap (the low-pass's age)
    age_s: float = 0.0

    def t_stat(self) -> float:
        return self.rate / self.se if self.se > 0 and math.isfinite(self.se) else 0.0


class _Window:
    """A field's pixels with their tangent coordinate about the heading."""

    def __init__(self, rf: BaseReceptiveField, n_rows: int, n_cols: int, side: int = 0) -> None:
        rows, cols = rf.window(n_rows, n_cols)
        if side:
            # one half of the window, with the columns next to the heading on both halves
            az = np.asarray(azimuth_of_column(np.asarray(cols, float), n_cols))
            cols = np.asarray(cols)[side * az >= -deg_per_column(n_cols)]
        rr, cc = np.meshgrid(np.arange(rows.start, rows.stop), np.asarray(cols), indexing="ij")
        self.rows, self.cols = rr.ravel(), cc.ravel()
        self.row_index = self.rows - rows.start
        self.n_window_rows = rows.stop - rows.start
        self.row_onehot = np.eye(self.n_window_rows)[self.row_index]
        self.n_rows, self.n_cols = n_rows, n_cols
        self.tan_az = np.tan(np.radians(azimuth_of_column(self.cols.astype(float), n_cols)))
        # columns per radian of azimuth (columns fall as the azimuth grows)
        self.col_per_rad = -n_cols / (2.0 * math.pi)


class FrontalScale:
    """Streaming frontal readout: one working image in per frame, each looming field's rate,
    standard error and estimate out (module docstring). State: the log images of the last
    ``max(baselines_s)`` seconds with their times and yaws, and each field's last scale per
    baseline; :meth:`reset` forgets it.

    Parameters
    ----------
    receptive_fields : the fields to read (camera-fixed windows; their expansion is measured
        about the heading and the horizon wherever they lie).
    settings : :class:`FrontalSettings`.
    """

    def __init__(self, receptive_fields: Sequence[BaseReceptiveField],
                 settings: FrontalSettings | None = None) -> None:
        self.receptive_fields = tuple(receptive_fields)
        self.settings = settings if settings is not None else FrontalSettings()
        self._windows: dict[tuple[int, int], list[_Window]] = {}
        self._history: deque[tuple[float, float, np.ndarray, np.ndarray]] = deque()
        #: each field's parts: the whole window, then its left and right halves
        self._parts = [(j, side) for j in range(len(self.receptive_fields))
                       for side in ((0, 1, -1) if self.settings.halves else (0,))]
        self.reset()

    def reset(self) -> None:
        self._history.clear()
        self._start: list[dict[float, float]] = [{} for _ in self._parts]
        self._part_fits: list[FrontalFit] = [FrontalFit() for _ in self._parts]
        self.fits: list[FrontalFit] = [FrontalFit() for _ in self.receptive_fields]
        self._last_t: float | None = None

    def _window_list(self, shape: tuple[int, int]) -> list[_Window]:
        if shape not in self._windows:
            self._windows[shape] = [_Window(self.receptive_fields[j], *shape, side)
                                    for j, side in self._parts]
        return self._windows[shape]

    def _prepare(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The blurred log image and its column derivative."""
        x = np.log(np.maximum(np.asarray(image, np.float64), LOG_FLOOR))
        if self.settings.blur_px > 0:
            x = gaussian_filter(x, self.settings.blur_px, mode=("nearest", "wrap"))
        return x, 0.5 * (np.roll(x, -1, 1) - np.roll(x, 1, 1))

    def step(self, image: np.ndarray, t_s: float, yaw_rad: float | None = None
             ) -> list[FrontalFit]:
        """Read the working image (linear intensities, ``(rows, cols)``) taken at stream time
        ``t_s`` (s), the camera's yaw ``yaw_rad`` (REP-103; None: not known, a turn is then
        left to the shift term). Returns (and keeps in :attr:`fits`) each field's fit."""
        img = np.asarray(image)
        if img.ndim != 2:
            raise ValueError(f"frontal readout: expected one image (rows, cols), got {img.shape}")
        t = float(t_s)
        yaw = 0.0 if yaw_rad is None else float(yaw_rad)
        new = self._prepare(img)
        keep = max(self.settings.baselines_s) * 1.5
        while self._history and t - self._history[0][0] > keep:
            self._history.popleft()
        windows = self._window_list(img.shape)
        dt = t - self._last_t if self._last_t is not None else 0.0
        self._shift: dict[tuple[int, float], float] = {}
        self._yaw_known = yaw_rad is not None
        self._part_fits = [self._smoothed(self._part_fits[i],
                                          self._fit_field(i, win, new[0], t, yaw), dt)
                           for i, win in enumerate(windows)]
        self._history.append((t, yaw, *new))
        self._last_t = t
        self.fits = [self._part_fits[self._chosen_part(j)] for j in range(len(self.fits))]
        return self.fits

    def _smoothed(self, prev: FrontalFit, fit: FrontalFit, dt: float) -> FrontalFit:
        """The first-order low-pass of the rate with its variance (of independent fits: the
        variance of the average is ``a / (2 - a)`` of one fit's); a frame with no fit, or the
        first one, starts it again."""
        tau = self.settings.tau_s
        if tau <= 0 or math.isnan(fit.rate) or math.isnan(prev.rate) or dt <= 0:
            return fit
        a = 1.0 - math.exp(-dt / tau)
        rate = prev.rate + a * (fit.rate - prev.rate)
        # the running variance of one fit, low-passed alike; the average's is a / (2 - a) of it
        var1 = prev.var1 + a * (fit.se ** 2 - prev.var1)
        return FrontalFit(rate, math.sqrt(var1 * a / (2.0 - a)), fit.baseline_s, var1,
                          prev.age_s + dt)

    def _old_frame(self, t: float, baseline: float
                   ) -> tuple[float, float, np.ndarray, np.ndarray] | None:
        """The kept frame closest to ``t - baseline`` (at least 0.75 baseline back)."""
        best, err = None, math.inf
        for h in self._history:
            age = t - h[0]
            if age >= 0.75 * baseline and abs(age - baseline) < err:
                best, err = h, abs(age - baseline)
        return best

    def _fit_field(self, j: int, win: _Window, new: np.ndarray, t: float, yaw: float
                   ) -> FrontalFit:
        """Part ``j``'s fit on the longest usable baseline. A half window does not fit the
        shift (it is nearly collinear with the scale there): 0 where the yaw is known, else
        the one its whole window found on the same baseline this frame (none: no fit)."""
        field, side = self._parts[j]
        whole = self._parts.index((field, 0))
        chosen = FrontalFit()
        target = new[win.rows, win.cols]
        for baseline in self.settings.baselines_s:
            old = self._old_frame(t, baseline)
            if old is None:
                break
            d = t - old[0]
            a0 = self._start[j].get(baseline, 0.0)
            # with the yaw known the shift is 0 (the turn is compensated); otherwise the
            # whole window's, which an asymmetric scene biases (its |x| part is even)
            c_fixed = (0.0 if self._yaw_known else self._shift.get((whole, baseline))) \
                if side else None
            if side and c_fixed is None:
                continue
            fit = _scale_fit(win, target, old[2:], yaw - old[1], a0, c_fixed)
            if fit is None:
                self._start[j].pop(baseline, None)
                continue
            a, se_a, c = fit
            if not side:
                self._shift[(j, baseline)] = c
            if not -MAX_SCALE_STEP < a <= math.log1p(MAX_SCALE_STEP):
                self._start[j].pop(baseline, None)
                continue
            self._start[j][baseline] = a
            s = math.exp(a)
            se = s * se_a / d
            chosen = FrontalFit((s - 1.0) / d, se, d, se * se)
        return chosen

    def _claims(self, fit: FrontalFit) -> bool:
        """Whether a (mature) fit claims an approach."""
        return (fit.age_s >= MATURE_TAUS * self.settings.tau_s and fit.rate > 0
                and fit.t_stat() >= self.settings.min_t)

    def _chosen_part(self, j: int) -> int:
        """The part field ``j`` reports: of the parts that claim an approach the fastest one
        (a near obstacle filling half the window, the far background the other), else the
        whole window."""
        parts = [i for i, (k, _) in enumerate(self._parts) if k == j]
        claiming = [i for i in parts if self._claims(self._part_fits[i])]
        return max(claiming, key=lambda i: self._part_fits[i].rate) if claiming else parts[0]

    def estimate(self, j: int, running_s: float, *, warmup_s: float, max_tti_s: float,
                 thresholds: tuple[float, float, float]) -> Estimate:
        """Field ``j``'s estimate after the last :meth:`step` (module docstring: an approach,
        nothing approaching, or unknown); ``thresholds``: ``(alert, warning, monitor)`` s."""
        fit = self.fits[j]
        if math.isnan(fit.rate) or fit.age_s < MATURE_TAUS * self.settings.tau_s:
            return Estimate(math.nan, 0.0, LEVEL_UNKNOWN)
        warning_rate = 1.0 / thresholds[1] if thresholds[1] > 0 else math.inf
        tstat = fit.t_stat()
        conf = warmup_factor(running_s, warmup_s)
        min_t = self.settings.min_t
        if tstat >= min_t and fit.rate > 0:
            tti = 1.0 / fit.rate
            if tti > max_tti_s:
                tti = math.inf
            else:
                conf *= 1.0 if min_t <= 0 else min(1.0, tstat / (2.0 * min_t))
            return Estimate(tti, conf, level_of(tti, *thresholds))
        if min_t * fit.se <= warning_rate:
            return Estimate(math.inf, conf, level_of(math.inf, *thresholds))
        return Estimate(math.nan, 0.0, LEVEL_UNKNOWN)


def _sample(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``img`` at fractional ``(rows, cols)``, columns wrapping."""
    n_cols = img.shape[1]
    wrapped = np.concatenate([img, img[:, :1]], axis=1)
    return map_coordinates(wrapped, [rows, np.mod(cols, n_cols)], order=1, mode="nearest")


def _scale_fit(win: _Window, target: np.ndarray,
               old: tuple[np.ndarray, np.ndarray], dyaw: float, a0: float,
               c_fixed: float | None = None) -> tuple[float, float, float] | None:
    """Gauss-Newton fit of ``target`` (the window's current log intensities) by the old
    image scaled horizontally by ``exp(a)`` about the heading, turned by ``dyaw`` (rad, the
    yaw change since), shifted by ``c`` (in ``tan phi``) and offset row by row, each row
    weighted by :func:`_row_weights`; ``c_fixed``: the shift given (a half window, where
    shift and scale are nearly collinear, takes the whole window's). Returns ``(a, se(a), c)``
    or None (no texture (:data:`MIN_TEXTURE_RATIO`), or a singular or non-finite fit).
"""
    x_old, gc_old = old
    free_c = c_fixed is None
    n_par = 1 + int(free_c) + win.n_window_rows
    p = np.zeros(n_par)
    p[0] = a0
    c = 0.0 if free_c else float(c_fixed)
    n = target.size
    w = _row_weights(win, target)
    for _ in range(GN_ITERATIONS):
        a = p[0]
        if free_c:
            c = p[1]
        if not abs(a) < 1.0:            # diverged: no scale this far from 1 is used anyway
            return None
        inv = math.exp(-a)
        xo = (win.tan_az - c) * inv
        phi_o = np.arctan(xo)
        # the old image's azimuth phi_o in today's camera is phi_o + dyaw in the old one
        cols = column_of_azimuth(np.degrees(phi_o + dyaw), win.n_cols)
        pred = _sample(x_old, win.rows, cols)
        d_phi = _sample(gc_old, win.rows, cols) * win.col_per_rad
        ja = -d_phi * xo / (1.0 + xo * xo)
        jc = -d_phi * inv / (1.0 + xo * xo)
        cols_j = [ja[:, None], jc[:, None]] if free_c else [ja[:, None]]
        J = np.concatenate(cols_j + [win.row_onehot], axis=1) * w[:, None]
        r = (target - (pred + p[n_par - win.n_window_rows:][win.row_index])) * w
        JtJ = J.T @ J
        try:
            step = np.linalg.solve(JtJ, J.T @ r)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        p = p + step
        if abs(step[0]) < 1e-4:
            break
    resid = r - J @ step
    dof = max(1, n - n_par)
    sigma2 = float(resid @ resid) / dof
    row_mean = np.bincount(win.row_index, target) / np.bincount(win.row_index)
    texture = (target - row_mean[win.row_index]) * w
    if not float(texture @ texture) / n >= MIN_TEXTURE_RATIO * sigma2:
        return None
    try:
        cov = np.linalg.inv(JtJ) * sigma2
    except np.linalg.LinAlgError:
        return None
    var_a = max(float(cov[0, 0]), _row_spread(win, J[:, 0], resid))
    if not (math.isfinite(p[0]) and math.isfinite(var_a) and var_a >= 0):
        return None
    return float(p[0]), math.sqrt(var_a), float(c)


def _row_weights(win: _Window, target: np.ndarray) -> np.ndarray:
    """Per pixel, the weight of its row: ``1 / max(row contrast, median row contrast)``, so
    that no row of more than the median contrast outweighs the others (the base line of a
    wall on the floor, a bright edge: a change that is not the wall's scaling would steer the
    whole fit), while rows of little contrast keep their own small weight."""
    rows = win.row_index
    n = np.bincount(rows)
    mean = np.bincount(rows, target) / n
    sd = np.sqrt(np.maximum(np.bincount(rows, target * target) / n - mean * mean, 0.0))
    floor = max(float(np.median(sd)), 1e-6)
    return (1.0 / np.maximum(sd, floor))[rows]


def _row_spread(win: _Window, ja: np.ndarray, resid: np.ndarray) -> float:
    """The variance of the scale from how much the window's rows disagree: each row's own
    correction of ``ln s`` (one linearised step on its residual), their weighted scatter over
    the rows' count. Where the image does not change as one scaling (a surface at two depths,
    an artefact of the sensor or the renderer), this exceeds the fit's own variance, which
    assumes independent pixel noise."""
    rows = win.row_index
    num = np.bincount(rows, ja * resid)
    den = np.bincount(rows, ja * ja)
    ok = den > 0
    if ok.sum() < 2:
        return math.inf
    a_r, w = num[ok] / den[ok], den[ok]
    mean = float(np.sum(w * a_r) / np.sum(w))
    return float(np.sum(w * (a_r - mean) ** 2) / np.sum(w)) / (ok.sum() - 1)

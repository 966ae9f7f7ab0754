"""A displacement readout beside the EMD (ours, not the paper's): per receptive field, the
image speed by gradient interpolation, turned into seconds by the geometry alone.

Why: an EMD is tuned to temporal frequency, not to image speed, so a field's motion energy
at a given time to impact depends on the texture in its window (docs/accuracy.md, "How far
could a calibration go?"): held out, no energy -> time curve of the 2 x 8 ring passes 0.79 of
the frames within 25 %, and the fitted curves transfer between worlds far worse. A speed
estimate that does not depend on the texture needs no fitted curve at all: for forward
translation at speed ``v`` a static point at azimuth ``theta`` (from the heading) and
horizontal range ``L`` moves at ``omega = v sin(theta) / L``, so the field's time to impact
``L / v`` (eq. 15) is ``|sin theta| / omega`` -- the calibration *is* the geometry.

The speed comes from the gradient constraint ``I_t + u I_x = 0`` solved by least squares over
the field's window (the image interpolation of Srinivasan 1994, proposed for the honeybee's
odometry; in computer vision Lucas & Kanade 1981), on an image for which brightness
constancy holds: the processor gives it the log of the photoreceptor's *input*
(:func:`log_intensity`, ``interp_signal``), not the photoreceptor's output, whose adaptation
makes a texture that moved and stopped read as moving for about a second:

* ``I_x``: the horizontal derivative of the image blurred by ``blur_px`` (a
  Gaussian, circular in azimuth), averaged over the two frames compared;
* ``I_t``: the change of the blurred image since the frame ``gap_frames`` back (a longer
  base than one frame: at 100 Hz the image of a 3 s approach moves 0.1 px per frame);
* the two are *matched* (Farid & Simoncelli 2004): ``I_x`` is their 5-tap derivative filter
  and ``I_t`` is prefiltered across the columns by its 5-tap partner, so that both see the
  same spatial frequency response and their ratio is the speed at every frequency (the
  central difference alone attenuates the gradient of fine texture by ``sin(k) / k`` and so
  overstates the speed: docs/bias.md);
* ``u = -sum(s I_x I_t) / sum(I_x^2)`` with ``s`` the sign of the column flow forward
  translation gives (towards the tail, :func:`translation_sign`), so ``u > 0`` is an
  approach and noise has zero mean; ``omega = u * (2 pi / n_cols) / (time of the gap)``;
* the two-frame difference measures ``2 tan(k d / 2)`` where the speed needs ``k d`` (``d``:
  the displacement over the gap), so ``u`` is corrected by the sampling model: ``d = 2
  atan(k_e u / 2) / k_e``, with ``k_e^2 = sum(I_xx^2) / sum(I_x^2)`` the window's mean squared
  frequency (exact for a grating, second-order right for any spectrum), and ``omega`` is
  read from ``d``;
* the per-pixel products are low-passed with ``tau_s`` (a weighted least squares over the
  recent past) before the window sums and the ratio, on the pipeline's image: world-fixed
  when it derotates, so a turning camera's field averages the recent past of the surfaces
  now in its window, not a mix of those that swept through it (a post the turn carried out
  of the window stops counting at once); a pixel whose gradient has left (its largest
  ``I_x^2`` within two columns under ``release_ratio`` of its low-passed ``I_x^2``) is
  low-passed with the shorter ``release_tau_s``, because the weights of a near edge that
  swept through a window of plain surface are ~1000x the surface's and would otherwise
  outweigh it for ``tau_s ln 1000``, over a second (docs/results/closed_loop.md, "A
  gradient that has left");
* a window is also solved in parts (``subwindows``: its columns split evenly, each part a
  least squares of its own): a window that holds a near post and the far background behind
  it reads a gradient-weighted mean of both speeds, a part clear of the post's edge reads
  the background and one on the post the post, and the field reports the fastest approach
  among the whole window and its parts that pass the t gate -- the nearest surface, which is
  what a robot has to avoid (docs/results/closed_loop.md, "Windows read in parts");
* no motion reads as no motion: the estimate counts only while its t statistic
  ``|u| / se(u)`` (``se^2`` = the residual variance of the constraint over ``sum(I_x^2)``)
  is at least ``min_t``; below it the field reports rate 0 (+inf, nothing approaching). A
  still camera gives ``u`` of zero mean and a t statistic of order 1; a uniform surface gives
  no gradient and so no evidence.

Looming fields are not read (NaN): at the heading translation gives no sideways flow, and an
affine expansion model ``u = a * s * |theta|`` fitted there was unusable: on the straight
stretches of the fit drives, with nothing within 4 s ahead, it said <= 2 s on 21 % of the
frames (3-4 % on the log intensity), and on head-on drives it was within 25 % on 19 % of
the frames (7-9 %). Adding a contrast-gain and an offset term to the least squares changed
neither, which the mechanism behind :func:`log_intensity` explains: the adaptation does not
scale or offset the image, it leaves the texture of the last movement decaying in place,
and that reads as motion to any gradient model (the log intensity removed most of those
false alarms). Why the expansion stays inaccurate on the log intensity is not known. The
processor keeps the energy readout and its calibration for them.

Rotation: the pipeline's frames are world-fixed when it gets the camera's yaw
(:mod:`.derotation`), so the image this readout compares (the pipeline's world-fixed input
or photoreceptor output) holds translation only; the low-passed per-pixel products are read
back at the camera's azimuths, like the LPTC map.

The rate a field reports (``1 / s``) is ``omega / |sin theta|``: the inverse of its time to
impact; :func:`rate_to_tti` maps it to seconds. ``|sin theta|`` is each window's own: the
mean over its pixels weighted by their ``I_x^2``, the weights of its least squares
(:meth:`GradientFlow._window_sines`). A part of a window lies off the field's centre (the
halves of the 22.5 deg field at 19 and 25 deg), and a texture need not spread its gradients
evenly over the columns; with the field's centre the outer half read 10 % fast and, as the
fastest of three estimates, set the field's seconds short.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from . import _kernels
from .fused import panorama_blur
from .geometry import azimuth_of_column
from .mli import horizontal_sign
from .receptive_field import BaseReceptiveField
from .schema import SCHEMA_BY_NAME

__all__ = ["DERIVATIVES", "LOG_FLOOR", "MATCHED", "SIGNALS", "GradientFlow",
           "InterpolationSettings", "displacement_from_gradient_ratio", "log_intensity",
           "rate_to_tti", "translation_sign"]

#: The images the readout can compare (the processor's ``interp_signal``): the
#: photoreceptor's output, or the log of its input (:func:`log_intensity`).
SIGNALS = ("photoreceptor", "log_intensity")

#: Added to an intensity (in [0, 1]) before its log: the photoreceptor's default dark level
#: (``pr_dark_level``), so that the sensor's noise in a black region is not magnified
#: without bound.
LOG_FLOOR: float = float(SCHEMA_BY_NAME["pr_dark_level"].default)


def translation_sign(n_cols: int) -> np.ndarray:
    """Per column of a panorama, the sign of the column flow forward translation gives
    (float32, ``(n_cols,)``): points move from the heading towards the tail, to decreasing
    columns on the LEFT half and increasing ones on the RIGHT half -- ``-S_h``, the sign #5's
    opponent output uses for the EMD (:func:`~ttimpact_ros.core.mli.horizontal_sign`)."""
    return (-horizontal_sign(n_cols)).astype(np.float32)


@dataclass(frozen=True)
class InterpolationSettings:
    """The readout's parameters (processor parameters ``interp_*``; module docstring)."""

    gap_frames: int = 5
    tau_s: float = 0.2
    blur_px: float = 0.5
    min_t: float = 1.0
    #: the spatial derivative pair: ``"matched"`` (Farid & Simoncelli's 5-tap filters, the
    #: speed at every frequency) or ``"central"`` (the central difference on ``I_x`` and no
    #: prefilter on ``I_t``: the speed overstated on fine texture, docs/bias.md)
    derivative: str = "matched"
    #: whether the two-frame difference's ``2 tan(k d / 2)`` is undone (module docstring)
    displacement_correction: bool = True
    #: the window's columns split into this many parts, each solved alone beside the whole
    #: window; the field reports the fastest approach among those that pass ``min_t`` (the
    #: nearest surface of a window that mixes a near one with the background; 1 = the whole
    #: window only)
    subwindows: int = 2
    #: a part counts only from ``part_t_factor * min_t``: the fastest of several estimates is
    #: more often a noise excursion than one estimate is, so its gate may be stricter
    part_t_factor: float = 1.0
    #: leave out the pixels whose gradient lies within about 18 deg of the vertical
    #: (``|I_x| < |I_y| / 3``): the readout models horizontal motion only, and a
    #: near-horizontal edge moving vertically (a wall's base line on the floor sinking as the
    #: camera approaches) changes ``I_t`` through ``I_y``, which the model reads as a fast
    #: horizontal motion (the aperture problem: on a wall 2.5 m ahead, ten times the real
    #: image speed of the 22.5 deg fields)
    skip_horizontal_edges: bool = True
    #: the release (0 = off): a pixel whose gradient has left -- the largest ``I_x^2``
    #: within two columns of it below ``release_ratio`` times its low-passed ``I_x^2`` --
    #: advances its products with this time constant instead of ``tau_s``, so that a near
    #: edge that swept through a window of plain surface stops outweighing it (module
    #: docstring)
    release_tau_s: float = 0.05
    release_ratio: float = 0.1

    def __post_init__(self) -> None:
        if self.derivative not in DERIVATIVES:
            raise ValueError(f"derivative must be one of {', '.join(DERIVATIVES)}, got "
                             f"{self.derivative!r}")
        if not (isinstance(self.gap_frames, (int, np.integer)) and 1 <= self.gap_frames <= 100):
            raise ValueError(f"gap_frames must be an integer in [1, 100], got {self.gap_frames!r}")
        if not (isinstance(self.subwindows, (int, np.integer)) and 1 <= self.subwindows <= 16):
            raise ValueError(f"subwindows must be an integer in [1, 16], got {self.subwindows!r}")
        for name, low in (("tau_s", 0.0), ("blur_px", 0.0), ("min_t", 0.0),
                          ("part_t_factor", 1.0), ("release_tau_s", 0.0),
                          ("release_ratio", 0.0)):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= low):
                raise ValueError(f"{name} must be finite and >= {low}, got {v!r}")
        if self.release_ratio > 1.0:    # a share of the low-passed gradient energy
            raise ValueError(f"release_ratio must be in [0, 1], got {self.release_ratio!r}")


#: Farid & Simoncelli (2004, "Differentiation of discrete multidimensional signals", IEEE
#: Trans. Image Processing 13(4)), 5 taps: the prefilter and the first and second derivative
#: matched to it, as correlation taps at column offsets -2..2; the first
#: derivative's response is ``k`` times the prefilter's within 0.4 % up to 1 rad/px, 3 % at 2.
_FS_PREFILTER = np.array([0.030320, 0.249724, 0.439911, 0.249724, 0.030320], np.float32)
_FS_DERIV1 = np.array([-0.104550, -0.292315, 0.0, 0.292315, 0.104550], np.float32)
_FS_DERIV2 = np.array([0.232905, 0.002668, -0.471147, 0.002668, 0.232905], np.float32)
#: the central difference and its second difference
_CD_DERIV1 = np.array([-0.5, 0.0, 0.5], np.float32)
_CD_DERIV2 = np.array([1.0, -2.0, 1.0], np.float32)
#: no taps: "no prefilter" / "no second derivative" for the fused kernel
_NO_TAPS = np.zeros(0, np.float32)
#: per ``derivative`` setting: (prefilter of ``I_t`` or None, first, second derivative)
DERIVATIVES: dict[str, tuple[np.ndarray | None, np.ndarray, np.ndarray]] = {
    "matched": (_FS_PREFILTER, _FS_DERIV1, _FS_DERIV2),
    "central": (None, _CD_DERIV1, _CD_DERIV2),
}

#: The unbiased estimator on the whole window, as docs/bias.md studies it (a 1 px blur): the
#: matched 5-tap pair with the two-frame difference's sampling error undone. The defaults
#: (the processor's) add the parts, blur half as much and release a gradient that has left.
MATCHED = InterpolationSettings(derivative="matched", displacement_correction=True,
                                subwindows=1, blur_px=1.0, release_tau_s=0.0)


def _columns(x: np.ndarray, *taps: np.ndarray) -> list[np.ndarray]:
    """Each of ``taps`` (odd length, symmetric or antisymmetric: every filter of
    :data:`DERIVATIVES`) correlated along the circle of columns (the last axis): ``out[...,
    c] = sum_j taps[j] x[..., c + j - h]``. The sums and differences of the column pairs
    ``c +- j`` are formed once for all of them (about twice as fast as
    ``scipy.ndimage.correlate1d`` on a 36 x 180 image)."""
    h = max(len(t) for t in taps) // 2
    n = x.shape[-1]
    xp = np.concatenate([x[..., n - h:], x, x[..., :h]], axis=-1)
    pairs: dict[tuple[int, bool], np.ndarray] = {}

    def pair(j: int, odd: bool) -> np.ndarray:
        if (j, odd) not in pairs:
            right, left = xp[..., h + j:h + j + n], xp[..., h - j:h - j + n]
            pairs[j, odd] = right - left if odd else right + left
        return pairs[j, odd]

    out = []
    for t in taps:
        c = len(t) // 2
        odd = t[c] == 0.0                  # antisymmetric (a derivative), else symmetric
        acc = np.zeros_like(x) if odd else float(t[c]) * x
        for j in range(1, c + 1):
            acc += float(t[c + j]) * pair(j, odd)
        out.append(acc)
    return out


def mean_abs_sin(flat_idx: np.ndarray, n_cols: int) -> float:
    """The mean ``|sin azimuth|`` over a window's pixels (flat row-major indices into a
    panorama of ``n_cols`` columns): what a least-squares speed over the window is the
    geometry's multiple of. For a surface at one range the flow of forward translation at a
    pixel is ``(v / L) sin(theta)`` (eq. 15's geometry), and the window's speed is the
    gradient-weighted mean of its pixels' speeds, on average ``(v / L)`` times this mean. A
    part of a window sits off the field's centre: its own mean, not the field's, turns its
    speed into seconds (with the field's, the outer half of the 22.5 deg field read 10 %
    short and the inner half 15 % long)."""
    az = np.radians(azimuth_of_column(np.asarray(flat_idx) % int(n_cols), int(n_cols)))
    return float(np.mean(np.abs(np.sin(az))))


def displacement_from_gradient_ratio(u: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """The displacement ``d`` (px) whose two-frame gradient ratio is ``u``: for a grating of
    frequency ``k`` the difference of two frames ``d`` apart over the derivative of their
    mean is ``2 tan(k d / 2) / k``, so ``d = 2 atan(k u / 2) / k`` with ``k = sqrt(k2)``;
    ``k2`` -> 0 gives ``d = u``."""
    k = np.sqrt(np.maximum(np.asarray(k2, float), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = 2.0 * np.arctan(0.5 * k * u) / k
    return np.where(k > 1e-9, d, u)


def log_intensity(x: np.ndarray, floor: float = LOG_FLOOR) -> np.ndarray:
    """``log(x + floor)`` less its mean over the image, float32 (a new array): the signal on
    which the gradient constraint holds.

    On the photoreceptor's output it does not. Its adaptation divides each pixel by a
    ~0.5 s low-pass of itself, so a still texture fades and what remains after the image
    moved and stopped is the adaptation's own transient, ``(I - A) / A`` decaying in place
    with ``tau``. That pattern's derivative ratio reads as a speed ``I_x / (tau I_xx)``,
    about ``1 / (tau k)`` for texture of frequency ``k``, whatever the size of the movement:
    after a turn whose compensation was 3 mrad late a 3-column part of a window read
    3.5-8 s on 16 % of the frames while the camera turned on the spot (docs/bias.md). The
    log of the input keeps a still texture still, so it reads no motion; a change of
    illumination multiplies the image, which the log makes an offset and the mean removes.
    """
    out = np.maximum(np.asarray(x, np.float32), np.float32(0))
    out += np.float32(floor)
    np.log(out, out=out)
    out -= np.float32(out.sum(dtype=np.float64) / out.size)
    return out


def rate_to_tti(rate: float, max_tti_s: float = math.inf) -> float:
    """Seconds to impact for a field's rate (1/s): ``1 / rate``; ``+inf`` for a rate <= 0
    (nothing approaching) or a time beyond ``max_tti_s``; NaN stays NaN."""
    r = float(rate)
    if math.isnan(r):
        return math.nan
    if r <= 0:
        return math.inf
    t = 1.0 / r
    return math.inf if t > max_tti_s else t


def _neighbourhood_max(x: np.ndarray) -> np.ndarray:
    """Per pixel the largest value of ``x`` within ``_kernels.RELEASE_RADIUS_PX`` columns
    either side (columns circular): the numba kernel's release test."""
    out = x.copy()
    for o in range(1, _kernels.RELEASE_RADIUS_PX + 1):
        np.maximum(out, np.roll(x, o, axis=-1), out=out)
        np.maximum(out, np.roll(x, -o, axis=-1), out=out)
    return out


def _edge_mask(mean: np.ndarray, ix2: np.ndarray) -> np.ndarray:
    """Per pixel 0 where the gradient lies within about 18 deg of the vertical (``9 I_x^2 <
    I_y^2``), else 1 (float32), of the gap's mean image ``mean``: ``I_y`` its central
    difference down the rows (one-sided at the first and last), ``ix2`` the pixels'
    ``I_x^2``; the numba kernel's rule in the same float32 operations."""
    half = np.float32(0.5)
    s = mean + mean                      # the kernel's (img + old) per row
    iy = np.zeros_like(mean)
    if mean.shape[0] > 1:
        iy[1:-1] = (half / np.float32(2.0)) * (s[2:] - s[:-2])
        iy[0] = half * (s[1] - s[0])
        iy[-1] = half * (s[-1] - s[-2])
    return (np.float32(9.0) * ix2 >= iy * iy).astype(np.float32)


class GradientFlow:
    """Streaming readout: one image in (:func:`log_intensity` or a photoreceptor output), each
    field's rate (1/s) and t statistic out (module docstring). State: the last ``gap_frames``
    blurred images with their times and the low-passed per-pixel products; :meth:`reset`
    forgets them (the next ``gap_frames`` frames report NaN).

    Parameters
    ----------
    receptive_fields : the fields to read (camera-fixed windows).
    settings : :class:`InterpolationSettings`.
    """

    def __init__(self, receptive_fields: Sequence[BaseReceptiveField],
                 settings: InterpolationSettings | None = None) -> None:
        self.settings = settings or InterpolationSettings()
        self.receptive_fields = tuple(receptive_fields)
        # looming fields are not read (module docstring): no window sums for them
        self._read = np.array([rf.needs_translational_flow for rf in self.receptive_fields],
                              bool)
        self._rfs = [rf for rf, r in zip(self.receptive_fields, self._read) if r]
        # (image, time, shift_cols) of the last gap_frames + 1 frames
        self._buf: deque[tuple[np.ndarray, float, float]] = deque(
            maxlen=self.settings.gap_frames + 1)
        self._avg: np.ndarray | None = None          # (4 to 6, rows, cols) low-passed products
        self._prod: np.ndarray | None = None         # this frame's products (numpy path)
        self._shape: tuple[int, int] | None = None
        self._t = 0.0
        # the windows summed each frame: first every read field's, then (settings.subwindows
        # > 1) their parts; all flat pixel indices in one array with each window's offsets,
        # its pixel count and |sin azimuth|
        self._idx = np.zeros(0, np.intp)
        self._offsets = np.zeros(1, np.intp)
        self._npx = np.zeros(0)
        self._sin = np.zeros(0)
        # _column_geometry's last result and the shift it was for
        self._wcol = np.zeros(0, np.float32)         # |sin azimuth| per world-fixed column
        self._scol = np.zeros(0, np.float32)         # translation's sign there
        self._wcol_shift: float | None = None
        self._sign = np.zeros(0, np.float32)
        self._part_of = np.zeros((len(self._rfs), 0), np.intp)   # (field, slot) -> window
        self._gate = np.zeros(0)                     # each window's smallest t statistic

    def reset(self) -> None:
        self._buf.clear()
        self._avg = None
        self._t = 0.0

    def _new_shape(self, n_rows: int, n_cols: int) -> None:
        windows, sins, parts = [], [], []
        for rf in self._rfs:
            idx = rf.flat_indices(n_rows, n_cols)
            if idx is None:
                raise ValueError(f"receptive field {rf.name!r} has no pixel window to read")
            windows.append(idx)
            sins.append(mean_abs_sin(idx, n_cols))
        for f, rf in enumerate(self._rfs if self.settings.subwindows > 1 else ()):
            # flat_indices runs row by row, so the window is (rows, columns) after reshape
            rows, _ = rf.window(n_rows, n_cols)
            win = windows[f].reshape(rows.stop - rows.start, -1)
            mine = []
            for cols in np.array_split(np.arange(win.shape[1]), self.settings.subwindows):
                if cols.size:
                    mine.append(len(windows))
                    windows.append(win[:, cols].ravel())
                    sins.append(mean_abs_sin(windows[-1], n_cols))
            parts.append(mine)
        self._idx = np.concatenate(windows).astype(np.intp)
        self._offsets = np.cumsum([0] + [w.size for w in windows]).astype(np.intp)
        self._npx = np.diff(self._offsets).astype(float)
        self._sin = np.array(sins)
        self._gate = np.full(len(windows), self.settings.min_t * self.settings.part_t_factor)
        self._gate[:len(self._rfs)] = self.settings.min_t
        slots = max((len(m) for m in parts), default=0)
        # a field with fewer parts than the most repeats its last one (the maximum is alike)
        self._part_of = np.array([m + m[-1:] * (slots - len(m)) for m in parts],
                                 np.intp).reshape(len(parts), slots)
        self._sign = translation_sign(n_cols)
        self._wcol_shift = None
        self._shape = (n_rows, n_cols)
        self.reset()

    def step(self, image: np.ndarray, dt: float,
             to_camera: Callable[[np.ndarray], np.ndarray] | None = None,
             shift_cols: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Read one image (``(rows, cols)`` float32, world-fixed when the pipeline derotates)
        taken ``dt`` s after the previous one. ``to_camera`` maps a stack of per-pixel maps
        (last axis the columns) back to the camera's azimuths as a new array (the pipeline's
        derotation; identity when ``None``); ``shift_cols`` is how far it shifts them (the
        world-fixed column ``c`` holds the camera's column ``c + shift_cols``,
        :func:`~ttimpact_ros.core.derotation.shift_columns`), so that each pixel's
        geometry is weighed in at the azimuth it had in the camera when its products were
        taken (halfway through the gap). Returns ``(rate, t_stat)``, one
        float64 per field: NaN until the buffer holds ``gap_frames`` earlier frames, and
        always for a looming field."""
        st = self.settings
        img = np.asarray(image, np.float32)
        if img.ndim != 2:
            raise ValueError(f"GradientFlow reads one (rows, cols) image, got {img.shape}")
        n_rows, n_cols = img.shape
        if self._shape != (n_rows, n_cols):
            self._new_shape(n_rows, n_cols)
        if st.blur_px > 0:     # gaussian_filter1d along the columns (wrap), then the rows
            img = panorama_blur(img, st.blur_px)
        self._t += float(dt)
        self._buf.append((img, self._t, float(shift_cols)))
        n = len(self.receptive_fields)
        rate, t_stat = np.full(n, np.nan), np.zeros(n)
        if len(self._buf) <= st.gap_frames or not self._rfs:
            return rate, t_stat
        old, t_old, shift_old = self._buf[0]
        span = self._t - t_old
        # the displacement over the gap is the flow's mean over it: its geometry is the
        # camera's halfway through (a 1 rad/s turn moves a pixel 1.4 deg in half a gap)
        self._products(img, old, dt,
                       *self._column_geometry(0.5 * (float(shift_cols) + shift_old), n_cols))
        # all the products back to the camera in one transform (a new array either way)
        # read, never written: the running low-pass itself where nothing maps it back
        lp = self._avg if to_camera is None else to_camera(self._avg)
        r, ts = self._read_windows(self._window_means(lp), n_cols, span)
        rate[self._read], t_stat[self._read] = r, ts
        return rate, t_stat

    def _column_geometry(self, shift_cols: float, n_cols: int
                         ) -> tuple[np.ndarray, np.ndarray]:
        """Per world-fixed column (the camera's column ``c + shift_cols``), float32: the sign
        of translation's flow and ``|sin azimuth|`` at that camera azimuth, what this frame's
        ``I_x I_t`` and ``I_x^2`` are weighed with (a pixel the turn carried across the
        heading moved the other way before). Kept for the last shift: a still or
        non-derotating camera computes them once."""
        if shift_cols != self._wcol_shift:
            cam = np.arange(n_cols) + shift_cols
            az = azimuth_of_column(cam, n_cols)
            self._wcol = np.abs(np.sin(np.radians(az))).astype(np.float32)
            self._scol = np.interp(cam % n_cols, np.arange(n_cols), self._sign,
                                   period=n_cols).astype(np.float32)
            self._wcol_shift = shift_cols
        return self._scol, self._wcol

    def _window_sines(self, avg: np.ndarray) -> np.ndarray:
        """Every window's ``|sin azimuth|`` weighted by its pixels' gradient energy: its mean
        low-passed ``I_x^2 |sin|`` (the last product; each frame's ``|sin|`` that of the
        azimuth the pixel had in the camera then) over its mean low-passed ``I_x^2``, the
        plain :func:`mean_abs_sin` where a window has no gradient. The least-squares speed of
        a window is the ``I_x^2``-weighted mean of its pixels' speeds over the low-pass, so
        translation past one range gives ``(v / L)`` times this ratio, wherever the texture
        puts its gradients and however the camera turned meanwhile (a turn carries the
        world-fixed pixels across the camera's azimuths: a 22.5 deg field's pixels were at
        11 or 34 deg 0.2 s into a 1 rad/s turn)."""
        mxx, mw = avg[:, 1], avg[:, -1]
        sines = self._sin.copy()
        np.divide(mw, mxx, out=sines, where=mxx > 0)
        return sines

    def _read_windows(self, avg: np.ndarray, n_cols: int,
                      span: float) -> tuple[np.ndarray, np.ndarray]:
        """Each read field's ``(rate, t_stat)`` from every window's mean products ``avg``
        (fields, then parts; the geometry from the last, :meth:`_window_sines`):
        :meth:`_solve`, then the fastest approach of each field's
        window and parts that passes the gate, then the gate itself. Two numba passes when
        numba is installed, else numpy: the same expressions in the same order."""
        n_read, min_t = len(self._rfs), float(self.settings.min_t)
        if _kernels.AVAILABLE:
            r, ts = np.empty(avg.shape[0]), np.empty(avg.shape[0])
            _kernels.interp_solve(avg, self._npx, self._sin, 2.0 * math.pi / n_cols, span,
                                  self.settings.displacement_correction, self._kept_index(),
                                  r, ts)
            _kernels.interp_pick(r, ts, self._gate, self._part_of, n_read, min_t)
            return r[:n_read], ts[:n_read]
        r, ts = self._solve(avg, self._window_sines(avg), n_cols, span)
        if self._part_of.size:
            # each part alone: a part the window's mean diluted (a near post in front of the
            # far background) is read at its own speed, and the field reports the fastest
            # approach that passes the t gate, the whole window's included
            ok = np.where(np.isfinite(r) & (ts >= self._gate), r, -np.inf)
            cand = np.concatenate([ok[:n_read, None], ok[self._part_of]], axis=1)
            best = np.argmax(cand, axis=1)
            take = (best > 0) & np.isfinite(cand[np.arange(n_read), best])
            pick = self._part_of[take, best[take] - 1]
            r[:n_read][take], ts[:n_read][take] = r[pick], ts[pick]
        r, ts = r[:n_read], ts[:n_read]
        r[np.isfinite(r) & ~(ts >= min_t)] = 0.0          # a NaN t is no evidence
        return r, np.nan_to_num(ts, nan=0.0)

    def _n_maps(self) -> int:
        """How many low-passed product maps the settings keep: ``s I_x I_t``, ``I_x^2``,
        ``I_t^2``, ``I_xx^2`` with the displacement correction, the share of pixels that
        counted with ``skip_horizontal_edges``, and last ``I_x^2 |sin|``."""
        st = self.settings
        return 4 + int(st.displacement_correction) + int(st.skip_horizontal_edges)

    def _kept_index(self) -> int:
        """The product map of the share of pixels that counted (``skip_horizontal_edges``:
        the last but one), -1 without it."""
        return self._n_maps() - 2 if self.settings.skip_horizontal_edges else -1

    def _products(self, img: np.ndarray, old: np.ndarray, dt: float, scol: np.ndarray,
                  wcol: np.ndarray) -> None:
        """Advance the low-passed per-pixel products ``self._avg`` by this frame's (module
        docstring; ``I_x I_t`` signed by ``scol`` and the last, ``I_x^2`` times ``wcol``, by
        each column's geometry now, :meth:`_column_geometry`): one numba pass when numba is
        installed, else numpy (the same sums to float32 rounding)."""
        st = self.settings
        prefilter, deriv1, deriv2 = DERIVATIVES[st.derivative]
        shape = (self._n_maps(),) + img.shape
        init = self._avg is None or self._avg.shape != shape or st.tau_s <= 0
        a = 1.0 if st.tau_s <= 0 else 1.0 - math.exp(-float(dt) / st.tau_s)
        # the release only shortens the memory: never a slower step than the low-pass's own
        releasing = st.release_tau_s > 0 and st.release_ratio > 0 and st.tau_s > 0
        a_rel = max(a, 1.0 - math.exp(-float(dt) / st.release_tau_s)) if releasing else a
        ratio = float(st.release_ratio) if releasing else 0.0
        if _kernels.AVAILABLE:
            if init:
                self._avg = np.empty(shape, np.float32)
            _kernels.interp_products(img, old, _NO_TAPS if prefilter is None else prefilter,
                                     deriv1, deriv2 if st.displacement_correction else _NO_TAPS,
                                     scol, wcol, self._avg, np.float32(a), init,
                                     bool(st.skip_horizontal_edges), np.float32(a_rel),
                                     np.float32(ratio))
            return
        it = img - old
        if prefilter is not None:
            it = _columns(it, prefilter)[0]
        mean = 0.5 * (img + old)
        ix, ixx = _columns(mean, deriv1, deriv2) if st.displacement_correction else \
            (_columns(mean, deriv1)[0], None)
        if self._prod is None or self._prod.shape != shape:
            self._prod = np.empty(shape, np.float32)
        prod = self._prod
        np.multiply(ix, it, out=prod[0])
        prod[0] *= scol
        np.multiply(ix, ix, out=prod[1])
        np.multiply(it, it, out=prod[2])
        if ixx is not None:
            np.multiply(ixx, ixx, out=prod[3])
        np.multiply(prod[1], wcol, out=prod[-1])
        if st.skip_horizontal_edges:
            prod[-2] = 1.0
            prod *= _edge_mask(mean, prod[1])
        # the low-pass runs per pixel on the pipeline's (world-fixed, when it derotates)
        # image, before the fields are read: a turning camera's field then averages over the
        # recent past of what is in its window now, not of what swept through it
        if init:
            self._avg = prod.copy()
        else:
            # each pixel's step: the release where its gradient has left (the kernel's rule)
            step = np.float32(a) if ratio <= 0 else np.where(
                _neighbourhood_max(ix * ix) < np.float32(ratio) * self._avg[1],
                np.float32(a_rel), np.float32(a))
            prod -= self._avg
            prod *= step
            self._avg += prod

    def _window_means(self, maps: np.ndarray) -> np.ndarray:
        """``(windows, maps)`` float64: every window's mean of each of ``maps`` (``(k, rows,
        cols)`` float32), numpy's ``mean`` to the bit (:func:`~._kernels.field_means`)."""
        flat = np.ascontiguousarray(maps).reshape(maps.shape[0], -1)
        if _kernels.AVAILABLE:
            out = np.empty((self._npx.size, flat.shape[0]))
            _kernels.field_means_any(flat, self._idx, self._offsets, out)
            return out
        return np.stack([flat[:, self._idx[a:b]].mean(axis=1, dtype=np.float64)
                         for a, b in zip(self._offsets[:-1], self._offsets[1:])])

    def _solve(self, avg: np.ndarray, sin: np.ndarray, n_cols: int,
               span: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rate, t_stat)`` of every window (fields, then parts) from its mean low-passed
        products ``avg`` (``(windows, 4 to 6)``: ``s I_x I_t``, ``I_x^2``, ``I_t^2``, with
        the displacement correction ``I_xx^2``, with ``skip_horizontal_edges`` the share of
        pixels that counted, and ``I_x^2 |sin|``) and its geometry ``sin``
        (:meth:`_window_sines`); NaN rate and t 0 where the window has no
        gradient or lies on the line of travel. The t gate is the caller's."""
        npx = self._npx
        mxt, mxx, mtt = avg.T[:3]
        kept = self._kept_index()
        # the pixels that counted: a window's products are means over all of its pixels
        n = npx * avg[:, kept] if kept >= 0 else npx
        with np.errstate(divide="ignore", invalid="ignore"):
            u = -mxt / mxx                                     # columns per gap
            res = np.maximum(mtt - mxt * mxt / mxx, 1e-30 / npx)   # per pixel
            ts = np.where(n > 0.0, np.abs(u) / np.sqrt(res / (mxx * n)), 0.0)
            if self.settings.displacement_correction:
                u = displacement_from_gradient_ratio(u, avg[:, 3] / mxx)
            omega = u * (2.0 * math.pi / n_cols) / span        # rad/s towards the tail
            r = np.where(sin > 1e-6, omega / sin, np.nan)
        # no gradient; or a mean that the sub-pixel shift of sparse maps (the skipped edges'
        # zeros) rang below 0: nothing can be read
        bad = ~np.isfinite(r) | ~(mxx > 0.0)
        r[bad], ts[bad] = np.nan, 0.0
        return r, ts

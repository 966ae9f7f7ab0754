"""Filter primitives shared by every stage: temporal first-order low-pass, spatial Gaussian by
FWHM with 360 deg wrap-around, one-pixel neighbour padding and the Naka-Rushton function.

Images are ``(rows, cols)`` or batches ``(B, rows, cols)``; every function works on the last two
axes and is exactly a loop over the batch (tests check this), so a batch and single streams
give identical numbers. Arrays are float32: the pipeline runs at >= 2000 frames/s and float64
buys nothing at 12-bit input precision.

These are the reference (numpy/OpenCV) primitives. The fused backend (:mod:`.fused`, chosen
per :class:`~ttimpact_ros.core.pipeline.Pipeline`) has its own low-pass
(:class:`~ttimpact_ros.core.fused.FusedLowPass`) and batch blur
(:func:`~ttimpact_ros.core.fused.gaussian_fused`), tested against these.
"""
from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

DTYPE = np.float32
#: sigma = FWHM / (2 sqrt(2 ln 2)) for a Gaussian (the one definition; optics and sim use it).
FWHM_TO_SIGMA: float = 1.0 / (2.0 * math.sqrt(2.0 * math.log(2.0)))
#: Gaussian kernels are truncated at this many sigmas (<0.3 % of the mass is dropped).
TRUNCATE_SIGMAS: float = 3.0


def lowpass_coefficient(dt: float, tau: float) -> float:
    """Coefficient ``a`` of the discrete first-order low-pass ``y += a * (x - y)``.

    ``a = 1 - exp(-dt / tau)`` is the exact zero-order-hold discretisation of
    ``tau * dy/dt = x - y``, so the step response reaches ``1 - 1/e`` at ``t = tau`` for any
    frame interval ``dt`` (recordings at 100.027 fps, decimated ones at half that, jittering
    live cameras).
    """
    return 1.0 - math.exp(-dt / tau)


def tau_from_cutoff(cutoff_hz: float) -> float:
    """Time constant (s) of a first-order low-pass with -3 dB cut-off ``cutoff_hz``."""
    return 1.0 / (2.0 * math.pi * cutoff_hz)


class LowPass:
    """First-order temporal low-pass state ``tau * dy/dt = x - y`` (one per filtered signal).

    The state starts empty; the first sample initialises it to the input (the steady state of
    a scene that was always like the first frame), so a pipeline starts without a transient.
    """

    __slots__ = ("state",)

    def __init__(self) -> None:
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        self.state = None

    def step(self, x: np.ndarray, dt: float, tau: float) -> np.ndarray:
        """Advance by ``dt`` seconds towards ``x`` and return the (internal) state array."""
        if self.state is None or self.state.shape != x.shape:
            self.state = np.array(x, dtype=DTYPE, copy=True)
            return self.state
        self._advance(x, self.state, DTYPE(lowpass_coefficient(dt, tau)))
        return self.state

    def _advance(self, x: np.ndarray, s: np.ndarray, a: np.float32) -> None:
        """``s += a * (x - s)`` in place (a backend may override how)."""
        # in place: no allocation on the 100 fps hot path.
        tmp = np.subtract(x, s, dtype=DTYPE)
        tmp *= a
        s += tmp


@lru_cache(maxsize=64)
def gaussian_kernel(fwhm_px: float) -> np.ndarray:
    """Normalised 1-D Gaussian kernel (column vector, float32) for a FWHM in pixels."""
    sigma = fwhm_px * FWHM_TO_SIGMA
    radius = max(1, int(math.ceil(TRUNCATE_SIGMAS * sigma)))
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    out = k.astype(DTYPE).reshape(-1, 1)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _wrap_index(n_cols: int, radius: int) -> np.ndarray:
    return np.arange(-radius, n_cols + radius) % n_cols


def _wrap_pad_columns(x: np.ndarray, radius: int) -> np.ndarray:
    n_cols = x.shape[-1]
    if radius <= n_cols:
        return np.concatenate([x[..., n_cols - radius:], x, x[..., :radius]], axis=-1)
    return x[..., _wrap_index(n_cols, radius)]


def spatial_gaussian(x: np.ndarray, fwhm_px: float, *, wrap: bool = True) -> np.ndarray:
    """Spatial Gaussian low-pass ``G_s(x; fwhm)`` over the last two axes.

    Parameters
    ----------
    x : (rows, cols) or (B, rows, cols) float32 array.
    fwhm_px : full width at half maximum in pixels (``sigma = fwhm / (2 sqrt(2 ln 2))``).
    wrap : wrap columns around (360 deg panorama); rows always replicate their edge.

    Notes
    -----
    Wraps ``cv2.sepFilter2D`` with a kernel truncated at 3 sigma. DC gain is exactly 1 (the
    kernel is normalised), so ``x - G_s(x)`` is an ideal, zero-DC high-pass. OpenCV has no
    BORDER_WRAP for filtering, so wrapped columns are padded circularly (once for a whole
    batch), filtered and cropped; without wrap the border replicates (a partial field of view
    has nothing beyond its edge).
    """
    k = gaussian_kernel(float(fwhm_px))
    radius = (k.shape[0] - 1) // 2
    x = np.asarray(x, dtype=DTYPE)
    n_cols = x.shape[-1]
    src = _wrap_pad_columns(x, radius) if wrap else x
    lo = radius if wrap else 0
    if x.ndim == 2:
        out = cv2.sepFilter2D(src, cv2.CV_32F, k, k, borderType=cv2.BORDER_REPLICATE)
        return out[:, lo:lo + n_cols] if wrap else out
    out = np.empty_like(x)
    for b in range(x.shape[0]):
        out[b] = cv2.sepFilter2D(src[b], cv2.CV_32F, k, k,
                                 borderType=cv2.BORDER_REPLICATE)[:, lo:lo + n_cols]
    return out


def pad_neighbours(x: np.ndarray, *, wrap: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """Pad the last two axes by one pixel: columns wrap (or replicate), rows replicate.

    Replicating an edge makes the missing neighbour equal to the pixel itself, which is how the
    paper's border rule drops out-of-image neighbours: a Reichardt correlator between a pixel
    and itself is exactly zero, and so is ``|I - I_n|`` in eq. 10-11.
    """
    shape = x.shape[:-2] + (x.shape[-2] + 2, x.shape[-1] + 2)
    if out is None or out.shape != shape:
        out = np.empty(shape, dtype=DTYPE)
    out[..., 1:-1, 1:-1] = x
    if wrap:
        out[..., 1:-1, 0] = x[..., :, -1]
        out[..., 1:-1, -1] = x[..., :, 0]
    else:
        out[..., 1:-1, 0] = x[..., :, 0]
        out[..., 1:-1, -1] = x[..., :, -1]
    out[..., 0, :] = out[..., 1, :]
    out[..., -1, :] = out[..., -2, :]
    return out


def shifted(padded: np.ndarray, drow: int, dcol: int) -> np.ndarray:
    """View of the neighbour at offset (drow, dcol) for every pixel of a padded image."""
    rows = padded.shape[-2] - 2
    cols = padded.shape[-1] - 2
    return padded[..., 1 + drow:1 + drow + rows, 1 + dcol:1 + dcol + cols]


def _abs_power(x: np.ndarray, exponent: float) -> np.ndarray:
    """``|x|^n`` in float32, with the common exponents as cheap special cases (a general
    ``pow`` costs several times a multiply)."""
    ax = np.abs(x, dtype=DTYPE)
    if exponent == 1.0:
        return ax
    if exponent == 2.0:
        return np.multiply(ax, ax, out=ax)
    if exponent == 0.5:
        return np.sqrt(ax, out=ax)
    if exponent == 1.5:
        return ax * np.sqrt(ax)
    return np.power(ax, DTYPE(exponent), out=ax)


def naka_rushton(x: np.ndarray, semisat: float | np.ndarray, exponent: float) -> np.ndarray:
    """Naka-Rushton function ``NR(x; s, n) = |x|^n / (|x|^n + s^n)`` in [0, 1).

    ``NR(s) = 0.5`` exactly. ``semisat`` may be an array (adaptive semi-saturation).
    """
    xn = _abs_power(x, exponent)
    sn = _abs_power(semisat, exponent) if isinstance(semisat, np.ndarray) \
        else DTYPE(abs(semisat) ** exponent)
    return xn / (xn + sn)


def naka_rushton_gain(x: np.ndarray, semisat: float, exponent: float) -> np.ndarray:
    """Adaptive gain ``1 - NR(x) = s^n / (|x|^n + s^n)`` in (0, 1].

    Passes weak signals (gain ~1) and divides strong ones by ``(|x| / s)^n``: the MLI's
    "low gained, high attenuated" adaptation (paper 3.2.4).
    """
    xn = _abs_power(x, exponent)
    sn = DTYPE(semisat ** exponent)
    xn += sn
    return np.divide(sn, xn, out=xn)

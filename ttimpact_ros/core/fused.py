"""The fused (numba) backend: each reference stage subclassed with a ``step`` that runs the
kernels of :mod:`._kernels` instead of chains of numpy passes.

A step of algorithm #4 in the reference is ~100 array passes, each bound by memory traffic
and call overhead rather than arithmetic; these stages fuse the elementwise work of each
stage into a few passes over the batch and compute the same expressions in the same order,
so they agree with the reference to float32 rounding (``test/test_core_fast.py``). The
spatial Gaussians are bit-identical to :func:`~ttimpact_ros.core.filters.spatial_gaussian`
(:func:`gaussian_fused`: a numba copy of OpenCV's arithmetic where a probe proved it equal,
else OpenCV), and transcendental ``pow`` with a general exponent stays in numpy (its float32
``pow`` is SIMD; see :mod:`._kernels`).

Which class implements which stage for which backend is said in one place,
:data:`ttimpact_ros.core.backend.BACKENDS`; a :class:`~ttimpact_ros.core.pipeline.Pipeline`
chooses its backend once, when it is built. Importing this module does not need numba (the
kernels then run as plain Python, far too slow to use); the backend table offers it only
when numba is installed.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, Mapping

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from . import _kernels
from .emd import EMD, KERNEL_X, KERNEL_Y
from .filters import DTYPE, LowPass, gaussian_kernel, lowpass_coefficient, tau_from_cutoff
from .lamina import Lamina
from .lptc import LPTC
from .mli import LCF_ORDINAL_WEIGHT, MLI, neighbour_counts, optical_scaling
from .photoreceptor import Photoreceptor

#: Largest kernel radius blurred as one stacked image (:func:`gaussian_fused`): the row
#: padding costs ``2 radius / rows`` extra work, which beats the per-image call overhead only
#: for small radii.
STACK_MAX_RADIUS: int = 4

#: Rows of the tall probe image :func:`_kernel_blur_matches` checks the numba blur on.
PROBE_ROWS: int = 1024

#: Placeholder scaling maps when optical scaling is off (the kernel does not read them).
_ONE_BY_ONE = np.ones((1, 1), dtype=DTYPE)


class FusedLowPass(LowPass):
    """:class:`~ttimpact_ros.core.filters.LowPass` advanced by one fused kernel pass, plus
    :meth:`fused_state` for the stage kernels that advance it themselves."""

    __slots__ = ()

    def _advance(self, x: np.ndarray, s: np.ndarray, a: np.float32) -> None:
        # one fused pass instead of three (subtract, scale, accumulate)
        _kernels.lowpass(np.ascontiguousarray(x, dtype=DTYPE).reshape(-1), s.reshape(-1),
                         a, False)

    def fused_state(self, shape: tuple[int, ...], dt: float,
                    tau: float) -> tuple[np.ndarray, DTYPE, bool]:
        """``(state, a, init)`` for a fused kernel that advances this low-pass itself: the
        state array (allocated, uninitialised, when ``init``), the coefficient and whether the
        kernel must set the state to its input (the first sample, as :meth:`step` does)."""
        a = DTYPE(lowpass_coefficient(dt, tau))
        if self.state is None or self.state.shape != shape:
            self.state = np.empty(shape, dtype=DTYPE)
            return self.state, a, True
        return self.state, a, False


#: (FWHM, rows, cols, wrap) -> whether :func:`~._kernels.separable_blur` computes
#: OpenCV's blur to the bit on this machine (:func:`_kernel_blur_matches`).
_BLUR_MATCHES: dict[tuple[float, int, int, bool], bool] = {}


def _kernel_blur_matches(fwhm_px: float, rows: int, cols: int, wrap: bool) -> bool:
    """Whether the numba blur gives :func:`_opencv_blur`'s result to the bit for this kernel
    and image geometry, tested once on random probes (then remembered). OpenCV's float
    filter has no data-dependent branches, so agreement on one image of a geometry is
    agreement on all of them; what can differ is the arithmetic OpenCV's CPU dispatch chose
    (fused multiply-adds or not, the vector width; kernels of 5 taps or fewer take other
    code), and then the blur stays OpenCV's."""
    ok = _BLUR_MATCHES.get((fwhm_px, rows, cols, wrap))   # equal numbers hash alike
    if ok is not None:
        return ok
    key = (float(fwhm_px), int(rows), int(cols), bool(wrap))
    ok = _BLUR_MATCHES.get(key)
    if ok is None:
        k, k1 = gaussian_kernel(float(fwhm_px)), _kernel_1d(float(fwhm_px))

        def fast(probe: np.ndarray) -> np.ndarray:
            got = np.empty_like(probe)
            _kernels.separable_blur(probe, k1, bool(wrap), got)
            return got

        ok = _BLUR_MATCHES[key] = _matches_on_probes(
            [(1, rows, cols), (1, PROBE_ROWS, cols)], fast, lambda x: _opencv_blur(x, k, wrap))
    return ok


def _matches_on_probes(shapes: list[tuple[int, ...]], fast: Any, reference: Any) -> bool:
    """Whether ``fast`` gives ``reference``'s float32 result to the bit on a random image of
    each shape in [-1, 1]. The shapes are the geometry itself and a tall image of its width:
    where the arithmetic differs by a fused multiply-add, most pixels still round alike, so
    telling them apart takes many rows."""
    rng = np.random.default_rng(0)
    for shape in shapes:
        probe = rng.uniform(-1.0, 1.0, shape).astype(DTYPE)
        if not np.array_equal(fast(probe), reference(probe)):
            return False
    return True


def gaussian_fused(x3: np.ndarray, fwhm_px: float, wrap: bool) -> np.ndarray:
    """:func:`~ttimpact_ros.core.filters.spatial_gaussian` of a C-contiguous float32
    ``(B, rows, cols)`` batch, returned C-contiguous, bit-identical to it.

    One numba pass (:func:`~._kernels.separable_blur`) where it was found to compute
    OpenCV's result to the bit (:func:`_kernel_blur_matches`), else OpenCV
    (:func:`_opencv_blur`).
    """
    n, rows, cols = x3.shape
    if _kernel_blur_matches(fwhm_px, rows, cols, wrap):
        out = np.empty_like(x3)
        _kernels.separable_blur(x3, _kernel_1d(float(fwhm_px)), bool(wrap), out)
        return out
    return _opencv_blur(x3, gaussian_kernel(float(fwhm_px)), wrap)


@lru_cache(maxsize=64)
def _kernel_1d(fwhm_px: float) -> np.ndarray:
    return np.ascontiguousarray(gaussian_kernel(fwhm_px).reshape(-1))


def _opencv_blur(x3: np.ndarray, k: np.ndarray, wrap: bool) -> np.ndarray:
    """The blur by ``cv2.sepFilter2D``, bit-identical to ``spatial_gaussian``.

    For small kernels the batch becomes one tall image in a single ``cv2.sepFilter2D`` call:
    each image is padded by ``radius`` wrapped columns and ``radius`` replicated rows above and
    below, so every output pixel sees exactly the values (and OpenCV the same row/column
    arithmetic) that a per-image call with ``BORDER_REPLICATE`` gives, and nothing leaks between
    images. Larger kernels keep the per-image loop.
    """
    radius = (k.shape[0] - 1) // 2
    n, rows, cols = x3.shape
    lo = radius if wrap else 0
    width = cols + 2 * lo
    if n == 1 or radius > STACK_MAX_RADIUS:
        p = np.empty((n, rows, width), dtype=DTYPE)
        _kernels.pad_for_blur(x3, 0, bool(wrap), p)
        out = np.empty_like(x3)
        for b in range(n):
            out[b] = cv2.sepFilter2D(p[b], cv2.CV_32F, k, k,
                                     borderType=cv2.BORDER_REPLICATE)[:, lo:lo + cols]
        return out
    p = np.empty((n, rows + 2 * radius, width), dtype=DTYPE)
    _kernels.pad_for_blur(x3, radius, bool(wrap), p)
    out = cv2.sepFilter2D(p.reshape(n * (rows + 2 * radius), width), cv2.CV_32F, k, k,
                          borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(
        out.reshape(n, rows + 2 * radius, width)[:, radius:radius + rows, lo:lo + cols])


@lru_cache(maxsize=16)
def scipy_weights(sigma: float) -> np.ndarray:
    """The weights ``scipy.ndimage.gaussian_filter1d`` correlates with (float64, reversed as
    it passes them; ``truncate`` 4; read-only)."""
    radius = int(4.0 * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (float(sigma) * float(sigma)) * x ** 2)
    out = np.ascontiguousarray((phi / phi.sum())[::-1])
    out.setflags(write=False)
    return out


#: (sigma, rows, cols) -> whether :func:`~._kernels.scipy_gaussian_panorama` computes scipy's
#: result to the bit here (:func:`panorama_blur`).
_SCIPY_MATCHES: dict[tuple[float, int, int], bool] = {}


def _scipy_panorama_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    return gaussian_filter1d(gaussian_filter1d(img, sigma, axis=1, mode="wrap"), sigma,
                             axis=0, mode="nearest")


def panorama_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """``gaussian_filter1d`` of a float32 ``(rows, cols)`` image along its columns (circular)
    and then its rows (edges replicated), bit-identical to those two scipy calls: one numba
    pass (:func:`~._kernels.scipy_gaussian_panorama`) where a probe of this geometry matched
    scipy to the bit (scipy's loop is the same float64 arithmetic for every pixel), else
    scipy itself."""
    rows, cols = img.shape
    key = (float(sigma), rows, cols)
    ok = _SCIPY_MATCHES.get(key) if _kernels.AVAILABLE and img.dtype == DTYPE else False
    if ok is None:
        ok = _SCIPY_MATCHES[key] = _matches_on_probes(
            [(rows, cols), (PROBE_ROWS, cols)], lambda x: _kernel_panorama_blur(x, sigma),
            lambda x: _scipy_panorama_blur(x, sigma))
    return _kernel_panorama_blur(img, sigma) if ok else _scipy_panorama_blur(img, sigma)


def _kernel_panorama_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    out = np.empty(img.shape, dtype=DTYPE)
    _kernels.scipy_gaussian_panorama(np.ascontiguousarray(img, dtype=DTYPE),
                                     scipy_weights(float(sigma)), out)
    return out


class FusedPhotoreceptor(Photoreceptor):
    """:class:`~ttimpact_ros.core.photoreceptor.Photoreceptor` with both low-passes and the
    Naka-Rushton ratio in one pass; the transcendental pow stays a numpy (SIMD) pass."""

    lowpass_class = FusedLowPass
    transduction: FusedLowPass
    adaptation: FusedLowPass

    def step(self, x: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        x3 = _kernels.as3d(x)
        pool = float(params["pr_pool_fwhm_px"])
        if pool > 0.0:
            x3 = gaussian_fused(x3, pool, params["wrap_columns"])
        s_tr, a_tr, init_tr = self.transduction.fused_state(x3.shape, dt, params["pr_tau_s"])
        s_ad, a_ad, init_ad = self.adaptation.fused_state(x3.shape, dt, params["pr_adapt_tau_s"])
        ratio = np.empty_like(x3)
        _kernels.photoreceptor(x3.reshape(-1), s_tr.reshape(-1), s_ad.reshape(-1), a_tr, a_ad,
                               init_tr, init_ad, DTYPE(params["pr_semisat_scale"]),
                               DTYPE(params["pr_dark_level"]), ratio.reshape(-1))
        self.adaptation_state = s_ad.reshape(np.shape(x))
        np.power(ratio, DTYPE(params["pr_exponent"]), out=ratio)
        _kernels.reciprocal_1p(ratio.reshape(-1))
        return ratio.reshape(np.shape(x))


class FusedLamina(Lamina):
    """:class:`~ttimpact_ros.core.lamina.Lamina` in three passes: temporal low-pass + relaxed
    high-pass, surround blur, centre-surround + gain + clip."""

    lowpass_class = FusedLowPass
    temporal: FusedLowPass

    def step(self, x: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        x3 = _kernels.as3d(x)
        s, a, init = self.temporal.fused_state(x3.shape, dt, params["lmc_tau_s"])
        y = np.empty_like(x3)
        _kernels.lamina_pre(x3.reshape(-1), s.reshape(-1), a, init,
                            DTYPE(1.0 - params["lmc_temporal_residual"]), y.reshape(-1))
        surround = gaussian_fused(y, params["lmc_surround_fwhm_px"], params["wrap_columns"])
        _kernels.lamina_post(y.reshape(-1), surround.reshape(-1),
                             DTYPE(params["lmc_surround_weight"]), DTYPE(params["lmc_gain"]))
        return y.reshape(np.shape(x))


class FusedEMD(EMD):
    """:class:`~ttimpact_ros.core.emd.EMD` in three passes: the high-pass blur, high-pass +
    delay low-pass, and all eight correlators at once (no padded copies, no per-image filter
    calls)."""

    lowpass_class = FusedLowPass
    delay: FusedLowPass

    def step(self, x: np.ndarray, *, dt: float,
             params: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        wrap = bool(params["wrap_columns"])
        x3 = _kernels.as3d(x)
        highpass = bool(params["emd_highpass_enabled"])
        blurred = gaussian_fused(x3, params["emd_hp_fwhm_px"], wrap) if highpass else x3
        s, a, init = self.delay.fused_state(x3.shape, dt, params["emd_tau_s"])
        h = np.empty_like(x3)
        _kernels.emd_delay(x3.reshape(-1), blurred.reshape(-1), s.reshape(-1), a, init,
                           h.reshape(-1), highpass)
        undelayed = h if (highpass and params["emd_hp_undelayed"]) else x3
        self.delay_arm = s.reshape(np.shape(x))
        e_h = np.empty_like(x3)
        e_v = np.empty_like(x3)
        _kernels.correlate(s, undelayed, KERNEL_X, KERNEL_Y, wrap, e_h, e_v)
        return e_h.reshape(np.shape(x)), e_v.reshape(np.shape(x))


class FusedMLI(MLI):
    """:class:`~ttimpact_ros.core.mli.MLI` by the fused kernels: scaling + magnitude in one
    pass, eq. 10-12 in one pass, and each adaptation's low-pass + Naka-Rushton gain + product
    in one pass."""

    lowpass_class = FusedLowPass
    contrast_lp: FusedLowPass
    motion_lp: FusedLowPass

    def magnitude(self, e_h: np.ndarray, e_v: np.ndarray, *, dt: float,
                  params: Mapping[str, Any], contrast_source: np.ndarray | None = None,
                  luminance: np.ndarray | float | None = None) -> np.ndarray:
        self.last = {}
        wrap = bool(params["wrap_columns"])
        shape = np.shape(e_h)
        eh3, ev3 = _kernels.as3d(e_h), _kernels.as3d(e_v)
        n_rows, n_cols = eh3.shape[-2:]
        scaled = bool(params["optical_scaling_enabled"])
        if scaled:
            alpha, beta = optical_scaling(n_rows, n_cols, params["os_offset"],
                                          self.heading_cols)
        else:
            alpha = beta = _ONE_BY_ONE
        r = np.empty_like(eh3)
        _kernels.magnitude(eh3, ev3, alpha, beta, scaled, r)
        flat = r.reshape(-1)

        if params["contrast_adaptation_enabled"]:
            if contrast_source is None:
                raise ValueError("contrast adaptation needs its intensity source image")
            src = _kernels.as3d(contrast_source)
            mode = params["ca_normaliser"]
            norm = None if mode == "source" else (1.0 if mode == "none" else luminance)
            if norm is None:
                norm = np.mean(np.abs(src), axis=(-2, -1))
            norm = np.asarray(norm, dtype=DTYPE).reshape(-1)
            if norm.size != src.shape[0]:       # one normaliser for every image
                norm = np.ascontiguousarray(np.broadcast_to(norm, (src.shape[0],)))
            lcf = np.empty_like(src)
            _kernels.local_contrast(src, neighbour_counts(n_rows, n_cols, wrap), norm, wrap,
                                    DTYPE(LCF_ORDINAL_WEIGHT), lcf)
            lcf = gaussian_fused(lcf, params["ca_fwhm_px"], wrap)
            gain = self._adapt(self.contrast_lp, lcf, flat, dt, params["ca_cutoff_hz"],
                               params["ca_semisat"], params["ca_exponent"])
            self.last["contrast_map"] = self.contrast_lp.state.reshape(shape)
            self.last["contrast_gain"] = gain.reshape(shape)

        if params["motion_adaptation_enabled"]:
            m = gaussian_fused(r, params["ma_fwhm_px"], wrap)
            gain = self._adapt(self.motion_lp, m, flat, dt, params["ma_cutoff_hz"],
                               params["ma_semisat"], params["ma_exponent"])
            self.last["motion_gain"] = gain.reshape(shape)

        if params["nonlinearity_enabled"]:
            n = params["nl_exponent"]
            code = _kernels.pow_code(n)
            if code == _kernels.POW_GENERAL:
                # a general exponent needs a transcendental pow: numpy's float32 pow is SIMD,
                # numba's scalar powf several times slower (tuned exponents land here)
                p = np.abs(flat, dtype=DTYPE)
                np.power(p, DTYPE(n), out=p)
                _kernels.naka_rushton_of_pow(p, DTYPE(abs(params["nl_semisat"]) ** n), flat)
            else:
                _kernels.naka_rushton(flat, DTYPE(abs(params["nl_semisat"]) ** n), code,
                                      DTYPE(n))
        return r.reshape(shape)

    @staticmethod
    def _adapt(lp: FusedLowPass, m: np.ndarray, r: np.ndarray, dt: float, cutoff_hz: float,
               semisat: float, exponent: float) -> np.ndarray:
        """Advance an adaptation low-pass by ``m``, return its gain ``1 - NR`` and apply it
        to the flat magnitude ``r`` in place."""
        code = _kernels.pow_code(exponent)
        s, a, init = lp.fused_state(m.shape, dt, tau_from_cutoff(cutoff_hz))
        gain = np.empty_like(m)
        if code == _kernels.POW_GENERAL:
            # the low-pass and |.| fused, the pow in numpy's SIMD float32 pow (see above),
            # then the gain and the product fused: the numbers of naka_rushton_gain
            g = gain.reshape(-1)
            _kernels.lowpass_abs(m.reshape(-1), s.reshape(-1), a, init, g)
            np.power(g, DTYPE(exponent), out=g)
            _kernels.gain_of_pow(g, DTYPE(semisat ** exponent), r)
            return gain
        _kernels.adapt_gain(m.reshape(-1), s.reshape(-1), a, init, DTYPE(semisat ** exponent),
                            code, DTYPE(exponent), r, gain.reshape(-1))
        return gain


class FusedLPTC(LPTC):
    """:class:`~ttimpact_ros.core.lptc.LPTC` with the batch blur of :func:`gaussian_fused`
    and the fused low-pass."""

    lowpass_class = FusedLowPass
    temporal: FusedLowPass

    def step(self, r: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        pooled = gaussian_fused(_kernels.as3d(r), params["lptc_fwhm_px"],
                                params["wrap_columns"]).reshape(np.shape(r))
        return self.temporal.step(pooled, dt, tau_from_cutoff(params["lptc_cutoff_hz"]))

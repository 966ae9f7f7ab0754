"""Optional fused per-pixel kernels (numba) for the pipeline's hot path: the kernels alone;
the stages that call them are the fused backend, :mod:`.fused`.

The stages are written in numpy/OpenCV (the reference); a step of algorithm #4 is ~100 array
passes, each bound by memory traffic and call overhead rather than arithmetic. These kernels
fuse the elementwise work of each stage into one pass over the batch (``(B, rows, cols)``
float32, C-contiguous) and compute the same expressions in the same order (no fastmath, so no
FMA contraction or reassociation), so they agree with the numpy path to float32 rounding --
on the development machine bit for bit (``test/test_core_fast.py`` checks rtol 1e-5).

* Spatial Gaussians must be OpenCV's to the bit: the pipeline's cascaded high-passes
  (``x - g LPF(x)``, ``y - w G(y)``, ``x - G(x)``) cancel most of their input, so a blur that
  differs from OpenCV's only by rounding still moves the LPTC output by up to ~5e-4
  (relative) in the first frames. :func:`separable_blur` reproduces the arithmetic of
  OpenCV's ``sepFilter2D`` (where its loops fuse multiply-adds and where not, by the
  ``llvm.fma`` intrinsic :func:`_fma`), and ``fused.gaussian_fused`` uses it for a
  geometry only once a probe matched OpenCV to the bit on this machine, else OpenCV. The
  readout's scipy prefilter has its copy the same way (:func:`scipy_gaussian_panorama`).
* Receptive-field means sum in numpy's pairwise order (:func:`field_means`), so they are
  ``np.mean``'s to the bit.

* numba is optional: :data:`AVAILABLE` says whether it is installed. Which backend a
  pipeline runs is chosen once, when it is built (:func:`ttimpact_ros.core.backend.resolve_backend`:
  numba when available unless ``TTIMPACT_NUMBA=0``); nothing here switches at run time.
* Transcendental ``pow`` stays in numpy (its float32 ``pow`` is SIMD; numba's scalar ``powf``
  is ~10x slower); the exponents 1, 2, 0.5 and 1.5 (the schema defaults) are special-cased
  here, and for any other exponent (the tuned presets') the fused MLI hands the pow to numpy.
* Kernels are compiled lazily on first call and cached on disk (``cache=True``), so importing
  the package costs nothing and later processes skip compilation.
* ``error_model="numpy"``: a float division by zero gives inf/nan as in numpy instead of
  raising (the photoreceptor relies on ``s / 0 = inf``).
"""
from __future__ import annotations

import math

import contextlib
import sys
from typing import Iterator

import numpy as np

try:  # pragma: no cover - exercised implicitly by whichever environment runs the tests
    import numba
except ImportError:  # pragma: no cover
    numba = None

#: numba is importable, so the kernels compile (an import-time fact; the backend choice is
#: :func:`ttimpact_ros.core.backend.resolve_backend`'s).
AVAILABLE: bool = numba is not None

#: The interpolation readout's release (``interp_products``): a pixel's gradient counts as
#: gone when the largest ``I_x^2`` within this many columns either side of it is small
#: against its low-passed ``I_x^2``. Two columns: a texture whose period is at least five
#: columns keeps a crest within reach at every phase, so a passing trough is no release.
RELEASE_RADIUS_PX: int = 2

#: Exponent codes for ``_abs_pow``: the presets' exponents without a transcendental pow.
POW_GENERAL, POW_1, POW_2, POW_HALF, POW_1_5 = 0, 1, 2, 3, 4


_POW_CODES: dict[float, int] = {1.0: POW_1, 2.0: POW_2, 0.5: POW_HALF, 1.5: POW_1_5}


def pow_code(exponent: float) -> int:
    return _POW_CODES.get(float(exponent), POW_GENERAL)


def as3d(x: np.ndarray) -> np.ndarray:
    """C-contiguous float32 ``(B, rows, cols)`` view/copy of a single image or a batch."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    return x.reshape((1,) + x.shape) if x.ndim == 2 else x


def _identity(**_kw):  # pragma: no cover - used only when numba is missing
    def deco(fn):
        return fn
    return deco


_jit = numba.njit if numba is not None else _identity
_OPTS = dict(cache=True, nogil=True, error_model="numpy", boundscheck=False)


if numba is not None:
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def _fma(typingctx, a, b, c):  # pragma: no cover - compiled, not traced
        """``a * b + c`` rounded once (``llvm.fma.f32``), as OpenCV's FMA loops compute it;
        numba contracts nothing by itself (no fastmath), so a fused multiply-add is asked
        for by name."""
        sig = numba.types.float32(numba.types.float32, numba.types.float32,
                                  numba.types.float32)

        def codegen(context, builder, signature, args):
            import llvmlite.ir as ir     # lazy: llvmlite comes with numba, needed only here
            f32 = ir.FloatType()
            fn = cgutils.get_or_insert_function(builder.module,
                                                ir.FunctionType(f32, [f32, f32, f32]),
                                                "llvm.fma.f32")
            return builder.call(fn, args)
        return sig, codegen
else:  # pragma: no cover - the kernels then run as plain Python and are never used
    def _fma(a, b, c):
        return a * b + c


@_jit(inline="always", **_OPTS)
def _abs_pow(x, code, exponent):
    """``|x|^n`` exactly as ``filters._abs_power`` computes it for the special exponents."""
    ax = abs(x)
    if code == 1:
        return ax
    if code == 2:
        return ax * ax
    if code == 3:
        return math.sqrt(ax)
    if code == 4:
        return ax * math.sqrt(ax)
    return ax ** exponent


@_jit(**_OPTS)
def lowpass(x, s, a, init):
    """First-order low-pass ``s += a * (x - s)`` in place over flat arrays (``s = x`` on init)."""
    n = x.size
    if init:
        for i in range(n):
            s[i] = x[i]
    else:
        for i in range(n):
            s[i] += a * (x[i] - s[i])


@_jit(**_OPTS)
def photoreceptor(x, s_tr, s_ad, a_tr, a_ad, init_tr, init_ad, scale, dark, ratio):
    """Transduction and adaptation low-passes, then ``ratio = (s_ad * k + dark) / max(I, 0)``
    (the base of the Naka-Rushton ``1 / (1 + ratio^n)``; the pow stays in numpy)."""
    zero = np.float32(0.0)
    for i in range(x.size):
        if init_tr:
            t = x[i]
        else:
            t = s_tr[i] + a_tr * (x[i] - s_tr[i])
        s_tr[i] = t
        if init_ad:
            s_ad[i] = t
        else:
            s_ad[i] += a_ad * (t - s_ad[i])
        r = s_ad[i] * scale
        r += dark
        ratio[i] = r / max(t, zero)


@_jit(**_OPTS)
def reciprocal_1p(x):
    """``x = 1 / (1 + x)`` in place (the photoreceptor's ``1 / (1 + (s / I)^n)``)."""
    one = np.float32(1.0)
    for i in range(x.size):
        x[i] = one / (x[i] + one)


@_jit(**_OPTS)
def lamina_pre(x, s, a, init, g, y):
    """The lamina's temporal low-pass and relaxed high-pass ``y = x - g * LPF(x)``."""
    for i in range(x.size):
        if init:
            s[i] = x[i]
        else:
            s[i] += a * (x[i] - s[i])
        y[i] = x[i] - g * s[i]


@_jit(**_OPTS)
def lamina_post(y, surround, w, gain):
    """Centre-surround high-pass, linear gain, clip to [-1, 1], in place on ``y``. (In place
    by signature, not by passing ``y`` twice: aliased in/out arrays make LLVM's runtime overlap
    check fall back to the scalar loop.)"""
    lo, hi = np.float32(-1.0), np.float32(1.0)
    for i in range(y.size):
        v = (y[i] - w * surround[i]) * gain
        y[i] = min(max(v, lo), hi)


@_jit(**_OPTS)
def emd_delay(x, blurred, s, a, init, h, highpass):
    """Ideal high-pass ``h = x - G(x)`` (when enabled) and the delay-arm low-pass of ``h``."""
    for i in range(x.size):
        v = x[i] - blurred[i] if highpass else x[i]
        h[i] = v
        if init:
            s[i] = v
        else:
            s[i] += a * (v - s[i])


@_jit(inline="always", **_OPTS)
def _corr_px(d, u, b, iu, i, idn, jl, j, jr, kx, ky):
    xu = kx[0, 0] * u[b, iu, jl] + kx[0, 1] * u[b, iu, j] + kx[0, 2] * u[b, iu, jr] \
        + kx[1, 0] * u[b, i, jl] + kx[1, 1] * u[b, i, j] + kx[1, 2] * u[b, i, jr] \
        + kx[2, 0] * u[b, idn, jl] + kx[2, 1] * u[b, idn, j] + kx[2, 2] * u[b, idn, jr]
    xd = kx[0, 0] * d[b, iu, jl] + kx[0, 1] * d[b, iu, j] + kx[0, 2] * d[b, iu, jr] \
        + kx[1, 0] * d[b, i, jl] + kx[1, 1] * d[b, i, j] + kx[1, 2] * d[b, i, jr] \
        + kx[2, 0] * d[b, idn, jl] + kx[2, 1] * d[b, idn, j] + kx[2, 2] * d[b, idn, jr]
    yu = ky[0, 0] * u[b, iu, jl] + ky[0, 1] * u[b, iu, j] + ky[0, 2] * u[b, iu, jr] \
        + ky[1, 0] * u[b, i, jl] + ky[1, 1] * u[b, i, j] + ky[1, 2] * u[b, i, jr] \
        + ky[2, 0] * u[b, idn, jl] + ky[2, 1] * u[b, idn, j] + ky[2, 2] * u[b, idn, jr]
    yd = ky[0, 0] * d[b, iu, jl] + ky[0, 1] * d[b, iu, j] + ky[0, 2] * d[b, iu, jr] \
        + ky[1, 0] * d[b, i, jl] + ky[1, 1] * d[b, i, j] + ky[1, 2] * d[b, i, jr] \
        + ky[2, 0] * d[b, idn, jl] + ky[2, 1] * d[b, idn, j] + ky[2, 2] * d[b, idn, jr]
    dp = d[b, i, j]
    up = u[b, i, j]
    return dp * xu - up * xd, dp * yu - up * yd


@_jit(**_OPTS)
def correlate(d, u, kx, ky, wrap, e_h, e_v):
    """HR-EMD energies ``E = D * (K * u) - u * (K * D)`` for the 3 x 3 projection kernels
    ``K_x``, ``K_y`` (emd.correlate); rows replicate, columns wrap or replicate. The two edge
    columns are done apart so the interior loop has no branches (SIMD)."""
    nb, nr, nc = d.shape
    for b in range(nb):
        for i in range(nr):
            iu = max(i - 1, 0)
            idn = min(i + 1, nr - 1)
            for j in range(1, nc - 1):
                e_h[b, i, j], e_v[b, i, j] = _corr_px(d, u, b, iu, i, idn, j - 1, j, j + 1,
                                                      kx, ky)
            e_h[b, i, 0], e_v[b, i, 0] = _corr_px(d, u, b, iu, i, idn, nc - 1 if wrap else 0,
                                                  0, 1, kx, ky)
            e_h[b, i, nc - 1], e_v[b, i, nc - 1] = _corr_px(
                d, u, b, iu, i, idn, nc - 2, nc - 1, 0 if wrap else nc - 1, kx, ky)


@_jit(inline="always", **_OPTS)
def _lcf_px(img, b, iu, i, idn, jl, j, jr, ordinal_w, count, nm):
    p = img[b, i, j]
    c_nn = abs(img[b, i, jr] - p) + abs(p - img[b, i, jl])
    c_nn += abs(img[b, idn, j] - p)
    c_nn += abs(p - img[b, iu, j])
    c_nnn = abs(img[b, idn, jr] - p) + abs(p - img[b, iu, jl])
    c_nnn += abs(img[b, idn, jl] - p)
    c_nnn += abs(p - img[b, iu, jr])
    c_nnn *= ordinal_w
    v = (c_nn + c_nnn) / count
    return v / nm


@_jit(**_OPTS)
def local_contrast(img, counts, norm, wrap, ordinal_w, out):
    """Local contrast factor (eq. 10-12), summed in mli.local_contrast_factor's order.

    ``norm`` is one normaliser per image; a non-positive one gives a zero map."""
    nb, nr, nc = img.shape
    for b in range(nb):
        nm = norm[b]
        if not nm > 0:
            out[b] = 0.0
            continue
        for i in range(nr):
            iu = max(i - 1, 0)
            idn = min(i + 1, nr - 1)
            for j in range(1, nc - 1):
                out[b, i, j] = _lcf_px(img, b, iu, i, idn, j - 1, j, j + 1, ordinal_w,
                                       counts[i, j], nm)
            out[b, i, 0] = _lcf_px(img, b, iu, i, idn, nc - 1 if wrap else 0, 0, 1, ordinal_w,
                                   counts[i, 0], nm)
            out[b, i, nc - 1] = _lcf_px(img, b, iu, i, idn, nc - 2, nc - 1,
                                        0 if wrap else nc - 1, ordinal_w, counts[i, nc - 1], nm)


@_jit(**_OPTS)
def magnitude(e_h, e_v, alpha, beta, scaled, r):
    """Optical scaling by division (eq. 6-9) and the polar magnitude ``hypot(E_h, E_v)``.

    The hypot is taken in float64 (no overflow/underflow of the squares), then rounded."""
    nb, nr, nc = e_h.shape
    for b in range(nb):
        for i in range(nr):
            if scaled:
                for j in range(nc):
                    hd = np.float64(e_h[b, i, j] / alpha[i, j])
                    vd = np.float64(e_v[b, i, j] / beta[i, j])
                    r[b, i, j] = np.float32(math.sqrt(hd * hd + vd * vd))
            else:
                for j in range(nc):
                    hd = np.float64(e_h[b, i, j])
                    vd = np.float64(e_v[b, i, j])
                    r[b, i, j] = np.float32(math.sqrt(hd * hd + vd * vd))


@_jit(inline="always", **_OPTS)
def _lp_gain(m, s, a, init, sn, code, exponent, r, gain, i):
    if init:
        s[i] = m[i]
    else:
        s[i] += a * (m[i] - s[i])
    g = sn / (_abs_pow(s[i], code, exponent) + sn)
    gain[i] = g
    r[i] = r[i] * g


@_jit(**_OPTS)
def adapt_gain(m, s, a, init, sn, code, exponent, r, gain):
    """Temporal low-pass of an adaptation map, its Naka-Rushton gain
    ``s^n / (|LPF(m)|^n + s^n)`` and ``r *= gain`` (contrast and motion adaptation). One loop
    per exponent code so each is branch-free (SIMD)."""
    n = m.size
    if code == POW_1:
        for i in range(n):
            _lp_gain(m, s, a, init, sn, POW_1, exponent, r, gain, i)
    elif code == POW_2:
        for i in range(n):
            _lp_gain(m, s, a, init, sn, POW_2, exponent, r, gain, i)
    elif code == POW_HALF:
        for i in range(n):
            _lp_gain(m, s, a, init, sn, POW_HALF, exponent, r, gain, i)
    elif code == POW_1_5:
        for i in range(n):
            _lp_gain(m, s, a, init, sn, POW_1_5, exponent, r, gain, i)
    else:
        for i in range(n):
            _lp_gain(m, s, a, init, sn, POW_GENERAL, exponent, r, gain, i)


@_jit(inline="always", **_OPTS)
def _nr(x, sn, code, exponent, i):
    xn = _abs_pow(x[i], code, exponent)
    x[i] = xn / (xn + sn)


@_jit(**_OPTS)
def naka_rushton(x, sn, code, exponent):
    """Nonlinearity adjustment ``|x|^n / (|x|^n + s^n)`` in place (see lamina_post on why)."""
    n = x.size
    if code == POW_1:
        for i in range(n):
            _nr(x, sn, POW_1, exponent, i)
    elif code == POW_2:
        for i in range(n):
            _nr(x, sn, POW_2, exponent, i)
    elif code == POW_HALF:
        for i in range(n):
            _nr(x, sn, POW_HALF, exponent, i)
    elif code == POW_1_5:
        for i in range(n):
            _nr(x, sn, POW_1_5, exponent, i)
    else:
        for i in range(n):
            _nr(x, sn, POW_GENERAL, exponent, i)


@_jit(**_OPTS)
def lowpass_abs(x, s, a, init, out):
    """The low-pass ``s += a * (x - s)`` (``s = x`` on init) and ``out = |s|``: the base of
    an adaptation gain whose general-exponent pow numpy takes next (:func:`gain_of_pow`)."""
    for i in range(x.size):
        if init:
            s[i] = x[i]
        else:
            s[i] += a * (x[i] - s[i])
        out[i] = abs(s[i])


@_jit(**_OPTS)
def gain_of_pow(p, sn, r):
    """From ``p = |LPF(m)|^n``: the gain ``p = s^n / (p + s^n)`` in place and ``r *= p``
    (``filters.naka_rushton_gain`` and the product, in its order)."""
    for i in range(p.size):
        g = sn / (p[i] + sn)
        p[i] = g
        r[i] = r[i] * g


@_jit(**_OPTS)
def naka_rushton_of_pow(p, sn, x):
    """From ``p = |x|^n``: ``x = p / (p + s^n)`` (``filters.naka_rushton``, in its order)."""
    for i in range(p.size):
        x[i] = p[i] / (p[i] + sn)


@_jit(**_OPTS)
def pad_for_blur(x, radius, wrap, p):
    """Copy each image of ``x`` into ``p`` (``(B, rows + 2 radius, cols + 2 lo)``, ``lo =
    radius`` when wrapping, else 0) with ``lo`` wrapped columns either side and ``radius``
    replicated rows above and below: one pass instead of five numpy slice copies."""
    nb, nr, nc = x.shape
    lo = p.shape[2] - nc
    lo //= 2
    for b in range(nb):
        for pi in range(nr + 2 * radius):
            i = min(max(pi - radius, 0), nr - 1)
            for j in range(nc):
                p[b, pi, lo + j] = x[b, i, j]
            if wrap:
                for j in range(lo):
                    p[b, pi, j] = x[b, i, (j - lo) % nc]
                    p[b, pi, lo + nc + j] = x[b, i, j % nc]


@_jit(inline="always", **_OPTS)
def _block_sum(x, row, idx, start, n):
    """numpy's ``pairwise_sum`` of at most 128 terms (float64): below 8 one by one, else
    eight running sums combined as ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``,
    then the terms past the last multiple of 8."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += np.float64(x[row, idx[start + i]])
        return res
    r0 = np.float64(x[row, idx[start]])
    r1 = np.float64(x[row, idx[start + 1]])
    r2 = np.float64(x[row, idx[start + 2]])
    r3 = np.float64(x[row, idx[start + 3]])
    r4 = np.float64(x[row, idx[start + 4]])
    r5 = np.float64(x[row, idx[start + 5]])
    r6 = np.float64(x[row, idx[start + 6]])
    r7 = np.float64(x[row, idx[start + 7]])
    i = 8
    while i < n - (n % 8):
        k = start + i
        r0 += np.float64(x[row, idx[k]])
        r1 += np.float64(x[row, idx[k + 1]])
        r2 += np.float64(x[row, idx[k + 2]])
        r3 += np.float64(x[row, idx[k + 3]])
        r4 += np.float64(x[row, idx[k + 4]])
        r5 += np.float64(x[row, idx[k + 5]])
        r6 += np.float64(x[row, idx[k + 6]])
        r7 += np.float64(x[row, idx[k + 7]])
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += np.float64(x[row, idx[start + i]])
        i += 1
    return res


@_jit(**_OPTS)
def _pairwise_sum(x, row, idx, start, n):
    """float64 sum of ``x[row, idx[start:start + n]]`` in numpy's pairwise order (the
    ``pairwise_sum`` of ``np.add.reduce``): blocks of up to 128 terms (:func:`_block_sum`),
    a longer run as the sum of its two halves, split at a multiple of 8 -- the recursion
    walked with an explicit stack (IEEE addition commutes, so only the grouping matters)."""
    if n <= 128:
        return _block_sum(x, row, idx, start, n)
    seg_start = np.empty(64, np.int64)
    seg_n = np.empty(64, np.int64)
    seg_done = np.empty(64, np.bool_)
    vals = np.empty(64, np.float64)
    top, nv = 1, 0
    seg_start[0], seg_n[0], seg_done[0] = start, n, False
    while top > 0:
        top -= 1
        s0, m, done = seg_start[top], seg_n[top], seg_done[top]
        if m <= 128:
            vals[nv] = _block_sum(x, row, idx, s0, m)
            nv += 1
        elif done:
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
        else:
            m2 = m // 2
            m2 -= m2 % 8
            seg_start[top], seg_n[top], seg_done[top] = s0, m, True
            seg_start[top + 1], seg_n[top + 1], seg_done[top + 1] = s0 + m2, m - m2, False
            seg_start[top + 2], seg_n[top + 2], seg_done[top + 2] = s0, m2, False
            top += 3
    return vals[0]


@_jit(**_OPTS)
def field_means(x, idx, offsets, out):
    """Every receptive field's mean of every map in one pass: ``x`` is ``(maps, pixels)``
    (float32 or float64), field ``f`` reads the flat pixels ``idx[offsets[f]:offsets[f + 1]]``; ``out[f, m]`` is
    the float64 mean, numpy's ``x[m, idx[...]].mean(dtype=float64)`` to the bit."""
    for f in range(offsets.size - 1):
        start = offsets[f]
        n = offsets[f + 1] - start
        for m in range(x.shape[0]):
            out[f, m] = _pairwise_sum(x, m, idx, start, n) / n


@_jit(**_OPTS)
def field_means_maps(x, idx, offsets, out):
    """:func:`field_means` to the bit, faster for several maps: a window of at most 128
    pixels reads each index once for every map (eight running sums per map, as
    :func:`_block_sum` keeps them), a larger one goes through :func:`_pairwise_sum` map by
    map. One or two maps are faster through :func:`field_means` (1.9 against 2.9 us for
    the processor's 17 fields on one map), more here (the readout's 48 windows on its six
    maps 12 against 19 us, the 17 fields on 32 maps 20 against 53 us)."""
    nm = x.shape[0]
    acc = np.empty((8, nm))
    res = np.empty(nm)
    for f in range(offsets.size - 1):
        start = offsets[f]
        n = offsets[f + 1] - start
        if n > 128:
            for m in range(nm):
                out[f, m] = _pairwise_sum(x, m, idx, start, n) / n
            continue
        if n < 8:
            for m in range(nm):
                res[m] = 0.0
            for i in range(n):
                j = idx[start + i]
                for m in range(nm):
                    res[m] += np.float64(x[m, j])
        else:
            for k in range(8):
                j = idx[start + k]
                for m in range(nm):
                    acc[k, m] = np.float64(x[m, j])
            i = 8
            while i < n - (n % 8):
                for k in range(8):
                    j = idx[start + i + k]
                    for m in range(nm):
                        acc[k, m] += np.float64(x[m, j])
                i += 8
            for m in range(nm):
                res[m] = ((acc[0, m] + acc[1, m]) + (acc[2, m] + acc[3, m])) + \
                    ((acc[4, m] + acc[5, m]) + (acc[6, m] + acc[7, m]))
            while i < n:
                j = idx[start + i]
                for m in range(nm):
                    res[m] += np.float64(x[m, j])
                i += 1
        for m in range(nm):
            out[f, m] = res[m] / n


def warm_field_means() -> None:
    """Compile (or load from numba's cache) the field-means kernels for the maps the
    processor reads: float32 through both (the pipeline's fields, the readout's six maps)
    and float64 through :func:`field_means` (the blank-view rules' two maps, image and
    square): otherwise the first frame that reads one of them -- the readout's first full
    buffer -- stalls for the compilation (1.4 s seen)."""
    idx, offsets = np.zeros(1, np.intp), np.array([0, 1], np.intp)
    out = np.empty((1, 3))
    x = np.zeros((3, 1), np.float32)
    field_means(x, idx, offsets, out)
    field_means_maps(x, idx, offsets, out)
    field_means(x.astype(np.float64), idx, offsets, out)


def field_means_any(x: np.ndarray, idx: np.ndarray, offsets: np.ndarray,
                    out: np.ndarray) -> None:
    """:func:`field_means` or :func:`field_means_maps`, whichever is faster for the number
    of maps in ``x`` (the same numbers)."""
    (field_means_maps if x.shape[0] > 2 else field_means)(x, idx, offsets, out)


@_jit(**_OPTS)
def separable_blur(x, k, wrap, out):
    """The spatial Gaussian of each image of ``x`` (``(B, rows, cols)``) with the symmetric
    1-D kernel ``k``, in the arithmetic of OpenCV's ``sepFilter2D`` (CV_32F) on the image
    padded by ``len(k) // 2`` wrapped columns when ``wrap``, rows and the padded columns
    replicating their edge: rows first, ``s = x_0 k_0``, then ``s += x_t k_t`` in kernel
    order; columns ``s = x_c k_c + 0``, then ``s += (x_{+t} + x_{-t}) k_t``. OpenCV's vector
    loops fuse each multiply-add (FMA) over the first multiple of 4 (rows) or 8 (columns)
    of the padded width; its tail loops do not, but for the last taps of a row
    (:func:`_blur_row_tail`); so do these. Whether this is OpenCV's result
    to the bit depends on the CPU OpenCV dispatched to, which
    :func:`ttimpact_ros.core.fused.gaussian_fused` checks once per geometry.

    Both passes run as flat loops over all rows (rows ``E`` apart, the extended width), so
    they vectorise without per-row remainders; the few tail columns are then recomputed
    without fusing."""
    nb, nr, nc = x.shape
    nk = k.size
    r = nk // 2
    lo = r if wrap else 0
    w = nc + 2 * lo
    ew = w + 2 * r
    row_fma = min(max((w // 4) * 4 - lo, 0), nc)
    col_fma = min(max((w // 8) * 8 - lo, 0), nc)
    # the source column of each tap position (the padded row, extended by replication),
    # needed only when the wrap is wider than the image (integer modulo is slow)
    src = np.empty(ew if lo > nc else 0, dtype=np.intp)
    for e in range(src.size):
        src[e] = (min(max(e - r, 0), w - 1) - lo) % nc
    ext = np.empty(nr * ew, dtype=np.float32)
    tmp = np.empty((nr + 2 * r) * ew, dtype=np.float32)     # r replicated rows either side
    acc = np.empty(nr * ew, dtype=np.float32)
    n_flat = (nr - 1) * ew + nc
    base = r * ew
    for b in range(nb):
        for i in range(nr):
            row = x[b, i]
            dst = ext[i * ew:(i + 1) * ew]
            if lo <= nc:             # contiguous copies: the wrapped row, then the edges
                mid = dst[r:r + w]
                for j in range(lo):
                    mid[j] = row[nc - lo + j]
                    mid[lo + nc + j] = row[j]
                for j in range(nc):
                    mid[lo + j] = row[j]
                for e in range(r):
                    dst[e] = mid[0]
                    dst[r + w + e] = mid[w - 1]
            else:
                for e in range(ew):
                    dst[e] = row[src[e]]
        _blur_rows(ext, k, lo, n_flat, tmp[base:])
        for i in range(nr):
            for j in range(row_fma, nc):
                _blur_row_tail(ext, k, i * ew + j + lo, tmp, base + i * ew + j)
        first = tmp[base:base + nc]
        last = tmp[base + (nr - 1) * ew:base + (nr - 1) * ew + nc]
        for e in range(r):
            top = tmp[e * ew:e * ew + nc]
            bottom = tmp[base + (nr + e) * ew:base + (nr + e) * ew + nc]
            for j in range(nc):
                top[j] = first[j]
                bottom[j] = last[j]
        _blur_columns(tmp, k, ew, n_flat, acc)
        for i in range(nr):
            for j in range(col_fma, nc):
                _blur_column_tail(tmp, k, base + i * ew + j, ew, acc, i * ew + j)
            res = out[b, i]
            a = acc[i * ew:i * ew + nc]
            for j in range(nc):
                res[j] = a[j]


@_jit(inline="always", **_OPTS)
def _blur_rows(ext, k, lo, n, tmp):
    """The row pass, every tap fused: ``tmp[p] = sum_t ext[p + lo + t] k[t]``."""
    # (slices, not offset indices: LLVM vectorises ``a[p] op b[p]`` but not ``b[p + off]``)
    k0 = k[0]
    dst = tmp[:n]
    e = ext[lo:lo + n]
    for p in range(n):
        dst[p] = e[p] * k0
    t = 1
    while t + 8 <= k.size:           # eight taps a pass (in tap order): fewer passes over dst
        k1, k2, k3, k4 = k[t], k[t + 1], k[t + 2], k[t + 3]
        k5, k6, k7, k8 = k[t + 4], k[t + 5], k[t + 6], k[t + 7]
        e1 = ext[lo + t:lo + t + n]
        e2 = ext[lo + t + 1:lo + t + 1 + n]
        e3 = ext[lo + t + 2:lo + t + 2 + n]
        e4 = ext[lo + t + 3:lo + t + 3 + n]
        e5 = ext[lo + t + 4:lo + t + 4 + n]
        e6 = ext[lo + t + 5:lo + t + 5 + n]
        e7 = ext[lo + t + 6:lo + t + 6 + n]
        e8 = ext[lo + t + 7:lo + t + 7 + n]
        for p in range(n):
            v = _fma(e4[p], k4, _fma(e3[p], k3, _fma(e2[p], k2, _fma(e1[p], k1, dst[p]))))
            dst[p] = _fma(e8[p], k8, _fma(e7[p], k7, _fma(e6[p], k6, _fma(e5[p], k5, v))))
        t += 8
    while t + 4 <= k.size:
        k1, k2, k3, k4 = k[t], k[t + 1], k[t + 2], k[t + 3]
        e1 = ext[lo + t:lo + t + n]
        e2 = ext[lo + t + 1:lo + t + 1 + n]
        e3 = ext[lo + t + 2:lo + t + 2 + n]
        e4 = ext[lo + t + 3:lo + t + 3 + n]
        for p in range(n):
            dst[p] = _fma(e4[p], k4, _fma(e3[p], k3, _fma(e2[p], k2, _fma(e1[p], k1,
                                                                            dst[p]))))
        t += 4
    while t < k.size:
        kt = k[t]
        e = ext[lo + t:lo + t + n]
        for p in range(n):
            dst[p] = _fma(e[p], kt, dst[p])
        t += 1


@_jit(inline="always", **_OPTS)
def _blur_row_tail(ext, k, e0, tmp, p):
    """One output of the row pass in OpenCV's scalar tail, as its compiled loop computes it
    (measured: taps in groups of four unfused, the remaining taps fused)."""
    s = ext[e0] * k[0]
    t = 1
    while t + 4 <= k.size:
        for u in range(t, t + 4):
            s = s + ext[e0 + u] * k[u]
        t += 4
    while t < k.size:
        s = _fma(ext[e0 + t], k[t], s)
        t += 1
    tmp[p] = s


@_jit(inline="always", **_OPTS)
def _blur_columns(tmp, k, ew, n, acc):
    """The column pass, every tap fused, as flat loops over all rows: ``tmp`` holds the
    row-blurred image from its row ``r`` on, with ``r`` copies of the first row above and of
    the last row below (the replicated border), so no row needs its own case."""
    r = k.size // 2
    kc = k[r]
    zero = np.float32(0.0)
    base = r * ew
    dst = acc[:n]
    c = tmp[base:base + n]
    for p in range(n):
        dst[p] = c[p] * kc + zero
    t = 1
    while t + 4 <= r + 1:            # four taps a pass, in tap order
        k1, k2, k3, k4 = k[r + t], k[r + t + 1], k[r + t + 2], k[r + t + 3]
        u1 = tmp[base + t * ew:base + t * ew + n]
        v1 = tmp[base - t * ew:base - t * ew + n]
        u2 = tmp[base + (t + 1) * ew:base + (t + 1) * ew + n]
        v2 = tmp[base - (t + 1) * ew:base - (t + 1) * ew + n]
        u3 = tmp[base + (t + 2) * ew:base + (t + 2) * ew + n]
        v3 = tmp[base - (t + 2) * ew:base - (t + 2) * ew + n]
        u4 = tmp[base + (t + 3) * ew:base + (t + 3) * ew + n]
        v4 = tmp[base - (t + 3) * ew:base - (t + 3) * ew + n]
        for p in range(n):
            v = _fma(u2[p] + v2[p], k2, _fma(u1[p] + v1[p], k1, dst[p]))
            dst[p] = _fma(u4[p] + v4[p], k4, _fma(u3[p] + v3[p], k3, v))
        t += 4
    while t <= r:
        kt = k[r + t]
        u = tmp[base + t * ew:base + t * ew + n]
        v = tmp[base - t * ew:base - t * ew + n]
        for p in range(n):
            dst[p] = _fma(u[p] + v[p], kt, dst[p])
        t += 1


@_jit(inline="always", **_OPTS)
def _blur_column_tail(tmp, k, q, ew, acc, p):
    """One output of the column pass in OpenCV's scalar tail (nothing fused), at ``tmp``
    index ``q`` (the padded layout of :func:`_blur_columns`)."""
    r = k.size // 2
    s = tmp[q] * k[r] + np.float32(0.0)
    for t in range(1, r + 1):
        s = s + (tmp[q + t * ew] + tmp[q - t * ew]) * k[r + t]
    acc[p] = s


@_jit(**_OPTS)
def scipy_gaussian_panorama(x, w, out):
    """``scipy.ndimage.gaussian_filter1d`` of a float32 image along its columns (``mode
    "wrap"``), then along its rows (``"nearest"``), with scipy's weights ``w`` (float64,
    ``2 r + 1``), in the arithmetic of scipy's ``correlate1d`` for a symmetric kernel: each
    line in float64, ``s = x_c w_c``, then ``s += (x_{c-t} + x_{c+t}) w_{r-t}`` from the
    outermost pair in, rounded to float32 after each pass. Computed one tap at a time over
    a whole row (same order per pixel, vectorised across the row)."""
    nr, nc = x.shape
    r = w.size // 2
    line = np.empty(nc + 2 * r, dtype=np.float64)
    acc = np.empty(nc, dtype=np.float64)
    tmp = np.empty((nr, nc), dtype=np.float32)
    wc = w[r]
    src = np.empty(nc + 2 * r, dtype=np.intp)
    for e in range(nc + 2 * r):
        src[e] = (e - r) % nc
    for i in range(nr):
        row = x[i]
        for e in range(nc + 2 * r):
            line[e] = row[src[e]]
        c = line[r:r + nc]
        for j in range(nc):
            acc[j] = c[j] * wc
        for t in range(r, 0, -1):
            a = line[r - t:r - t + nc]
            b = line[r + t:r + t + nc]
            wt = w[r - t]
            for j in range(nc):
                acc[j] += (a[j] + b[j]) * wt
        for j in range(nc):
            tmp[i, j] = np.float32(acc[j])
    for i in range(nr):
        c = tmp[i]
        for j in range(nc):
            acc[j] = np.float64(c[j]) * wc
        for t in range(r, 0, -1):
            a = tmp[max(i - t, 0)]
            b = tmp[min(i + t, nr - 1)]
            wt = w[r - t]
            for j in range(nc):
                acc[j] += (np.float64(a[j]) + np.float64(b[j])) * wt
        o = out[i]
        for j in range(nc):
            o[j] = np.float32(acc[j])


@_jit(inline="always", **_OPTS)
def _row_taps(taps, ext, start, out):
    """``out[j] = sum_t taps[t] ext[start + t + j]``, one unit-stride pass per tap (what LLVM
    vectorises)."""
    n = out.size
    out[:] = 0.0
    for t in range(taps.size):
        tap, src = taps[t], ext[start + t:start + t + n]
        for j in range(n):
            out[j] += tap * src[j]


# one numba pass over the rows: a helper per product would re-read the row buffers
# long: every product's update inline, the fused loop's point
@_jit(**_OPTS)
def interp_products(img, old, pre, d1, d2, scol, wcol, avg, a, init, edges, a_release,
                    release_ratio):
    """The interpolation readout's per-pixel least-squares products, low-passed in place
    (:class:`~ttimpact_ros.core.interpolation.GradientFlow`): with ``I_t = pre * (img -
    old)`` (the column correlation by ``pre``; the plain difference when ``pre`` is empty),
    ``I_x = d1 * mean`` and ``I_xx = d2 * mean`` of ``mean = (img + old) / 2`` (columns
    circular), ``avg[0..2] = scol I_x I_t, I_x^2, I_t^2``, then, when ``d2`` is not empty,
    ``avg[3] = I_xx^2``, and last ``I_x^2 wcol`` (``scol``, ``wcol``: one float32 per column,
    the sign of translation's flow and the ``|sin|`` of the column's azimuth in the camera),
    each advanced by ``avg += a (p - avg)`` (set to ``p`` on ``init``). With ``edges`` a
    pixel whose gradient lies within about 18 deg of the vertical (``9 I_x^2 < I_y^2``,
    ``I_y`` the central difference of ``mean`` down the rows, one-sided at the first and
    last) adds 0 to every product, and the last but one map is the share of the pixel's
    frames that counted (low-passed 1 or 0). With ``release_ratio`` > 0 a pixel whose
    largest ``I_x^2`` within :data:`RELEASE_RADIUS_PX` columns is below ``release_ratio``
    times its low-passed ``I_x^2`` advances every product by ``a_release`` instead of ``a``
    (the release of a gradient that has left; ``GradientFlow``'s ``release_tau_s``). All
    taps have odd length; ``img``, ``old`` are ``(rows, cols)`` float32."""
    nr, nc = img.shape
    hp, h1, h2 = pre.size // 2, d1.size // 2, d2.size // 2
    h = max(hp, max(h1, h2))
    w = nc + 2 * h
    diff = np.empty(w, np.float32)
    mean = np.empty(w, np.float32)
    it = np.empty(nc, np.float32)
    ix = np.empty(nc, np.float32)
    ixx = np.empty(nc, np.float32)
    cw = np.ones(nc, np.float32)
    aj = np.full(nc, a, np.float32)      # each pixel's low-pass step this row
    rr = RELEASE_RADIUS_PX
    e2 = np.empty(nc + 2 * rr, np.float32)   # I_x^2 with rr columns wrapped either side
    half = np.float32(0.5)
    nine = np.float32(9.0)
    one, zero = np.float32(1.0), np.float32(0.0)
    # row by row: the padded rows, then each filter tap by tap (:func:`_row_taps`)
    for i in range(nr):
        x, y = img[i], old[i]
        for e in range(h):
            diff[e] = x[nc - h + e] - y[nc - h + e]
            mean[e] = half * (x[nc - h + e] + y[nc - h + e])
            diff[h + nc + e] = x[e] - y[e]
            mean[h + nc + e] = half * (x[e] + y[e])
        dm, mm = diff[h:h + nc], mean[h:h + nc]
        for j in range(nc):
            dm[j] = x[j] - y[j]
            mm[j] = half * (x[j] + y[j])
        if pre.size:
            _row_taps(pre, diff, h - hp, it)
        else:
            it[:] = dm
        _row_taps(d1, mean, h - h1, ix)
        if edges:
            up = i - 1 if i > 0 else i
            dn = i + 1 if i < nr - 1 else i
            k = half / np.float32(dn - up) if dn > up else np.float32(0.0)
            xu, yu, xd, yd = img[up], old[up], img[dn], old[dn]
            for j in range(nc):
                iy = k * ((xd[j] + yd[j]) - (xu[j] + yu[j]))
                cw[j] = zero if nine * ix[j] * ix[j] < iy * iy else one
        a0, a1, a2 = avg[0, i], avg[1, i], avg[2, i]
        if release_ratio > 0 and not init:
            for j in range(nc):
                e2[rr + j] = ix[j] * ix[j]
            for o in range(rr):
                e2[o] = e2[nc + o]
                e2[nc + rr + o] = e2[rr + o]
            for j in range(nc):
                m = e2[j]
                for o in range(1, 2 * rr + 1):
                    m = max(m, e2[j + o])
                aj[j] = a_release if m < release_ratio * a1[j] else a
        if init:
            for j in range(nc):
                a0[j] = cw[j] * ix[j] * it[j] * scol[j]
                a1[j] = cw[j] * ix[j] * ix[j]
                a2[j] = cw[j] * it[j] * it[j]
        else:
            for j in range(nc):
                a0[j] += aj[j] * (cw[j] * ix[j] * it[j] * scol[j] - a0[j])
                a1[j] += aj[j] * (cw[j] * ix[j] * ix[j] - a1[j])
                a2[j] += aj[j] * (cw[j] * it[j] * it[j] - a2[j])
        if d2.size:
            _row_taps(d2, mean, h - h2, ixx)
            a3 = avg[3, i]
            if init:
                for j in range(nc):
                    a3[j] = cw[j] * ixx[j] * ixx[j]
            else:
                for j in range(nc):
                    a3[j] += aj[j] * (cw[j] * ixx[j] * ixx[j] - a3[j])
        aw = avg[avg.shape[0] - 1, i]
        if init:
            for j in range(nc):
                aw[j] = cw[j] * ix[j] * ix[j] * wcol[j]
        else:
            for j in range(nc):
                aw[j] += aj[j] * (cw[j] * ix[j] * ix[j] * wcol[j] - aw[j])
        if edges:
            ak = avg[avg.shape[0] - 2, i]
            if init:
                for j in range(nc):
                    ak[j] = cw[j]
            else:
                for j in range(nc):
                    ak[j] += aj[j] * (cw[j] - ak[j])


@_jit(**_OPTS)
def interp_solve(avg, npx, sin, c, span, correction, kept, r, ts):
    """Every window's rate and t statistic from its mean products ``avg`` (``(windows, 4 to
    6)`` float64), into ``r`` and ``ts``: the expressions of
    :meth:`~ttimpact_ros.core.interpolation.GradientFlow._solve`, in its order, one window at
    a time (``c`` = 2 pi / columns, ``span`` the gap's seconds; NaN rate and t 0 where the
    window has no gradient or lies on the line of travel), each window's ``|sin|`` its
    mean ``I_x^2 |sin|`` (the last product) over its mean ``I_x^2``, ``sin`` where that is
    not positive (:meth:`~ttimpact_ros.core.interpolation.GradientFlow._window_sines`);
    ``kept`` >= 0: the column of the share of pixels that counted, which scales the pixel
    count of the standard error (``npx`` otherwise)."""
    last = avg.shape[1] - 1
    for w in range(avg.shape[0]):
        mxt, mxx, mtt = avg[w, 0], avg[w, 1], avg[w, 2]
        if not mxx > 0.0:
            # no gradient; or a mean that the sub-pixel shift of sparse maps (the skipped
            # edges' zeros) rang below 0: nothing can be read
            r[w], ts[w] = math.nan, 0.0
            continue
        s = avg[w, last] / mxx
        u = -mxt / mxx
        res = mtt - mxt * mxt / mxx
        floor = 1e-30 / npx[w]
        if res < floor:                     # np.maximum: a NaN stays NaN
            res = floor
        n = npx[w] * avg[w, kept] if kept >= 0 else npx[w]
        t = abs(u) / math.sqrt(res / (mxx * n)) if n > 0.0 else 0.0
        if correction:
            k2 = avg[w, 3] / mxx
            k = math.sqrt(k2) if k2 > 0.0 else 0.0
            if k > 1e-9:
                u = 2.0 * math.atan(0.5 * k * u) / k
        rate = u * c / span / s if s > 1e-6 else math.nan
        if math.isfinite(rate):
            r[w], ts[w] = rate, t
        else:
            r[w], ts[w] = math.nan, 0.0


@_jit(**_OPTS)
def interp_pick(r, ts, gate, part_of, n_read, min_t):
    """Per field ``f < n_read``: the fastest approach among its window and its parts
    (``part_of[f]``, window indices) whose rate is finite and whose t statistic reaches that
    window's ``gate`` (ties to the earlier: the whole window first), copied into ``r[f]``,
    ``ts[f]``; then a finite rate below ``min_t`` becomes 0 (no evidence) and a NaN t
    statistic 0. The vectorised
    selection of :meth:`~ttimpact_ros.core.interpolation.GradientFlow.step`."""
    for f in range(n_read):
        best, best_v = -1, -math.inf
        if math.isfinite(r[f]) and ts[f] >= gate[f]:
            best_v = r[f]
        for s in range(part_of.shape[1]):
            w = part_of[f, s]
            if math.isfinite(r[w]) and ts[w] >= gate[w] and r[w] > best_v:
                best, best_v = w, r[w]
        if best >= 0:
            r[f], ts[f] = r[best], ts[best]
        if math.isfinite(r[f]) and not ts[f] >= min_t:      # a NaN t is no evidence
            r[f] = 0.0
        if ts[f] != ts[f]:                  # np.nan_to_num
            ts[f] = 0.0


class NotCompiled(RuntimeError):
    """Raised inside :func:`compiled_only` by a kernel call that would need compiling (or
    loading from numba's disk cache) first."""


def _not_compiled(name: str):  # the stand-in for a kernel that has no signature yet
    def stub(*_args, **_kw):
        raise NotCompiled(f"kernel {name} is not compiled in this process")
    return stub


@contextlib.contextmanager
def compiled_only() -> Iterator[None]:
    """Within: a kernel call that needs a signature this process has not compiled raises
    :class:`NotCompiled` instead of compiling -- a dry run tells whether running some code
    would compile (used to move a rebuild's compile into a child interpreter, see
    :func:`ttimpact_ros.processing.frame_processor.precompile_out_of_process`). A kernel with
    signatures refuses new ones (``disable_compile``; its compiled ones still run, in any
    thread); one never called is swapped for a raising stand-in. One caller at a time;
    without numba, nothing happens."""
    if numba is None:
        yield
        return
    mod = sys.modules[__name__]
    kernels = {n: k for n, k in vars(mod).items()
               if isinstance(k, numba.core.registry.CPUDispatcher)}
    swapped = {n: k for n, k in kernels.items() if not k.signatures}
    disabled = [k for k in kernels.values() if k.signatures]
    for k in disabled:
        k.disable_compile(True)
    for n in swapped:
        setattr(mod, n, _not_compiled(n))
    try:
        yield
    except TypeError as exc:
        if "No matching definition" in str(exc):       # numba's refusal of a new signature
            raise NotCompiled(str(exc).splitlines()[0]) from exc
        raise
    finally:
        for n, k in swapped.items():
            setattr(mod, n, k)
        for k in disabled:
            k.disable_compile(False)

"""Annular image -> 36 x 180 working panorama: unwrap, acceptance-angle blur, reduction.

Paper 3.1: the front end "unwraps the annulus to a panorama at the highest resolution that
does not oversample, applies an optical blur that mimics ommatidial acceptance angles (a
Gaussian), then downsamples to 180 x 36". All three steps are linear, so they are
precomputed once per calibration and applied per frame as:

1. radial bands (:func:`default_plan`): the intermediate panorama is as fine as the raw image
   at the inner circle; further out raw pixels are up to r_outer / r_inner (~3x) finer in
   azimuth, and point-resampling them would alias. There the raw image is first box-reduced
   by an integer factor ``p`` (``cv2.resize`` ``INTER_AREA`` over the annulus's bounding box:
   exact area integration of ``p x p`` raw pixels);
2. one ``cv2.remap`` per band (bilinear, float32 maps) into the rows of an intermediate
   panorama that tiles azimuth 360 deg and the elevation band in equal cells
   (``rows_per_px`` x ``cols_per_px`` cells per output pixel); samples keep their
   interpolation support inside the annulus (clamped by up to 1 px at the circles);
3. the acceptance-angle Gaussian and the reduction as two small matrices, ``R @ P @ C``:
   ``R`` (36 x rows) and ``C`` (cols x 180) hold the integral of the Gaussian over each
   intermediate cell (exact area integration of a separable Gaussian in azimuth and
   elevation degrees, wrapped in azimuth), each output's weights normalised to sum 1.

Against an exact reference (the Gaussian integrated over every raw pixel of the annulus,
weighted by its solid angle) the default plan errs by ~1 % of the image's standard deviation
on a textured scene and halves the aliasing of pixel-scale noise compared with a single
full-resolution remap; it takes ~1.5 ms per 1936 x 1216 uint16 frame on one core
(:func:`ttimpact_ros.optics.unwrap_bench.unwrap_ms`).

Acceptance angle: an isotropic Gaussian of ``acceptance_fwhm_deg`` (lens YAML; 2 deg by
default, the 2 deg column pitch, i.e. acceptance angle = interommatidial angle) in
(azimuth, elevation) degrees -- the blur is applied in panorama coordinates as the paper does
(blur of the unwrapped panorama), not on the sphere. Where the Gaussian of the top or bottom
row reaches past the lens's field of view, it is truncated there and renormalised (the
"nearest" treatment: no light comes from outside the field of view, so none is invented).

The output layout is :mod:`ttimpact_ros.core.geometry`'s: column ``c`` centred on
``azimuth_of_column(c)``, row ``r`` on ``elevation_of_row(r)``; the lens's heading maps to
FRONT (column coordinate 134.5).

Inputs that are already panoramic (any size, rows spanning +38..-15 deg and columns 360 deg
in the same layout) are resampled with the same Gaussian (:class:`PanoramaResampler`); a
36 x 180 input passes unchanged (:class:`FrontEnd`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import ndtr

from ttimpact_ros.core import geometry
from ttimpact_ros.core.filters import FWHM_TO_SIGMA
from ttimpact_ros.optics.lens import LensCalibration

#: Gaussian weights beyond this many sigma are dropped (they sum to < 6e-5 of the total).
TRUNCATE_SIGMA: float = 4.0


def _wrap180(deg: np.ndarray) -> np.ndarray:
    return -np.mod(-np.asarray(deg, dtype=float) + 180.0, 360.0) + 180.0


def gaussian_cell_weights(out_centres: np.ndarray, cell_lo: np.ndarray, cell_hi: np.ndarray,
                          sigma: float, *, wrap: float | None = None,
                          truncate_sigma: float | None = TRUNCATE_SIGMA) -> np.ndarray:
    """Integral of a unit Gaussian centred on each output over each input cell.

    Parameters
    ----------
    out_centres : ndarray, shape (n_out,)
        Output sample positions (degrees).
    cell_lo, cell_hi : ndarray, shape (n_in,)
        Lower and upper bounds of each input cell (degrees).
    sigma : float
        Gaussian standard deviation (degrees).
    wrap : float, optional
        Period (degrees) for a circular axis (azimuth: 360).
    truncate_sigma : float or None
        Cells whose nearest edge lies further than this many sigma from the output get weight
        0 (``None``: every cell keeps its integral -- the simulator's renderer truncates by
        sample centre itself, then renormalises).

    Returns
    -------
    ndarray, shape (n_out, n_in), float64
        Weights, each row normalised to sum 1 (so a constant input gives the same constant:
        the Gaussian is renormalised where it is truncated at a field-of-view edge).
    """
    centres = np.asarray(out_centres, dtype=float)[:, None]
    lo = np.asarray(cell_lo, dtype=float)[None, :]
    hi = np.asarray(cell_hi, dtype=float)[None, :]
    mid = 0.5 * (lo + hi)
    d = mid - centres
    if wrap is not None:
        d = np.mod(d + 0.5 * wrap, wrap) - 0.5 * wrap
    half = 0.5 * (hi - lo)
    w = ndtr((d + half) / sigma) - ndtr((d - half) / sigma)
    if truncate_sigma is not None:
        w[np.abs(d) - half > truncate_sigma * sigma] = 0.0
    s = w.sum(axis=1, keepdims=True)
    if np.any(s <= 0):
        raise ValueError("acceptance Gaussian covers no input cell for some output pixel; "
                         "the input does not cover the working image's field of view")
    return w / s


def _output_axes(n_rows: int, n_cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Elevation of each output row and azimuth of each output column (degrees)."""
    el = np.asarray(geometry.elevation_of_row(np.arange(n_rows), n_rows), dtype=float)
    az = np.asarray(geometry.azimuth_of_column(np.arange(n_cols), n_cols), dtype=float)
    return el, az


class _SeparableReducer:
    """``out = scale * (R @ P) @ C`` with preallocated buffers (P float32)."""

    def __init__(self, row_w: np.ndarray, col_w: np.ndarray) -> None:
        self.R = np.ascontiguousarray(row_w, dtype=np.float32)          # (n_rows, rows_in)
        self.C = np.ascontiguousarray(col_w.T, dtype=np.float32)        # (cols_in, n_cols)
        self._tmp = np.empty((self.R.shape[0], self.C.shape[0]), np.float32)
        self._pano32 = np.empty((self.R.shape[1], self.C.shape[0]), np.float32)

    def __call__(self, pano: np.ndarray, scale: float, out: np.ndarray | None) -> np.ndarray:
        if pano.dtype != np.float32:
            # BLAS needs float32 operands; reuse one buffer rather than allocate per frame.
            np.copyto(self._pano32, pano, casting="unsafe")
            pano = self._pano32
        np.matmul(self.R, pano, out=self._tmp)
        if out is None:
            out = np.empty((self.R.shape[0], self.C.shape[1]), np.float32)
        np.matmul(self._tmp, self.C, out=out)
        if scale != 1.0:
            out *= np.float32(scale)
        return out


def _check_out(out: np.ndarray | None, shape: tuple[int, int]) -> None:
    if out is not None and (out.shape != shape or out.dtype != np.float32
                            or not out.flags.c_contiguous):
        raise ValueError(f"out must be a C-contiguous float32 array of shape {shape}, got "
                         f"{out.dtype} {out.shape}")


class PanoramaResampler:
    """Acceptance-angle blur and resampling of a panorama of any size to the working image.

    The input's rows are taken to span the working image's elevations (row 0 at +38 deg, the
    last at -15 deg, as :func:`geometry.elevation_of_row`) and its columns 360 deg of azimuth
    in the working image's layout (:func:`geometry.azimuth_of_column` with ``n_cols`` equal
    to the input width).

    Parameters
    ----------
    in_shape : (int, int)
        Input panorama shape ``(rows, cols)``.
    fwhm_deg : float
        Acceptance angle (FWHM, degrees).
    n_rows, n_cols : int
        Output shape (default 36 x 180).
    """

    def __init__(self, in_shape: tuple[int, int], *, fwhm_deg: float = 2.0,
                 n_rows: int = geometry.N_ROWS, n_cols: int = geometry.N_COLS) -> None:
        h, w = (int(in_shape[0]), int(in_shape[1]))
        if h < 2 or w < 2:
            raise ValueError(f"panorama input must be at least 2 x 2 pixels, got {h} x {w}")
        if not fwhm_deg > 0:
            raise ValueError(f"fwhm_deg={fwhm_deg} must be > 0")
        self.in_shape = (h, w)
        self.out_shape = (int(n_rows), int(n_cols))
        sigma = fwhm_deg * FWHM_TO_SIGMA
        el_out, az_out = _output_axes(n_rows, n_cols)
        el_in = np.asarray(geometry.elevation_of_row(np.arange(h), h), dtype=float)
        d_el = (geometry.ELEVATION_TOP_DEG - geometry.ELEVATION_BOTTOM_DEG) / (h - 1)
        lo = np.clip(el_in - 0.5 * d_el, geometry.ELEVATION_BOTTOM_DEG, None)
        hi = np.clip(el_in + 0.5 * d_el, None, geometry.ELEVATION_TOP_DEG)
        row_w = gaussian_cell_weights(el_out, lo, hi, sigma)
        az_in = np.asarray(geometry.azimuth_of_column(np.arange(w), w), dtype=float)
        half = 180.0 / w
        col_w = gaussian_cell_weights(az_out, az_in - half, az_in + half, sigma, wrap=360.0)
        self._reduce = _SeparableReducer(row_w, col_w)

    def __call__(self, pano: np.ndarray, *, scale: float = 1.0,
                 out: np.ndarray | None = None) -> np.ndarray:
        """Blur and resample ``pano`` (any real dtype) to float32 ``out_shape``, times ``scale``."""
        if pano.shape != self.in_shape:
            raise ValueError(f"panorama shape {pano.shape} does not match the resampler's "
                             f"{self.in_shape}")
        _check_out(out, self.out_shape)
        return self._reduce(pano, scale, out)


@dataclass(frozen=True)
class UnwrapPlan:
    """Resolution choices of an :class:`Unwrapper` (see :func:`default_plan`).

    ``bands`` lists ``(prereduce, radius_from_px)`` in increasing radius: from
    ``radius_from_px`` outwards (up to the next band) the intermediate panorama is resampled
    from the raw image box-reduced by the integer factor ``prereduce`` (1 = full resolution).
    The first band starts at the inner circle.
    """

    rows_per_px: int                       #: intermediate cells per output row
    cols_per_px: int                       #: intermediate cells per output column
    bands: tuple[tuple[int, float], ...] = ((1, 0.0),)


def default_plan(lens: LensCalibration, n_rows: int = geometry.N_ROWS,
                 n_cols: int = geometry.N_COLS, *, max_cells: int = 8,
                 max_prereduce: int = 4) -> UnwrapPlan:
    """Choose the intermediate resolution and the pre-reduction bands for a lens.

    The intermediate panorama is as fine as the raw image at the *inner* circle, where the
    raw image is coarsest in azimuth -- the paper's "highest resolution that does not
    oversample" -- capped at ``max_cells`` cells per output pixel (beyond that the acceptance
    Gaussian, ~1.3 output pixels wide, is integrated to better than 1e-3 anyway). Further out
    the raw pixels are finer than the cells (by r_outer / r_inner, ~3x), and bilinear
    resampling would alias the detail between them; there the raw image is first box-reduced
    by the largest integer factor ``p`` whose reduced pixels are still no larger than a cell
    in azimuth and no larger than two cells radially (so the box adds < 2 % to the variance
    of the acceptance Gaussian).
    """
    deg_col = 360.0 / n_cols
    deg_row = (geometry.ELEVATION_TOP_DEG - geometry.ELEVATION_BOTTOM_DEG) / (n_rows - 1)
    span_el = lens.elevation_max_deg - lens.elevation_min_deg
    # Radial pixels per degree of elevation, at its smallest over the annulus (polynomial
    # mappings vary).
    t = np.linspace(0.0, 1.0, 257)
    dfdt = np.gradient(lens._radial_fraction(t), t)
    radial_px_deg = (lens.outer_radius_px - lens.inner_radius_px) / (span_el * dfdt.max())
    r_in = max(lens.inner_radius_px, 1.0)
    az_px_deg_in = math.pi * r_in / 180.0
    cols = min(max_cells, max(1, int(deg_col * az_px_deg_in)))
    rows = min(max_cells, max(1, int(deg_row * radial_px_deg)))
    cell_az, cell_el = deg_col / cols, deg_row / rows
    bands: list[tuple[int, float]] = [(1, 0.0)]
    for p in range(2, max_prereduce + 1):
        if p / radial_px_deg > 2.0 * cell_el:
            break
        # p-reduced azimuth pitch at radius r: p * (180 / pi) / r <= cell_az
        r_from = p * 180.0 / (math.pi * cell_az)
        if r_from >= lens.outer_radius_px:
            break
        bands.append((p, max(r_from, lens.inner_radius_px)))
    return UnwrapPlan(rows, cols, tuple(bands))


#: One remap of :class:`Unwrapper`: (pre-reduction factor, raw region read, reduced size
#: (w, h), intermediate rows written, x map, y map).
_RemapStep = tuple[int, tuple[slice, slice], tuple[int, int], slice, np.ndarray, np.ndarray]


def _check_coverage(lens: LensCalibration) -> None:
    """Raise unless the lens sees the working image's whole elevation band."""
    top, bottom = geometry.ELEVATION_TOP_DEG, geometry.ELEVATION_BOTTOM_DEG
    if lens.elevation_max_deg < top - 1e-9 or lens.elevation_min_deg > bottom + 1e-9:
        raise ValueError(
            f"lens field of view {lens.elevation_min_deg:g}..{lens.elevation_max_deg:g} "
            f"deg does not cover the working image's {bottom:g}..{top:g} deg")


def _intermediate_axes(lens: LensCalibration, plan: UnwrapPlan, n_rows: int, n_cols: int,
                       sigma: float) -> tuple[np.ndarray, float, np.ndarray]:
    """(lower elevation edge of each row, row height, azimuth of each column centre) of the
    intermediate panorama, row 0 at the top."""
    top, bottom = geometry.ELEVATION_TOP_DEG, geometry.ELEVATION_BOTTOM_DEG
    # Elevation band of the intermediate panorama: the working band plus the Gaussian's
    # reach where the lens sees beyond it, so edge rows are not truncated needlessly.
    reach = TRUNCATE_SIGMA * sigma
    el_hi = min(lens.elevation_max_deg, top + reach)
    el_lo = max(lens.elevation_min_deg, bottom - reach)
    deg_row = (top - bottom) / (n_rows - 1)
    rows = max(2, int(math.ceil((el_hi - el_lo) / deg_row * plan.rows_per_px)))
    d_el = (el_hi - el_lo) / rows
    el_lo_edges = el_hi - d_el * (np.arange(rows) + 1.0)
    cols = int(n_cols * plan.cols_per_px)
    az_centres = np.asarray(geometry.azimuth_of_column(np.arange(cols), cols), dtype=float)
    return el_lo_edges, d_el, az_centres


def _row_prereduce(lens: LensCalibration, plan: UnwrapPlan, radius: np.ndarray) -> np.ndarray:
    """Pre-reduction factor of each intermediate row (sampled at ``radius``): its band's,
    except that rows within reach of a circle fall back to full resolution -- a p-box there
    would mix in the unlit border around the annulus (bilinear reads reduced pixels up to p
    raw px away, each averaging raw pixels up to (p - 1)/2 px further: reach 1.5 p - 0.5)."""
    p_row = np.ones(radius.size, dtype=int)
    for p, r_from in sorted(plan.bands, key=lambda b: b[1]):
        p = int(p)
        reach = 1.5 * p - 0.5
        ok = ((radius >= r_from) & (radius >= lens.inner_radius_px + reach)
              & (radius <= lens.outer_radius_px - reach))
        p_row[radius >= r_from] = 1
        p_row[ok] = p
    return p_row


def _remap_steps(lens: LensCalibration, plan: UnwrapPlan, el_centres: np.ndarray,
                 az_centres: np.ndarray) -> list[_RemapStep]:
    """The remaps that sample the intermediate panorama (rows at ``el_centres``, columns at
    ``az_centres``) from the raw image."""
    # Raw region read: the annulus's bounding box.
    r = lens.outer_radius_px
    x0 = max(0, int(math.floor(lens.centre_x - r)))
    y0 = max(0, int(math.floor(lens.centre_y - r)))
    x1 = min(lens.width, int(math.ceil(lens.centre_x + r)) + 1)
    y1 = min(lens.height, int(math.ceil(lens.centre_y + r)) + 1)
    radius = np.asarray(lens.radius_of_elevation(el_centres), dtype=float)
    if not np.all(np.isfinite(radius)):  # pragma: no cover - coverage checked above
        raise ValueError("lens model returned no radius for part of the panorama")
    angle = np.radians(np.asarray(lens.image_angle_of_azimuth(az_centres), dtype=float))
    cos_a, sin_a = np.cos(angle)[None, :], np.sin(angle)[None, :]
    # One remap per run of rows sharing a pre-reduction factor: those rows read the raw image
    # box-reduced by it. Rows are contiguous per factor because radius is monotonic in
    # elevation.
    p_row = _row_prereduce(lens, plan, radius)
    edges = np.flatnonzero(np.diff(p_row)) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [radius.size]))
    steps: list[_RemapStep] = []
    for a, b in zip(starts, stops):
        p = int(p_row[a])
        bx1 = x0 + max(p, (x1 - x0) // p * p)
        by1 = y0 + max(p, (y1 - y0) // p * p)
        roi = (slice(y0, min(by1, lens.height)), slice(x0, min(bx1, lens.width)))
        size = ((roi[1].stop - x0) // p, (roi[0].stop - y0) // p)   # cv2 (w, h)
        rs = slice(int(a), int(b))
        # Full-resolution bilinear at the circles still reads 1 px across them: clamp
        # the sample radius by 1 px there (moves the edge cells by < 0.15 deg).
        rr = np.clip(radius[rs], lens.inner_radius_px + 1.0,
                     lens.outer_radius_px - 1.0)[:, None]
        x = lens.centre_x + rr * cos_a
        y = lens.centre_y - rr * sin_a
        # A p-reduced pixel (i, j) averages raw pixels p*i .. p*i + p - 1, so its centre
        # sits at raw coordinate p*i + (p - 1)/2.
        mx = np.ascontiguousarray((x - x0 - 0.5 * (p - 1)) / p, dtype=np.float32)
        my = np.ascontiguousarray((y - y0 - 0.5 * (p - 1)) / p, dtype=np.float32)
        steps.append((p, roi, size, rs, mx, my))
    return steps


class Unwrapper:
    """Precomputed annular raw image -> 36 x 180 float32 working image.

    Parameters
    ----------
    lens : LensCalibration, optional
        Calibration (default: ``LensCalibration.default()``, i.e. ``config/lens.yaml``).
    fwhm_deg : float, optional
        Acceptance angle FWHM (degrees); default the lens's ``acceptance_fwhm_deg``.
    plan : UnwrapPlan, optional
        Resolution choices; default :func:`default_plan`.
    n_rows, n_cols : int
        Output shape.

    Raises
    ------
    ValueError
        If the lens does not see the working image's elevation band (-15..+38 deg).

    Notes
    -----
    Wraps ``cv2.resize`` (``INTER_AREA``), ``cv2.remap`` (``INTER_LINEAR``, float32 maps,
    ``BORDER_REPLICATE``) and two float32 matrix products. The caller's thread settings apply
    (``cv2.setNumThreads``, BLAS threads); the benchmark pins one core.
    """

    def __init__(self, lens: LensCalibration | None = None, *, fwhm_deg: float | None = None,
                 plan: UnwrapPlan | None = None, n_rows: int = geometry.N_ROWS,
                 n_cols: int = geometry.N_COLS) -> None:
        self.lens = lens if lens is not None else LensCalibration.default()
        lens = self.lens
        self.fwhm_deg = float(lens.acceptance_fwhm_deg if fwhm_deg is None else fwhm_deg)
        if not self.fwhm_deg > 0:
            raise ValueError(f"fwhm_deg={self.fwhm_deg} must be > 0")
        _check_coverage(lens)
        self.plan = plan if plan is not None else default_plan(lens, n_rows, n_cols)
        for p, _ in self.plan.bands:
            if not 1 <= int(p) <= 16:
                raise ValueError(f"plan band prereduce={p} must be in 1..16")
        self.out_shape = (int(n_rows), int(n_cols))
        sigma = self.fwhm_deg * FWHM_TO_SIGMA
        el_lo_edges, d_el, az_centres = _intermediate_axes(lens, self.plan, n_rows, n_cols,
                                                           sigma)
        rows, cols = el_lo_edges.size, az_centres.size
        half_az = 180.0 / cols
        el_out, az_out = _output_axes(n_rows, n_cols)
        row_w = gaussian_cell_weights(el_out, el_lo_edges, el_lo_edges + d_el, sigma)
        col_w = gaussian_cell_weights(az_out, az_centres - half_az, az_centres + half_az, sigma,
                                      wrap=360.0)
        self._reduce = _SeparableReducer(row_w, col_w)
        self.intermediate_shape = (rows, cols)
        self._steps = _remap_steps(lens, self.plan, el_lo_edges + 0.5 * d_el, az_centres)
        self._pano: dict[np.dtype, np.ndarray] = {}

    def panorama(self, frame: np.ndarray) -> np.ndarray:
        """The intermediate (unblurred) panorama, ``intermediate_shape``, in the input dtype.

        The returned array is a buffer reused by the next call.
        """
        if frame.shape != self.lens.shape:
            raise ValueError(f"raw frame shape {frame.shape} does not match the lens "
                             f"calibration's {self.lens.shape} (height, width)")
        if frame.dtype not in (np.uint8, np.uint16, np.float32):
            frame = frame.astype(np.float32)
        pano = self._pano.get(frame.dtype)
        if pano is None:
            pano = np.empty(self.intermediate_shape, dtype=frame.dtype)
            self._pano[frame.dtype] = pano
        reduced: dict[int, np.ndarray] = {}
        for p, roi, size, rs, mx, my in self._steps:
            src = reduced.get(p)
            if src is None:
                src = frame[roi]
                if p > 1:
                    src = cv2.resize(src, size, interpolation=cv2.INTER_AREA)
                reduced[p] = src
            cv2.remap(src, mx, my, cv2.INTER_LINEAR, dst=pano[rs],
                      borderMode=cv2.BORDER_REPLICATE)
        return pano

    def __call__(self, frame: np.ndarray, *, scale: float = 1.0,
                 out: np.ndarray | None = None) -> np.ndarray:
        """Unwrap, blur and reduce one raw frame.

        Parameters
        ----------
        frame : ndarray, shape (height, width)
            Raw annular frame, uint8, uint16 or float32 (native sensor units).
        scale : float
            Factor applied to the result (e.g. ``1/4095`` for 12-bit data in uint16, giving
            intensities in [0, 1]); free, since it is applied to the small output.
        out : ndarray, optional
            float32 (n_rows, n_cols) buffer to write into.

        Returns
        -------
        ndarray, float32, shape (n_rows, n_cols)
        """
        _check_out(out, self.out_shape)
        return self._reduce(self.panorama(frame), scale, out)


class FrontEnd:
    """The optics front end for any input: annular raw, panoramic of any size, or 36 x 180.

    Parameters
    ----------
    lens : LensCalibration, optional
        Used for annular input (default ``config/lens.yaml``; loaded lazily).
    input_kind : {"auto", "annular", "panorama"}
        ``"auto"``: a frame of the lens's raw size is annular, a 36 x 180 frame passes
        unchanged, anything else is a panorama to resample.
    fwhm_deg : float, optional
        Acceptance angle (default the lens's).
    """

    def __init__(self, lens: LensCalibration | None = None, *, input_kind: str = "auto",
                 fwhm_deg: float | None = None) -> None:
        if input_kind not in ("auto", "annular", "panorama"):
            raise ValueError(f"input_kind={input_kind!r} is not one of auto, annular, panorama")
        self._lens = lens
        self.input_kind = input_kind
        self._fwhm = fwhm_deg
        self._unwrapper: Unwrapper | None = None
        self._resamplers: dict[tuple[int, int], PanoramaResampler] = {}

    @property
    def lens(self) -> LensCalibration:
        if self._lens is None:
            self._lens = LensCalibration.default()
        return self._lens

    def _fwhm_deg(self) -> float:
        return float(self._fwhm if self._fwhm is not None else self.lens.acceptance_fwhm_deg)

    def __call__(self, frame: np.ndarray, *, scale: float = 1.0,
                 out: np.ndarray | None = None) -> np.ndarray:
        """Working image (float32, 36 x 180) of one frame, times ``scale``."""
        if frame.ndim != 2:
            raise ValueError(f"expected a single-channel 2-D frame, got shape {frame.shape}")
        shape = (int(frame.shape[0]), int(frame.shape[1]))
        working = (geometry.N_ROWS, geometry.N_COLS)
        kind = self.input_kind
        if kind == "auto":
            if shape == working:
                kind = "working"
            else:
                kind = "annular" if shape == self.lens.shape else "panorama"
        if kind == "working" or (kind == "panorama" and shape == working):
            _check_out(out, working)
            res = np.multiply(frame, np.float32(scale), dtype=np.float32,
                              out=out, casting="unsafe")
            return res
        if kind == "annular":
            if self._unwrapper is None:
                self._unwrapper = Unwrapper(self.lens, fwhm_deg=self._fwhm)
            return self._unwrapper(frame, scale=scale, out=out)
        res = self._resamplers.get(shape)
        if res is None:
            res = PanoramaResampler(shape, fwhm_deg=self._fwhm_deg())
            self._resamplers[shape] = res
        return res(frame, scale=scale, out=out)


def unwrap(frame: np.ndarray, lens: LensCalibration | None = None, *,
           scale: float = 1.0) -> np.ndarray:
    """One-off convenience: build an :class:`Unwrapper` and apply it (use the class per
    stream; building the maps costs ~0.1 s)."""
    return Unwrapper(lens)(frame, scale=scale)

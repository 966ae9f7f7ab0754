"""Medulla-lobula interneurons (MLI), paper section 3.2.4: optical scaling (eq. 6-9), polar
magnitude, contrast adaptation (local contrast factor, eq. 10-12), motion adaptation and the
nonlinearity adjustment, in that order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

from .filters import (DTYPE, LowPass, naka_rushton, naka_rushton_gain, pad_neighbours,
                      spatial_gaussian, tau_from_cutoff)
from .geometry import ELEVATION_BOTTOM_DEG, ELEVATION_TOP_DEG
from .stage import Stage

N_QUADRANTS: int = 4
LCF_CARDINAL_WEIGHT: float = 1.0              # a in eq. 12
LCF_ORDINAL_WEIGHT: float = 1.0 / math.sqrt(2.0)  # b in eq. 12


@dataclass(frozen=True)
class ContrastSource:
    """One choice of the contrast adaptation's intensity source (parameter ``ca_source``).

    ``signal`` is the recorded pipeline output the local contrast factor is computed from (a
    name in :data:`ttimpact_ros.core.pipeline.STAGE_NAMES`); ``description`` is its name in
    the paper.
    """

    signal: str
    description: str


#: ``ca_source`` choice -> the intensity image of the local contrast factor (eq. 10-12): the
#: paper's four candidate sources (section 3.2.4, numbered as there; option 4 won, section 4.1).
CONTRAST_SOURCES: dict[int, ContrastSource] = {
    1: ContrastSource("pr_adaptation", "PR adaptation state"),
    2: ContrastSource("photoreceptor", "PR output"),
    3: ContrastSource("lamina", "LMC output"),
    4: ContrastSource("emd_delay", "EMD delay arm"),
}


def quadrant_angle(n_cols: int) -> np.ndarray:
    """Quadrant-corrected column angle ``phi(ic) = 2 pi (ic - floor(ic Nq / Nc)) / (Nc - Nq)``
    (eq. 6-7). The two columns either side of each cardinal direction get the same angle."""
    ic = np.arange(n_cols)
    return 2.0 * np.pi * (ic - np.floor(ic * N_QUADRANTS / n_cols)) / (n_cols - N_QUADRANTS)


def horizontal_sign(n_cols: int) -> np.ndarray:
    """``S_h``: -1 on the RIGHT half (FRONT -> RIGHT -> REAR), +1 on the LEFT half.

    The halves meet at REAR (between columns Nc/4 - 1 | Nc/4) and FRONT (3Nc/4 - 1 | 3Nc/4),
    the discontinuities of paper Fig. 4a ("black denotes perpendicular right, white left").
    """
    ic = np.arange(n_cols)
    return np.where((ic >= n_cols // 4) & (ic < 3 * n_cols // 4), 1.0, -1.0)


@lru_cache(maxsize=64)
def optical_scaling(n_rows: int, n_cols: int, offset: float,
                    heading_cols: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical optical scaling maps ``(alpha, beta)`` (eq. 6-9), each
    ``(n_rows, n_cols)`` with values in [-1, -C] U [C, 1].

    ``heading_cols``: the maps for stage images resampled to world-fixed azimuths by a yaw of
    that many columns (:func:`~.derotation.yaw_columns`, rounded): column ``c`` then looks
    where the camera's column ``c + heading_cols`` does, so the maps (which belong to the
    directions relative to the heading, where the flow of a translation is defined) are
    rolled with the image (:mod:`.derotation`).

    * ``alpha = S_h (C + (1 - C) |cos phi|)``: the extraction's ``-cos`` is carried by the sign
      map ``S_h`` so the magnitude peaks (1) at the LEFT/RIGHT perpendiculars and bottoms out
      (C) at the point of expansion (FRONT) and contraction (REAR).
    * ``beta = S_v S_c (C + (1 - C) |beta_r beta_c|)``, ``beta_c = -sin phi`` (eq. 7),
      ``beta_r = sin(theta_p - ir (theta_p - theta_n) / (Nr - 1))`` (eq. 8). The sign is
      that of the vertical flow under forward translation: ``S_v`` is +1 above the horizon and
      -1 below, ``S_c`` +1 on the front half (LEFT -> FRONT -> RIGHT) and -1 on the rear half.
      This places the discontinuities at the horizon and the LEFT/RIGHT perpendiculars, as
      paper Fig. 4b describes; the paper's ``S_h`` factor in eq. 9 would add discontinuities
      at FRONT/REAR that Fig. 4b does not show. Only ``|E_v / beta|`` reaches the magnitude R,
      so the sign choice affects the direction theta alone.
    """
    if heading_cols % n_cols:
        alpha0, beta0 = optical_scaling(n_rows, n_cols, offset)
        return _rolled(alpha0, heading_cols), _rolled(beta0, heading_cols)
    c = float(offset)
    phi = quadrant_angle(n_cols)
    alpha_c = horizontal_sign(n_cols) * (c + (1.0 - c) * np.abs(np.cos(phi)))
    theta_p, theta_n = math.radians(ELEVATION_TOP_DEG), math.radians(ELEVATION_BOTTOM_DEG)
    ir = np.arange(n_rows)
    beta_r = np.sin(theta_p - ir * (theta_p - theta_n) / (n_rows - 1))
    beta_c = -np.sin(phi)
    s_v = np.where(beta_r >= 0.0, 1.0, -1.0)
    ic = np.arange(n_cols)
    s_c = np.where(ic >= n_cols // 2, 1.0, -1.0)
    beta = (s_v[:, None] * s_c[None, :]) * (c + (1.0 - c) * np.abs(beta_r[:, None] * beta_c[None, :]))
    # C order: the fused magnitude kernel streams them row by row (an F-ordered map halves
    # its speed).
    alpha = np.ascontiguousarray(np.broadcast_to(alpha_c, (n_rows, n_cols)), dtype=DTYPE)
    beta = np.ascontiguousarray(beta, dtype=DTYPE)
    alpha.setflags(write=False)
    beta.setflags(write=False)
    return alpha, beta


@lru_cache(maxsize=16)
def neighbour_counts(n_rows: int, n_cols: int, wrap: bool) -> np.ndarray:
    """Denominator ``a N_nn + b N_nnn`` of eq. 12 per pixel: neighbour counts actually present
    (fill 4/4, edge 3/2, corner 2/1 without wrap; rows never wrap)."""
    inside = np.ones((n_rows, n_cols), dtype=np.float64)
    padded = np.zeros((n_rows + 2, n_cols + 2))
    padded[1:-1, 1:-1] = inside
    if wrap:
        padded[1:-1, 0] = inside[:, -1]
        padded[1:-1, -1] = inside[:, 0]

    def present(dr: int, dc: int) -> np.ndarray:
        return padded[1 + dr:1 + dr + n_rows, 1 + dc:1 + dc + n_cols]

    n_nn = sum(present(dr, dc) for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)))
    n_nnn = sum(present(dr, dc) for dr, dc in ((1, 1), (1, -1), (-1, 1), (-1, -1)))
    out = (LCF_CARDINAL_WEIGHT * n_nn + LCF_ORDINAL_WEIGHT * n_nnn).astype(DTYPE)
    out.setflags(write=False)
    return out


def local_contrast_factor(image: np.ndarray, *, wrap: bool = True,
                          normaliser: np.ndarray | float | None = None) -> np.ndarray:
    """Local contrast factor map (eq. 10-12).

    ``C_xy = (a C_nn + b C_nnn) / (a N_nn + b N_nnn) / norm`` with ``C_nn``, ``C_nnn`` the sums
    of absolute differences to the cardinal and ordinal neighbours, ``a = 1``,
    ``b = 1/sqrt(2)``. ``norm`` defaults to eq. 12's mean absolute intensity of ``image``
    (per image of a batch); pass a value (or a ``(B,)`` array) to normalise by something else,
    e.g. the global luminance. A zero normaliser gives a zero map (no contrast to adapt to).
    """
    image = np.asarray(image, dtype=DTYPE)
    p = pad_neighbours(image, wrap=wrap)
    rows, cols = image.shape[-2:]
    # Each |I_p - I_q| is shared by p and q: compute the four pair-difference maps once on
    # the padded grid and read both ends from them (16 array passes instead of 24).
    d_e = np.abs(p[..., 1:-1, 1:] - p[..., 1:-1, :-1])   # (rows, cols + 1): q = right
    d_s = np.abs(p[..., 1:, 1:-1] - p[..., :-1, 1:-1])   # (rows + 1, cols): q = below
    d_se = np.abs(p[..., 1:, 1:] - p[..., :-1, :-1])     # (rows + 1, cols + 1): q = below-right
    d_sw = np.abs(p[..., 1:, :-1] - p[..., :-1, 1:])     # (rows + 1, cols + 1): q = below-left
    c_nn = d_e[..., :, 1:] + d_e[..., :, :-1]
    c_nn += d_s[..., 1:, :]
    c_nn += d_s[..., :-1, :]
    c_nnn = d_se[..., 1:, 1:] + d_se[..., :-1, :-1]
    c_nnn += d_sw[..., 1:, :-1]
    c_nnn += d_sw[..., :-1, 1:]
    if LCF_CARDINAL_WEIGHT != 1.0:
        c_nn *= DTYPE(LCF_CARDINAL_WEIGHT)
    c_nnn *= DTYPE(LCF_ORDINAL_WEIGHT)
    lcf = c_nn
    lcf += c_nnn
    lcf /= neighbour_counts(rows, cols, bool(wrap))
    if normaliser is None:
        normaliser = np.mean(np.abs(image), axis=(-2, -1))
    norm = np.asarray(normaliser, dtype=DTYPE)
    if norm.ndim == 0:
        if norm == 1:
            return lcf
        return lcf / norm if norm > 0 else np.zeros_like(lcf)
    norm = norm.reshape(norm.shape + (1, 1))
    safe = np.where(norm > 0, norm, DTYPE(1))
    return np.where(norm > 0, lcf / safe, DTYPE(0)).astype(DTYPE, copy=False)


def _rolled(m: np.ndarray, heading_cols: int) -> np.ndarray:
    """A camera-frame map as seen in a stage frame resampled by ``heading_cols`` columns
    (``out[..., c] = m[..., c + heading_cols]``, as :func:`~.derotation.shift_columns`), C
    order, read-only."""
    out = np.ascontiguousarray(np.roll(m, -int(heading_cols), axis=-1), dtype=DTYPE)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _translation_sign(n_cols: int, heading_cols: int = 0) -> np.ndarray:
    """``-S_h`` as float32: the sign of the horizontal EMD output for forward translation (flow
    towards REAR: decreasing column on the LEFT half, increasing on the RIGHT half); rolled
    like :func:`optical_scaling` for ``heading_cols``."""
    out = (-horizontal_sign(n_cols)).astype(DTYPE)
    if heading_cols % n_cols:
        return _rolled(out, heading_cols)
    out.setflags(write=False)
    return out


def mli_output(r: np.ndarray, e_h: np.ndarray, params: Mapping[str, Any],
               heading_cols: int = 0) -> np.ndarray:
    """The MLI's output as ``params["mli_output"]`` says (ours, not the paper's).

    ``"magnitude"``: ``r`` unchanged (the paper). ``"opponent"``: ``r`` times the
    sign of ``E_h`` relative to forward translation, ``sign(-S_h E_h)`` (0 where ``E_h = 0``):
    a direction-opponent output. The magnitude of uncorrelated noise has a positive mean that
    the LPTC integrates into a floor -- a still camera then reads an obstacle seconds away --
    while its sign is random, so the signed value averages to zero; coherent flow of a
    translation keeps one sign. Only the horizontal component decides: on the horizon the
    translational flow is horizontal, and towards FRONT and REAR, where it vanishes, the sign
    becomes as uncertain as the estimate itself.
    """
    if params["mli_output"] == "magnitude":
        return r
    return r * np.sign(e_h * _translation_sign(e_h.shape[-1], heading_cols))


class MLI(Stage):
    """MLI state: the temporal low-passes of the contrast and motion adaptation maps."""

    name = "mli"
    outputs = ("contrast_gain", "motion_gain", "mli_magnitude")

    def __init__(self) -> None:
        self.contrast_lp: LowPass = self.lowpass_class()
        self.motion_lp: LowPass = self.lowpass_class()
        #: diagnostics of the last step (for debug topics and figures)
        self.last: dict[str, np.ndarray] = {}
        #: columns the stage images are resampled by (a compensated yaw, set by the pipeline
        #: before each step): the geometry maps follow the heading (:func:`optical_scaling`)
        self.heading_cols = 0

    def reset(self) -> None:
        super().reset()
        self.last = {}

    def step(self, e_h: np.ndarray, e_v: np.ndarray, *, dt: float, params: Mapping[str, Any],
             contrast_source: np.ndarray | None = None,
             luminance: np.ndarray | float | None = None) -> np.ndarray:
        """MLI output from the EMD energies: the adapted magnitude (:meth:`magnitude`), signed
        by :func:`mli_output` when ``mli_output`` is ``"opponent"``. Arguments as
        :meth:`magnitude`."""
        r = self.magnitude(e_h, e_v, dt=dt, params=params, contrast_source=contrast_source,
                           luminance=luminance)
        return mli_output(r, e_h, params, self.heading_cols)

    def magnitude(self, e_h: np.ndarray, e_v: np.ndarray, *, dt: float,
                  params: Mapping[str, Any], contrast_source: np.ndarray | None = None,
                  luminance: np.ndarray | float | None = None) -> np.ndarray:
        """MLI magnitude from the EMD energies (eq. 6-12 and the adaptations).

        ``contrast_source`` is the intensity source image chosen by ``ca_source`` (see
        :data:`CONTRAST_SOURCES`) and ``luminance`` the global luminance (for
        ``ca_normaliser = 'luminance'``); both are supplied by the pipeline.
        """
        wrap = params["wrap_columns"]
        self.last = {}
        if params["optical_scaling_enabled"]:
            alpha, beta = optical_scaling(e_h.shape[-2], e_h.shape[-1], params["os_offset"],
                                          self.heading_cols)
            # Division, as the paper implements it (its discussion notes the cost).
            e_h = e_h / alpha
            e_v = e_v / beta
        r = np.hypot(e_h, e_v, dtype=DTYPE)

        if params["contrast_adaptation_enabled"]:
            if contrast_source is None:
                raise ValueError("contrast adaptation needs its intensity source image")
            mode = params["ca_normaliser"]
            norm = None if mode == "source" else (1.0 if mode == "none" else luminance)
            lcf = local_contrast_factor(contrast_source, wrap=wrap, normaliser=norm)
            lcf = spatial_gaussian(lcf, params["ca_fwhm_px"], wrap=wrap)
            lcf = self.contrast_lp.step(lcf, dt, tau_from_cutoff(params["ca_cutoff_hz"]))
            gain = naka_rushton_gain(lcf, params["ca_semisat"], params["ca_exponent"])
            r = r * gain
            self.last["contrast_map"] = lcf
            self.last["contrast_gain"] = gain

        if params["motion_adaptation_enabled"]:
            m = spatial_gaussian(r, params["ma_fwhm_px"], wrap=wrap)
            m = self.motion_lp.step(m, dt, tau_from_cutoff(params["ma_cutoff_hz"]))
            gain = naka_rushton_gain(m, params["ma_semisat"], params["ma_exponent"])
            r = r * gain
            self.last["motion_gain"] = gain

        if params["nonlinearity_enabled"]:
            # Redistribution around the operating point nl_semisat with exponent k (> 1 is
            # "more nonlinear", Skelton et al. 2019); output in [0, 1).
            r = naka_rushton(r, params["nl_semisat"], params["nl_exponent"])
        return r

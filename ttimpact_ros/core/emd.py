"""Elaborated Hassenstein-Reichardt elementary motion detector (EMD), paper section 3.2.3.

Each pixel p is correlated with its 8 neighbours q (4 cardinal, weight 1; 4 ordinal, weight
1/sqrt(2)): ``R(p, q) = D_p * u_q - u_p * D_q`` with ``D = LPF_t(h)`` the delay arm and ``u``
the undelayed arm. ``R`` is positive for a pattern moving from p towards q. The horizontal and
vertical energies are the weighted sums of ``R`` projected on each direction's unit vector:
``E_h = sum_d w_d cos(theta_d) R_d``, ``E_v = sum_d w_d sin(theta_d) R_d``.

Design decisions where the paper is silent (docs/algorithm.md section 7):

* The extra spatial high-pass is "ideal" (zero DC): ``h = x - G_s(x)`` with a normalised
  Gaussian, so a uniform image gives exactly 0. It sits before the delay arm's low-pass.
* By default the undelayed arm also sees ``h`` (``emd_hp_undelayed``): then neither arm carries
  the mean luminance and the correlator loses the term linear in contrast that makes a plain
  HR-EMD contrast dependent. ``emd_hp_undelayed=false`` feeds the undelayed arm the LMC output.
* Coordinates: +x is increasing column, +y is *up* (decreasing row, increasing elevation).

Neighbours +e and -e of a pixel project onto opposite unit vectors, so their two correlators
combine into ``cos(theta_e) * [D_p (u_{p+e} - u_{p-e}) - u_p (D_{p+e} - D_{p-e})]``: four
direction pairs instead of eight correlators (same numbers, half the work).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import cv2
import numpy as np

from .filters import DTYPE, LowPass, pad_neighbours, shifted, spatial_gaussian
from .stage import Stage

CARDINAL_WEIGHT: float = 1.0
ORDINAL_WEIGHT: float = 1.0 / math.sqrt(2.0)

#: (drow, dcol, weight * cos(theta), weight * sin(theta)) for one neighbour of each
#: opposite pair; theta is measured from +x (right) towards +y (up = row - 1).
DIRECTION_PAIRS: tuple[tuple[int, int, float, float], ...] = (
    (0, 1, CARDINAL_WEIGHT, 0.0),                                   # E, theta = 0
    (-1, 0, 0.0, CARDINAL_WEIGHT),                                  # N, theta = 90 deg
    (-1, 1, ORDINAL_WEIGHT * math.sqrt(0.5), ORDINAL_WEIGHT * math.sqrt(0.5)),   # NE, 45 deg
    (-1, -1, -ORDINAL_WEIGHT * math.sqrt(0.5), ORDINAL_WEIGHT * math.sqrt(0.5)),  # NW, 135 deg
)


def ideal_highpass(x: np.ndarray, fwhm_px: float, *, wrap: bool = True) -> np.ndarray:
    """Zero-DC spatial high-pass ``x - G_s(x; fwhm)`` (exactly 0 for a uniform image)."""
    return x - spatial_gaussian(x, fwhm_px, wrap=wrap)


def _projection_kernels() -> tuple[np.ndarray, np.ndarray]:
    """3 x 3 kernels ``K_x``, ``K_y`` with ``(K * s)(p) = sum_e w_e (s_{p+e} - s_{p-e})``
    projected on x and y: the neighbour differences of every direction pair at once."""
    kx = np.zeros((3, 3))
    ky = np.zeros((3, 3))
    for drow, dcol, wx, wy in DIRECTION_PAIRS:
        for sign in (1, -1):
            kx[1 + sign * drow, 1 + sign * dcol] += sign * wx
            ky[1 + sign * drow, 1 + sign * dcol] += sign * wy
    return kx.astype(DTYPE), ky.astype(DTYPE)


#: ``K_x = [[-1/2, 0, 1/2], [-1, 0, 1], [-1/2, 0, 1/2]]`` (a Sobel kernel / 2), ``K_y`` its
#: transpose flipped so that +y is up.
KERNEL_X, KERNEL_Y = _projection_kernels()


def _neighbour_difference(padded: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    rows, cols = padded.shape[-2] - 2, padded.shape[-1] - 2
    if padded.ndim == 2:
        # cv2.filter2D correlates (no kernel flip); the padding supplies the neighbours.
        return cv2.filter2D(padded, cv2.CV_32F, kernel)[1:1 + rows, 1:1 + cols]
    out = np.empty(padded.shape[:-2] + (rows, cols), dtype=DTYPE)
    for b in range(padded.shape[0]):
        out[b] = cv2.filter2D(padded[b], cv2.CV_32F, kernel)[1:1 + rows, 1:1 + cols]
    return out


def correlate(delayed: np.ndarray, undelayed: np.ndarray, *,
              wrap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical HR-EMD energies ``(E_h, E_v)`` of one frame.

    Parameters
    ----------
    delayed : the delay-arm signal ``D`` (low-passed), shape (..., rows, cols).
    undelayed : the undelayed-arm signal ``u``, same shape.
    wrap : columns wrap around (360 deg); otherwise out-of-image neighbours are dropped.

    Notes
    -----
    Summed over the four direction pairs, ``E_h = D * (K_x * u) - u * (K_x * D)`` with
    ``K_x`` the 3 x 3 kernel of projected neighbour differences (likewise ``E_y``), so the
    eight correlators cost four 3 x 3 filters (``cv2.filter2D``) and a few products.
    """
    delayed = np.asarray(delayed, dtype=DTYPE)
    undelayed = np.asarray(undelayed, dtype=DTYPE)
    dp = pad_neighbours(delayed, wrap=wrap)
    up = pad_neighbours(undelayed, wrap=wrap)
    e_h = delayed * _neighbour_difference(up, KERNEL_X)
    e_h -= undelayed * _neighbour_difference(dp, KERNEL_X)
    e_v = delayed * _neighbour_difference(up, KERNEL_Y)
    e_v -= undelayed * _neighbour_difference(dp, KERNEL_Y)
    return e_h, e_v


def correlate_reference(delayed: np.ndarray, undelayed: np.ndarray, *,
                        wrap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The eight correlators written out one by one (slow; the test oracle of
    :func:`correlate`)."""
    dp = pad_neighbours(np.asarray(delayed, DTYPE), wrap=wrap)
    up = pad_neighbours(np.asarray(undelayed, DTYPE), wrap=wrap)
    e_h = np.zeros(np.shape(delayed), dtype=np.float64)
    e_v = np.zeros(np.shape(delayed), dtype=np.float64)
    for drow, dcol, wx, wy in DIRECTION_PAIRS:
        for sign in (1, -1):
            q_d, q_u = shifted(dp, sign * drow, sign * dcol), shifted(up, sign * drow, sign * dcol)
            r = delayed * q_u - undelayed * q_d          # R(p, q) = D_p u_q - u_p D_q
            e_h += sign * wx * r
            e_v += sign * wy * r
    return e_h.astype(DTYPE), e_v.astype(DTYPE)


class EMD(Stage):
    """EMD stage state: the delay-arm low-pass of every pixel."""

    name = "emd"
    outputs = ("emd_h", "emd_v", "emd_delay")

    def __init__(self) -> None:
        self.delay: LowPass = self.lowpass_class()
        #: delay-arm output of the last step (contrast-adaptation intensity source 4)
        self.delay_arm: np.ndarray | None = None

    def reset(self) -> None:
        super().reset()
        self.delay_arm = None

    def step(self, x: np.ndarray, *, dt: float,
             params: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Horizontal and vertical energies ``(E_h, E_v)`` of the LMC output ``x``."""
        wrap = params["wrap_columns"]
        if params["emd_highpass_enabled"]:
            h = ideal_highpass(x, params["emd_hp_fwhm_px"], wrap=wrap)
            undelayed = h if params["emd_hp_undelayed"] else x
        else:
            h = undelayed = x
        delayed = self.delay.step(h, dt, params["emd_tau_s"])
        self.delay_arm = delayed
        return correlate(delayed, undelayed, wrap=wrap)

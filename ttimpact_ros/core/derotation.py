"""Yaw stabilisation: the pipeline run in a frame that does not turn with the camera.

A turn of the camera about its vertical axis by ``psi`` (REP-103: counter-clockwise positive)
moves the whole 36 x 180 panorama sideways by ``psi / deg_per_column`` columns, at every
elevation alike (the annular lens looks along the vertical axis). An EMD cannot tell that
rotational flow from translational flow: during a turn to the left the right side's image moves
front-to-back exactly as it does when the camera drives forward, and the fields there read an
approach that is not there (docs/results/closed_loop.md: the robot's own turns sustained themselves). The
rotation is known to any robot, from its gyro or odometry, so it is removed before the flow is
computed instead of being masked afterwards:

- each frame is resampled to the world-fixed azimuths of the yaw it was taken at
  (:func:`shift_columns` by ``+psi / deg_per_column``): the photoreceptor, lamina, EMD and MLI
  states then belong to fixed directions in the world and see only translational flow;
- the maps the receptive fields read (the EMD outputs and the LPTC map) are resampled back to
  the camera's azimuths (by ``-psi / deg_per_column``), so a field keeps its place relative to
  the heading, where the flow of a translation is defined.

The resampling is a circular sub-pixel shift by the Fourier shift theorem: exact for the
panorama's band-limited content, shift-equivariant (content moving at a constant rate yields
the same signal at every fractional offset, so a steady turn adds no flicker a linear
interpolation would) and cheap (a real FFT of 36 rows of 180 columns, ~0.05 ms).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.fft as _fft

from .geometry import deg_per_column


def yaw_columns(yaw_rad: float, n_cols: int) -> float:
    """The columns a yaw of ``yaw_rad`` (REP-103) moves the panorama by, wrapped to
    ``[-n_cols / 2, n_cols / 2)``: a turn to the left moves the image towards larger columns
    (smaller azimuths; :func:`~.geometry.column_of_azimuth`)."""
    cols = math.degrees(float(yaw_rad)) / deg_per_column(n_cols)
    return (cols + n_cols / 2.0) % n_cols - n_cols / 2.0


class YawSteps:
    """The columns the panorama moved by between consecutive frames of a stream, from each
    frame's absolute yaw: what a flow method that compares frames (DIS) subtracts, where the
    pipeline takes the absolute yaw itself."""

    def __init__(self) -> None:
        self._last: float | None = None

    def step(self, yaw_rad: float, n_cols: int) -> float:
        """:func:`yaw_columns` of the yaw change since the previous call (0 for the first)."""
        yaw = float(yaw_rad)
        out = 0.0 if self._last is None else yaw_columns(yaw - self._last, n_cols)
        self._last = yaw
        return out


def shift_columns_linear(x: np.ndarray, cols: float) -> np.ndarray:
    """:func:`shift_columns` by linear interpolation between the two nearest columns
    (circular), float32, a new array: no ringing, so a map of non-negative values stays
    non-negative. For sparse maps (many zeros beside large values: the interpolation
    readout's products with the horizontal edges left out), where the Fourier shift's ringing
    can carry a window's mean below zero; it blurs a little (a half-column shift averages two
    columns), which a window's mean does not see."""
    whole = math.floor(cols)
    f = np.float32(cols - whole)
    a = np.roll(x, -int(whole), axis=-1).astype(np.float32, copy=True)
    if f == 0.0:
        return a
    b = np.roll(a, -1, axis=-1)
    b -= a
    b *= f
    a += b
    return a


def shift_columns(x: np.ndarray, cols: float) -> np.ndarray:
    """``out[..., c] = x[..., c + cols]`` on the circle of columns (last axis), for a
    fractional ``cols``, by the Fourier shift theorem; float32, a new array. A whole number of
    columns is an exact roll. Any leading axes are shifted alike, in one transform (several
    maps stacked cost far less than one call each).

    The transform keeps the input's precision (scipy.fft): a float32 map, the pipeline's, is
    shifted in single precision (relative error ~3e-7, below float32's own resolution of the
    maps' values and 1.5x faster than double), a float64 one in double."""
    n = x.shape[-1]
    if cols == round(cols):
        return np.roll(x, -int(round(cols)), axis=-1).astype(np.float32, copy=True)
    spec = _fft.rfft(x, axis=-1)
    k = np.arange(spec.shape[-1])
    phase = np.exp(2j * np.pi * k * cols / n)
    if n % 2 == 0:
        # the Nyquist bin of a real signal must stay real: its shift is a cosine
        phase[-1] = np.cos(np.pi * cols)
    spec *= phase.astype(spec.dtype)
    return _fft.irfft(spec, n=n, axis=-1).astype(np.float32, copy=False)

"""Sensor model: radiance -> 12-bit raw values in 16-bit containers (paper 3.1).

The paper's camera (IDS UI-3060CP-M-GL Rev.2, a Sony IMX174 sensor) captures "12-bit
monochrome images, left padded in 16-bit containers": values 0..4095 in ``uint16`` (the top
four bits zero). Defaults follow the IMX174's published figures: a full well of about 32,000
electrons spread over the 12-bit range (8 e-/DN at unity gain) and about 6 e- read noise.

Per pixel and frame::

    electrons = radiance * electrons_per_unit * exposure * flicker(t)
    electrons += sqrt(electrons + read_noise_e**2) * N(0, 1)     # shot + read noise
    raw = clip(round(electrons / gain_e_per_dn) + black_level_dn, 0, 2**bit_depth - 1)

Shot noise is Poisson; above a few electrons per pixel its Gaussian approximation (used here,
in one normal draw together with the read noise) is indistinguishable, and it keeps a frame
to one random draw. ``exact_poisson=True`` draws true Poisson counts instead (slower).

Mains flicker (optional, off by default): LED drivers on 50 Hz mains ripple at twice the mains
frequency, so the scene light is ``1 + depth * <cos(2 pi 100 Hz t + phase)>`` averaged over the
exposure window. At the dataset's 100.027 fps this aliases to a slow 0.027 Hz drift, which is
why the paper kept 100 fps, "a multiple of the local AC power frequency" (3.1).

Every draw comes from the generator the caller passes, so frames are deterministic for a seed
(:func:`frame_rng` gives the per-frame generator recordings use).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ttimpact_ros.core.intensity import to_float01

__all__ = ["SensorModel", "frame_rng", "to_linear"]


def frame_rng(seed: int, frame_index: int) -> np.random.Generator:
    """The generator for one frame of a recording: independent of every other frame, so a
    frame can be produced alone (random access, decimation) with the same values."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(frame_index)])


@dataclass(frozen=True)
class SensorModel:
    """Exposure, noise and quantisation of the monochrome sensor.

    Parameters
    ----------
    bit_depth : int
        ADC bits (12); values are stored in ``uint16``.
    gain_e_per_dn : float
        Electrons per digital number (8.0: 32,760 e- full scale).
    read_noise_e : float
        Read noise, electrons RMS.
    black_level_dn : int
        Offset added after conversion (DN). 0 by default so that ``raw / 4095`` is linear.
    electrons_per_unit : float
        Electrons collected for scene radiance 1.0 at ``exposure`` 1 (radiance is relative: a
        white diffuser in the reference light is ~1). 16,000 puts the white fabric (0.85) at
        the camera's height at about 45 % of full scale, leaving headroom for the brighter
        upper fabric near the ceiling fixtures (up to ~90 %).
    exposure : float
        Relative exposure (multiplies ``electrons_per_unit``).
    exposure_time_s : float
        Integration time (s), used only to average the flicker over the exposure window.
    flicker_depth : float
        Peak relative modulation of the light at twice the mains frequency (0 = off).
    mains_hz : float
        Mains frequency (Hz); the light flickers at ``2 * mains_hz``.
    flicker_phase_rad : float
        Phase of the flicker at ``t = 0``.
    shot_noise : bool
        Include photon shot noise.
    exact_poisson : bool
        Draw Poisson counts instead of the Gaussian approximation.
    """

    bit_depth: int = 12
    gain_e_per_dn: float = 8.0
    read_noise_e: float = 6.0
    black_level_dn: int = 0
    electrons_per_unit: float = 16000.0
    exposure: float = 1.0
    exposure_time_s: float = 0.005
    flicker_depth: float = 0.0
    mains_hz: float = 50.0
    flicker_phase_rad: float = 0.0
    shot_noise: bool = True
    exact_poisson: bool = False

    def __post_init__(self) -> None:
        if not 1 <= int(self.bit_depth) <= 16:
            raise ValueError(f"bit_depth={self.bit_depth} must be within 1..16")
        if not self.gain_e_per_dn > 0:
            raise ValueError(f"gain_e_per_dn={self.gain_e_per_dn} must be > 0")
        if self.read_noise_e < 0 or self.exposure < 0 or self.electrons_per_unit < 0:
            raise ValueError("read_noise_e, exposure and electrons_per_unit must be >= 0")
        if not 0 <= self.black_level_dn < self.max_dn:
            raise ValueError(f"black_level_dn={self.black_level_dn} must be in [0, {self.max_dn})")
        if not 0.0 <= self.flicker_depth < 1.0:
            raise ValueError(f"flicker_depth={self.flicker_depth} must be in [0, 1)")
        if not self.exposure_time_s > 0:
            raise ValueError(f"exposure_time_s={self.exposure_time_s} must be > 0")

    @property
    def max_dn(self) -> int:
        """Largest raw value (4095 for 12 bits)."""
        return (1 << int(self.bit_depth)) - 1

    def flicker(self, t_s: float) -> float:
        """Light multiplier at capture time ``t_s`` (s), averaged over the exposure window."""
        if self.flicker_depth == 0.0:
            return 1.0
        w = 2.0 * math.pi * 2.0 * self.mains_hz
        half = 0.5 * w * self.exposure_time_s
        box = math.sin(half) / half      # mean of cos over the window, relative to its centre
        centre = t_s + 0.5 * self.exposure_time_s
        return 1.0 + self.flicker_depth * box * math.cos(w * centre + self.flicker_phase_rad)

    def expected_electrons(self, radiance: np.ndarray, t_s: float = 0.0) -> np.ndarray:
        """Mean signal (electrons) for a radiance image (no noise)."""
        k = self.electrons_per_unit * self.exposure * self.flicker(t_s)
        return np.asarray(radiance, dtype=np.float32) * np.float32(k)

    def expose(self, radiance: np.ndarray, rng: np.random.Generator | None, *,
               t_s: float = 0.0, out: np.ndarray | None = None) -> np.ndarray:
        """Convert a radiance image to raw values.

        Parameters
        ----------
        radiance : ndarray
            Scene radiance (relative units), any shape.
        rng : numpy.random.Generator or None
            Noise source; ``None`` gives the noise-free expected value (rounded).
        t_s : float
            Capture time (s), for the flicker.
        out : ndarray, optional
            ``uint16`` buffer of the same shape.

        Returns
        -------
        ndarray, uint16, values in ``[0, 2**bit_depth - 1]``
        """
        e = self.expected_electrons(radiance, t_s)
        if rng is not None:
            if self.exact_poisson and self.shot_noise:
                e = rng.poisson(np.maximum(e, 0.0)).astype(np.float32)
                if self.read_noise_e > 0:
                    e += rng.standard_normal(e.shape, dtype=np.float32) * np.float32(
                        self.read_noise_e)
            else:
                var = (np.maximum(e, 0.0) if self.shot_noise else np.zeros_like(e))
                var += np.float32(self.read_noise_e ** 2)
                e = e + np.sqrt(var) * rng.standard_normal(e.shape, dtype=np.float32)
        dn = e * np.float32(1.0 / self.gain_e_per_dn)
        if self.black_level_dn:
            dn += np.float32(self.black_level_dn)
        np.rint(dn, out=dn)
        np.clip(dn, 0, self.max_dn, out=dn)
        if out is None:
            return dn.astype(np.uint16)
        np.copyto(out, dn, casting="unsafe")
        return out

    def to_linear(self, raw: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """Raw values -> float32 linear intensity in [0, 1] (black level removed)."""
        return to_linear(raw, bit_depth=self.bit_depth, black_level_dn=self.black_level_dn,
                         out=out)

    def radiance_of(self, raw: np.ndarray) -> np.ndarray:
        """Invert the mean response: raw values -> radiance (relative units, no flicker)."""
        k = self.electrons_per_unit * self.exposure
        return ((np.asarray(raw, np.float32) - self.black_level_dn) * self.gain_e_per_dn
                / np.float32(k))


def to_linear(raw: np.ndarray, *, bit_depth: int = 12, black_level_dn: int = 0,
              out: np.ndarray | None = None) -> np.ndarray:
    """Raw sensor values -> float32 linear intensities in [0, 1], what the pipeline consumes.

    ``(raw - black_level_dn) / (2**bit_depth - 1 - black_level_dn)``, clipped to [0, 1]: the
    project's one scaling rule (:func:`ttimpact_ros.core.intensity.to_float01`) with the
    clip on, since a sensor model's output is in range by construction and the clip only
    removes the black-level undershoot of noise.

    Parameters
    ----------
    raw : ndarray of unsigned integers
        Raw values (``uint16`` holding 12-bit data).
    bit_depth : int
        Bits of the data (12 for the paper's camera).
    black_level_dn : int
        Sensor offset to remove (DN).
    out : ndarray, optional
        float32 buffer of the same shape.

    Raises
    ------
    ValueError
        Non-integer ``raw``, or a bit depth / black level the data's dtype cannot hold.
    """
    raw = np.asarray(raw)
    if raw.dtype.kind not in "ui":
        raise ValueError(f"raw frames must be integers, got {raw.dtype}")
    return to_float01(raw, int(bit_depth), clip=True, black_level=int(black_level_dn), out=out)

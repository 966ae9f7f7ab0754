"""Photoreceptor (PR) stage, paper section 3.2.1 (after Brinkworth & O'Carroll 2009).

Phototransduction low-pass, then a Naka-Rushton compression whose semi-saturation follows a
slowly low-passed copy of the input (the adaptation state). In steady state the output is
``1 / (1 + k^n)`` whatever the mean luminance, which is how the paper's PR "nearly normalised
the intensity" across the 12 backgrounds, and the dark-noise floor gives a high-gain state in
a dark scene. The exponent is the "dynamic gamma correction".
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .filters import DTYPE, LowPass, spatial_gaussian
from .stage import Stage


class Photoreceptor(Stage):
    """PR state: the phototransduction and adaptation low-passes of every pixel."""

    name = "photoreceptor"
    outputs = ("photoreceptor", "pr_adaptation")

    def __init__(self) -> None:
        self.transduction: LowPass = self.lowpass_class()
        self.adaptation: LowPass = self.lowpass_class()
        #: adaptation state of the last step (contrast-adaptation intensity source 1)
        self.adaptation_state: np.ndarray | None = None

    def reset(self) -> None:
        super().reset()
        self.adaptation_state = None

    def step(self, x: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        """Compress linear intensities ``x`` (in [0, 1]) to a PR response in [0, 1).

        With ``pr_pool_fwhm_px`` > 0 the input is first pooled by a spatial Gaussian (ours):
        the sensor's noise is independent per pixel while the texture that matters for slow,
        low-contrast approaches is coarse, so pooling raises the signal-to-noise ratio that
        the EMD's multiplication squares."""
        pool = float(params["pr_pool_fwhm_px"])
        if pool > 0.0:
            x = spatial_gaussian(x, pool, wrap=params["wrap_columns"])
        i_in = self.transduction.step(x, dt, params["pr_tau_s"])
        adapt = self.adaptation.step(i_in, dt, params["pr_adapt_tau_s"])
        self.adaptation_state = adapt
        # NR(I; s, n) = I^n / (I^n + s^n) = 1 / (1 + (s / I)^n): one pow instead of two.
        ratio = adapt * DTYPE(params["pr_semisat_scale"])
        ratio += DTYPE(params["pr_dark_level"])
        with np.errstate(divide="ignore"):
            ratio /= np.maximum(i_in, DTYPE(0))  # I = 0 -> inf -> response 0
        np.power(ratio, DTYPE(params["pr_exponent"]), out=ratio)
        ratio += DTYPE(1)
        return np.divide(DTYPE(1), ratio, out=ratio)

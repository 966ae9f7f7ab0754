"""Lamina monopolar cell (LMC) stage, paper section 3.2.2.

Redundancy removal and edge enhancement: a relaxed ("leaky") temporal high-pass
``x - (1 - r) * LPF_t(x)`` -- its residual DC fraction ``r`` is why the paper's LMC output "is
not centred around 0" -- then a spatial centre-surround high-pass ``y - w * G_s(y)``, then a
linear gain clipped to [-1, 1]. Light-to-dark transitions give negative responses.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .filters import DTYPE, LowPass, spatial_gaussian
from .stage import Stage


class Lamina(Stage):
    """LMC state: the temporal low-pass of the relaxed high-pass."""

    name = "lamina"
    outputs = ("lamina",)

    def __init__(self) -> None:
        self.temporal: LowPass = self.lowpass_class()

    def step(self, x: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        """LMC response in [-1, 1] to the PR output ``x``."""
        slow = self.temporal.step(x, dt, params["lmc_tau_s"])
        y = x - DTYPE(1.0 - params["lmc_temporal_residual"]) * slow
        surround = spatial_gaussian(y, params["lmc_surround_fwhm_px"], wrap=params["wrap_columns"])
        y -= DTYPE(params["lmc_surround_weight"]) * surround
        y *= DTYPE(params["lmc_gain"])
        return np.clip(y, -1.0, 1.0, out=y)

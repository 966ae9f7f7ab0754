"""Lobula plate tangential cells (LPTC), paper section 3.2.5: spatio-temporal pooling of the
MLI magnitude (spatial Gaussian low-pass, then temporal low-pass) into the "LPTC map" from
which the receptive fields are read.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .filters import LowPass, spatial_gaussian, tau_from_cutoff
from .stage import Stage


class LPTC(Stage):
    """LPTC state: the temporal low-pass of the pooled map."""

    name = "lptc"
    outputs = ("lptc",)

    def __init__(self) -> None:
        self.temporal: LowPass = self.lowpass_class()

    def step(self, r: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        """Pool the MLI magnitude ``r``: spatial Gaussian, then temporal low-pass."""
        pooled = spatial_gaussian(r, params["lptc_fwhm_px"], wrap=params["wrap_columns"])
        return self.temporal.step(pooled, dt, tau_from_cutoff(params["lptc_cutoff_hz"]))

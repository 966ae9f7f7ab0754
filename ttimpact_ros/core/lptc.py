"""Lobula plate tangential cells (LPTC), paper section 3.2.5: spatio-temporal pooling of the
MLI magnitude (spatial Gaussian low-pass, then temporal low-pass) into the "LPTC map" from
which the receptive fields are read.

Ours, not the paper's: :meth:`LPTC.field_flow` pools the EMD's horizontal and vertical
outputs (the MLI's inputs ``E_h``, ``E_v``) over each receptive field with the same temporal
low-pass, so every field also reports the direction of its mean local motion
(``TimeToImpact.flow_direction_deg``). The LPTC map itself is unchanged by it.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .filters import DTYPE, LowPass, spatial_gaussian, tau_from_cutoff
from .stage import Stage


class LPTC(Stage):
    """LPTC state: the temporal low-pass of the pooled map."""

    name = "lptc"
    outputs = ("lptc",)

    def __init__(self) -> None:
        self.temporal: LowPass = self.lowpass_class()
        #: the low-pass of the receptive fields' mean EMD outputs (:meth:`field_flow`)
        self.flow: LowPass = self.lowpass_class()

    def step(self, r: np.ndarray, *, dt: float, params: Mapping[str, Any]) -> np.ndarray:
        """Pool the MLI magnitude ``r``: spatial Gaussian, then temporal low-pass."""
        pooled = spatial_gaussian(r, params["lptc_fwhm_px"], wrap=params["wrap_columns"])
        return self.temporal.step(pooled, dt, tau_from_cutoff(params["lptc_cutoff_hz"]))

    def field_flow(self, means: np.ndarray, *, dt: float, params: Mapping[str, Any]
                   ) -> np.ndarray:
        """Low-pass the receptive fields' mean EMD outputs with the LPTC's temporal cutoff
        (``lptc_cutoff_hz``): ``means`` is ``(2, n_fields[, B])``, the field means of
        ``E_h`` (+ towards increasing column) and ``E_v`` (+ up); returns the filtered state
        (same shape, float32)."""
        x = np.ascontiguousarray(means, dtype=DTYPE)
        return self.flow.step(x, dt, tau_from_cutoff(params["lptc_cutoff_hz"]))

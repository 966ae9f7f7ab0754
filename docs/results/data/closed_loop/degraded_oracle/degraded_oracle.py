"""A study, not a benchmark method: the ``oracle_lateral`` of ``ttimpact avoid`` (true seconds
in the fields the processor reads) with one or more of ``tti``'s imperfections put back, to
see which of them costs the robot what (docs/results/closed_loop.md, "What each
imperfection costs the oracle").

Usage: ``DEGRADE=lag,noise python degraded_oracle.py avoid --methods oracle_lateral ...``
(any ``ttimpact`` command line; the patch applies to ``oracle_lateral`` only). Degradations:

- ``lag``: each field's rate ``1 / tau`` low-passed with 0.225 s (the readout's 0.2 s plus
  half its 5-frame gap);
- ``noise``: the rate times ``exp(N(0, 0.25))``, independently per field and frame;
- ``long`` / ``short``: the rate divided / multiplied by 1.15;
- ``noahead``: the looming field ``ahead`` reads NaN (UNKNOWN) always;
- ``blindlow``: a ring field whose centre ray meets a ``fabric`` or ``uniform`` surface reads
  ``+inf`` (nothing approaching), as a flow readout that finds no texture.

The noise is drawn from ``default_rng(world index)``, so a run is reproducible.
"""
from __future__ import annotations

import math
import os
import sys

import numpy as np

from ttimpact_ros.evaluate.closed_loop import methods as _methods
from ttimpact_ros.processing.avoidance import DirectionEstimate, level_of
from ttimpact_ros.processing.estimation import LEVEL_UNKNOWN

KNOWN = {"lag", "noise", "long", "short", "noahead", "blindlow"}
DEGRADE = {d for d in os.environ.get("DEGRADE", "").split(",") if d}
if DEGRADE - KNOWN:
    raise SystemExit(f"unknown DEGRADE {sorted(DEGRADE - KNOWN)} (known: {sorted(KNOWN)})")
LAG_S, NOISE_SIGMA, SCALE, FPS = 0.225, 0.25, 1.15, 100.0

_base_init = _methods.LateralOracleMethod.__init__


def _init(self, values, world, **kw):  # type: ignore[no-untyped-def]
    _base_init(self, values, world, **kw)
    self._world, self._lp = world, None
    self._rng = np.random.default_rng(world.index)
    self._looming = [not rf.needs_translational_flow for rf in self.fields]


def _estimates(self, t_s, raw, yaw_rad, robot):  # type: ignore[no-untyped-def]
    v = robot.v_m_s * 1000.0
    head = math.degrees(robot.heading_rad)
    rate = np.empty(len(self.fields))
    for j, (rf, blind, loom) in enumerate(zip(self.fields, self.blind, self._looming)):
        if blind or ("noahead" in DEGRADE and loom):
            rate[j] = math.nan
            continue
        if v <= 0:
            rate[j] = 0.0
            continue
        d, which = self.scene.hit_at(robot.x_mm, robot.y_mm, head + rf.azimuth_deg,
                                     self.height_mm)
        texture = "photo" if which < 0 else self._world.textures[which]
        low = texture in ("fabric", "uniform") and not loom
        rate[j] = 0.0 if ("blindlow" in DEGRADE and low) else v / d
    if "noise" in DEGRADE:
        rate = rate * np.exp(self._rng.normal(0.0, NOISE_SIGMA, rate.size))
    if "long" in DEGRADE:
        rate = rate / SCALE
    if "short" in DEGRADE:
        rate = rate * SCALE
    if "lag" in DEGRADE:
        a = 1.0 - math.exp(-1.0 / (FPS * LAG_S))
        if self._lp is None:
            self._lp = rate.copy()
        else:
            ok = np.isfinite(rate) & np.isfinite(self._lp)
            self._lp = np.where(ok, self._lp + a * (rate - self._lp), rate)
        rate = self._lp
    out = []
    for rf, r in zip(self.fields, rate):
        if math.isnan(r):
            out.append(DirectionEstimate(rf.azimuth_deg, math.nan, LEVEL_UNKNOWN, 0.0))
            continue
        tau = math.inf if r <= 0 else 1.0 / r
        out.append(DirectionEstimate(rf.azimuth_deg, tau, level_of(tau, *self.levels), 1.0))
    return out


_methods.LateralOracleMethod.__init__ = _init
_methods.LateralOracleMethod.estimates = _estimates

if __name__ == "__main__":
    from ttimpact_ros.tools.cli import main
    sys.exit(main(sys.argv[1:]))

"""A study, not a benchmark method: ``tti`` (the processor's estimates, as ``ttimpact avoid``
runs them) with the truth put in for one kind of its errors at a time, to see which of them
costs the robot what (docs/results/closed_loop.md, "What a perfect part of tti would buy").
The mirror image of ``degraded_oracle/``: there the oracle gets tti's imperfections one by
one, here tti loses them one by one.

Usage: ``HYBRID=ahead_nofalse python hybrid.py avoid --methods tti ...`` (any ``ttimpact``
command line; the patch applies to ``tti`` only). The truth of a field is the oracle's,
``L / v`` along its centre ray (0 speed: ``+inf``), its level by the processor's thresholds.
Rules (comma-separated, applied in this order):

- ``ahead``: the looming field ``ahead`` reads the truth always;
- ``ahead_nofalse``: ``ahead`` as tti reads it, except that a WARNING or ALERT while the
  truth is above twice ``level_warning_s`` (the benchmark's false warning) reads the truth
  instead (CLEAR: nothing near);
- ``ahead_nomiss``: ``ahead`` as tti reads it, except that a level below WARNING while the
  truth is at most ``level_warning_s`` reads the truth instead (the warning it missed);
- ``ring_nofalse`` / ``ring_nomiss``: the same two for every ring field (the controller
  considers those within +/-45 deg);
- ``low``: every field whose centre ray meets a ``fabric`` or ``uniform`` surface reads the
  truth (a perfect low-contrast channel).
"""
from __future__ import annotations

import math
import os
import sys

from ttimpact_ros.evaluate.closed_loop import methods as _methods
from ttimpact_ros.processing.avoidance import DirectionEstimate, level_of
from ttimpact_ros.processing.estimation import LEVEL_WARNING
from ttimpact_ros.sim.camera import PanoramicCamera

KNOWN = ("ahead", "ahead_nofalse", "ahead_nomiss", "ring_nofalse", "ring_nomiss", "low")
HYBRID = [h for h in os.environ.get("HYBRID", "").split(",") if h]
if set(HYBRID) - set(KNOWN):
    raise SystemExit(f"unknown HYBRID {sorted(set(HYBRID) - set(KNOWN))} (known: {KNOWN})")

_base_init = _methods.TtiMethod.__init__
_base_estimates = _methods.TtiMethod.estimates


def _init(self, values, world, **kw):  # type: ignore[no-untyped-def]
    _base_init(self, values, world, **kw)
    self._world = world
    self._levels = _methods.level_thresholds(values)
    self._height = float(PanoramicCamera().height_mm)
    self._rfs = list(self.proc.receptive_fields)
    self.replaced = 0


def _estimates(self, t_s, raw, yaw_rad, robot):  # type: ignore[no-untyped-def]
    ests = _base_estimates(self, t_s, raw, yaw_rad, robot)
    if ests is None or not HYBRID:
        return ests
    v = robot.v_m_s * 1000.0
    head = math.degrees(robot.heading_rad)
    warn = self._levels[1]
    out = []
    for rf, e in zip(self._rfs, ests):
        d, which = self._world.scene.hit_at(robot.x_mm, robot.y_mm, head + rf.azimuth_deg,
                                            self._height)
        tau = d / v if v > 0 else math.inf
        texture = "photo" if which < 0 else self._world.textures[which]
        loom = not rf.needs_translational_flow
        take = False
        for h in HYBRID:
            if h == "ahead":
                take |= loom
            elif h in ("ahead_nofalse", "ring_nofalse"):
                take |= (loom == (h == "ahead_nofalse")) and e.level >= LEVEL_WARNING \
                    and tau > 2.0 * warn
            elif h in ("ahead_nomiss", "ring_nomiss"):
                take |= (loom == (h == "ahead_nomiss")) and e.level < LEVEL_WARNING \
                    and tau <= warn
            elif h == "low":
                take |= texture in ("fabric", "uniform")
        if take:
            self.replaced += 1
            e = DirectionEstimate(rf.azimuth_deg, tau, level_of(tau, *self._levels), 1.0)
        out.append(e)
    return out


_methods.TtiMethod.__init__ = _init
_methods.TtiMethod.estimates = _estimates

if __name__ == "__main__":
    from ttimpact_ros.tools.cli import main
    sys.exit(main(sys.argv[1:]))

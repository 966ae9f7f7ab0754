"""Fitness functions for :class:`~.tuner.Tuner` (picklable, so they run in worker processes
and Ray tasks): :class:`GridObjective`, Gadj of an algorithm over a recording grid (what
``ttimpact tune`` maximises), and :class:`SphereObjective`, a cheap function with a known
optimum for tests and engine benchmarks."""
from __future__ import annotations

import time
from typing import Any, Mapping

import numpy as np

from ttimpact_ros.evaluate.fitness import GridEvaluation
from ttimpact_ros.evaluate.invariance import property_check, violation
from ttimpact_ros.tuning.space import SearchSpace


class SphereObjective:
    """A cheap objective with a known optimum: ``fitness = -|u - u*|^2`` in the search space's
    unit coordinates, maximal (0) at ``target``. For tests and engine benchmarks; ``cost_s``
    adds a sleep to mimic an expensive evaluation."""

    def __init__(self, space: SearchSpace, target: Mapping[str, Any], cost_s: float = 0.0) -> None:
        self.space = space
        self.target = space.to_unit(target)
        self.cost_s = cost_s

    def __call__(self, values: Mapping[str, Any]) -> dict[str, Any]:
        if self.cost_s:
            time.sleep(self.cost_s)
        u = self.space.to_unit(values)
        d2 = float(np.sum((u - self.target) ** 2))
        return {"fitness": -d2, "abs_spearman": float(abs(u[0] - self.target[0])),
                "separation": -d2}


#: Fitness of a candidate that breaks the contrast constraint: below every feasible Gadj
#: (and the tuner's failed-evaluation value), lower the larger the violation.
INFEASIBLE_FITNESS: float = -1e12


class GridObjective:
    """Gadj of ``algorithm`` over a recording grid; picklable (only the grid spec travels):
    each worker process builds and caches its own :class:`GridEvaluation` on first use.

    With ``contrast_limit`` a candidate must first pass the drifting-texture check of
    :mod:`ttimpact_ros.evaluate.invariance`: max/min response over 9x the contrast at most
    ``contrast_limit`` on every texture, and a response that still rises with speed (at least
    3x from 0.05 to 0.5 px/frame). One that fails is not evaluated on the grid (seconds
    instead of minutes) and ranks below every feasible candidate, ordered by how far it
    misses (log-ratio units), so the search is pulled back towards feasibility."""

    def __init__(self, algorithm: int, grid: str, cache: str | None = None,
                 contrast_limit: float | None = None) -> None:
        if contrast_limit is not None and not contrast_limit >= 1.0:
            raise ValueError(f"contrast limit is a max/min ratio, >= 1; got {contrast_limit}")
        self.algorithm, self.grid, self.cache = algorithm, grid, cache
        self.contrast_limit = contrast_limit

    def __call__(self, values: Mapping[str, Any]) -> dict[str, Any]:
        metrics: dict[str, Any] = {}
        if self.contrast_limit is not None:
            check = property_check(self.algorithm, dict(values))
            metrics.update(check)
            excess = violation(check, self.contrast_limit)
            if excess > 0:
                metrics.update(infeasible=True, gadj=None,
                               fitness=INFEASIBLE_FITNESS - 1e6 * excess)
                return metrics
        metrics.update(_evaluation(self.grid, self.cache).evaluate(self.algorithm, dict(values)))
        metrics["fitness"] = metrics["gadj"]
        metrics["abs_spearman"] = abs(metrics["spearman_mean"])
        return metrics


#: One grid evaluation (its rendered frames and cache) per worker process and grid.
_EVALUATIONS: dict[tuple[str, str | None], Any] = {}


def _evaluation(grid: str, cache: str | None) -> Any:
    key = (grid, cache)
    if key not in _EVALUATIONS:
        _EVALUATIONS[key] = GridEvaluation(grid, cache_dir=cache)
    return _EVALUATIONS[key]

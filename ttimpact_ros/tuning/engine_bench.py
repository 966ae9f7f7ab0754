"""Fitness evaluations per hour, local processes vs Ray (``ttimpact bench --suite tuning``;
prints figures, never a unit test). Each configuration evaluates the same ``n`` candidates
(random points of algorithm #4's search space, fixed seed) on the grid."""
from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np

from ttimpact_ros.tuning.engines import available_engines, make_engine
from ttimpact_ros.tuning.objectives import GridObjective
from ttimpact_ros.tuning.space import SearchSpace
from ttimpact_ros.tuning.tuner import CandidateEvaluation

CONFIGS: tuple[tuple[str, int], ...] = (("local", 1), ("local", 2), ("ray", 1), ("ray", 2))


def evaluations_per_hour(grid: str = "quick", n: int = 4, algorithm: int = 4,
                         configs: Sequence[tuple[str, int]] = CONFIGS,
                         cache: str | None = None) -> dict[str, Any]:
    space = SearchSpace.for_algorithm(algorithm)
    units = list(np.random.default_rng(0).random((n, space.dim)))
    evaluate = CandidateEvaluation(GridObjective(algorithm, grid, cache), space, {})
    evaluate(units[0])  # render / load the grid's frames once, outside the timing
    have = set(available_engines())
    rows = []
    for name, workers in configs:
        if name not in have:
            rows.append({"engine": name, "workers": workers, "error": "not installed"})
            continue
        engine = make_engine(name, workers)
        try:
            engine.map(evaluate, units[:workers])  # warm the workers (import, frame cache)
            t0 = time.perf_counter()
            fitness = [m["fitness"] for m in engine.map(evaluate, units)]
            wall = time.perf_counter() - t0
        finally:
            engine.close()
        rows.append({"engine": name, "workers": workers, "evaluations": n,
                     "wall_s": round(wall, 2), "per_hour": round(3600 * n / wall, 1),
                     "fitness": [round(f, 6) for f in fitness]})
    base = next((r["per_hour"] for r in rows if "per_hour" in r), None)
    for r in rows:
        if "per_hour" in r and base:
            r["speedup_vs_local1"] = round(r["per_hour"] / base, 2)
    return {"grid": grid, "algorithm": algorithm, "results": rows,
            "same_fitness_everywhere": len({tuple(r["fitness"]) for r in rows
                                            if "fitness" in r}) == 1}

"""Tuning: search space, optimisers on a cheap known objective, checkpoint/resume, engines."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.core.schema import SCHEMA_BY_NAME, preset
from ttimpact_ros.tuning import SearchSpace, TuneConfig, Tuner, pareto_front, relevant_parameters
from ttimpact_ros.tuning.engines import LocalEngine, make_engine
from ttimpact_ros.tuning.objectives import SphereObjective


def test_search_space_is_log_scaled_and_round_trips() -> None:
    sp = SearchSpace.for_algorithm(4)
    values = {k: preset(4)[k] for k in sp.names}
    back = sp.from_unit(sp.to_unit(values))
    for k in sp.names:
        assert back[k] == pytest.approx(values[k], rel=1e-9)
    # ca_semisat has the log range [1e-6, 1e3]: the middle is sqrt(lo * hi)
    u = np.full(sp.dim, 0.5)
    p = SCHEMA_BY_NAME["ca_semisat"]
    assert sp.from_unit(u)["ca_semisat"] == pytest.approx(math.sqrt(p.low * p.high))
    assert all(SCHEMA_BY_NAME[k].low <= v <= SCHEMA_BY_NAME[k].high
               for k, v in sp.from_unit(np.full(sp.dim, 2.0)).items())  # clipped into range
    with pytest.raises(ValueError, match="expected a vector of"):
        sp.from_unit(np.zeros(3))


def test_only_parameters_of_enabled_stages_are_searched() -> None:
    names1 = {p.name for p in relevant_parameters(1)}
    names4 = {p.name for p in relevant_parameters(4)}
    assert "emd_tau_s" in names1 and "lptc_cutoff_hz" in names1
    assert not any(n.startswith(("pr_", "lmc_", "ca_", "ma_", "nl_")) for n in names1)
    assert {"ca_semisat", "ma_semisat", "pr_tau_s"} <= names4
    assert not any(n.startswith("ca_") for n in (p.name for p in relevant_parameters(3)))
    with pytest.raises(ValueError, match="unknown parameter"):
        relevant_parameters(4, ["nope"])


@pytest.mark.parametrize("optimizer", ["cma", "de"])
def test_optimiser_improves_a_known_objective(tmp_path: Path, optimizer: str) -> None:
    sp = SearchSpace.for_algorithm(2, ["emd_tau_s", "lmc_gain", "pr_exponent", "lptc_fwhm_px"])
    target = sp.from_unit(np.array([0.2, 0.8, 0.35, 0.6]))
    tuner = Tuner(SphereObjective(sp, target), sp,
                  TuneConfig(algorithm=2, optimizer=optimizer, generations=25, popsize=8, seed=3),
                  tmp_path, start=preset(2))
    res = tuner.run()
    first = res.generations[0]["generation_best"]
    assert res.best_fitness > first and res.best_fitness > res.start_fitness
    assert res.best_fitness > -0.05  # within ~0.2 of the optimum in unit coordinates
    best = [res.generations[g]["best_fitness"] for g in range(len(res.generations))]
    assert all(b2 >= b1 for b1, b2 in zip(best, best[1:]))  # best-so-far never gets worse
    log = json.loads((tmp_path / "log.json").read_text())
    assert len(log["generations"]) == 25 and log["best"]["fitness"] == pytest.approx(res.best_fitness)


def test_resume_continues_from_the_checkpoint(tmp_path: Path) -> None:
    sp = SearchSpace.for_algorithm(2, ["emd_tau_s", "lmc_gain"])
    obj = SphereObjective(sp, sp.from_unit(np.array([0.3, 0.7])))
    full = Tuner(obj, sp, TuneConfig(algorithm=2, generations=8, popsize=6), tmp_path / "a").run()
    Tuner(obj, sp, TuneConfig(algorithm=2, generations=4, popsize=6), tmp_path / "b").run()
    resumed = Tuner(obj, sp, TuneConfig(algorithm=2, generations=8, popsize=6),
                    tmp_path / "b").run(resume=True)
    assert resumed.evaluations == full.evaluations == 49  # 8 x 6 and the start point
    # CMA-ES state is pickled: the resumed run is the uninterrupted run
    assert resumed.best_fitness == pytest.approx(full.best_fitness)
    assert [g["best_fitness"] for g in resumed.generations] == pytest.approx(
        [g["best_fitness"] for g in full.generations])
    with pytest.raises(OSError, match="no checkpoint"):
        Tuner(obj, sp, TuneConfig(algorithm=2), tmp_path / "none").run(resume=True)
    with pytest.raises(ValueError, match="different run"):
        other = SearchSpace.for_algorithm(2, ["emd_tau_s"])
        Tuner(SphereObjective(other, {"emd_tau_s": 0.02}), other,
              TuneConfig(algorithm=2, generations=9), tmp_path / "b").run(resume=True)


def test_process_pool_engine_gives_the_same_result_as_in_process(tmp_path: Path) -> None:
    sp = SearchSpace.for_algorithm(2, ["emd_tau_s", "lmc_gain"])
    obj = SphereObjective(sp, sp.from_unit(np.array([0.3, 0.7])))
    cfg = TuneConfig(algorithm=2, generations=3, popsize=4, seed=5)
    a = Tuner(obj, sp, cfg, tmp_path / "a", engine=LocalEngine(1)).run()
    engine = LocalEngine(2)
    try:
        b = Tuner(obj, sp, cfg, tmp_path / "b", engine=engine).run()
    finally:
        engine.close()
    assert a.best_values == b.best_values and a.best_fitness == b.best_fitness
    with pytest.raises(ValueError, match="unknown engine"):
        make_engine("spark")


def test_pareto_front_keeps_only_non_dominated_candidates() -> None:
    archive = [{"metrics": {"fitness": f, "abs_spearman": s}, "values": {"i": i}}
               for i, (f, s) in enumerate([(1, 0.5), (2, 0.6), (0.5, 0.1), (0.4, 0.7), (2, 0.4)])]
    front = {a["values"]["i"] for a in pareto_front(archive)}
    assert front == {2, 4}  # (2, 0.4) dominates (1, 0.5) and (2, 0.6); (0.5, 0.1) is best in rho


@pytest.mark.slow
def test_ray_engine_agrees_with_the_local_engine(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    from ttimpact_ros.tuning.engines import RayEngine

    sp = SearchSpace.for_algorithm(2, ["emd_tau_s", "lmc_gain"])
    obj = SphereObjective(sp, sp.from_unit(np.array([0.3, 0.7])))
    cfg = TuneConfig(algorithm=2, generations=3, popsize=4, seed=5)
    local = Tuner(obj, sp, cfg, tmp_path / "local").run()
    engine = RayEngine(workers=2)
    try:
        import ray

        # loopback only: the node this test started is 127.0.0.1
        assert {n["NodeManagerAddress"] for n in ray.nodes()} == {"127.0.0.1"}
        remote = Tuner(obj, sp, cfg, tmp_path / "ray", engine=engine).run()
    finally:
        engine.close()
    assert remote.best_values == local.best_values
    assert [g["best_fitness"] for g in remote.generations] == [g["best_fitness"] for g in local.generations]


class _SlowSphere(SphereObjective):
    def __call__(self, values):  # type: ignore[no-untyped-def]
        import time

        time.sleep(0.02)
        return super().__call__(values)


@pytest.mark.parametrize("optimizer", ["cma", "de"])
def test_a_time_budget_stops_the_run_at_a_generation_boundary(tmp_path: Path,
                                                              optimizer: str) -> None:
    sp = SearchSpace.for_algorithm(2, ["emd_tau_s", "lmc_gain"])
    obj = _SlowSphere(sp, sp.from_unit(np.array([0.3, 0.7])))
    cfg = TuneConfig(algorithm=2, optimizer=optimizer, generations=50, popsize=5,
                     max_seconds=0.3)
    res = Tuner(obj, sp, cfg, tmp_path).run()
    # each generation takes >= 5 x 20 ms: the budget ends the run long before 50 generations
    assert 1 <= len(res.generations) < 10
    assert res.evaluations == 1 + 5 * len(res.generations)   # only whole generations
    assert res.elapsed_s >= 0.3
    log = json.loads((tmp_path / "log.json").read_text())
    assert len(log["generations"]) == len(res.generations)
    with pytest.raises(ValueError, match="max_seconds"):
        TuneConfig(max_seconds=0)

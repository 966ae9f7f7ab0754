"""Racing (successive halving over recordings, tuning/racing.py): elimination, the ranking the
optimizer sees, budget accounting, determinism, the stratified subsets, and a real partial
evaluation on the tiny grid."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ttimpact_ros.evaluate.grids import tiny_grid
from ttimpact_ros.tuning import SearchSpace, TuneConfig, Tuner
from ttimpact_ros.tuning.engines import LocalEngine
from ttimpact_ros.tuning.racing import (PooledObjective, Racing, Rung, default_rungs,
                                        rank_fitness, stratified_order)
from ttimpact_ros.tuning.tuner import WORST_FITNESS, CandidateEvaluation

FULL_FRAMES = 1000


class FakeObjective:
    """Quality = -|u - 0.5|^2 in unit coordinates; a rung sees it with a deterministic error
    that shrinks as the rung grows, and costs frames in proportion to its recordings."""

    def __init__(self, space: SearchSpace, n_recordings: int = 12) -> None:
        self.space = space
        self.n = n_recordings
        self.calls: list[tuple[int, int]] = []      # (rung size, round(quality * 1e6))

    def quality(self, values) -> float:
        u = self.space.to_unit(values)
        return -float(np.sum((u - 0.5) ** 2))

    def __call__(self, values):
        q = self.quality(values)
        self.calls.append((self.n, round(q * 1e6)))
        return {"fitness": q, "frames_processed": FULL_FRAMES}

    def rung(self, values, rung: Rung):
        q = self.quality(values)
        k = len(rung.indices)
        noise = 1e-4 * (self.n - k) / self.n * math.sin(1e3 * q)
        self.calls.append((k, round(q * 1e6)))
        return {"fitness": q + noise, "frames_processed": FULL_FRAMES * k // (2 * self.n)}


def _space() -> SearchSpace:
    return SearchSpace.for_algorithm(2, ["lmc_gain", "emd_tau_s"])


def _rungs(n: int = 12) -> list[Rung]:
    idx = tuple(range(n))
    return [Rung(idx[:4], ("target",), 1 / 3), Rung(idx[:8], ("target",), 1 / 3),
            Rung(idx, ("no_motion", "background", "target"), None)]


def _population(rng_seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(rng_seed)
    pop = [np.clip(0.5 + 0.1 * rng.standard_normal(2), 0, 1) for _ in range(8)]
    pop.append(np.array([0.0, 1.0]))        # clearly the worst: a corner of the cube
    return pop


def test_a_clearly_worse_candidate_is_eliminated_at_the_first_rung() -> None:
    space = _space()
    obj = FakeObjective(space)
    racing = Racing(_rungs(), full_frames=FULL_FRAMES)
    res = racing.evaluate(LocalEngine(1), CandidateEvaluation(obj, space, {}), _population())
    worst = res[-1]
    assert worst["racing"]["rung"] == 0 and not worst["racing"]["full"]
    # 9 candidates -> 3 -> 1: one full evaluation per generation
    assert racing.last["per_rung"] == [9, 3, 1]
    full = [r for r in res if r["racing"]["full"]]
    assert len(full) == 1
    # the fully evaluated one is the truly best of the population
    qualities = [obj.quality(space.from_unit(u)) for u in _population()]
    assert full[0]["fitness"] == pytest.approx(max(qualities))
    # and the ranking the optimizer sees puts it first, the corner last
    order = np.argsort([-r["fitness"] for r in res])
    assert order[0] == int(np.argmax(qualities)) and order[-1] == 8


def test_budget_accounting() -> None:
    space = _space()
    obj = FakeObjective(space)
    racing = Racing(_rungs(), full_frames=FULL_FRAMES)
    engine = LocalEngine(1)
    ev = CandidateEvaluation(obj, space, {})
    racing.evaluate(engine, ev, _population(0))
    racing.evaluate(engine, ev, _population(1))
    # frames per rung: 4/12 and 8/12 of the recordings, target only (half a recording each)
    per_gen = 9 * (FULL_FRAMES * 4 // 24) + 3 * (FULL_FRAMES * 8 // 24) + 1 * FULL_FRAMES
    assert racing.last["frames"] == per_gen
    assert racing.last["full_frames"] == 9 * FULL_FRAMES
    assert racing.last["saving"] == pytest.approx(9 * FULL_FRAMES / per_gen)
    assert racing.totals["generations"] == 2 and racing.totals["candidates"] == 18
    assert racing.totals["per_rung"] == [18, 6, 2]
    assert racing.totals["frames"] == 2 * per_gen
    assert len(obj.calls) == 2 * (9 + 3 + 1)      # nothing evaluated twice


def test_racing_is_deterministic() -> None:
    space = _space()
    runs = []
    for _ in range(2):
        obj = FakeObjective(space)
        res = Racing(_rungs(), full_frames=FULL_FRAMES).evaluate(
            LocalEngine(1), CandidateEvaluation(obj, space, {}), _population(3))
        runs.append(([r["fitness"] for r in res], obj.calls))
    assert runs[0] == runs[1]


class _Unscorable(FakeObjective):
    def rung(self, values, rung):
        return {"fitness": float("nan"), "frames_processed": 1}


def test_a_race_always_ends_with_a_full_evaluation() -> None:
    """Rungs that cannot score anything (NaN) still promote candidates to the full one."""
    space = _space()
    racing = Racing(_rungs(), full_frames=FULL_FRAMES)
    res = racing.evaluate(LocalEngine(1), CandidateEvaluation(_Unscorable(space), space, {}),
                          _population())
    assert racing.last["per_rung"] == [9, 3, 1]
    assert sum(r["racing"]["full"] for r in res) == 1
    assert res[0]["racing"]["full"]                 # population order when nothing is scored


def test_rank_fitness_orders_by_rung_then_score() -> None:
    # candidates 0, 1 reached the full rung (2); 2 and 3 stopped at 1; 4 and 5 at 0, and 5's
    # partial score is higher than any full score: it must still rank below them
    partial = [1.0, 2.0, 0.5, 3.0, 0.1, 9.0]
    reached = [2, 2, 1, 1, 0, 0]
    f = rank_fitness(partial, reached)
    assert f[0] == 1.0 and f[1] == 2.0                   # full scores unchanged
    assert max(f[2], f[3]) < min(f[0], f[1])
    assert f[3] > f[2]                                   # order inside a rung kept
    assert max(f[4], f[5]) < min(f[2], f[3]) and f[5] > f[4]
    assert rank_fitness([WORST_FITNESS, 1.0], [0, 1])[0] == WORST_FITNESS


def test_rungs_must_end_with_the_full_evaluation() -> None:
    with pytest.raises(ValueError, match="last rung must be the full evaluation"):
        Racing([Rung((0, 1), ("target",), 0.5)])
    with pytest.raises(ValueError, match="keep fraction"):
        Rung((0,), ("target",), 1.5)
    with pytest.raises(ValueError, match="rung segments"):
        Rung((0,), ("peak",), 0.5)


def test_stratified_order_covers_every_tti_group_early() -> None:
    from ttimpact_ros.evaluate.frames import plans_from_recordings
    from ttimpact_ros.sim.experiment import quick_grid
    plans = plans_from_recordings(quick_grid())
    order = stratified_order(plans)
    assert sorted(order) == list(range(len(plans)))
    groups = sorted({p.tti_s for p in plans})
    assert {plans[i].tti_s for i in order[:len(groups)]} == set(groups)
    # the first third holds each of the 7 TTI groups once and mixes the backgrounds
    first = [plans[i] for i in order[:7]]
    assert len({p.background for p in first}) == 3
    assert order == stratified_order(plans)
    rungs = default_rungs(plans, eta=3, fractions=(1 / 3, 2 / 3))
    assert [len(r.indices) for r in rungs] == [7, 14, 21]
    assert set(rungs[0].indices) <= set(rungs[1].indices)
    assert rungs[0].constraint and not rungs[1].constraint
    assert set(rungs[-1].segments) == {"no_motion", "background", "target"}
    with pytest.raises(ValueError, match="eta"):
        default_rungs(plans, eta=1.0)
    exact = default_rungs(plans, fractions=(1.0,))      # every target segment: exact Gadj
    assert len(exact) == 2 and sorted(exact[0].indices) == list(range(21))
    assert exact[0].segments == ("target",)
    with pytest.raises(ValueError, match="increase within"):
        default_rungs(plans, fractions=(0.5, 0.5))


def test_tuner_with_racing_logs_the_race_and_only_full_candidates_are_best(tmp_path) -> None:
    space = _space()
    obj = FakeObjective(space)
    tuner = Tuner(obj, space, TuneConfig(algorithm=2, generations=2, popsize=6, seed=2),
                  tmp_path, racing=Racing(_rungs(), full_frames=FULL_FRAMES))
    res = tuner.run()
    log = json.loads((tmp_path / "log.json").read_text())
    assert [g["racing"]["per_rung"] for g in log["generations"]] == [[6, 2, 1], [6, 2, 1]]
    best = tuner.best()
    assert best["metrics"].get("racing", {"full": True})["full"]     # start point or a full one
    assert res.evaluations == 1 + 12


@pytest.fixture(scope="module")
def tiny_objective(tmp_path_factory):
    return PooledObjective(5, "tiny-test", recordings=tiny_grid(),
                           cache=str(tmp_path_factory.mktemp("cache")))


@pytest.mark.slow
def test_partial_rung_on_every_recording_gives_the_full_gadj(tiny_objective) -> None:
    """A rung's Gadj is the full evaluation's Gadj computed from the target segments only."""
    full = tiny_objective({})
    n = len(tiny_objective.plans)
    rung = Rung(tuple(range(n)), ("target",), 0.5)
    part = tiny_objective.rung({}, rung)
    assert part["gadj"] == pytest.approx(full["gadj"], rel=1e-12)
    assert part["frames_processed"] < 0.7 * full["frames_processed"]
    sub = tiny_objective.rung({}, Rung(tuple(stratified_order(tiny_objective.plans)[:4]),
                                       ("target",), 0.5))
    assert sub["recordings"] == 4 and sub["frames_processed"] < part["frames_processed"]


@pytest.mark.slow
def test_race_check_compares_the_race_with_full_evaluation(tiny_objective) -> None:
    from ttimpact_ros.core.schema import preset
    from ttimpact_ros.tuning.racing import race_check
    space = SearchSpace.for_algorithm(5, ["lmc_gain", "nl_semisat"])
    base = preset(5)
    cands = [{"lmc_gain": base["lmc_gain"] * f, "nl_semisat": base["nl_semisat"]}
             for f in (1.0, 0.5, 2.0)]
    r = race_check(tiny_objective, space, cands, fixed={k: v for k, v in base.items()
                                                         if k not in space.names})
    assert r["candidates"] == 3 and len(r["full_fitness"]) == 3
    # the race's pick was fully evaluated: its fitness is its full-evaluation fitness
    assert r["race_pick_matches_full"]
    assert r["race_fitness"][r["race_pick"]] == pytest.approx(r["full_fitness"][r["race_pick"]])
    assert 1 <= r["race_pick_full_rank"] <= 3
    assert r["frames"]["frames"] < r["frames"]["full_frames"]
    assert r["full_cpu_seconds"] > 0 and r["race_cpu_seconds"] > 0
    assert [a["recordings"] for a in r["rung_agreement"]] == [2, 4]

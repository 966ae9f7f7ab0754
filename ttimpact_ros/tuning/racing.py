"""Racing (successive halving) over recordings: rank a generation's candidates on a cheap
subset of the grid first and give the full evaluation only to the best.

One tuner generation of ``n`` candidates runs through *rungs* (:class:`Rung`): every
candidate is scored on a rung of recordings, only their *target* segments (Gadj needs no
other segment); a candidate breaking the contrast constraint (``contrast_limit``) is
rejected there before any frame is processed; the best ``ceil(n / eta)`` feasible ones go on
to the next rung, and the last rung is the full evaluation (every recording and segment:
the same metrics as without racing).

By default (:data:`DEFAULT_FRACTIONS`) the one partial rung is *every* recording's target
segment: it ranks exactly as the full evaluation does (Gadj is computed from the target
peaks alone) at about 60 % of its frames, and only the best ``1/eta`` pay for the
background and no-motion segments (the secondary metrics: rho, separation, the Pareto
front). Rungs on stratified *subsets* of the recordings (``fractions`` below 1, e.g.
:data:`SUBSET_FRACTIONS`: a third, then two thirds) are cheaper -- 2.3x the evaluations per
core-hour on the pooled families -- but ranked the candidates of docs/results/families.md poorly
(Spearman -0.15 with the full Gadj at a third of the recordings; the race dropped the full
evaluation's best): Gadj over a few recordings per TTI group is dominated by its confidence
limit. :func:`race_check` measures this for a grid and a candidate set.

The subsets are nested prefixes of one *stratified order* of the recordings
(:func:`stratified_order`): round-robin over the TTI groups and, inside a group, over the
configurations / families and backgrounds, so every rung holds every TTI group in the same
proportions as the grid.

**What the optimizer sees.** CMA-ES and DE rank candidates, so each candidate's fitness must
order them: a candidate eliminated at rung ``k`` ranks below every candidate that reached a
higher rung, and in the order of its rung-``k`` score among those eliminated with it. Its
``fitness`` is its partial score shifted down just below the lowest fitness of the rung above
when needed (the unshifted score stays in ``racing.partial_fitness``); only fully evaluated
candidates can be the run's best. ``Racing.last`` and the generation record (``racing``)
account for the work: candidates per rung, frames processed, and the frames a full
evaluation of every candidate would have cost.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ttimpact_ros.core import statistics as st
from ttimpact_ros.core.responses import segment_response
from ttimpact_ros.evaluate.families import FAMILIES, TUNED_ON
from ttimpact_ros.evaluate.fitness import GridEvaluation, Responses, statistics
from ttimpact_ros.evaluate.frames import SEGMENTS, RecordingPlan
from ttimpact_ros.evaluate.invariance import property_check, violation

from .engines import LocalEngine
from .objectives import INFEASIBLE_FITNESS
from .tuner import WORST_FITNESS, CandidateEvaluation

__all__ = ["DEFAULT_FRACTIONS", "FAMILIES_PREFIX", "PooledObjective", "Racing", "Rung",
           "RungEvaluation", "SUBSET_FRACTIONS", "default_rungs", "race_check", "rank_fitness",
           "stratified_order"]

#: ``--grid`` value prefix selecting the pooled recordings of scene families.
FAMILIES_PREFIX = "families"


@dataclass(frozen=True)
class Rung:
    """One stage of the race: the recordings (plan indices) and segments scored, and how many
    candidates go on to the next rung (``None``: the last rung)."""

    indices: tuple[int, ...]
    segments: tuple[str, ...]
    keep_fraction: float | None
    #: Run the objective's constraint (contrast invariance) here: the first rung's job.
    constraint: bool = False

    def __post_init__(self) -> None:
        if not self.indices:
            raise ValueError("a rung needs at least one recording")
        if not set(self.segments) <= set(SEGMENTS) or not self.segments:
            raise ValueError(f"rung segments must be among {SEGMENTS}, got {self.segments}")
        if self.keep_fraction is not None and not 0 < self.keep_fraction < 1:
            raise ValueError(f"keep fraction must be in (0, 1), got {self.keep_fraction}")

    def keep(self, n: int) -> int:
        """Candidates promoted out of ``n`` scored here (at least one)."""
        assert self.keep_fraction is not None
        return max(1, math.ceil(n * self.keep_fraction - 1e-9))


def stratified_order(plans: Sequence[RecordingPlan]) -> list[int]:
    """Plan indices in an order whose every prefix covers the TTI groups evenly: round-robin
    over the groups (increasing TTI), taking inside each group the next recording of a
    round-robin over its strata (name prefix = family, then configuration) and backgrounds.
    Deterministic (no randomness: the race must be reproducible)."""
    tti = np.array([p.tti_s for p in plans])
    t_g, _ = st.group_by_tti(tti, np.zeros(len(plans)))
    queues: list[list[int]] = []
    for t in t_g:
        members = [i for i in range(len(plans)) if abs(plans[i].tti_s - t) <= 0.005 * t]
        # interleave strata (family prefix + configuration), each in background order
        strata: dict[tuple, list[int]] = {}
        for i in members:
            p = plans[i]
            fam = getattr(p.recording, "family", "")
            strata.setdefault((fam, p.configuration), []).append(i)
        lists = [sorted(v, key=lambda i: (plans[i].intensity, plans[i].name))
                 for _, v in sorted(strata.items(), key=lambda kv: str(kv[0]))]
        # alternate backgrounds between strata so a short prefix mixes them
        for k, lst in enumerate(lists):
            r = k % len(lst)
            lists[k] = lst[r:] + lst[:r]
        q = []
        while any(lists):
            for lst in lists:
                if lst:
                    q.append(lst.pop(0))
        # rotate each group by its rank, so the groups' first picks differ in background
        r = len(queues) % len(q)
        queues.append(q[r:] + q[:r])
    order: list[int] = []
    while any(queues):
        for q in queues:
            if q:
                order.append(q.pop(0))
    return order


#: The default partial rungs: every recording's target segment (exact Gadj). Smaller
#: subsets are cheaper but ranked the candidates of docs/results/families.md poorly (Spearman -0.15
#: at a third of the recordings): pass them explicitly, e.g. ``(1 / 3, 2 / 3)``.
DEFAULT_FRACTIONS: tuple[float, ...] = (1.0,)
#: Subset rungs measured in docs/results/families.md (a third, then two thirds of the recordings).
SUBSET_FRACTIONS: tuple[float, ...] = (1 / 3, 2 / 3)


def default_rungs(plans: Sequence[RecordingPlan], *, eta: float = 3.0,
                  fractions: Sequence[float] = DEFAULT_FRACTIONS) -> list[Rung]:
    """Rungs on nested stratified prefixes of ``fractions`` of the recordings (target segments
    only), then the full evaluation; ``1/eta`` of the candidates go on from each rung.
    A fraction of 1 is every recording's target segment: Gadj exactly (it needs no other
    segment), so that rung ranks as the full evaluation does, at about 60 % of its frames."""
    if not eta > 1:
        raise ValueError(f"eta must be > 1, got {eta}")
    fr = list(fractions)
    if any(not 0 < f <= 1 for f in fr) or fr != sorted(set(fr)):
        raise ValueError(f"rung fractions must increase within (0, 1], got {fractions}")
    order = stratified_order(plans)
    n = len(order)
    rungs = []
    for j, f in enumerate(fr):
        k = max(1, math.ceil(f * n - 1e-9))
        rungs.append(Rung(tuple(order[:k]), ("target",), 1.0 / eta, constraint=j == 0))
    rungs.append(Rung(tuple(range(n)), tuple(SEGMENTS), None))
    return rungs


class RungEvaluation:
    """Picklable unit-vector -> metrics of one rung (as :class:`CandidateEvaluation` for the
    full evaluation): the objective's ``rung(values, rung)`` with the same error handling."""

    def __init__(self, candidate: CandidateEvaluation, rung: Rung) -> None:
        self.candidate, self.rung = candidate, rung

    def __call__(self, u: np.ndarray) -> dict[str, Any]:
        c = self.candidate
        values = dict(c.fixed)
        values.update(c.space.from_unit(u))
        try:
            metrics = dict(c.objective.rung(values, self.rung))   # type: ignore[attr-defined]
        except (ValueError, FloatingPointError, ArithmeticError) as exc:
            metrics = {"fitness": float("nan"), "error": str(exc)}
        f = metrics.get("fitness", float("nan"))
        metrics["fitness"] = float(f) if f is not None and math.isfinite(float(f)) \
            else WORST_FITNESS
        return metrics


def rank_fitness(partial: Sequence[float], reached: Sequence[int]) -> list[float]:
    """Fitness values that order candidates by (rung reached, score there): each rung's
    eliminated candidates keep their score, shifted down (together) just below the lowest
    value of the candidates that went further, if needed. Values at or below
    :data:`WORST_FITNESS` (failed or infeasible) are left alone."""
    out = [float(x) for x in partial]
    top = max(reached) if reached else 0
    floor = math.inf
    for k in range(top, -1, -1):
        idx = [i for i, r in enumerate(reached) if r == k]
        ok = [i for i in idx if out[i] > WORST_FITNESS]
        if k < top and ok and math.isfinite(floor):
            hi = max(out[i] for i in ok)
            if hi >= floor:
                shift = hi - floor + 1e-6 * max(1.0, abs(floor))
                for i in ok:
                    out[i] -= shift
        vals = [out[i] for i in ok]
        if vals:
            floor = min(floor, min(vals))
    return out


class Racing:
    """Successive halving of one generation over :class:`Rung` s (module docstring).

    ``rungs``: e.g. :func:`default_rungs` of the objective's plans; the last must be the full
    evaluation (``CandidateEvaluation``'s ``objective(values)``), which is what makes a
    racing run's best candidate comparable with a full run's."""

    def __init__(self, rungs: Sequence[Rung], *, full_frames: int | None = None) -> None:
        rungs = list(rungs)
        if not rungs or rungs[-1].keep_fraction is not None:
            raise ValueError("the last rung must be the full evaluation (keep_fraction None)")
        if any(r.keep_fraction is None for r in rungs[:-1]):
            raise ValueError("every rung but the last must promote a fraction")
        self.rungs = rungs
        self.full_frames = full_frames
        self.last: dict[str, Any] = {}
        self.totals: dict[str, Any] = {"generations": 0, "candidates": 0, "frames": 0,
                                       "full_frames": 0, "per_rung": [0] * len(rungs)}

    def evaluate(self, engine: Any, candidate: CandidateEvaluation,
                 population: Sequence[np.ndarray]) -> list[dict[str, Any]]:
        """Metrics for every candidate of ``population`` (in order), raced."""
        pop = [np.asarray(u) for u in population]
        n = len(pop)
        results: list[dict[str, Any]] = [{} for _ in range(n)]
        reached = [0] * n
        alive = list(range(n))
        scored = []
        frames = 0
        for k, rung in enumerate(self.rungs):
            last = rung.keep_fraction is None
            fn: Callable[[np.ndarray], dict[str, Any]] = candidate if last else \
                RungEvaluation(candidate, rung)
            ms = engine.map(fn, [pop[i] for i in alive])
            scored.append(len(alive))
            for i, m in zip(alive, ms):
                results[i] = dict(m)
                reached[i] = k
                frames += int(m.get("frames_processed", m.get("frames", 0)) or 0)
            if last:
                break
            feasible = [i for i in alive if not results[i].get("infeasible")
                        and results[i]["fitness"] > WORST_FITNESS]
            if not feasible:
                # nothing could be scored here (e.g. a failed evaluation): never end a race
                # without a full evaluation -- promote the candidates that are not
                # infeasible, in population order
                feasible = [i for i in alive if not results[i].get("infeasible")]
            ranked = sorted(feasible, key=lambda i: (-results[i]["fitness"], i))
            alive = sorted(ranked[:rung.keep(len(alive))])
            if not alive:
                break
        partial = [r["fitness"] for r in results]
        fitness = rank_fitness(partial, reached)
        top = len(self.rungs) - 1
        for i, r in enumerate(results):
            r["racing"] = {"rung": reached[i], "rungs": len(self.rungs),
                           "partial_fitness": partial[i], "full": reached[i] == top}
            r["fitness"] = fitness[i]
        full = (self.full_frames or 0) * n
        self.last = {"candidates": n, "per_rung": scored, "frames": frames,
                     "full_frames": full,
                     "saving": (full / frames) if frames and full else None}
        t = self.totals
        t["generations"] += 1
        t["candidates"] += n
        t["frames"] += frames
        t["full_frames"] += full
        t["per_rung"] = [a + b for a, b in zip(t["per_rung"], scored + [0] * (
            len(self.rungs) - len(scored)))]
        return results


# ============================================================================ objective
def _parse_source(source: str) -> tuple[str, tuple[str, ...]]:
    if source == FAMILIES_PREFIX or source.startswith(FAMILIES_PREFIX + ":"):
        names = tuple(n for n in source.partition(":")[2].split(",") if n) or TUNED_ON
        for n in names:
            if n not in FAMILIES:
                raise ValueError(f"unknown family {n!r}; known: {', '.join(FAMILIES)}")
        return FAMILIES_PREFIX, names
    return source, ()


#: Constraint results per (algorithm, limit) and parameter set, in this process.
_CHECKS: dict[tuple[int, float], dict[tuple, dict[str, Any]]] = {}
#: One evaluation (plans, cached frames) per worker process and source.
_EVALUATIONS: dict[tuple[str, str | None, bool], GridEvaluation] = {}


class PooledObjective:
    """Gadj of ``algorithm`` over a recording pool, with the rung evaluations racing needs.

    ``source``: ``"families"`` (the tuned-on families pooled, :data:`TUNED_ON`),
    ``"families:a,b,..."``, or anything :class:`GridEvaluation` takes (``"quick"``,
    ``"paper"``, a manifest directory); or ``recordings`` (then ``source`` only names
    them). Picklable: only the specification travels, each process builds and caches its
    evaluation on first use. Its full evaluation
    (``objective(values)``) gives the same metrics as :class:`~.objectives.GridObjective`
    on the same recordings, plus, for families, each family's Gadj (``family_gadj``)."""

    def __init__(self, algorithm: int, source: str = FAMILIES_PREFIX, *,
                 cache: str | os.PathLike[str] | None = None,
                 contrast_limit: float | None = None, quick: bool = False,
                 recordings: Sequence[Any] | None = None) -> None:
        if contrast_limit is not None and not contrast_limit >= 1.0:
            raise ValueError(f"contrast limit is a max/min ratio, >= 1; got {contrast_limit}")
        self.algorithm = int(algorithm)
        self.source = str(source)
        self.kind, self.families = _parse_source(self.source)
        self.cache = str(cache) if cache is not None else None
        self.contrast_limit = contrast_limit
        self.quick = bool(quick)
        #: Explicit recordings (``source`` then only names them, e.g. in tests).
        self.recordings = list(recordings) if recordings is not None else None

    def evaluation(self) -> GridEvaluation:
        key = (self.source, self.cache, self.quick)
        if key not in _EVALUATIONS:
            if self.recordings is not None:
                _EVALUATIONS[key] = GridEvaluation(self.recordings, cache_dir=self.cache, jobs=1)
            elif self.kind == FAMILIES_PREFIX:
                recs = [r for n in self.families for r in FAMILIES[n].recordings(
                    quick=self.quick)]
                _EVALUATIONS[key] = GridEvaluation(recs, cache_dir=self.cache, jobs=1)
            else:
                _EVALUATIONS[key] = GridEvaluation(self.source, cache_dir=self.cache, jobs=1)
        return _EVALUATIONS[key]

    @property
    def plans(self) -> list[RecordingPlan]:
        return self.evaluation().plans

    def _constraint(self, values: Mapping[str, Any]) -> dict[str, Any] | None:
        """The contrast-invariance check's metrics; with ``infeasible`` set when it fails.
        Memoised per parameter set in this process, so a candidate promoted to the full
        evaluation is not checked twice."""
        if self.contrast_limit is None:
            return None
        key = tuple(sorted((k, repr(v)) for k, v in values.items()))
        memo = _CHECKS.setdefault((self.algorithm, self.contrast_limit), {})
        if key not in memo:
            check = dict(property_check(self.algorithm, dict(values)))
            excess = violation(check, self.contrast_limit)
            if excess > 0:
                check.update(infeasible=True, gadj=None,
                             fitness=INFEASIBLE_FITNESS - 1e6 * excess, frames_processed=0)
            if len(memo) > 256:
                memo.clear()
            memo[key] = check
        return dict(memo[key])

    def __call__(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The full evaluation: every recording and segment."""
        metrics: dict[str, Any] = {}
        check = self._constraint(values)
        if check is not None:
            metrics.update(check)
            if check.get("infeasible"):
                return metrics
        ev = self.evaluation()
        tr = ev.traces(self.algorithm, dict(values))
        resp = _responses(ev.plans, tr, range(len(ev.plans)))
        metrics.update(statistics(ev.plans, resp))
        metrics["fitness"] = metrics["gadj"]
        metrics["abs_spearman"] = abs(metrics["spearman_mean"])
        metrics["frames_processed"] = ev.n_frames
        if self.kind == FAMILIES_PREFIX:
            fam: dict[str, Any] = {}
            for name in self.families:
                idx = [i for i, p in enumerate(ev.plans) if p.name.startswith(name + "_")]
                sub = [ev.plans[i] for i in idx]
                r = Responses(*(getattr(resp, s)[idx] for s in ("no_motion", "background",
                                                                 "target")))
                fam[name] = statistics(sub, r).get("gadj")
            metrics["family_gadj"] = fam
        return metrics

    def rung(self, values: Mapping[str, Any], rung: Rung) -> dict[str, Any]:
        """A partial evaluation: Gadj of the target peaks of ``rung.indices`` (the contrast
        check first where ``rung.constraint``: the first rung, so later rungs see only
        candidates that passed)."""
        metrics: dict[str, Any] = {}
        if rung.constraint:
            check = self._constraint(values)
            if check is not None:
                metrics.update(check)
                if check.get("infeasible"):
                    return metrics
        ev = self.evaluation()
        segs = tuple(rung.segments)
        tr = ev.traces(self.algorithm, dict(values), segments=segs, indices=rung.indices)
        plans = ev.plans
        peaks = np.array([float(segment_response(tr[(i, "target")][:, 0], "target",
                                                 plans[i].windows["target"]))
                          for i in rung.indices])
        tti = np.array([plans[i].tti_s for i in rung.indices])
        frames = sum(plans[i].segments[s][1] - plans[i].segments[s][0]
                     for i in rung.indices for s in segs)
        metrics.update(frames_processed=frames, recordings=len(rung.indices))
        if not np.all(np.isfinite(peaks)):
            metrics.update(fitness=math.nan, error="non-finite responses")
            return metrics
        t_g, groups = st.group_by_tti(tti, peaks)
        try:
            gs = st.geometric_score(groups, t_g)
        except ValueError as exc:
            metrics.update(fitness=math.nan, error=str(exc))
            return metrics
        metrics.update(gadj=gs.gadj, g_raw=gs.g_raw, fitness=gs.gadj)
        if not math.isfinite(gs.gadj) and math.isfinite(gs.g_raw):
            # too few TTI pairs in the subset for Gadj's confidence interval: rank by the
            # geometric mean of D alone (the same for every candidate of the rung)
            metrics.update(fitness=gs.g_raw, partial_metric="g_raw")
        return metrics


def _responses(plans: Sequence[RecordingPlan], tr: Mapping[tuple[int, str], np.ndarray],
               indices: Any) -> Responses:
    vals: dict[str, list[float]] = {s: [] for s in SEGMENTS}
    for i in indices:
        for s in SEGMENTS:
            vals[s].append(float(segment_response(tr[(i, s)][:, 0], s, plans[i].windows[s])))
    return Responses(*(np.array(vals[s]) for s in ("no_motion", "background", "target")))


def race_check(objective: "PooledObjective", space: Any,
               candidates: Sequence[Mapping[str, Any]], *, eta: float = 3.0,
               fractions: Sequence[float] = SUBSET_FRACTIONS,
               fixed: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Racing against the full evaluation on the same candidates, one process (no
    constraint): the time of each (CPU seconds of this process, so other load on the
    machine does not enter; wall seconds beside), evaluations per hour of one core, every
    candidate's full fitness, the Spearman rank agreement of each partial rung's score with
    the full fitness, and where the race's pick ranks in the full evaluation (1 = the race
    chose the full evaluation's best).

    Every candidate's rung scores come from the traces of its full evaluation (a segment is
    processed from a cold start, so its trace does not depend on what else is evaluated;
    ``test_tuning_racing`` checks a rung against the full evaluation); the race itself is run
    and timed separately."""
    import time  # lazy: only this measurement needs the clock
    from scipy.stats import spearmanr  # lazy: start-up time (scipy.stats)

    ev = objective.evaluation()
    plans = ev.plans
    rungs = default_rungs(plans, eta=eta, fractions=fractions)
    base = dict(fixed or {})
    full_fit, part_fit = [], [[] for _ in rungs[:-1]]
    part_raw: list[list[float]] = [[] for _ in rungs[:-1]]
    responses = []
    t0, c0 = time.perf_counter(), time.process_time()
    for c in candidates:
        values = dict(base)
        values.update(c)
        tr = ev.traces(objective.algorithm, values)
        resp = _responses(plans, tr, range(len(plans)))
        full_fit.append(float(statistics(plans, resp)["gadj"]))
        responses.append(resp.to_dict())
        for k, rung in enumerate(rungs[:-1]):
            idx = list(rung.indices)
            t_g, groups = st.group_by_tti(np.array([plans[i].tti_s for i in idx]),
                                          resp.target[idx])
            gs = st.geometric_score(groups, t_g)
            part_fit[k].append(float(gs.gadj))
            part_raw[k].append(float(gs.g_raw))
    w_full, t_full = time.perf_counter() - t0, time.process_time() - c0
    cand = CandidateEvaluation(objective, space, base)
    racing = Racing(rungs, full_frames=ev.n_frames)
    t0, c0 = time.perf_counter(), time.process_time()
    raced = racing.evaluate(LocalEngine(1), cand, [space.to_unit(c) for c in candidates])
    w_race, t_race = time.perf_counter() - t0, time.process_time() - c0
    f_full = np.array(full_fit)
    agreement = [{"rung": k, "recordings": len(r.indices),
                  "spearman": float(spearmanr(part_fit[k], f_full).statistic),
                  "spearman_g_raw": float(spearmanr(part_raw[k], f_full).statistic),
                  "scores": part_fit[k], "g_raw": part_raw[k]}
                 for k, r in enumerate(rungs[:-1])]
    pick = max(range(len(candidates)), key=lambda i: raced[i]["fitness"])
    n = len(candidates)
    return {"candidates": n, "recordings": len(plans), "frames_per_full_evaluation": ev.n_frames,
            "full_cpu_seconds": t_full, "race_cpu_seconds": t_race,
            "full_wall_seconds": w_full, "race_wall_seconds": w_race,
            "full_evaluations_per_hour": 3600.0 * n / t_full,
            "raced_evaluations_per_hour": 3600.0 * n / t_race,
            "speedup": t_full / t_race, "full_fitness": full_fit,
            "race_fitness": [m["fitness"] for m in raced],
            "race_rung_reached": [m["racing"]["rung"] for m in raced],
            "race_pick": pick, "race_pick_full_rank": 1 + int(np.sum(f_full > f_full[pick])),
            "race_pick_matches_full": bool(np.isclose(raced[pick]["fitness"], f_full[pick])),
            "full_best": int(np.argmax(f_full)), "rung_agreement": agreement,
            "frames": racing.last, "order": stratified_order(plans),
            "tti": [p.tti_s for p in plans], "names": [p.name for p in plans],
            "responses": responses}

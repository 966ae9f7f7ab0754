"""The closed-loop obstacle avoidance benchmark (``ttimpact avoid``):
every method of :data:`~.methods.METHODS` drives an :mod:`.episode` in each of the benchmark's
random courses (:data:`~ttimpact_ros.sim.world_table.WORLDS` ``"random"``), with the same
controller and goal seeking; the report sums them up per method and pairs them world by
world. What runs, the methods and the metrics: docs/results/closed_loop.md.

::

    from ttimpact_ros.evaluate.closed_loop import benchmark
    report = benchmark.benchmark(benchmark.quick_config())          # 2 small worlds
    report["methods"]["tti"]["collision_rate"]
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.calibration import LogisticCalibration
from ttimpact_ros.core.geometry import N_COLS
from ttimpact_ros.core.statistics import mcnemar_exact, wilson_interval
from ttimpact_ros.processing.avoidance import AvoidanceConfig, AvoidanceController
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.processing.readouts import calibration_for
from ttimpact_ros.sim.courses import GOAL_MM, QUICK_GOAL_MM, TEXTURE_FAMILIES, AvoidWorld
from ttimpact_ros.sim.world_table import BENCHMARK_WORLD, course_world

from ..dis import DIS_PRESETS, DisSettings
from .dis_reference import default_dis_calibration_path, load_dis_calibration
from .episode import (BENCHMARK_CONTROLLER, QUICK_TIME_LIMIT_S, STATES, Episode, EpisodeConfig,
                      run_episode)
from .explain import FieldView, explain_collision
from .methods import ALL_METHODS, METHODS, min_flow_angle, ring_fields

__all__ = ["FALLBACK_RING", "GOALS", "TEXTURED", "REPORTED_METHODS", "PAIRED_OUTCOMES", "BenchmarkConfig",
           "benchmark", "benchmark_values", "explain_collisions", "false_warning_summary", "goal_checks",
           "paired_comparison", "quick_config", "spl_of", "summarise_method"]

#: The methods every report compares (the JSON's ``methods`` keys; :data:`~.methods.METHODS`
#: has one more, the diagnostic ``oracle_lateral``).
REPORTED_METHODS: tuple[str, ...] = ("tti", "dis", "dis_geometry", "oracle", "none")
#: The closed-loop goals (checked in the report's ``goals``, docs/results/closed_loop.md "Goals"): what a
#: robot driving on the estimates needs, beside the oracle and the fair DIS reference.
GOALS: dict[str, str] = {
    "tti_success_rate": ">= 0.85",
    "tti_collision_rate": "<= 0.10",
    "tti_collision_rate_textured": "<= 0.05 (collisions into bark and photo surfaces)",
    "tti_false_warning_rate": "<= 0.01 of the field-frames on every texture and the looming "
                              "fields",
    "tti_spl_vs_oracle": "tti spl >= 0.8 x oracle spl",
    "tti_success_above_dis_geometry": "tti success > dis_geometry success, paired p < 0.05",
}
#: Texture families with texture a flow method can see (the collisions the textured goal
#: counts).
TEXTURED: tuple[str, ...] = ("bark", "photo")
#: Used only while the processor's default receptive fields are not a ring (fewer than 8):
#: 16 windows every 22.5 deg, 2 x 8 px, ``left`` / ``right`` at +/-90 (interfaces.md).
FALLBACK_RING: tuple[str, ...] = tuple(
    "{}:{:g}:0:2:8".format(
        "left" if a == 90 else "right" if a == -90
        else ("azm" if a < 0 else "az") + f"{abs(a):g}".replace(".", "_"), a)
    for a in (i * 22.5 if i <= 8 else i * 22.5 - 360.0 for i in range(16)))


@dataclass(frozen=True)
class BenchmarkConfig:
    """What ``ttimpact avoid`` runs. ``quick`` worlds are
    :data:`~ttimpact_ros.sim.courses.QUICK_GOAL_MM` long (:func:`quick_config`: 2 of them, a
    :data:`~.episode.QUICK_TIME_LIMIT_S` limit; the test's run)."""

    n_worlds: int = 50
    seed: int = 0
    quick: bool = False
    methods: tuple[str, ...] = ALL_METHODS
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    controller: AvoidanceConfig = BENCHMARK_CONTROLLER
    overrides: Mapping[str, Any] = field(default_factory=dict)
    algorithm: int | None = None
    dis_calibration: str | None = None
    dis_preset: str = "medium"
    goal_mm: float | None = None           # None: GOAL_MM (QUICK_GOAL_MM when quick)
    keep_trajectories: bool = False        # per-world trajectories (0.2 s steps) in the JSON
    explain: bool = False                  # one row per collision: collisions_explained

    def __post_init__(self) -> None:
        if self.n_worlds < 1:
            raise ValueError(f"need at least one world, got {self.n_worlds}")
        unknown = sorted(set(self.methods) - set(ALL_METHODS))
        if unknown or not self.methods:
            raise ValueError(f"methods must be a non-empty subset of {', '.join(ALL_METHODS)}, "
                             f"got {list(self.methods)}")
        if self.dis_preset not in DIS_PRESETS:
            raise ValueError(f"DIS preset {self.dis_preset!r} is not one of "
                             f"{', '.join(DIS_PRESETS)}")

    @property
    def world_goal_mm(self) -> float:
        if self.goal_mm is not None:
            return float(self.goal_mm)
        return QUICK_GOAL_MM if self.quick else GOAL_MM


def quick_config(**kw: Any) -> BenchmarkConfig:
    """The ``--quick`` settings: 2 worlds, a 3 m goal, a :data:`~.episode.QUICK_TIME_LIMIT_S`
    limit."""
    ep = kw.pop("episode", EpisodeConfig())
    return BenchmarkConfig(**{"n_worlds": 2, "quick": True, **kw},
                           episode=replace(ep, time_limit_s=min(ep.time_limit_s,
                                                                QUICK_TIME_LIMIT_S)))


def benchmark_values(overrides: Mapping[str, Any] | None = None,
                     algorithm: int | None = None) -> dict[str, Any]:
    """The processor's parameters for the benchmark: its defaults under ``overrides``; when
    the default receptive fields are not a ring (fewer than 8 fields, i.e. before the ring
    became the default) and ``overrides`` sets none, :data:`FALLBACK_RING`."""
    ov = dict(overrides or {})
    values = processor_values(ov, algorithm=algorithm)
    if "receptive_fields" not in ov and len(values["receptive_fields"]) < 8:
        values = processor_values({**ov, "receptive_fields": list(FALLBACK_RING)},
                                  algorithm=algorithm)
    return values


def _mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if len(xs) else math.nan


def _by_texture(episodes: Sequence[Episode]) -> dict[str, int]:
    """Collisions per texture family of the surface hit (the room's walls: ``photo``)."""
    out = {f: 0 for f in TEXTURE_FAMILIES}
    for e in episodes:
        if e.hit is not None:
            out[e.hit[1]] = out.get(e.hit[1], 0) + 1
    return out


def spl_of(episodes: Sequence[Episode], goal_radius_mm: float) -> float:
    """Success weighted by path length (Anderson et al. 2018): the mean over episodes of
    ``S l / max(p, l)``, ``S`` success, ``p`` the path driven, ``l`` the straight distance from
    the start to the goal circle -- shorter than the shortest free path (the straight line
    collides by construction), so the figure is a lower bound, for every method alike."""
    def term(e: Episode) -> float:
        shortest = e.start_distance_mm - goal_radius_mm
        return shortest / max(e.path_mm, shortest) if e.reached else 0.0

    return float(np.mean([term(e) for e in episodes])) if episodes else math.nan


def false_warning_summary(episodes: Sequence[Episode]) -> dict[str, Any]:
    """The episodes' :class:`~.episode.FalseWarnings` pooled: the share of frames with a false
    warning, and of field-frames per texture seen and for the looming fields (None where no
    frame was counted); the truth the nearest surface in each field's window. The same on
    each field's centre ray alone (the older measure, which counts a warning of a surface in
    the window's outer columns as false) under ``..._centre_ray``; the part of the false
    warnings that the blank-view rule gave (NaN seconds) under ``..._blank``."""
    total: dict[str, list[int]] = {}
    for e in episodes:
        for key, (bad, n) in e.false_warnings.items():
            t = total.setdefault(key, [0, 0])
            t[0] += bad
            t[1] += n

    def rate(key: str) -> float | None:
        bad, n = total.get(key, (0, 0))
        return bad / n if n else None

    textures = sorted(k for k in total if k not in ("frames", "looming")
                      and not k.startswith(("centre:", "blank:")))
    return {"false_warning_frame_rate": rate("frames"),
            "false_warning_rate_looming": rate("looming"),
            "false_warning_rate_by_texture": {k: rate(k) for k in textures},
            "false_warning_frame_rate_centre_ray": rate("centre:frames"),
            "false_warning_rate_looming_centre_ray": rate("centre:looming"),
            "false_warning_rate_by_texture_centre_ray": {k: rate("centre:" + k)
                                                         for k in textures},
            "false_warning_rate_blank_by_texture": {k: rate("blank:" + k) for k in textures},
            "false_warning_rate_looming_blank": rate("blank:looming"),
            "false_warning_counts": {k: list(v) for k, v in sorted(total.items())}}


def _by_kind(episodes: Sequence[Episode], kinds: Mapping[str, str]) -> dict[str, Any]:
    """Success and collisions per world kind (``kinds``: world name -> kind)."""
    out: dict[str, Any] = {}
    for kind in dict.fromkeys(kinds.get(e.world, "?") for e in episodes):
        mine = [e for e in episodes if kinds.get(e.world, "?") == kind]
        out[kind] = {"episodes": len(mine), "success": sum(e.reached for e in mine),
                     "collisions": sum(e.collided for e in mine)}
    return out


def summarise_method(episodes: Sequence[Episode], *, goal_radius_mm: float = 300.0,
                     kinds: Mapping[str, str] | None = None) -> dict[str, Any]:
    """One method's metrics over its episodes (docs/results/closed_loop.md, "Metrics"); ``kinds`` (world
    name -> kind) adds the split by world kind."""
    if not episodes:
        raise ValueError("no episodes to summarise")
    n = len(episodes)
    reached = [e for e in episodes if e.reached]
    steps = np.zeros(len(STATES))
    for e in episodes:
        if e.state.size:
            steps += np.bincount(e.state, minlength=len(STATES))
    mins = [e.min_clearance_mm for e in episodes]
    collided = sum(e.collided for e in episodes)
    timeouts = n - collided - len(reached)        # an episode that reached the goal ended there
    return {
        "episodes": n,
        "collision_rate": collided / n,
        # 50 worlds leave a rate near 0.4 uncertain by about +/-0.13: say so beside it
        "collision_rate_ci95": list(wilson_interval(collided, n)),
        "goal_rate": len(reached) / n,
        "goal_rate_ci95": list(wilson_interval(len(reached), n)),
        "timeout_rate": timeouts / n,
        "timeout_rate_ci95": list(wilson_interval(timeouts, n)),
        # the goal within the time limit without a collision (an episode ends at one)
        "success_rate": len(reached) / n,
        "success_rate_ci95": list(wilson_interval(len(reached), n)),
        "spl": spl_of(episodes, goal_radius_mm),
        "mean_speed_mm_s": _mean([e.mean_speed_mm_s for e in episodes]),
        "min_clearance_mm": float(np.min(mins)),
        "median_min_clearance_mm": float(np.median(mins)),
        "time_s": _mean([e.time_s for e in reached]),
        "mean_episode_s": _mean([e.time_s for e in episodes]),
        "mean_progress": _mean([1.0 - e.goal_distance_mm / e.start_distance_mm
                                for e in episodes]),
        "state_share": {s: float(c / steps.sum()) if steps.sum() else math.nan
                        for s, c in zip(STATES, steps)},
        "collisions": [e.world for e in episodes if e.collided],
        # what was hit: a flow method cannot see a surface without texture at its resolution
        # (fabric's 2 % ripples, uniform), so the rate is split by the family hit
        "collisions_by_texture": _by_texture(episodes),
        "by_kind": _by_kind(episodes, kinds or {}),
        **false_warning_summary(episodes),
        "rejected_frames": sum(e.rejected for e in episodes),
        "masked_share": sum(e.masked for e in episodes)
        / max(1, sum(e.t_s.size for e in episodes)),
        "seconds": sum(e.seconds for e in episodes),
        "ms_per_step": 1e3 * sum(e.seconds for e in episodes)
        / max(1, sum(e.t_s.size for e in episodes)),
    }


#: The per-world outcomes :func:`paired_comparison` compares (keys of a ``per_world`` record's
#: ``methods.<method>``).
PAIRED_OUTCOMES: tuple[str, ...] = ("collided", "reached_goal")


def paired_comparison(per_world_a: Sequence[Mapping[str, Any]], method_a: str,
                      per_world_b: Sequence[Mapping[str, Any]], method_b: str
                      ) -> dict[str, Any]:
    """Two methods on the same worlds, world by world (``per_world`` records of one report or
    of two, joined by world name; worlds only one of them has are left out).

    For each of :data:`PAIRED_OUTCOMES`: how many worlds had it under both methods, under
    ``method_a`` only, under ``method_b`` only, under neither, and the two-sided exact McNemar
    p-value of the difference (:func:`~ttimpact_ros.core.statistics.mcnemar_exact`). The
    same worlds make the comparison far sharper than two independent rates: only the worlds
    where the methods differ count.
    """
    def outcomes(records: Sequence[Mapping[str, Any]], m: str) -> dict[str, Mapping[str, Any]]:
        return {r["name"]: r["methods"][m] for r in records if m in r.get("methods", {})}

    a, b = outcomes(per_world_a, method_a), outcomes(per_world_b, method_b)
    common = [w for w in a if w in b]
    out: dict[str, Any] = {"a": method_a, "b": method_b, "worlds": len(common)}
    for key in PAIRED_OUTCOMES:
        both = sum(bool(a[w][key]) and bool(b[w][key]) for w in common)
        only_a = sum(bool(a[w][key]) and not b[w][key] for w in common)
        only_b = sum(bool(b[w][key]) and not a[w][key] for w in common)
        out[key] = {"both": both, "only_a": only_a, "only_b": only_b,
                    "neither": len(common) - both - only_a - only_b,
                    "p_value": mcnemar_exact(only_a, only_b)}
    return out


def goal_checks(methods: Mapping[str, Mapping[str, Any]],
                paired: Mapping[str, Mapping[str, Any]] | None = None
                ) -> dict[str, dict[str, Any]]:
    """The goals (:data:`GOALS`) for the measured methods; ``pass`` is None where a method it
    needs was not run."""
    def get(m: str, k: str) -> Any:
        return methods[m][k] if m in methods else None

    out: dict[str, dict[str, Any]] = {}

    def check(name: str, value: Any, ok: bool | None) -> None:
        out[name] = {"goal": GOALS[name], "value": value, "pass": ok}

    success, coll = get("tti", "success_rate"), get("tti", "collision_rate")
    check("tti_success_rate", success, None if success is None else success >= 0.85)
    check("tti_collision_rate", coll, None if coll is None else coll <= 0.10)
    by_tex, n = get("tti", "collisions_by_texture"), get("tti", "episodes")
    textured = None if by_tex is None else sum(by_tex.get(t, 0) for t in TEXTURED) / n
    check("tti_collision_rate_textured", textured, None if textured is None else
          textured <= 0.05)
    rates = [] if "tti" not in methods else [
        r for r in [get("tti", "false_warning_rate_looming"),
                    *get("tti", "false_warning_rate_by_texture").values()] if r is not None]
    worst = max(rates) if rates else None
    check("tti_false_warning_rate", worst, None if worst is None else worst <= 0.01)
    spl, ora = get("tti", "spl"), get("oracle", "spl")
    ratio = None if spl is None or not ora else spl / ora
    check("tti_spl_vs_oracle", ratio, None if ratio is None else ratio >= 0.8)
    pair = (paired or {}).get("tti_vs_dis_geometry", {}).get("reached_goal")
    d_success = get("dis_geometry", "success_rate")
    check("tti_success_above_dis_geometry",
          None if pair is None else [success, d_success, pair.get("p_value")],
          None if pair is None else bool(success > d_success and pair["p_value"] < 0.05))
    return out


def benchmark(cfg: BenchmarkConfig, *, log: Callable[[str], Any] | None = None,
              keep: list[tuple[AvoidWorld, dict[str, Episode]]] | None = None,
              partial: Callable[[dict[str, Any]], Any] | None = None) -> dict[str, Any]:
    """Run every method in every world; the report of ``ttimpact avoid``.

    Returns
    -------
    dict
        ``worlds`` (the number of worlds run), ``complete`` (all ``n_worlds`` done),
        ``methods`` (method -> :func:`summarise_method` block), ``goals``, ``settings``,
        ``per_world`` (the world's draw and each method's episode record) and ``seconds``.
        ``keep`` receives ``(world, {method: Episode})`` per world (for plots); ``partial``
        gets the report of the worlds done so far after each one (``complete`` false until
        the last), so a long run that is stopped leaves its largest completed part.
    """
    t0 = time.perf_counter()
    values = benchmark_values(cfg.overrides, cfg.algorithm)
    dis_cals = None
    dis_path = None
    dis_flow = DisSettings(cfg.dis_preset)
    if any(METHODS[m].needs_dis for m in cfg.methods):
        dis_path = Path(cfg.dis_calibration) if cfg.dis_calibration else \
            default_dis_calibration_path()
        dis_cals, dis_flow = load_dis_calibration(dis_path, cfg.dis_preset)
    courses = course_world(BENCHMARK_WORLD)
    ctrl = AvoidanceController(cfg.controller)
    episodes: dict[str, list[Episode]] = {m: [] for m in cfg.methods}
    per_world: list[dict[str, Any]] = []
    worlds: dict[str, AvoidWorld] = {}        # kept to explain their collisions
    for i in range(cfg.n_worlds):
        world = courses.course(cfg.seed, i, goal_mm=cfg.world_goal_mm)
        if cfg.explain:
            worlds[world.name] = world
        got: dict[str, Episode] = {}
        for m in cfg.methods:
            e = run_episode(world, m, values, episode=cfg.episode, controller=ctrl,
                            dis_calibrations=dis_cals, dis_preset=cfg.dis_preset,
                            dis_flow=dis_flow)
            got[m] = e
            episodes[m].append(e)
        per_world.append({**world.to_dict(),
                          "methods": {m: e.record(trajectory=cfg.keep_trajectories)
                                      for m, e in got.items()}})
        if keep is not None:
            keep.append((world, got))
        if log is not None:
            log(f"world {i + 1}/{cfg.n_worlds} {world.name}: " + ", ".join(
                f"{m} {e.outcome} {e.time_s:.1f} s {e.mean_speed_mm_s:.0f} mm/s "
                f"clr {e.min_clearance_mm:.0f}" for m, e in got.items())
                + f" ({sum(e.seconds for e in got.values()):.0f} s)")
        if partial is not None and i + 1 < cfg.n_worlds:
            partial(_report(cfg, values, episodes, per_world, dis_cals, dis_path, t0, dis_flow,
                            worlds))
    return _report(cfg, values, episodes, per_world, dis_cals, dis_path, t0, dis_flow, worlds)


def _report(cfg: BenchmarkConfig, values: Mapping[str, Any],
            episodes: Mapping[str, Sequence[Episode]], per_world: Sequence[dict[str, Any]],
            dis_cals: Mapping[str, LogisticCalibration] | None, dis_path: Path | None,
            t0: float, dis_flow: DisSettings,
            worlds: Mapping[str, AvoidWorld]) -> dict[str, Any]:
    kinds = {w["name"]: w["kind"] for w in per_world}
    blocks = {m: summarise_method(eps, goal_radius_mm=cfg.episode.goal_radius_mm, kinds=kinds)
              for m, eps in episodes.items()}
    rfs = ring_fields(values)
    choice = calibration_for(values, rfs)   # the processor's own statement
    settle = float(values["warmup_s"]) if cfg.episode.settle_s is None else cfg.episode.settle_s
    settings: dict[str, Any] = {
        "seed": cfg.seed, "quick": cfg.quick, "n_worlds": cfg.n_worlds,
        "goal_mm": cfg.world_goal_mm,
        "methods": list(cfg.methods), "episode": {**asdict(cfg.episode), "settle_s": settle},
        "controller": asdict(cfg.controller),
        "algorithm": int(values["algorithm"]),
        "receptive_fields": list(values["receptive_fields"]),
        "receptive_fields_fallback": list(values["receptive_fields"]) == list(FALLBACK_RING),
        "calibration_file": values["calibration_file"],
        "calibration": {"path": choice.path or None, "source": choice.source,
                        "uncalibrated": choice.uncalibrated},
        "min_flow_angle_deg": min_flow_angle(values),
        "level_alert_s": values["level_alert_s"], "level_warning_s": values["level_warning_s"],
        "level_monitor_s": values["level_monitor_s"], "warmup_s": values["warmup_s"],
        "overrides": dict(cfg.overrides), "sensor_noise": True,
        "fields": [{"name": rf.name, "azimuth_deg": rf.azimuth_deg} for rf in rfs],
        "truth": "tau = L / v per field: horizontal range at the camera's height along the "
                 "field's azimuth over the robot's forward speed (eq. 15); +inf when still",
    }
    if dis_cals is not None:
        settings["dis"] = {
            "preset": cfg.dis_preset, "calibration_file": str(dis_path),
            "flow": dis_flow.to_dict(),
            "named_fields": [rf.name for rf in rfs if rf.name in dis_cals],
            "transfer": "fields the file does not name: the 'left' curve on "
                        "E0 + (E - E0) / |sin(azimuth)|, E0 its long-TTI asymptote"}
    # tti against every other method measured, on the same worlds
    paired = {f"tti_vs_{m}": paired_comparison(per_world, "tti", per_world, m)
              for m in blocks if m != "tti" and "tti" in blocks}
    out = {"worlds": len(per_world), "complete": len(per_world) == cfg.n_worlds,
           "methods": blocks, "goals": goal_checks(blocks, paired), "paired": paired,
           "settings": settings, "per_world": list(per_world),
           "seconds": time.perf_counter() - t0}
    if cfg.explain:
        out["collisions_explained"] = explain_collisions(cfg, values, worlds, episodes)
    return out


def explain_collisions(cfg: BenchmarkConfig, values: Mapping[str, Any],
                       worlds: Mapping[str, AvoidWorld],
                       episodes: Mapping[str, Sequence[Episode]]) -> list[dict[str, Any]]:
    """One :func:`~.explain.explain_collision` row per collision of a method that avoids."""
    # a working-image column spans 360 / N_COLS deg of azimuth
    fields = [FieldView(rf.name, float(rf.azimuth_deg), rf.needs_translational_flow,
                        float(getattr(rf, "width_px", 0)) * 360.0 / N_COLS)
              for rf in ring_fields(values)]
    rows = []
    for m, eps in episodes.items():
        if not METHODS[m].avoids:
            continue
        for e in eps:
            if e.collided and e.window is not None and e.hit is not None:
                rows.append(explain_collision(
                    worlds[e.world], m, e.hit, e.window, fields,
                    min_flow_angle_deg=min_flow_angle(values),
                    field_of_regard_deg=cfg.controller.field_of_regard_deg))
    return rows

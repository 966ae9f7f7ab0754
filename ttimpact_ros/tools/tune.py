"""``ttimpact tune``: evolutionary search of an algorithm's parameter set (paper section 3.9).

Maximises Gadj (section 5) of one algorithm over a recording grid (``--grid quick|paper`` of
the simulated experiment, or a directory holding a ``manifest.json``), with CMA-ES (default)
or differential evolution, evaluating each generation's candidates in local processes or on
a Ray cluster (``--engine ray [--address ...]``). Writes into ``--out``:

- ``log.json``: every generation (best so far, generation best, median fitness, best
  parameters, evaluations, time) and the best candidate's metrics;
- ``pareto.json``: the non-dominated candidates over (Gadj, |Spearman rho|, separation);
- ``algorithm<N>_tuned.yaml``: the processor's parameter file (``processor_node:
  ros__parameters:``) with the best values -- load it at start-up or live with
  ``--params-file``/SetParameters;
- ``checkpoint.pkl`` after every generation (``--resume`` continues from it);
- ``fitness.png`` with ``--plot`` (``--resume --plot`` on a finished run only redraws it).

Prints a JSON summary on stdout (the best fitness, the YAML, the counts); the progress, one bar
tick per generation with the fitness so far, goes to stderr.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Mapping

from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import ALGORITHMS, preset
from ttimpact_ros.tools.arguments import add_progress_argument, progress_bar, start_values
from ttimpact_ros.tools.parameter_files import processor_yaml

COMMAND = "tune"
HELP = "tune an algorithm's parameters (CMA-ES / DE, local or Ray) to maximise Gadj"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algorithm", type=int, default=DEFAULT_ALGORITHM, choices=ALGORITHMS,
                        help=f"the algorithm tuned (default {DEFAULT_ALGORITHM}, the "
                             "processor's; the paper's #4: --algorithm 4)")
    parser.add_argument("--grid", default="quick",
                        help="'quick', 'paper', a directory with manifest.json, or "
                             "'families[:NAME,...]' (scene families pooled; default the "
                             "tuned-on ones, docs/results/families.md)")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--optimizer", default="cma", choices=("cma", "de"))
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="stop after the generation in which the run's evaluation time "
                             "passes this budget (resume counts the time already spent)")
    parser.add_argument("--sigma0", type=float, default=0.15,
                        help="CMA-ES initial step size in unit-cube coordinates")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--params", nargs="+", metavar="NAME",
                        help="tune only these parameters (default: every tunable parameter of "
                             "the algorithm's enabled stages)")
    parser.add_argument("--engine", default="local", choices=("local", "ray"))
    parser.add_argument("--workers", type=int, default=1, help="parallel evaluations")
    parser.add_argument("--address", help="Ray cluster address (with --engine ray)")
    parser.add_argument("--cache", type=Path, default=None,
                        help="frame cache directory of the grid evaluation")
    parser.add_argument("--start", type=Path, default=None,
                        help="start point: a parameter YAML (e.g. an earlier run's "
                             "algorithm<N>_tuned.yaml) or an earlier run's log.json (its best "
                             "values); default: the algorithm's preset")
    parser.add_argument("--contrast-limit", type=float, default=None, metavar="RATIO",
                        help="constraint: a candidate's steady response to drifting natural "
                             "textures may vary at most this max/min ratio over 9x the "
                             "contrast, and must rise with speed (e.g. 1.6; candidates that "
                             "fail skip the grid)")
    parser.add_argument("--racing", action="store_true",
                        help="race each generation over recordings (successive halving, "
                             "tuning/racing.py): every candidate on the recordings' target "
                             "segments (or stratified subsets: --racing-fractions), the best "
                             "1/eta fully evaluated")
    parser.add_argument("--racing-eta", type=float, default=3.0,
                        help="with --racing: 1/eta of a rung's candidates go on (default 3)")
    parser.add_argument("--racing-fractions", type=float, nargs="+", default=[1.0],
                        metavar="F", help="with --racing: recordings per partial rung, as "
                                          "fractions of the grid (default 1: every "
                                          "recording's target segment, which ranks exactly "
                                          "as Gadj; smaller subsets, e.g. 0.333 0.667, are "
                                          "cheaper but ranked poorly in docs/results/families.md)")
    parser.add_argument("--resume", action="store_true", help="continue from --out's checkpoint")
    parser.add_argument("--plot", action="store_true", help="draw fitness vs generation")
    add_progress_argument(parser)


def command_line(args: argparse.Namespace) -> str:
    """The ``ttimpact tune`` command that reproduces this run's search (for the log)."""
    parts = ["ttimpact", "tune", "--algorithm", str(args.algorithm), "--grid", str(args.grid),
             "--optimizer", args.optimizer, "--generations", str(args.generations),
             "--popsize", str(args.popsize), "--sigma0", f"{args.sigma0:g}",
             "--seed", str(args.seed)]
    if args.params:
        parts += ["--params", *args.params]
    if args.start:
        parts += ["--start", str(args.start)]
    if args.contrast_limit is not None:
        parts += ["--contrast-limit", f"{args.contrast_limit:g}"]
    if args.max_minutes is not None:
        parts += ["--max-minutes", f"{args.max_minutes:g}"]
    if getattr(args, "racing", False):
        parts += ["--racing", "--racing-eta", f"{args.racing_eta:g}", "--racing-fractions",
                  *(f"{f:.6g}" for f in args.racing_fractions)]
    return shlex.join(parts)


def tuned_yaml(algorithm: int, values: Mapping[str, Any], note: str) -> str:
    """The processor parameter file of ``algorithm`` with ``values`` in place of the
    defaults (same layout as ``config/algorithm<N>.yaml``)."""
    return processor_yaml(algorithm, overrides=values, note=note)


def plot_log(log_path: Path, png: Path) -> None:
    import matplotlib  # lazy: start-up time (the CLI imports every subcommand)
    import matplotlib.pyplot as plt  # lazy: start-up time

    from ttimpact_ros.tuning.objectives import INFEASIBLE_FITNESS  # lazy: start-up time

    matplotlib.use("Agg")
    log = json.loads(log_path.read_text())
    gens = log["generations"]
    g = [r["generation"] for r in gens]

    def shown(key: str) -> list[float]:   # constraint-breaking values would flatten the axes
        return [r[key] if r[key] > INFEASIBLE_FITNESS / 10 else float("nan") for r in gens]

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(g, shown("best_fitness"), label="best so far")
    ax.plot(g, shown("generation_best"), ".", label="generation best")
    ax.plot(g, shown("median_fitness"), "--", label="generation median")
    if any(r["generation_best"] <= INFEASIBLE_FITNESS / 10 or
           r["median_fitness"] <= INFEASIBLE_FITNESS / 10 for r in gens):
        ax.text(0.01, 0.01, "gaps: generation best / median broke the constraint",
                transform=ax.transAxes, fontsize=7, va="bottom")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (Gadj)")
    ax.set_title(f"ttimpact tune: algorithm #{log['config']['algorithm']}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the tuner pulls in the evaluation stack (simulator, statistics)
    from ttimpact_ros.tuning import SearchSpace, TuneConfig, Tuner
    from ttimpact_ros.tuning.engines import make_engine  # lazy: start-up time
    from ttimpact_ros.tuning.objectives import GridObjective  # lazy: start-up time
    from ttimpact_ros.tuning.racing import (  # lazy: start-up time
        FAMILIES_PREFIX, PooledObjective, Racing, default_rungs)

    out: Path = args.out
    config = TuneConfig(algorithm=args.algorithm, optimizer=args.optimizer,
                        generations=args.generations, popsize=args.popsize, seed=args.seed,
                        sigma0=args.sigma0,
                        max_seconds=args.max_minutes * 60 if args.max_minutes else None)
    space = SearchSpace.for_algorithm(args.algorithm, args.params)
    racing = None
    if args.racing or str(args.grid).startswith(FAMILIES_PREFIX):
        objective: Any = PooledObjective(args.algorithm, str(args.grid),
                                         cache=str(args.cache) if args.cache else None,
                                         contrast_limit=args.contrast_limit)
        if args.racing:
            racing = Racing(default_rungs(objective.plans, eta=args.racing_eta,
                                          fractions=args.racing_fractions),
                            full_frames=objective.evaluation().n_frames)
    else:
        objective = GridObjective(args.algorithm, args.grid,
                                  str(args.cache) if args.cache else None, args.contrast_limit)
    engine = make_engine(args.engine, args.workers, args.address)

    bar = progress_bar(args, total=args.generations, unit="generation", desc="tune")

    def progress(rec: dict[str, Any]) -> None:
        bar.set_postfix(best=f"{rec['best_fitness']:.4g}", median=f"{rec['median_fitness']:.4g}",
                        evaluations=rec["evaluations"], refresh=False)
        bar.update(1)

    try:
        start = start_values(args.algorithm, args.start)
        # values of the start file outside the search space stay fixed at the file's values
        base = preset(args.algorithm)
        fixed = {k: v for k, v in start.items() if k not in space.names and v != base[k]}
        tuner = Tuner(objective, space, config, out, engine=engine, start=start, fixed=fixed,
                      progress=progress, meta={"grid": args.grid, "engine": args.engine,
                                               "workers": args.workers,
                                               "contrast_limit": args.contrast_limit,
                                               "racing": bool(args.racing),
                                               "command": command_line(args)},
                      racing=racing)
        result = tuner.run(resume=args.resume)
    finally:
        bar.close()
        engine.close()
    note = (f"tuned by `ttimpact tune --algorithm {args.algorithm} --grid {args.grid}`: "
            f"Gadj {result.best_fitness:.4g} after {len(result.generations)} generations, "
            f"{result.evaluations} evaluations, {result.elapsed_s:.0f} s")
    yaml_path = out / f"algorithm{args.algorithm}_tuned.yaml"
    yaml_path.write_text(tuned_yaml(args.algorithm, result.best_values, note))
    (out / "pareto.json").write_text(json.dumps(result.pareto, indent=2, default=float))
    if args.plot:
        plot_log(out / "log.json", out / "fitness.png")
    summary = {"best_fitness": result.best_fitness, "yaml": str(yaml_path),
               "generations": len(result.generations), "evaluations": result.evaluations,
               "elapsed_s": round(result.elapsed_s, 1)}
    if racing is not None:
        summary["racing"] = racing.totals
    print(json.dumps(summary, indent=2), file=sys.stdout)
    return 0

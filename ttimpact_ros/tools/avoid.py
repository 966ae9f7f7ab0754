"""``ttimpact avoid [--worlds N] [--seed S] [--quick] [--json OUT] [--plot DIR]``: the
closed-loop obstacle-avoidance benchmark; ``ttimpact avoid --compare A B``
compares two saved reports world by world.

A unicycle robot drives towards a goal through randomly generated worlds whose straight line
collides; the camera is rendered at every step and the example avoidance controller
(:mod:`ttimpact_ros.processing.avoidance`) runs on each method's estimates: ``tti`` (this
package), ``dis`` (OpenCV DIS optical flow in the same receptive fields), ``oracle`` (true
times to impact) and ``none`` (no avoidance), plus the diagnostic ``oracle_lateral`` (true
times in the fields a flow method can measure). Definitions and the JSON layout:
:mod:`ttimpact_ros.evaluate.closed_loop.benchmark` and docs/results/closed_loop.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import sys
from typing import Any

from ttimpact_ros.processing.local_planner import CONTROLLERS
from ttimpact_ros.processing.readouts import calibration_for
from ttimpact_ros.tools.arguments import (add_processor_and_dis_arguments, add_progress_argument,
                                          number_settings, overrides_from_args, progress_enabled,
                                          warn_untrusted_calibration)

COMMAND = "avoid"
HELP = ("closed-loop obstacle-avoidance benchmark: a robot drives through random worlds on "
        "tti / DIS / oracle estimates or none; collision rate, speed, clearance (JSON, PNG)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", type=int, default=None, metavar="N",
                        help="number of worlds (default 50; --quick: 2)")
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument("--quick", action="store_true",
                        help="2 small worlds (3 m to the goal), 14 s per episode")
    parser.add_argument("--json", metavar="OUT", help="write the report as JSON")
    parser.add_argument("--plot", metavar="DIR",
                        help="write trajectory figures (trajectories.png, world_NNN.png)")
    parser.add_argument("--methods", default=None,
                        help="comma-separated subset of tti,dis,oracle,oracle_lateral,none "
                             "(default all)")
    parser.add_argument("--trajectories", action="store_true",
                        help="include each episode's trajectory (0.2 s steps) in the JSON")
    parser.add_argument("--fps", type=float, default=100.0, help="step rate (default 100)")
    parser.add_argument("--time-limit", type=float, default=None, metavar="S",
                        help="driving time per episode before a timeout (default 40; "
                             "--quick 14)")
    parser.add_argument("--body-radius", type=float, default=150.0, metavar="MM",
                        help="robot body radius for collisions (default 150 mm)")
    parser.add_argument("--gate", choices=("all", "side", "off"), default="all",
                        help="while turning, mask the estimates of all fields (default), of "
                             "the side the rotation adds flow to, or none")
    parser.add_argument("--derotate", action="store_true",
                        help="tti and dis: compensate the robot's own rotation with its "
                             "heading (a perfect gyro) instead of only masking it; combine "
                             "with --gate off")
    parser.add_argument("--memory", action="store_true",
                        help="the controller also considers an obstacle memory (what the "
                             "fields saw, moved by the robot's odometry; "
                             "processing/obstacle_memory.py) read ahead within +/-45 deg")
    parser.add_argument("--controller", choices=CONTROLLERS, default="reactive",
                        help="reactive: the example controller on each frame's levels; "
                             "planner: steer around the obstacle memory's points "
                             "(processing/local_planner.py)")
    parser.add_argument("--controller-param", action="append", default=[],
                        metavar="NAME=VALUE",
                        help="set one of the benchmark controller's settings (AvoidanceConfig, "
                             "processing/avoidance.py; e.g. turn_commit_s=1), for every "
                             "method alike; repeatable")
    add_processor_and_dis_arguments(parser)
    parser.add_argument("--explain", action="store_true",
                        help="one row per collision: the surface, the field that should have "
                             "warned and what it reported in the 2 s before contact, the "
                             "controller's state, a cause class (JSON collisions_explained)")
    add_progress_argument(parser)
    parser.add_argument("--quiet", dest="progress", action="store_false", default=None,
                        help="the same as --no-progress")
    parser.add_argument("--compare", nargs=2, metavar=("A.json[:METHOD]", "B.json[:METHOD]"),
                        help="run nothing: compare two reports' methods world by world (the "
                             "worlds both hold; collisions and goals, exact McNemar p). "
                             "METHOD may be left out when a report holds one method; "
                             "reports joined by commas (A13.json,A14.json:tti) are pooled")


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table(report: dict[str, Any]) -> str:
    """The stdout summary: one row per method, then the goals."""
    head = (f"{'method':15} {'collision':>9} {'goal':>6} {'timeout':>7} {'speed_mm_s':>10} "
            f"{'min_clr_mm':>10} {'med_clr_mm':>10} {'time_s':>7} {'spl':>5}")
    done = "" if report.get("complete", True) else \
        f" (incomplete: {report['worlds']} of {report['settings']['n_worlds']})"
    lines = [f"{report['worlds']} worlds{done}", head, "-" * len(head)]
    for m, b in report["methods"].items():
        lines.append(f"{m:15} {_fmt(b['collision_rate']):>9} {_fmt(b['goal_rate'], '.2f'):>6} "
                     f"{_fmt(b['timeout_rate'], '.2f'):>7} "
                     f"{_fmt(b['mean_speed_mm_s'], '.0f'):>10} "
                     f"{_fmt(b['min_clearance_mm'], '.0f'):>10} "
                     f"{_fmt(b['median_min_clearance_mm'], '.0f'):>10} "
                     f"{_fmt(b['time_s'], '.1f'):>7} {_fmt(b.get('spl'), '.2f'):>5}")
    for m, b in report["methods"].items():
        if "collision_rate_ci95" not in b:          # a report written before they existed
            continue
        lo, hi = b["collision_rate_ci95"]
        glo, ghi = b["goal_rate_ci95"]
        lines.append(f"{m}: 95 % intervals: collision {_fmt(lo, '.2f')}-{_fmt(hi, '.2f')}, "
                     f"goal {_fmt(glo, '.2f')}-{_fmt(ghi, '.2f')}")
    for name, c in report.get("paired", {}).items():
        lines.append(f"paired {name} over {c['worlds']} worlds:")
        lines += [f"  {line}" for line in _paired_lines(c, c["a"], c["b"])]
    for k, g in report["goals"].items():
        verdict = "n/a" if g["pass"] is None else "pass" if g["pass"] else "FAIL"
        lines.append(f"goal {k} ({g['goal']}): {verdict}")
    return "\n".join(lines)


#: Columns of the --explain table: (row key, header, width).
_EXPLAIN_COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("world", "world", 16), ("method", "method", 6), ("texture", "texture", 8),
    ("surface", "surface", 8), ("contact_bearing_deg", "bearing", 7), ("field", "field", 9),
    ("reported_min_s", "min_s", 6), ("first_warning_before_contact_s", "warn_ago", 8),
    ("true_s_at_first_warning", "true_s", 6), ("masked_share", "masked", 6),
    ("state_at_contact", "state", 8), ("heading_turn_deg", "turn", 6), ("cause", "cause", 0))


def explain_table(rows: list[dict[str, Any]]) -> str:
    """``--explain``: one line per collision, then the count of each cause."""
    def cell(v: Any, width: int) -> str:
        text = _fmt(v, ".2f") if isinstance(v, float) or v is None else str(v)
        return f"{text:>{width}}" if width else text

    head = " ".join(f"{h:>{w}}" if w else h for _, h, w in _EXPLAIN_COLUMNS)
    lines = ["collisions explained:", head, "-" * len(head)]
    lines += [" ".join(cell(r.get(k), w) for k, _, w in _EXPLAIN_COLUMNS) for r in rows]
    causes: dict[str, int] = {}
    for r in rows:
        causes[r["cause"]] = causes.get(r["cause"], 0) + 1
    lines.append("causes: " + (", ".join(f"{c} {n}" for c, n in causes.items()) or "none"))
    return "\n".join(lines)


def command_line(args: argparse.Namespace) -> str:
    parts = ["ttimpact", COMMAND]
    if args.quick:
        parts.append("--quick")
    for opt, val, default in (
            ("--worlds", args.worlds, None), ("--seed", args.seed, 0),
            ("--methods", args.methods, None), ("--fps", args.fps, 100.0),
            ("--time-limit", args.time_limit, None), ("--body-radius", args.body_radius, 150.0),
            ("--gate", args.gate, "all"),
            ("--params-file", args.params_file, None), ("--algorithm", args.algorithm, None),
            ("--calibration", args.calibration, None),
            ("--dis-calibration", args.dis_calibration, None),
            ("--dis-preset", args.dis_preset, "medium"), ("--json", args.json, None),
            ("--plot", args.plot, None)):
        if val is not None and val != default:
            parts += [opt, f"{val:g}" if isinstance(val, float) else str(val)]
    if args.trajectories:
        parts.append("--trajectories")
    if args.derotate:
        parts.append("--derotate")
    if args.explain:
        parts.append("--explain")
    if args.memory:
        parts.append("--memory")
    if args.controller != "reactive":
        parts += ["--controller", args.controller]
    for item in args.controller_param:
        parts += ["--controller-param", item]
    for item in args.param:
        parts += ["-p", item]
    return " ".join(shlex.quote(p) for p in parts)


def _paired_lines(c: dict[str, Any], a: str, b: str) -> list[str]:
    """One line per outcome of a paired comparison (``paired_comparison``), the two methods
    called ``a`` and ``b``."""
    return [f"{key}: both {v['both']}, only {a} {v['only_a']}, only {b} {v['only_b']}, "
            f"neither {v['neither']}; exact McNemar p {v['p_value']:.3g}"
            for key, v in c.items() if isinstance(v, dict)]          # the outcomes


def _report_method(spec: str) -> tuple[dict[str, Any], str, str]:
    """``PATH[,PATH...][:METHOD]`` -> (report, method, label) for ``--compare``: several
    reports joined by commas (e.g. two seeds) are pooled, their worlds side by side (a
    world's name carries its seed); each must hold the method."""
    paths, method = spec, None
    if not all(os.path.exists(p) for p in spec.split(",")) and ":" in spec:
        paths, method = spec.rsplit(":", 1)
    per_world: list[Any] = []
    methods: set[str] | None = None
    for path in paths.split(","):
        with open(path) as f:
            report = json.load(f)
        if not isinstance(report, dict) or "per_world" not in report or \
                "methods" not in report:
            raise ValueError(f"{path} is not a ttimpact avoid report (no per_world / methods)")
        have = list(report["methods"])
        if method is None:
            if len(have) != 1:
                raise ValueError(f"{path} holds methods {have}: say which, as {path}:METHOD")
        elif method not in have:
            raise ValueError(f"{path} has no method {method!r} (it holds {have})")
        methods = set(have) if methods is None else methods & set(have)
        per_world += report["per_world"]
    if method is None:
        if len(methods or ()) != 1:
            raise ValueError(f"{paths} hold different methods: say which, as PATHS:METHOD")
        method = next(iter(methods or ()))
    names = [w.get("name") for w in per_world]
    if len(set(names)) != len(names):
        raise ValueError(f"{paths}: a world appears twice (the same report or seed pooled "
                         f"twice?)")
    label = "+".join(os.path.basename(p) for p in paths.split(","))
    return {"per_world": per_world}, method, f"{label}:{method}"


def compare(specs: list[str]) -> str:
    """``--compare``: the paired comparison of two saved reports, as text."""
    # lazy: start-up time -- the benchmark module pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop.benchmark import paired_comparison

    (ra, ma, la), (rb, mb, lb) = (_report_method(s) for s in specs)
    c = paired_comparison(ra["per_world"], ma, rb["per_world"], mb)
    if not c["worlds"]:
        raise ValueError(f"{la} and {lb} share no world (different --seed or --quick?)")
    return "\n".join([f"{la} (a) vs {lb} (b) over {c['worlds']} common worlds",
                      *_paired_lines(c, "a", "b")])


def controller_config(items: list[str]) -> Any:
    """The benchmark's controller (``BENCHMARK_CONTROLLER``) with ``NAME=VALUE`` settings
    replaced; an unknown name, a value that is not a number or one out of range is a
    ValueError that names it."""
    # lazy: start-up time -- the episode module pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop.episode import BENCHMARK_CONTROLLER

    known = sorted(f.name for f in dataclasses.fields(BENCHMARK_CONTROLLER))
    changes = number_settings(items, "controller-param", known)
    return dataclasses.replace(BENCHMARK_CONTROLLER, **changes)


def run(args: argparse.Namespace) -> int:
    if args.compare:
        print(compare(list(args.compare)))
        return 0
    # the benchmark pulls in the simulator, the processor and OpenCV: only when it runs
    # lazy: start-up time
    from ttimpact_ros.evaluate.closed_loop.benchmark import (BenchmarkConfig, benchmark,
                                                             benchmark_values)
    from ttimpact_ros.evaluate.closed_loop.episode import (QUICK_TIME_LIMIT_S, TIME_LIMIT_S,
                                                           EpisodeConfig)
    from ttimpact_ros.evaluate.closed_loop.methods import ALL_METHODS, ring_fields
    from ttimpact_ros.evaluate.closed_loop.trajectory_plots import plot_trajectories
    from ttimpact_ros.evaluate.jsonio import json_safe

    if args.worlds is not None and args.worlds < 1:
        raise ValueError(f"--worlds {args.worlds} must be >= 1")
    methods = tuple(ALL_METHODS)
    if args.methods is not None:
        methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    limit = args.time_limit if args.time_limit is not None else (
        QUICK_TIME_LIMIT_S if args.quick else TIME_LIMIT_S)
    episode = EpisodeConfig(fps=args.fps, time_limit_s=limit, body_radius_mm=args.body_radius,
                            gate_mode=args.gate, derotate=args.derotate, memory=args.memory,
                            controller=args.controller)
    overrides, algorithm = overrides_from_args(args)
    if "tti" in methods:
        values = benchmark_values(overrides, algorithm)
        warn_untrusted_calibration("avoid", calibration_for(values, ring_fields(values)))
    n = args.worlds if args.worlds is not None else (2 if args.quick else 50)
    cfg = BenchmarkConfig(n_worlds=n, seed=args.seed, quick=args.quick, methods=methods,
                          episode=episode, controller=controller_config(args.controller_param),
                          overrides=overrides, algorithm=algorithm,
                          dis_calibration=args.dis_calibration, dis_preset=args.dis_preset,
                          keep_trajectories=args.trajectories, explain=args.explain)

    def note(msg: str) -> None:
        print(f"ttimpact avoid: {msg}", file=sys.stderr, flush=True)

    def log(msg: str) -> None:         # the per-world lines are progress
        if progress_enabled(args):
            note(msg)

    def write(report: dict[str, Any]) -> None:
        report["command"] = command_line(args)
        tmp = f"{args.json}.tmp"
        with open(tmp, "w") as f:
            json.dump(json_safe(report), f, indent=1)
            f.write("\n")
        os.replace(tmp, args.json)       # a reader never sees a half-written report

    kept: list[Any] | None = [] if args.plot else None
    # with --json, the report so far is written after every world ("complete": false)
    report = benchmark(cfg, log=log, keep=kept, partial=write if args.json else None)
    report["command"] = command_line(args)
    print(table(report))
    if args.explain:
        print(explain_table(report["collisions_explained"]))
    if args.json:
        write(report)
        note(f"wrote {args.json}")
    if args.plot and kept is not None:
        paths = plot_trajectories(kept, args.plot)
        note(f"wrote {len(paths)} figure(s) to {args.plot}")
    note(f"{report['worlds']} worlds in {report['seconds']:.0f} s")
    return 0

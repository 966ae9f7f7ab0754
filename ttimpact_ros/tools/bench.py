"""``ttimpact bench``: print throughput/latency figures as JSON (benchmarks, not tests).

Suites: ``core`` (pipeline frames/s per algorithm, single stream and batches, with OpenCV DIS
optical flow as reference, and per stage of the single-stream step, also printed as one line
per algorithm on stderr), ``optics`` (annular unwrap ms/frame), ``sim`` (render frames/s),
``nodes`` (end-to-end ROS latency), ``soak`` (``--minutes M`` of a 100 Hz full-resolution
stream through the processor across processes, default an hour: drops, latency, resident
memory growth), ``tuning`` (fitness evaluations per hour, local vs Ray).
Each suite is a function of its own layer; this tool only
collects them.

Before and after: ``--paired CHECKOUT`` times this checkout against another one in
alternating blocks on one core and prints the median ratio (:mod:`.bench_paired`), the figure
to quote for a change on a machine whose speed drifts.

Regression guard: ``--check BASELINE.json`` runs the ``core`` and ``processor`` suites and
compares their figures, each divided by OpenCV DIS measured in the same run (so the machine
cancels out), with a committed baseline; it exits 1 when a figure fell below the baseline
divided by the tolerance (default the baseline's own, 1.5). A figure that fails is measured
once more before it counts (a busy moment is not a regression). ``--write-baseline PATH``
records a new baseline from the same figures (refresh it, with ``--quick`` as CI runs it,
after a change that makes the pipeline faster or, deliberately, slower).
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping

from . import bench_paired

COMMAND = "bench"
HELP = "benchmark the pipeline, optics, simulator and nodes; prints JSON figures"

#: suite name -> (module, function, keyword arguments for --quick)
SUITES: dict[str, tuple[str, str, dict[str, Any]]] = {
    "core": ("ttimpact_ros.core.pipeline_bench", "pipeline_fps",
             {"seconds": 0.5, "batches": (1, 32)}),
    "processor": ("ttimpact_ros.processing.readout_bench", "readout_fps", {"seconds": 0.5}),
    "optics": ("ttimpact_ros.optics.unwrap_bench", "unwrap_ms", {"n_frames": 50}),
    "sim": ("ttimpact_ros.sim.render_bench", "render_fps", {}),
    "nodes": ("ttimpact_ros.nodes.node_bench", "node_latency_bench", {"duration_s": 3.0}),
    "soak": ("ttimpact_ros.nodes.soak_bench", "soak", {"minutes": 0.5}),
    "tuning": ("ttimpact_ros.tuning.engine_bench", "evaluations_per_hour", {"n": 2}),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--suite", action="append", choices=sorted(SUITES),
                        help="suite(s) to run (repeatable; default: core, processor, optics, sim; "
                             "'nodes' "
                             "and 'soak' start ROS processes on loopback)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="soak: minutes of 100 Hz stream (default 60; --quick 0.5)")
    parser.add_argument("--speed", type=float, default=None,
                        help="soak: replay speed, > 1 compresses time (default 1: real time)")
    parser.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    parser.add_argument("--out", help="also write the JSON to this file")
    parser.add_argument("--check", metavar="BASELINE", default=None,
                        help="run the core and processor suites and fail (exit 1) when a "
                             "DIS-normalised figure is slower than the baseline's by more "
                             "than the tolerance")
    parser.add_argument("--tolerance", type=float, default=None,
                        help="--check: the slowdown factor that fails (> 1; default the "
                             f"baseline's, else {DEFAULT_TOLERANCE:g})")
    parser.add_argument("--write-baseline", metavar="PATH", default=None,
                        help="write the DIS-normalised figures of this run as a baseline")
    parser.add_argument("--paired", metavar="CHECKOUT", default=None,
                        help="time this checkout against another one's (its root, e.g. made "
                             "by 'git worktree add') in alternating blocks on one core; "
                             "prints the median ratio of their times instead of the suites")
    parser.add_argument("--workload", action="append", choices=bench_paired.WORKLOADS,
                        help="--paired: what to time (repeatable; default processor)")
    parser.add_argument("--pairs", type=int, default=None,
                        help="--paired: pairs of blocks (default 200; --quick 20)")


def _suite(name: str) -> Callable[..., Any] | None:
    module, func, _ = SUITES[name]
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return None
    return getattr(mod, func, None)


#: The suites whose figures the regression guard compares.
CHECKED_SUITES: tuple[str, ...] = ("core", "processor")
#: Slowdown factor beyond which ``--check`` fails, unless the baseline or the user says.
DEFAULT_TOLERANCE: float = 1.5


def normalised_figures(report: Mapping[str, Any]) -> dict[str, float]:
    """Each throughput of a bench report divided by the OpenCV DIS rate of the same run:
    ``core/<algorithm>/<mode>`` (frames/s of the pipeline) and ``processor/<readout>``
    (frames/s of the frame processor). ``ValueError`` when the report has no DIS figure."""
    core = report.get("core") or {}
    dis = core.get("dis_optical_flow_ultrafast")
    if not isinstance(dis, (int, float)) or not dis > 0:
        raise ValueError("the report has no DIS rate (core suite) to normalise by")
    out = {f"core/{alg}/{mode}": fps / dis
           for alg, modes in (core.get("algorithms") or {}).items()
           for mode, fps in modes.items()}
    out.update({f"processor/{name}": fps / dis
                for name, fps in ((report.get("processor") or {}).get("fps") or {}).items()})
    return out


def read_baseline(path: str | Path) -> dict[str, Any]:
    """A baseline file (``figures``: name -> DIS-normalised rate, ``tolerance``); a clear
    ``ValueError`` for a missing, unreadable or malformed file."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read bench baseline {path}: {exc}") from None
    figures = data.get("figures") if isinstance(data, dict) else None
    if not isinstance(figures, dict) or not figures or not all(
            isinstance(v, (int, float)) and math.isfinite(v) and v > 0
            for v in figures.values()):
        raise ValueError(f"bench baseline {path}: 'figures' must map names to rates > 0")
    return data


def slower_than_baseline(figures: Mapping[str, float], baseline: Mapping[str, float],
                         tolerance: float) -> list[str]:
    """The baseline's figures that ``figures`` lacks or that fell below baseline /
    ``tolerance``, each as one line (empty: no regression)."""
    if not tolerance > 1:
        raise ValueError(f"the tolerance must be > 1, got {tolerance!r}")
    out = []
    for name, base in baseline.items():
        now = figures.get(name)
        if now is None:
            out.append(f"{name}: not measured (baseline {base:.4f})")
        elif now * tolerance < base:
            out.append(f"{name}: {now:.4f} of DIS, {base / now:.2f}x slower than the "
                       f"baseline's {base:.4f} (tolerance {tolerance:g}x)")
    return out


def _run_suites(names: list[str], args: argparse.Namespace) -> dict[str, Any]:
    report: dict[str, Any] = {}
    for name in names:
        fn = _suite(name)
        if fn is None:
            report[name] = {"error": f"suite '{name}' is not available in this installation"}
            continue
        kwargs = dict(SUITES[name][2]) if args.quick else {}
        if name == "soak":
            if args.minutes is not None:
                kwargs["minutes"] = args.minutes
            if args.speed is not None:
                kwargs["speed"] = args.speed
        if name in ("nodes", "soak"):  # progress lines go to stderr: stdout is the JSON
            kwargs["log"] = lambda line: print(line, file=sys.stderr, flush=True)
        print(f"ttimpact bench: running {name} ...", file=sys.stderr, flush=True)
        report[name] = fn(**kwargs)
        for line in stage_lines(report[name]):
            print(f"ttimpact bench: {line}", file=sys.stderr, flush=True)
    return report


def stage_lines(suite_report: Any) -> list[str]:
    """One line per algorithm of a core report's ``stages_single`` (frames/s each part of a
    single-stream step alone would allow; ``off``: switched off), for the terminal."""
    stages = suite_report.get("stages_single") if isinstance(suite_report, dict) else None
    return [f"#{alg} single, frames/s per stage: " + " | ".join(
        f"{k} {'off' if v is None else f'{v:,.0f}'}" for k, v in parts.items())
        for alg, parts in (stages or {}).items()]


def _check(report: dict[str, Any], args: argparse.Namespace) -> int:
    """The regression guard of ``--check`` (module docstring); 0 or 1."""
    baseline = read_baseline(args.check)
    tolerance = args.tolerance if args.tolerance is not None else \
        float(baseline.get("tolerance", DEFAULT_TOLERANCE))
    failed = slower_than_baseline(normalised_figures(report), baseline["figures"], tolerance)
    if failed:
        print("ttimpact bench: measuring again what fell below the baseline ...",
              file=sys.stderr, flush=True)
        report.update(_run_suites(list(CHECKED_SUITES), args))
        failed = slower_than_baseline(normalised_figures(report), baseline["figures"],
                                      tolerance)
    figures = normalised_figures(report)
    report["check"] = {"baseline": str(args.check), "tolerance": tolerance,
                       "ratio_to_baseline": {k: round(figures[k] / v, 3)
                                             for k, v in baseline["figures"].items()
                                             if k in figures},
                       "failed": failed}
    for line in failed:
        print(f"ttimpact bench: SLOWER {line}", file=sys.stderr)
    if not failed:
        print(f"ttimpact bench: {len(baseline['figures'])} figures within {tolerance:g}x of "
              f"the baseline", file=sys.stderr)
    return 1 if failed else 0


def _argument_error(args: argparse.Namespace, names: list[str]) -> str | None:
    """Why the options cannot run (``None``: they can)."""
    if args.tolerance is not None and not args.tolerance > 1:
        return "--tolerance must be > 1"
    if (args.minutes is not None or args.speed is not None) and "soak" not in names:
        return "--minutes and --speed apply to --suite soak only"
    if (args.minutes is not None and not args.minutes > 0) or \
            (args.speed is not None and not args.speed > 0):
        return "--minutes and --speed must be > 0"
    if args.check:
        try:
            read_baseline(args.check)
        except ValueError as exc:
            return str(exc)
    if args.paired is None and (args.workload or args.pairs is not None):
        return "--workload and --pairs apply to --paired only"
    if args.paired is not None:
        if args.check or args.write_baseline or args.suite:
            return "--paired runs on its own (not with --suite, --check or --write-baseline)"
        if args.pairs is not None and args.pairs < 1:
            return "--pairs must be >= 1"
        try:
            bench_paired.checkout_root(args.paired)
        except ValueError as exc:
            return str(exc)
    return None


def _run_paired(args: argparse.Namespace) -> dict[str, Any]:
    pairs = args.pairs if args.pairs is not None else (20 if args.quick else 200)
    out = []
    for workload in args.workload or ["processor"]:
        print(f"ttimpact bench: pairing {workload} against {args.paired} ...",
              file=sys.stderr, flush=True)
        result = bench_paired.paired_times(args.paired, workload, pairs)
        print(f"ttimpact bench: {bench_paired.summary_line(result)}", file=sys.stderr,
              flush=True)
        out.append(result)
    command = " ".join(["ttimpact bench --paired", str(args.paired), "--pairs", str(pairs),
                        *(f"--workload {w}" for w in args.workload or [])])
    return {"command": command, "paired": out}


def _write_baseline(report: Mapping[str, Any], args: argparse.Namespace) -> None:
    baseline = {"command": "ttimpact bench" + (" --quick" if args.quick else "")
                + f" --write-baseline {args.write_baseline}",
                "tolerance": args.tolerance or DEFAULT_TOLERANCE,
                "unit": "frames/s divided by OpenCV DIS ultrafast in the same run",
                "figures": {k: round(v, 5) for k, v in normalised_figures(report).items()}}
    Path(args.write_baseline).write_text(json.dumps(baseline, indent=2) + "\n")


def run(args: argparse.Namespace) -> int:
    names = args.suite or ["core", "processor", "optics", "sim"]
    if args.check or args.write_baseline:
        names = list(dict.fromkeys([*CHECKED_SUITES, *(args.suite or [])]))
    error = _argument_error(args, names)
    if error:
        print(f"ttimpact bench: {error}", file=sys.stderr)
        return 2
    if args.paired is not None:
        try:
            report = _run_paired(args)
        except (RuntimeError, ValueError) as exc:
            print(f"ttimpact bench: {exc}", file=sys.stderr)
            return 2
        status = 0
    else:
        report = _run_suites(names, args)
        try:
            status = _check(report, args) if args.check else 0
            if args.write_baseline:
                _write_baseline(report, args)
        except ValueError as exc:          # a suite that did not run: nothing to compare
            print(f"ttimpact bench: {exc}", file=sys.stderr)
            status = 2
    text = json.dumps(report, indent=2, default=str)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return status

"""``ttimpact bench``: print throughput/latency figures as JSON (benchmarks, not tests).

Suites: ``core`` (pipeline frames/s per algorithm, single stream and batches, with OpenCV DIS
optical flow as reference), ``optics`` (annular unwrap ms/frame), ``sim`` (render frames/s),
``nodes`` (end-to-end ROS latency), ``soak`` (``--minutes M`` of a 100 Hz full-resolution
stream through the processor across processes, default an hour: drops, latency, resident
memory growth), ``tuning`` (fitness evaluations per hour, local vs Ray).
Each suite is a function of its own layer; this tool only
collects them.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any, Callable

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


def _suite(name: str) -> Callable[..., Any] | None:
    module, func, _ = SUITES[name]
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return None
    return getattr(mod, func, None)


def run(args: argparse.Namespace) -> int:
    names = args.suite or ["core", "processor", "optics", "sim"]
    if (args.minutes is not None or args.speed is not None) and "soak" not in names:
        print("ttimpact bench: --minutes and --speed apply to --suite soak only",
              file=sys.stderr)
        return 2
    if (args.minutes is not None and not args.minutes > 0) or \
            (args.speed is not None and not args.speed > 0):
        print("ttimpact bench: --minutes and --speed must be > 0", file=sys.stderr)
        return 2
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
    text = json.dumps(report, indent=2, default=str)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return 0

"""``ttimpact blank-view [--seeds S ...] [--json OUT]``: the looming window's contrast
rendered head-on in front of the partition of the benchmark's ``walls`` worlds, per texture
and distance (:mod:`ttimpact_ros.evaluate.blank_view`; what the processor's
``blank_contrast`` is chosen from, docs/results/closed_loop.md, "A blank wall ahead").
A few seconds::

    ttimpact blank-view --seeds 0 1 2 --json docs/results/data/closed_loop/blank_view_survey.json
"""
from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

COMMAND = "blank-view"
HELP = "the looming window's contrast in front of blank and textured walls (blank_contrast)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], metavar="S",
                        help="world seeds (default 0 1 2: the design seeds)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write the survey")


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the survey pulls in the renderer and the processor
    from ttimpact_ros.evaluate.blank_view import survey

    report = survey(args.seeds)
    parts = ["ttimpact", COMMAND, "--seeds", *map(str, args.seeds)]
    if args.json is not None:
        parts += ["--json", str(args.json)]
    report["command"] = shlex.join(parts)
    print(f"{'texture':>8} {'mm':>6} {'n':>3} {'min':>7} {'median':>7} {'max':>7}")
    for r in report["rows"]:
        print(f"{r['texture']:>8} {r['distance_mm']:6.0f} {r['n']:3d} {r['min']:7.4f} "
              f"{r['median']:7.4f} {r['max']:7.4f}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0

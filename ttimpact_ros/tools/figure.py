"""``ttimpact figure [--out PNG] [--json OUT]``: the front page's figure.

A simulated drive through the live demo's posts world with the processor's defaults; the PNG
shows the panorama with every receptive field outlined in the colour of its level and each
field's seconds beside the truth (:mod:`ttimpact_ros.evaluate.front_figure`). ``--json`` writes
what the figure shows, with the command that made it.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

COMMAND = "figure"
HELP = "draw the front page's figure (panorama, ring of receptive fields, levels)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("docs/results/front_page.png"),
                        help="PNG to write (default docs/results/front_page.png)")
    parser.add_argument("--json", type=Path, help="also write what the figure shows (JSON)")
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="seconds of driving after 0.5 s standing still (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="layout and noise seed (default 0)")


def run(args: argparse.Namespace) -> int:
    # lazy: rendering and the processor only when the command runs
    from ttimpact_ros.evaluate.front_figure import front_page_figure

    shown = front_page_figure(args.out, seconds=args.seconds, seed=args.seed)
    print(f"ttimpact figure: wrote {args.out} (t = {shown['t_s']:.2f} s)", file=sys.stderr)
    if args.json:
        shown["command"] = "ttimpact figure " + shlex.join(sys.argv[2:])
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(shown, indent=1, allow_nan=True) + "\n")
    return 0

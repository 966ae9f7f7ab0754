"""``ttimpact grid-readout [--grid paper] [--field SPEC] [--json OUT]``: the paper's statistics
of the interpolation readout on a recording grid.

``ttimpact reproduce`` scores the motion energy; this scores #5's default readout instead
(:mod:`ttimpact_ros.evaluate.grid_readout`): the processor's ``left`` field (or ``--field
SPEC``) read by gradient interpolation, the response being the field's rate (1 / seconds).
Prints the headline figures as JSON (Gadj, Spearman's rho, the separation, the target medians
per TTI group, the no-motion rates, the per-frame and peak accuracy without any calibration);
``--json`` writes the whole report. About 14 core-minutes with the paper grid's frames cached
(they are rendered first otherwise)::

    ttimpact grid-readout --json docs/results/data/paper/paper_grid_interpolation.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from ttimpact_ros.tools.arguments import add_progress_argument, progress_enabled

COMMAND = "grid-readout"
HELP = ("the interpolation readout's statistics and calibration-free accuracy on a recording "
        "grid (default: the paper's); JSON")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--field", default=None, metavar="SPEC",
                        help="window read instead of the processor's default left field")
    parser.add_argument("--grid", default="paper",
                        help="recording grid: quick, paper (default) or a directory of "
                             "`ttimpact simulate` recordings")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write the report")
    add_progress_argument(parser)


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the evaluation stack pulls in the simulator
    from ttimpact_ros.evaluate.grid_readout import grid_readout, summary

    report = grid_readout(args.grid, args.field, progress=progress_enabled(args))
    print(json.dumps(summary(report), indent=1, default=float))
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1, default=float) + "\n")
    return 0

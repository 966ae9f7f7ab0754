"""``ttimpact bias [--families NAME ...] [--full] [--json OUT] [--figure PNG]``: where the
interpolation readout's seconds err, factor by factor (:mod:`ttimpact_ros.evaluate.bias_study`,
docs/bias.md).

A drifting texture of known speed is read with one factor changed at a time (the spatial
derivative, the two-frame difference, the blur, the photoreceptor, the gap, the low-pass on a
speed ramp, the window); then each family's recordings (docs/results/families.md; ``--quick``
recordings unless ``--full``) are read by the estimators of ``bias_study.ESTIMATORS`` (the
central difference, each fix alone, both fixes, both fixes with each window also read in two
parts, and the processor's default) from one stream of the pipeline: the photoreceptor's
output, or for the default the log of its input. Prints the tables; ``--json``
writes the report, ``--figure`` its figure. About a minute for the drift, 20 s per quick family with its frames
cached::

    ttimpact bias --families grass pink dim3 near200 brick ridges coarse dim10 noise2x \\
        far800 short3s --json docs/results/data/bias.json --figure docs/results/bias.png
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
from pathlib import Path
from typing import Any, Mapping

from ttimpact_ros.tools.arguments import add_progress_argument, progress_bar

COMMAND = "bias"
HELP = "the interpolation readout's systematic error, factor by factor (drift, families)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--families", nargs="*", default=[], metavar="NAME",
                        help="rail families to read (docs/results/families.md; default none)")
    parser.add_argument("--full", action="store_true",
                        help="every recording of each family (default: the quick subset)")
    parser.add_argument("--frames", type=int, default=300,
                        help="frames per drifting-texture run (default 300; first 100 skipped)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write the report")
    parser.add_argument("--figure", type=Path, default=None, metavar="PNG",
                        help="write the figure")
    add_progress_argument(parser)


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def tables(report: Mapping[str, Any]) -> str:
    """The report as markdown: the drift factors (effect on the rate, per texture and
    speed), then the families' median signed errors of the seconds."""
    drift = report["drift"]
    keys = sorted({(r["sigma_px"], r["speed_px_per_frame"]) for r in drift})
    head = " | ".join(f"σ {s:g}, {v:g} px/f" for s, v in keys)
    out = [f"| factor | {head} |", "|---|" + "---|" * len(keys)]
    for factor in dict.fromkeys(r["factor"] for r in drift):
        cells = {(r["sigma_px"], r["speed_px_per_frame"]): r for r in drift
                 if r["factor"] == factor}
        vals = [(cells[k]["with"] - 1.0) if factor.startswith("estimator") else
                cells[k]["effect"] for k in keys]
        out.append(f"| {factor} | " + " | ".join(_pct(v) for v in vals) + " |")
    # lazy: start-up time, as in run() -- the study pulls in the pipeline and the renderer
    from ttimpact_ros.evaluate.bias_study import FAMILY_ESTIMATORS as names
    out += ["", "| family | recordings | " + " | ".join(f"peak, {n}" for n in names) + " | "
            + " | ".join(f"inside, {n}" for n in names) + " | nearest surface vs axis |",
            "|---|---|" + "---|" * (2 * len(names) + 1)]
    for name, fam in report["families"].items():
        s = fam["summary"]
        cells = [_pct(s.get(f"{stat}_{n}", math.nan)) for stat in ("peak", "inside")
                 for n in names]
        out.append(f"| {name} | {s['recordings']} | " + " | ".join(cells)
                   + f" | {_pct(s['surface_vs_axis'])} |")
    return "\n".join(out)


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this run (recorded in the JSON)."""
    parts = ["ttimpact", COMMAND]
    if args.families:
        parts += ["--families", *args.families]
    if args.full:
        parts.append("--full")
    if args.frames != 300:
        parts += ["--frames", str(args.frames)]
    for flag, path in (("--json", args.json), ("--figure", args.figure)):
        if path is not None:
            parts += [flag, str(path)]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the study pulls in the pipeline, the renderer and the processor
    from ttimpact_ros.evaluate.bias_study import figure, study

    if args.frames < 150:
        raise SystemExit("--frames must be at least 150 (the first 100 are skipped)")
    with progress_bar(args, total=1 + len(args.families), desc="bias", unit="part") as bar:
        report = study(args.families, quick=not args.full, n_frames=args.frames,
                       progress=lambda _part: bar.update(1))
    report["command"] = command_line(args)
    print(tables(report))
    print(f"low-pass on a speed ramp (rate read / true, median): {report['ramp']}")
    print(f"window (rate read / true at 0.03 px/frame, mean and peak): {report['window']}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1, default=float) + "\n")
    if args.figure is not None:
        args.figure.parent.mkdir(parents=True, exist_ok=True)
        figure(report, str(args.figure))
    return 0

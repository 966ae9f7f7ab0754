"""``ttimpact reproduce --grid quick|paper --out DIR``: the paper's comparison on the simulator.

Runs algorithms #1-#4 and, as a conventional-vision reference, the mean OpenCV DIS optical
flow magnitude in the same receptive field, over the simulated grid (``--grid paper``: the
360 recordings of Tables 2-3; ``--grid quick``: 21; or ``--manifest DIR`` for recordings
written by ``ttimpact simulate``), through the same batched evaluation the tuner uses
(:class:`ttimpact_ros.evaluate.GridEvaluation`). Writes ``DIR/report.json``
(``{"algorithms": {"1": {...}, ..., "dis": {...}}}`` with ``gadj``, ``g_raw``,
``spearman_mean``, ``spearman_ci95``, ``overlap_free``, ``table4`` ...), ``DIR/report.md`` (our
numbers beside the paper's) and the figures ``fig7`` ... ``fig11`` as PNG.

Rendered frames are cached (``--cache``, default ``$TTIMPACT_CACHE`` or ``~/.cache/ttimpact``),
so a second run only processes. Each algorithm runs with its preset: the tuned values of
``ttimpact_ros/core/tuned.py`` (the same values as ``config/algorithm<N>.yaml``); ``--untuned``
runs the schema defaults instead, and ``--params 4=tuned.yaml`` a parameter set of your own (a
ROS parameter file or a flat YAML of schema names) over the preset. ``report.json`` records
which (``algorithms.<N>.preset``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from ttimpact_ros.core.schema import ALGORITHMS, preset
from ttimpact_ros.processing.processor_schema import pipeline_parameters, read_parameter_file
from ttimpact_ros.tools.arguments import add_grid_evaluation_arguments, build_grid_evaluation

COMMAND = "reproduce"
HELP = "evaluate algorithms #1-#4 and DIS on the simulated grid; report.json + paper figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--grid", choices=("quick", "paper"), default=None,
                     help="simulated grid (default quick)")
    src.add_argument("--manifest", metavar="DIR",
                     help="recordings of `ttimpact simulate` (full, not --clip)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    add_grid_evaluation_arguments(parser)
    methods = ",".join([*map(str, ALGORITHMS), "dis"])
    parser.add_argument("--algorithms", default=methods,
                        help=f"comma-separated subset of {methods} (default all)")
    parser.add_argument("--params", action="append", default=[], metavar="ALG=YAML",
                        help="parameters for one algorithm (e.g. 4=tuned.yaml), repeatable")
    parser.add_argument("--untuned", action="store_true",
                        help="run the schema defaults, not the tuned presets (--params still "
                             "applies on top)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


def parse_params(items: list[str]) -> dict[str, dict[str, Any]]:
    """``--params ALG=YAML`` items -> ALG -> parameters. ``dis=YAML``: a mapping of
    :class:`~ttimpact_ros.evaluate.dis.DisSettings` fields (preset, gap_frames, readout, wrap),
    or a DIS calibration file (its ``metadata.dis_flow``)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        algo, eq, path = item.partition("=")
        if eq and algo == "dis":
            out[algo] = _dis_options(path)
            continue
        if not eq or algo not in {str(a) for a in ALGORITHMS}:
            raise ValueError(f"--params {item!r}: expected ALG=YAML with ALG one of "
                             f"{', '.join(map(str, ALGORITHMS))} or dis")
        out[algo] = pipeline_parameters(read_parameter_file(path), algorithm=int(algo))
    return out


def _dis_options(path: str) -> dict[str, Any]:
    # lazy: start-up time -- the DIS module imports OpenCV
    from ttimpact_ros.evaluate.dis import DisSettings, dis_settings_of

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"--params dis={path}: {exc}") from None
    if isinstance(doc, dict) and doc.get("format") == "ttimpact_calibration":
        return dis_settings_of(doc.get("metadata")).to_dict()
    if not isinstance(doc, dict):
        raise ValueError(f"--params dis={path}: expected a mapping of DIS settings")
    return DisSettings.from_mapping(doc, f"key(s) in --params dis={path}").to_dict()


def run(args: argparse.Namespace) -> int:
    from ttimpact_ros.evaluate.report import METHODS, reproduce  # lazy: start-up time

    algos = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    bad = [a for a in algos if a not in METHODS]
    if bad or not algos:
        raise ValueError(f"--algorithms: {', '.join(bad) or 'empty'} not in "
                         f"{', '.join(METHODS)}")
    params = parse_params(args.params)
    if args.untuned:
        for a in algos:
            if a != "dis":  # the untuned values as explicit overrides of the tuned preset
                params[a] = {**preset(int(a), tuned=False), **params.get(a, {})}
    t0 = time.perf_counter()
    ev = build_grid_evaluation(args)
    render_s = time.perf_counter() - t0

    def log(msg: str) -> None:
        print(f"ttimpact reproduce: {msg}", file=sys.stderr, flush=True)

    log(f"{len(ev.plans)} recordings, {ev.n_frames} frames per algorithm "
        f"({ev.rendered_frames} rendered in {render_s:.0f} s)")
    grid_kw = {"seed": args.seed} if ev.source_name in ("quick", "paper") else None
    report = reproduce(ev, args.out, algorithms=algos, params=params, jobs=args.jobs,
                       figures=not args.no_figures, grid_kw=grid_kw, render_s=render_s,
                       log=log)
    total = time.perf_counter() - t0
    print(open(os.path.join(args.out, "report.md")).read().split("\n## ")[0])
    log(f"wrote {os.path.join(args.out, 'report.json')} and {len(report['figures'])} "
        f"figure(s) in {total:.0f} s")
    return 0

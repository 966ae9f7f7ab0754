"""``ttimpact families``: one algorithm (and parameter set) on every scene family, one row per
family, tuned-on and held-out families marked (docs/results/families.md).

The families (:mod:`ttimpact_ros.evaluate.families`) are small rail grids that differ from the
paper's in the target's texture spectrum, the light, the sensor noise, the distance or the
adaptation time. Per family: whether the median target response falls monotonically with TTI,
Gadj, Spearman rho, the separation of the weakest target from the background, the stationary
CLEAR rate (the recordings' last 50 frames, standing still, through the processor's estimator
with ``--calibration``), and accuracy where the ground truth is defined (frames in which the
target covers the receptive field; the estimate at the target peak). The default readout is
the processor's: its default ``left`` field read by the interpolation readout (#5's default:
seconds from the geometry, no calibration; the statistics then rank its rate, 1 / seconds);
``--readout energy`` reads the paper's field through a calibration curve instead
(``--calibration``, ``--also``).

Frames are rendered once into the evaluation cache (``--cache``, default ``$TTIMPACT_CACHE`` or
``~/.cache/ttimpact``); all eleven families are 358,473 frames per evaluation (about 2
core-minutes; rendering them the first time about 10 core-minutes).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Mapping

from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import ALGORITHMS
from ttimpact_ros.processing.processor_schema import processor_defaults
from ttimpact_ros.processing.readouts import READOUTS, EnergyReadout, readout_class
from ttimpact_ros.tools.arguments import add_progress_argument, progress_enabled, start_values

#: The processor's default readout (of its default algorithm), this command's default.
DEFAULT_READOUT: str = str(processor_defaults()["readout"])

COMMAND = "families"
HELP = "evaluate an algorithm on the scene families (tuned-on vs held-out), one row per family"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algorithm", type=int, default=DEFAULT_ALGORITHM, choices=ALGORITHMS,
                        help=f"the algorithm (default {DEFAULT_ALGORITHM}, the processor's)")
    parser.add_argument("--params", type=Path, default=None,
                        help="parameter YAML (e.g. a tuner's algorithm<N>_tuned.yaml) or a "
                             "tuner log.json laid over the algorithm's preset")
    parser.add_argument("--families", nargs="+", metavar="NAME", default=None,
                        help="families to evaluate (default: all)")
    parser.add_argument("--tuned-on", nargs="+", metavar="NAME", default=None,
                        help="families marked tuned-on (default: the protocol's: "
                             "grass pink dim3 near200)")
    parser.add_argument("--calibration", default=None,
                        help="with --readout energy: 'auto' (the curve shipped for the "
                             "algorithm), 'fit' (eq. 18 fitted on the tuned-on families only) "
                             "or a calibration file; default: auto, or fit with --params")
    parser.add_argument("--also", nargs="+", metavar="CAL", default=[],
                        help="with --readout energy: more calibrations (auto, fit or files) "
                             "whose CLEAR rate and accuracy are reported beside (same traces)")
    parser.add_argument("--readout", choices=tuple(READOUTS), default=DEFAULT_READOUT,
                        help="'interpolation': the processor's default left field (6 x 12) "
                             "read by the interpolation readout, seconds from the geometry "
                             "(no calibration); 'energy': the paper's field left (2 x 8) "
                             f"through a calibration curve (default {DEFAULT_READOUT}, the "
                             "processor's)")
    parser.add_argument("--field", default=None, metavar="SPEC",
                        help="with --readout interpolation: the window read instead of the "
                             "processor's default left field, e.g. the paper's left:90:0:2:8")
    parser.add_argument("--quick", action="store_true",
                        help="every other TTI group on black and white (6-8 recordings per "
                             "family)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write the full report (with per-recording responses) here")
    parser.add_argument("--cache", type=Path, default=None, help="frame cache directory")
    parser.add_argument("--jobs", type=int, default=1, help="processes rendering missing frames")
    add_progress_argument(parser)


def _fmt(x: Any, spec: str = ".3g") -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and math.isnan(x):
        return "—"
    return format(x, spec)


def table(report: Mapping[str, Any]) -> str:
    """The report as a Markdown table, one row per family, then each family's medians."""
    head = ("| family | split | varies | n | monotonic | Gadj | ρ | separation | "
            "no-motion median | stationary CLEAR | within ±25 % (covered frames) | "
            "peak within ±25 % | peak median abs error |")
    lines = [head, "|" + "---|" * 13]
    for name, r in report["families"].items():
        lines.append(
            f"| {name} | {r['split']} | {r['axis']} | {r['n_recordings']} | "
            f"{_fmt(r['monotonic'])} | {_fmt(r.get('gadj'))} | "
            f"{_fmt(r.get('spearman_mean'), '+.2f')} | {_fmt(r.get('separation'), '+.2f')} | "
            f"{_fmt(r['no_motion_median'], '.2g')} | {_fmt(r['stationary_clear_rate'], '.3f')} | "
            f"{_fmt(r['within_25pct'], '.3f')} | {_fmt(r['peak_within_25pct'], '.2f')} | "
            f"{_fmt(r['peak_median_abs_error'], '.2f')} |")
    lines.append("")
    for cal in report.get("also", {}):
        lines.append(f"With calibration {cal}: stationary CLEAR / within ±25 % (covered) / "
                     "peak within ±25 % / peak median abs error")
        for name, r in report["families"].items():
            b = r.get("by_calibration", {}).get(cal)
            if b:
                lines.append(f"- {name}: {_fmt(b['stationary_clear_rate'], '.3f')} / "
                             f"{_fmt(b['within_25pct'], '.3f')} / "
                             f"{_fmt(b['peak_within_25pct'], '.2f')} / "
                             f"{_fmt(b['peak_median_abs_error'], '.2f')}")
        lines.append("")
    for name, r in report["families"].items():
        meds = ", ".join(f"{t:g} s: {m:.3g}" for t, m in zip(r["tti_groups"],
                                                             r["target_medians"]))
        lines.append(f"- {name}: target medians {meds}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the evaluation stack (simulator, statistics, scipy)
    from ttimpact_ros.evaluate.families import TUNED_ON, evaluate_families

    params = None
    if args.params is not None:
        params = start_values(args.algorithm, args.params)
    if args.calibration and readout_class(args.readout).by_geometry:
        raise ValueError(f"--calibration applies to --readout {EnergyReadout.name}; the "
                         f"{args.readout} readout needs no calibration")
    calibration = args.calibration or ("fit" if args.params is not None else "auto")
    t0 = time.perf_counter()
    report = evaluate_families(args.algorithm, params, families=args.families,
                               tuned_on=tuple(args.tuned_on or TUNED_ON),
                               calibration=calibration, also=args.also, quick=args.quick,
                               cache_dir=args.cache, jobs=args.jobs, progress=progress_enabled(args),
                               readout=args.readout, field_spec=args.field)
    report["params_file"] = str(args.params) if args.params else None
    report["seconds"] = round(time.perf_counter() - t0, 1)
    print(f"algorithm #{args.algorithm}"
          f"{' with ' + str(args.params) if args.params else ' (preset)'}; "
          f"readout: {args.readout}; calibration: "
          f"{report['calibration']}; {'quick' if args.quick else 'full'} families; "
          f"{report['seconds']:.0f} s")
    print(table(report))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1, default=_json_default) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


def _json_default(x: Any) -> Any:
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)

"""``ttimpact accuracy [--quick] [--json OUT]``: per-frame accuracy of the processor in closed
loop, beside an OpenCV DIS optical-flow estimate.

The simulated robot stands still, drives and stands still again in the posts world (one
layout per ``--seeds`` entry), a corridor and an open hall; every frame goes through the
processor node's exact per-frame logic (:class:`ttimpact_ros.processing.FrameProcessor`) and
each receptive field's estimate is compared with that field's ground truth ``L / v``. The
metrics (``within_25pct``, ``false_alarm_rate``, ``stationary_clear_rate``,
``detection_latency_s``), their definitions and the JSON layout are in
:mod:`ttimpact_ros.evaluate.closed_loop.metrics` and docs/accuracy.md.

The processor is configured like ``ttimpact process-bag``: ``--params-file``, ``-p
NAME:=VALUE``, ``--algorithm``, ``--calibration``; otherwise its defaults apply. The DIS
reference reads ``config/calibration_dis_ring.yaml`` (``--dis-calibration``; the file says
how its flow is computed), the closed-loop fit of ``ttimpact calibrate --closed-loop --method
dis``. ``ttimpact accuracy --fit-dis-calibration OUT --grid paper`` fits the original
reference instead (per-frame flow magnitude, the paper grid's target peaks:
``config/calibration_dis.yaml``).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import sys
import time
from typing import Any

from ttimpact_ros.tools.arguments import (add_processor_and_dis_arguments, add_progress_argument,
                                          csv_list, int_list, overrides_from_args,
                                          progress_bar, progress_enabled)

COMMAND = "accuracy"
HELP = ("per-frame time-to-impact accuracy in closed loop (posts, corridor, hall) beside "
        "DIS optical flow; JSON report")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="one short posts run and one short corridor run (~8 s each)")
    parser.add_argument("--json", metavar="OUT", help="write the report as JSON")
    parser.add_argument("--csv", metavar="FILE",
                        help="also write every frame (run, t, field, method, truth, estimate, "
                             "level) as CSV")
    parser.add_argument("--methods", default="tti,dis",
                        help="comma-separated subset of tti,dis (default both)")
    parser.add_argument("--worlds", default=None,
                        help="comma-separated subset of posts,corridor,hall (default: all of "
                             "the run set)")
    parser.add_argument("--seeds", default="0,1,2",
                        help="posts layouts, one run each; the first is also the corridor's "
                             "and hall's noise seed (default 0,1,2; --quick uses the first)")
    parser.add_argument("--speed", type=float, default=250.0, metavar="MM_S",
                        help="driving speed in mm/s (default 250, the live demo's)")
    parser.add_argument("--fps", type=float, default=100.0,
                        help="frame rate of capture and stamps (default 100)")
    parser.add_argument("--rotation", choices=("none", "heading", "gyro"), default=None,
                        help="rotation compensation for both methods: 'heading' = the "
                             "camera's exact heading with every frame (a perfect gyro); "
                             "'gyro' = the heading a simulated cheap gyro measures (0.5 deg/s "
                             "bias, 0.005 rad/s/sqrt(Hz) noise at 200 Hz; sim/imu.py) through "
                             "the processor's gyro path (rotation_source 'imu': bias learnt "
                             "while still); default none, so the trajectories' turns are read "
                             "as approaches")
    parser.add_argument("--derotate", action="store_true",
                        help="the same as --rotation heading")
    parser.add_argument("--gyro-bias", type=float, default=0.5, metavar="DEG_S",
                        help="--rotation gyro: the gyro's yaw-axis bias (deg/s, default 0.5)")
    parser.add_argument("--gyro-noise", type=float, default=0.005, metavar="RAD_S_SQRT_HZ",
                        help="--rotation gyro: its white-noise density (rad/s/sqrt(Hz), "
                             "default 0.005)")
    add_processor_and_dis_arguments(parser)
    add_progress_argument(parser)
    fit = parser.add_argument_group("fitting the DIS calibration")
    fit.add_argument("--fit-dis-calibration", metavar="OUT",
                     help="instead of measuring: fit eq. 18 to DIS target responses on --grid "
                          "and write the calibration file OUT")
    fit.add_argument("--grid", choices=("quick", "paper"), default="paper",
                     help="grid for --fit-dis-calibration (default paper, as the shipped "
                          "calibration_algorithm4.yaml)")
    fit.add_argument("--cache", metavar="DIR",
                     help="frame cache (default $TTIMPACT_CACHE or ~/.cache/ttimpact)")
    fit.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                     help="processes rendering the grid (default: CPUs)")


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this run (recorded in the JSON and the calibration)."""
    parts = ["ttimpact", COMMAND]
    if args.fit_dis_calibration:
        parts += ["--fit-dis-calibration", args.fit_dis_calibration, "--grid", args.grid,
                  "--dis-preset", args.dis_preset]
        if args.seeds != "0,1,2":
            parts += ["--seeds", args.seeds]
        return " ".join(shlex.quote(p) for p in parts)
    rotation = rotation_of(args)
    flags = [("--quick", args.quick), ("--derotate", rotation == "heading"),
             ("--rotation gyro", rotation == "gyro")]
    parts += [p for f, on in flags if on for p in f.split()]
    for opt, val, default in (
            ("--methods", args.methods, "tti,dis"), ("--worlds", args.worlds, None),
            ("--seeds", args.seeds, "0,1,2"), ("--speed", args.speed, 250.0),
            ("--fps", args.fps, 100.0), ("--params-file", args.params_file, None),
            ("--gyro-bias", args.gyro_bias if rotation == "gyro" else None, 0.5),
            ("--gyro-noise", args.gyro_noise if rotation == "gyro" else None, 0.005),
            ("--algorithm", args.algorithm, None), ("--calibration", args.calibration, None),
            ("--dis-calibration", args.dis_calibration, None),
            ("--dis-preset", args.dis_preset, "medium"), ("--json", args.json, None)):
        if val is not None and val != default:
            parts += [opt, f"{val:g}" if isinstance(val, float) else str(val)]
    for item in args.param:
        parts += ["-p", item]
    return " ".join(shlex.quote(p) for p in parts)


def rotation_of(args: argparse.Namespace) -> str:
    """``--rotation``, with ``--derotate`` its other spelling of 'heading'."""
    if args.derotate and args.rotation not in (None, "heading"):
        raise ValueError(f"--derotate is --rotation heading; it contradicts --rotation "
                         f"{args.rotation}")
    return "heading" if args.derotate else args.rotation or "none"


def gyro_spec(args: argparse.Namespace) -> Any:
    """The simulated gyro of ``--rotation gyro``: the default part with ``--gyro-bias`` on
    its yaw axis and ``--gyro-noise``."""
    # lazy: start-up time -- the simulator
    from ttimpact_ros.sim.imu import GyroSpec

    x, y, _ = GyroSpec().bias_rad_s
    return GyroSpec(bias_rad_s=(x, y, math.radians(args.gyro_bias)),
                    noise_density=args.gyro_noise)


def _fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table(report: dict[str, Any]) -> str:
    """The stdout summary: one row per method and world, then the goals."""
    head = (f"{'method':6} {'world':9} {'within25':>8} {'false_al':>8} {'still_clr':>9} "
            f"{'latency':>7} {'det/miss':>8} {'frames':>7} {'in_1_6s':>7}")
    lines = [head, "-" * len(head)]
    for m, block in report["methods"].items():
        rows = [("all", block)] + list(block["worlds"].items())
        for w, b in rows:
            c = b["counts"]
            lines.append(
                f"{m:6} {w:9} {_fmt(b['within_25pct']):>8} {_fmt(b['false_alarm_rate']):>8} "
                f"{_fmt(b['stationary_clear_rate']):>9} "
                f"{_fmt(b['detection_latency_s'], '.2f'):>7} "
                f"{c['detected']:>4}/{c['missed']:<3} {c['frames']:>7} "
                f"{c['frames_truth_1_6']:>7}")
    for m, block in report["methods"].items():
        goals = ", ".join(f"{k} {_fmt(g['value'])} {g['goal']}: "
                          f"{'pass' if g['pass'] else 'FAIL'}" for k, g in block["goals"].items())
        lines.append(f"goals ({m}): {goals}")
    for m, block in report["methods"].items():
        if "within_25pct_ceiling" in block:
            lines.append(f"headroom ({m}): within25 {_fmt(block['within_25pct'])}; the best "
                         f"decreasing curve of the response could reach "
                         f"{_fmt(block['within_25pct_ceiling'])}, one constant per field "
                         f"{_fmt(block['within_25pct_constant'])} (docs/accuracy.md)")
    return "\n".join(lines)


def _fit_dis(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the evaluation stack pulls in the simulator and the grid
    from ttimpact_ros.core.calibration import save_calibrations
    from ttimpact_ros.evaluate.closed_loop.dis_reference import fit_dis_calibration

    if args.jobs < 1:
        raise ValueError(f"--jobs {args.jobs} must be >= 1")
    seeds = csv_list(args.seeds, "seeds") or ["0"]
    t0 = time.perf_counter()
    cals, meta = fit_dis_calibration(args.grid, preset=args.dis_preset, cache_dir=args.cache,
                                     jobs=args.jobs, seed=int(seeds[0]),
                                     progress=progress_enabled(args))
    meta = {"algorithm": "dis", "source": command_line(args), **meta,
            "total_seconds": time.perf_counter() - t0}
    save_calibrations(args.fit_dis_calibration, cals, metadata=meta)
    for name, fit in meta["fits"].items():
        c = cals[name]
        print(f"receptive field {name}: A={c.A:.6g} K={c.K:.6g} B={c.B:.6g} C={c.C:.6g} "
              f"Q={c.Q:.6g} V={c.V:.6g}; weighted chi2 {fit['chi2']:.3g}, rms residual "
              f"{fit['rms_residual']:.3g}")
        for r in fit["table4"]:
            print(f"  TTI {r['tti']:6.3f} s  n {r['n']:3d}  mean flow {r['energy_mean']:.4g} "
                  f"px/frame  estimate {_fmt(r['estimate_mean'])} s")
    print(f"wrote {args.fit_dis_calibration} ({', '.join(cals)}) in "
          f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.fit_dis_calibration:
        return _fit_dis(args)
    # the simulator, the processor and OpenCV load in seconds: only when measuring
    from ttimpact_ros.evaluate.closed_loop.metrics import measure  # lazy: start-up time
    from ttimpact_ros.evaluate.closed_loop.runs import default_runs, frame_rows  # lazy: as above
    from ttimpact_ros.evaluate.jsonio import json_safe  # lazy: as above

    methods = csv_list(args.methods, "methods")
    worlds = csv_list(args.worlds, "worlds")
    seeds = int_list(args.seeds, "seeds", "0,1,2") or []
    if not (args.fps > 0 and math.isfinite(args.fps)):
        raise ValueError(f"--fps {args.fps} must be > 0")
    overrides, algorithm = overrides_from_args(args)
    rotation = rotation_of(args)
    runs = default_runs(quick=args.quick, seeds=seeds, speed_mm_s=args.speed, worlds=worlds)
    if not runs:
        raise ValueError("no runs left (check --worlds: --quick has posts and corridor)")
    total = sum(int(round((r.still_s + r.drive_s + r.end_still_s) * args.fps)) for r in runs)

    def log(msg: str) -> None:
        print(f"ttimpact accuracy: {msg}", file=sys.stderr, flush=True)

    kept: list[Any] | None = [] if args.csv else None
    with progress_bar(args, total=total, unit="frame", desc="accuracy") as bar:
        report = measure(runs, overrides=overrides, algorithm=algorithm, methods=methods,
                         dis_calibration=args.dis_calibration, dis_preset=args.dis_preset,
                         fps=args.fps, progress=bar.update, log=log, keep=kept,
                         derotate=rotation != "none",
                         gyro=gyro_spec(args) if rotation == "gyro" else None)
    report["settings"]["quick"] = bool(args.quick)
    report["command"] = command_line(args)
    print(table(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(json_safe(report), f, indent=1)
            f.write("\n")
        log(f"wrote {args.json}")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            rows = frame_rows(kept or [])
            first = next(rows, None)
            if first is not None:
                w = csv.DictWriter(f, fieldnames=list(first))
                w.writeheader()
                w.writerow(first)
                w.writerows(rows)
        log(f"wrote {args.csv}")
    log(f"{report['frames']} frames in {report['seconds']:.0f} s")
    return 0

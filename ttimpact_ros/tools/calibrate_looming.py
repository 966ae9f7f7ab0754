"""``ttimpact calibrate-looming --out OUT``: fit the frontal looming field's calibration on
head-on drives (docs/results/closed_loop.md).

The closed-loop fit (``ttimpact calibrate --closed-loop``) cannot fit a field at the heading:
its drives never head at anything. This command drives worlds of ``ttimpact avoid`` head-on
(:mod:`ttimpact_ros.evaluate.looming_calibration`: the drives, the fit, the held-out
judgement), fits the ``--fields`` on the drives of ``--fit-seed``, judges them on those of
``--held-seed`` and writes a copy of ``--base`` (default: the shipped
``calibration_algorithm5.yaml``) with the fits merged in.

The shipped ``ahead`` entry of config/calibration_algorithm5.yaml came from::

    ttimpact calibrate-looming --fit-seed 200 --fit-worlds 40 \\
        --held-seed 300 --held-worlds 20 --out /tmp/cal_front.yaml

(34 426 fitted driving frames; the field's width, 16 columns, was chosen on ``ttimpact avoid
--seed 100`` worlds; ``ttimpact avoid`` reports seed 0); the one of
config/calibration_algorithm5_tau02.yaml from the same with ``--field-tau-s 0.2
--noise-margin 1.75 --base <its closed-loop ring fit>``.

``--method dis`` fits the conventional baseline's looming field the same way: DIS optical flow
in the same windows of the same frames, computed as ``--base`` (a DIS ring fit of ``ttimpact
calibrate --closed-loop --method dis``) records in its ``metadata.dis_flow``. The shipped
config/calibration_dis_ring.yaml's ``ahead`` came from
``ttimpact calibrate-looming --method dis --base <its DIS ring fit> --out OUT`` with the other
defaults above.
"""
from __future__ import annotations

import argparse
import sys

from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.processing.processor_schema import read_parameter_file
from ttimpact_ros.tools.arguments import add_progress_argument, progress_enabled

COMMAND = "calibrate-looming"
HELP = ("fit the frontal looming field's calibration on head-on drives, judged on held-out "
        "worlds, merged into a copy of the base calibration")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fields", nargs="+", default=["looming/ahead:0:0:16:8"])
    parser.add_argument("--fit-seed", type=int, default=200)
    parser.add_argument("--fit-worlds", type=int, default=40)
    parser.add_argument("--held-seed", type=int, default=300)
    parser.add_argument("--held-worlds", type=int, default=20)
    parser.add_argument("--noise-margin", type=float, default=1.5,
                        help="the calibrated range ends where the curve falls to this many "
                             "times the still 99th percentile (with --field-tau-s 0.2, 1.5 "
                             "left the still-camera test's darkest, noisiest scene at 98.7 %% "
                             "CLEAR: 1.75)")
    parser.add_argument("--field-tau-s", type=float, default=0.0,
                        help="the processor's field_tau_s the energies are integrated with")
    parser.add_argument("--params", metavar="YAML", default=None,
                        help="processor parameter file (flat or ROS) the energies are computed "
                             "with, as `ttimpact calibrate --params` (default: the processor's "
                             "defaults)")
    parser.add_argument("--base", default=None,
                        help="calibration to add the fits to (default: the shipped one)")
    parser.add_argument("--out", required=True, help="--base plus these fits")
    parser.add_argument("--method", choices=("tti", "dis"), default="tti",
                        help="fit the processor's motion energy (default) or DIS flow as "
                             "--base (a DIS ring fit) records it")
    add_progress_argument(parser)


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time -- the drives pull in the simulator, the processor and OpenCV
    from ttimpact_ros.core.calibration import save_calibrations
    from ttimpact_ros.evaluate import looming_calibration as lc

    params = read_parameter_file(args.params) if args.params else {}
    params.pop("receptive_fields", None)      # the ring plus --fields, as always
    if args.method == "dis" and not args.base:
        raise ValueError("--method dis needs --base: a DIS ring fit (`ttimpact calibrate "
                         "--closed-loop --method dis`), whose DIS settings are fitted here")
    base = args.base or str(find_config("calibration_algorithm5.yaml"))
    ship, base_meta, dis_flow, pipeline = lc.base_calibration(base, params, args.field_tau_s,
                                                              args.method)

    def log(line: str) -> None:
        print(line, flush=True)

    def drive_log(line: str) -> None:     # one line per world: progress
        if progress_enabled(args):
            print(line, file=sys.stderr, flush=True)

    names, fit_runs = lc.drives(args.fit_seed, args.fit_worlds, args.fields, args.field_tau_s,
                                params, dis_flow, log=drive_log)
    _, held = lc.drives(args.held_seed, args.held_worlds, args.fields, args.field_tau_s,
                        params, dis_flow, log=drive_log)
    cals, meta, judged = lc.fit_looming(names, fit_runs, held, args.noise_margin, args.method,
                                        log)
    ship.update(cals)
    save_calibrations(args.out, ship, metadata=lc.looming_metadata(
        base_meta, meta, names, args.fields, cals, judged,
        fit={"seed": args.fit_seed, "worlds": args.fit_worlds},
        held={"seed": args.held_seed, "worlds": args.held_worlds},
        field_tau_s=args.field_tau_s, noise_margin=args.noise_margin, pipeline=pipeline))
    print("wrote", args.out)
    return 0

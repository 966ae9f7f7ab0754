"""``ttimpact process-bag IN OUT``: run the processor node's pipeline offline.

IN is any frame source ``ttimpact info`` reads (a bag's image topic, a ``.ttrec`` recording,
a raw dump, a video, ``sim:...``). Every frame goes through exactly the per-frame logic of
``processor_node`` (:class:`ttimpact_ros.processing.offline.OfflineProcessor`: same parameters,
input conversion, restart rules, calibration and estimate rules; a test compares it with the
real node), and OUT -- a new rosbag2 bag, ``NAME.mcap`` / ``NAME.db3`` or a directory with
``--storage`` -- receives ``/tti/estimate`` (``ttimpact_msgs/msg/TimeToImpactArray``) and
``/tti/lptc`` (32FC1 LPTC maps) stamped with the input frames' stamps. ``--csv FILE`` also
writes one row per frame and receptive field.

The processor is configured like the node: ``--params-file`` (a ROS parameter file such as
``config/algorithm4.yaml``, or a flat YAML of parameter names), ``-p NAME:=VALUE`` overrides,
``--algorithm``, ``--calibration``. The output is assembled in a hidden directory beside OUT
and renamed into place only when complete, so an interrupted run never leaves a bag that
looks finished; OUT must not exist (``--overwrite`` replaces it once the new one is done).

A damaged input (a recording cut short, a truncated last chunk, a corrupt message) is processed
as far as it is readable: what was lost or skipped is printed on stderr, one line each
(the first :data:`MAX_REPORTS`), and the exit code is 0. Only when no frame at all can be read
does it fail (exit code 2, nothing written).

Rotation compensation as the node does it (``-p rotation_source:=odom``): the yaw rates of the
bag's own ``nav_msgs/Odometry`` on ``odom_topic`` (default ``/odom``) are integrated, each
frame compensated with the samples stamped up to it (:mod:`ttimpact_ros.processing.offline`);
the summary says how many frames the odometry did not cover. An input without that topic is
an error (exit code 2), not an uncompensated run.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from ttimpact_ros.io.bag import BagError, one_line, read_yaw_rates
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID
from ttimpact_ros.processing.offline import OfflineProcessor, process_source
from ttimpact_ros.tools.arguments import (add_processor_arguments, add_progress_argument,
                                          add_source_arguments, open_source_cli,
                                          overrides_from_args, progress_bar,
                                          warn_untrusted_calibration)
from ttimpact_ros.tools.cli import CliError

COMMAND = "process-bag"
#: Skip reports printed one per line (the rest are counted).
MAX_REPORTS = 20
HELP = "process a bag / recording / video offline into /tti/estimate and /tti/lptc (bag, CSV)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("src", metavar="IN", help="input (as for `ttimpact info`)")
    parser.add_argument("out", metavar="OUT",
                        help="output bag: NAME.mcap, NAME.db3, or a directory (--storage)")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"),
                        help="bag storage (default: from OUT's extension, else sqlite3)")
    parser.add_argument("--csv", metavar="FILE", help="also write the estimates as CSV")
    add_processor_arguments(parser)
    parser.add_argument("--frame-id", default=DEFAULT_FRAME_ID,
                        help=f"header.frame_id of the outputs (default {DEFAULT_FRAME_ID})")
    parser.add_argument("--no-lptc", action="store_true", help="do not write /tti/lptc")
    parser.add_argument("--max-frames", type=int, help="stop after this many input frames")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace OUT (and the CSV) once the new output is complete")
    add_progress_argument(parser)
    add_source_arguments(parser)


def processor_from_args(args: argparse.Namespace) -> Any:
    values, algorithm = overrides_from_args(args)
    return OfflineProcessor(values, algorithm=algorithm)


def run(args: argparse.Namespace) -> int:
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f"--max-frames {args.max_frames} must be >= 1")
    proc = processor_from_args(args)
    warn_untrusted_calibration("process-bag", proc.calibration)
    src = open_source_cli(args)
    with src:
        for w in src.info.warnings:
            print(f"ttimpact process-bag: warning: {w}", file=sys.stderr)
        odometry = _odometry(proc, src)
        total = src.info.frames
        if args.max_frames is not None:
            total = min(total, args.max_frames) if total is not None else args.max_frames
        with progress_bar(args, total=total, unit="frame", desc="process-bag") as bar:
            try:
                summary = process_source(src, args.out, processor=proc, storage=args.storage,
                                         csv_path=args.csv, lptc=not args.no_lptc,
                                         frame_id=args.frame_id, max_frames=args.max_frames,
                                         progress=bar.update, overwrite=args.overwrite)
            except (ValueError, OSError) as exc:
                raise CliError(f"{one_line(exc)} (nothing written to {args.out})") from exc
    msg = (f"processed {summary.processed} of {summary.frames_in} frames (algorithm "
           f"{proc.algorithm}) into {summary.path} [{summary.storage}]")
    if summary.rejected:
        msg += "; rejected: " + ", ".join(f"{k} {v}" for k, v in sorted(summary.rejected.items()))
    if summary.handled:
        msg += "; restarts: " + ", ".join(f"{k} {v}" for k, v in sorted(summary.handled.items()))
    reports = summary.source_reports
    for line in reports[:MAX_REPORTS]:
        print(f"ttimpact process-bag: skipped: {line}", file=sys.stderr)
    if len(reports) > MAX_REPORTS:
        print(f"ttimpact process-bag: skipped: ... and {len(reports) - MAX_REPORTS} more",
              file=sys.stderr)
    if summary.skipped_by_source:
        msg += (f"; the source skipped or lost data: {summary.skipped_by_source} report(s) "
                "listed above")
    if summary.csv:
        msg += f"; CSV {summary.csv}"
    if odometry:
        msg += (f"; rotation compensation: {odometry} odometry samples on "
                f"{proc.values['odom_topic']}, {summary.uncompensated} of {summary.processed} "
                "frames uncompensated")
    print(msg, file=sys.stderr)
    return 0


def _odometry(proc: OfflineProcessor, src: Any) -> int:
    """Rotation compensation: hand the input bag's odometry (``odom_topic``) to the processor;
    the number of samples (0: not compensating). A source without odometry is an error: a run
    asked to compensate never silently does not."""
    if proc.yaw is None:
        return 0
    if src.info.kind != "bag":
        raise CliError(f"rotation compensation needs odometry ({proc.values['odom_topic']}) beside "
                       f"the images: only a bag carries it, the input is a {src.info.kind} source")
    try:
        stamps, rates, reports = read_yaw_rates(src.path, str(proc.values["odom_topic"]))
    except (BagError, OSError) as exc:
        raise CliError(f"rotation compensation: {one_line(exc)}") from exc
    for line in reports[:MAX_REPORTS]:
        print(f"ttimpact process-bag: skipped: {line}", file=sys.stderr)
    proc.set_odometry(stamps, rates)
    return len(stamps) - proc.odometry_rejected

"""``ttimpact convert SRC DST``: convert between frame formats.

SRC is anything ``ttimpact info`` reads (recording, raw dump, bag topic, video, ``sim:...``).
DST's kind follows its extension: ``.ttrec`` a ttimpact recording, ``.raw``/``.bin`` a
headerless raw dump (little-endian; timestamps are lost), anything else a rosbag2 bag
directory (``NAME.mcap`` / ``NAME.db3``: directory ``NAME`` in MCAP / sqlite3 storage;
otherwise ``--storage``). Pixels are copied unchanged (same encoding); stamps are kept. A
progress bar shows on a terminal. DST must not exist; a failed conversion removes it.
"""
from __future__ import annotations

import argparse
import sys

from ttimpact_ros.io.bag import one_line
from ttimpact_ros.io.sinks import DEFAULT_IMAGE_TOPIC, FrameSink
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID
from ttimpact_ros.tools.arguments import (add_progress_argument, add_source_arguments,
                                          open_source_cli, progress_bar)
from ttimpact_ros.tools.cli import CliError

COMMAND = "convert"
HELP = "convert between recordings, raw dumps, bags (sqlite3/MCAP) and video input"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("src", help="input (as for `ttimpact info`)")
    parser.add_argument("dst", help="output: X.ttrec, X.raw, or a bag (X, X.mcap, X.db3)")
    parser.add_argument("--to", choices=("binary", "raw", "bag"), dest="to_kind",
                        help="output kind (default: from DST's extension)")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"),
                        help="bag storage (default: from DST's extension, else sqlite3)")
    parser.add_argument("--out-topic", default=DEFAULT_IMAGE_TOPIC,
                        help=f"bag output: image topic (default {DEFAULT_IMAGE_TOPIC})")
    parser.add_argument("--frame-id", default=DEFAULT_FRAME_ID,
                        help=f"bag output: header.frame_id (default {DEFAULT_FRAME_ID})")
    parser.add_argument("--max-frames", type=int, help="stop after this many frames")
    add_progress_argument(parser)
    add_source_arguments(parser)


def run(args: argparse.Namespace) -> int:
    src = open_source_cli(args)
    with src:
        info = src.info
        for w in info.warnings:
            print(f"ttimpact convert: warning: {w}", file=sys.stderr)
        try:
            sink = FrameSink(args.dst, kind=args.to_kind, width=info.width,
                             height=info.height, encoding=info.encoding,
                             bit_depth=info.bit_depth, fps=info.fps, topic=args.out_topic,
                             storage=args.storage, frame_id=args.frame_id)
        except (ValueError, OSError) as exc:
            raise CliError(one_line(exc)) from exc
        total = info.frames
        if args.max_frames is not None:
            total = min(total, args.max_frames) if total is not None else args.max_frames
        bar = progress_bar(args, total=total, unit="frame", desc="convert")
        try:
            for t, frame in src:
                if args.max_frames is not None and sink.frames >= args.max_frames:
                    break
                sink.write(t, frame)
                bar.update(1)
            sink.close()
        except KeyboardInterrupt:
            bar.close()
            sink.discard()
            raise
        except Exception as exc:
            bar.close()
            sink.discard()
            raise CliError(f"conversion failed after {sink.frames} frames, {args.dst} "
                           f"removed: {type(exc).__name__}: {one_line(exc)}") from exc
        bar.close()
    skipped = src.skipped
    msg = f"wrote {sink.frames} frames ({info.width} x {info.height} {info.encoding}) to " \
          f"{sink.path} [{sink.kind}]"
    if skipped:
        msg += f"; {len(skipped)} skipped, first: {skipped[0]}"
    print(msg, file=sys.stderr)
    if sink.kind == "raw":
        dtype = {"mono8": "uint8", "mono16": "uint16", "32FC1": "float32"}[info.encoding]
        print(f"read it back with: --kind raw --width {info.width} --height {info.height} "
              f"--dtype {dtype} --fps {info.fps or 100.0:g}", file=sys.stderr)
    return 0

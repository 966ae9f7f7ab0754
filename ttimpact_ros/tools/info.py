"""``ttimpact info PATH [--json]``: what a frame source holds.

Prints ``kind``, ``width``, ``height``, ``frames``, ``duration_s``, ``fps``, ``encoding``,
``bit_depth`` and ``warnings``; for a bag also ``topic`` (the image topic counted in
``frames``; ``--topic`` chooses one when there are several) and ``topics`` (every topic's
type and message count). Unreadable input exits with status 2 and a one-line reason.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ttimpact_ros.io.sources import KINDS, FrameSource, open_source
from ttimpact_ros.tools.cli import CliError

COMMAND = "info"
HELP = "describe a recording, raw dump, bag or video (--json for machine-readable output)"

# -- options shared with `ttimpact convert` ---------------------------------------------------


def add_source_arguments(parser: argparse.ArgumentParser, *, topic_help: str | None = None
                         ) -> None:
    g = parser.add_argument_group("input options")
    g.add_argument("--kind", choices=KINDS,
                   help="input kind (default: from the file's magic or extension)")
    g.add_argument("--topic", help=topic_help or "image topic of a bag (needed when the bag "
                   "has several)")
    g.add_argument("--width", type=int, help="raw dumps: frame width (px)")
    g.add_argument("--height", type=int, help="raw dumps: frame height (px)")
    g.add_argument("--dtype", help="raw dumps: uint16 (little-endian, default), uint16be, "
                   "uint8, float32, float32be")
    g.add_argument("--fps", type=float, help="raw dumps and video: frame rate (Hz)")
    g.add_argument("--bit-depth", type=int, dest="bit_depth",
                   help="significant bits of 16-bit data without a header (default 12)")
    g.add_argument("--offset", type=int, help="raw dumps: bytes to skip at the start")


def source_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options for :func:`ttimpact_ros.io.open_source` (None = not given)."""
    return {k: getattr(args, k, None) for k in
            ("topic", "width", "height", "dtype", "fps", "bit_depth", "offset")}


def one_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


def open_source_cli(args: argparse.Namespace, path: str | None = None) -> FrameSource:
    """``open_source`` for a tool's source arguments, every failure as a one-line
    :class:`~ttimpact_ros.tools.cli.CliError` (a reader bug or exotic corruption too: still one
    line, no traceback)."""
    path = args.src if path is None else path
    try:
        return open_source(path, kind=args.kind, **source_options(args))
    except (ValueError, OSError, KeyError) as exc:
        raise CliError(one_line(exc)) from exc
    except Exception as exc:
        raise CliError(f"{path}: cannot read ({type(exc).__name__}: {one_line(exc)})") from exc

# -- the subcommand ---------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="recording, raw dump, bag (directory/.db3/.mcap), video, "
                        "or KIND:PATH")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_source_arguments(parser, topic_help="bag: the image topic to count (needed when the "
                         "bag has several)")


def describe(path: str, kind: str | None = None, **opts: Any) -> dict[str, Any]:
    """The ``info`` dict of a source (what ``--json`` prints)."""
    with open_source(path, kind=kind, **opts) as src:
        return src.info.to_dict()


def run(args: argparse.Namespace) -> int:
    with open_source_cli(args, args.path) as src:
        info = src.info.to_dict()
    for w in info.get("warnings", []):
        print(f"ttimpact info: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(info))
        return 0
    for key, value in info.items():
        if key == "topics" and value:
            print("topics:")
            for name, d in value.items():
                print(f"  {name}: {d['type']} ({d['count']} messages)")
        elif key != "warnings":
            print(f"{key}: {value}")
    return 0

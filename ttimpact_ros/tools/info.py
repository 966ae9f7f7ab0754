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

from ttimpact_ros.io.sources import open_source
from ttimpact_ros.tools.arguments import add_source_arguments, open_source_cli

COMMAND = "info"
HELP = "describe a recording, raw dump, bag or video (--json for machine-readable output)"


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

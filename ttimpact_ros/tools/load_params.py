"""``ttimpact load-params FILE``: load a parameter file (e.g. ``ttimpact tune``'s
``algorithm<N>_tuned.yaml``) into a running processor node, atomically and validated."""
from __future__ import annotations

import argparse

from ttimpact_ros.processing.processor_schema import read_parameter_file

COMMAND = "load-params"
HELP = "set a parameter YAML on a running processor node (validated, atomic, live)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="ROS 2 parameter file (node: ros__parameters: ...)")
    parser.add_argument("--node", default="processor_node",
                        help="name of the running node (default processor_node)")
    parser.add_argument("--key", default="processor_node",
                        help="node section of the file (default processor_node; '/**' applies too)")
    parser.add_argument("--timeout", type=float, default=10.0, help="seconds to wait")


def run(args: argparse.Namespace) -> int:
    # lazy: start-up time (rclpy)
    from ttimpact_ros.nodes.param_load import live_changes, set_parameters_atomically

    changes, skipped = live_changes(read_parameter_file(args.file, args.key))
    if skipped:
        print(f"skipped read-only (set at start-up with --params-file): {', '.join(skipped)}")
    try:
        ok, reason = set_parameters_atomically(args.node, changes, timeout_s=args.timeout)
    except TimeoutError as exc:
        raise OSError(str(exc)) from None
    if not ok:
        raise ValueError(f"{args.node} rejected the parameters: {reason}")
    print(f"{args.node}: {len(changes)} parameters set")
    return 0

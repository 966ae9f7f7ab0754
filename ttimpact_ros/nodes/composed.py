"""``ttimpact_composed``: the camera (or replay) node and the processor in one process, on one
executor, frames handed from the source to the processor directly.

For full-resolution cameras: a 4.7 MB 1936 x 1216 mono16 frame costs tens of milliseconds to
cross a process boundary in Python on two cores, and nothing but a copy is gained by it. The
nodes are the same classes as the standalone ``camera_node`` / ``replay_node`` /
``processor_node`` with the same names, topics and parameters (``--params-file`` keys
``camera_node:``, ``replay_node:``, ``processor_node:``; ``-p`` applies to every node, and
their parameter names do not collide).

Usage::

    ttimpact_composed [--replay] [--ros-args ...]

``--replay`` composes ``replay_node`` (parameter ``source``) instead of ``camera_node``.
"""
from __future__ import annotations

import argparse
import gc
import sys
from typing import Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.utilities import remove_ros_args

from .camera_node import CameraNode
from .processor_node import ProcessorNode
from .replay_node import ReplayNode


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="ttimpact_composed", description=__doc__.split("\n")[0])
    p.add_argument("--replay", action="store_true",
                   help="compose replay_node (parameter 'source') instead of camera_node")
    return p.parse_args(list(remove_ros_args(list(argv))[1:]))


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    opts = parse_args(argv)
    rclpy.init(args=argv)
    nodes = []
    executor = SingleThreadedExecutor()
    try:
        # Frames go from the source to the processor directly (no serialisation, no copy:
        # ProcessorNode.submit, processed on the shared executor); camera/image_raw is still
        # published when something else subscribes to it.
        processor = ProcessorNode(subscribe=False)
        nodes.append(processor)
        if opts.replay:
            nodes.append(ReplayNode(sink=processor.submit))
        else:
            nodes.append(CameraNode(sink=processor.submit))
        for n in nodes:
            executor.add_node(n)
        gc.freeze()  # start-up objects out of the collector's way: no long gen-2 pauses
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, OSError, ParameterException) as exc:
        print(f"ttimpact_composed: {exc}", file=sys.stderr)
        return 2
    finally:
        executor.shutdown()
        for n in reversed(nodes):
            n.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``ttimpact_composed``: the camera (or replay) node and the processor -- or the unwrap node --
in one process, on one executor, frames handed from the source to the next node directly.

For full-resolution cameras: a 4.7 MB 1936 x 1216 mono16 frame costs tens of milliseconds to
cross a process boundary in Python on two cores, and nothing but a copy is gained by it. The
nodes are the same classes as the standalone ``camera_node`` / ``replay_node`` /
``processor_node`` with the same names, topics and parameters (``--params-file`` keys
``camera_node:``, ``replay_node:``, ``processor_node:``; ``-p`` applies to every node, and
their parameter names do not collide).

Usage::

    ttimpact_composed [--replay] [--unwrap] [--ros-args ...]

``--replay`` composes ``replay_node`` (parameter ``source``) instead of ``camera_node``.

``--unwrap`` composes ``unwrap_node`` instead of the processor: the camera's process publishes
the 36 x 180 working image on ``camera/image_panorama`` (and ``camera/image_raw`` whenever
something subscribes to it, e.g. a recorder), and ``processor_node`` runs in a process of its
own on the panorama (``-r camera/image_raw:=camera/image_panorama``) -- the usual ROS layout,
at the composed process's frame rate and latency (docs/reliability_fullres.md). With
``--replay``, ``wait_for_subscriber`` then waits for a subscriber of the panorama. The camera's
``bits`` and the unwrap node's ``mono16_bits`` must agree (a warning says when they do not).
"""
from __future__ import annotations

import argparse
import gc
import sys
import threading
from typing import Any, Callable, Iterator, Sequence

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.utilities import remove_ros_args

from .camera_node import CameraNode
from .processor_node import ProcessorNode
from .replay_node import ReplayNode, open_frames
from .unwrap_node import UnwrapNode


class GatedFrames:
    """The replay's frames for ``--replay --unwrap``: the first one only once the panorama
    has a subscriber (the replay's own ``wait_for_subscriber`` looks at ``camera/image_raw``,
    which an in-process sink bypasses). Waiting before the first frame is read, not in the
    sink, keeps the replay's schedule: it starts with the first frame, so no backlog is sent
    in a burst once the subscriber appears.

    Passed to :class:`ReplayNode` as ``frames``; :meth:`bind` then opens the replay's
    ``source`` (a bad one fails at start-up, as without the gate)."""

    def __init__(self, unwrap: UnwrapNode) -> None:
        self._unwrap = unwrap
        self._ready = threading.Event()
        self._frames: Callable[[], Iterator[tuple[float, Any]]] | None = None
        self._wait = True

    def bind(self, replay: ReplayNode) -> None:
        try:
            self._frames = open_frames(replay.params["source"], replay.params["bag_topic"])
            self._wait = bool(replay.params["wait_for_subscriber"])
        finally:
            self._ready.set()  # a failed open: the replay's thread ends instead of waiting

    def __call__(self) -> Iterator[tuple[float, Any]]:
        while not self._ready.wait(0.1):
            if not self._unwrap.context.ok():
                return
        if self._frames is None:
            return
        if self._wait:
            if not self._unwrap.wait_for_subscriber():
                return
            self._wait = False  # later passes of a looping replay go on at once
        yield from self._frames()


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="ttimpact_composed", description=__doc__.split("\n")[0])
    p.add_argument("--replay", action="store_true",
                   help="compose replay_node (parameter 'source') instead of camera_node")
    p.add_argument("--unwrap", action="store_true",
                   help="compose unwrap_node instead of processor_node: publish the 36 x 180 "
                        "panorama on camera/image_panorama for a processor in another process")
    return p.parse_args(list(remove_ros_args(list(argv))[1:]))


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    opts = parse_args(argv)
    rclpy.init(args=argv)
    nodes = []
    executor = SingleThreadedExecutor()
    try:
        if opts.unwrap:
            # The expensive hop (4.7 MB frames) stays in this process; the 26 KB panorama
            # crosses to the processor (docs/reliability_fullres.md).
            target: UnwrapNode | ProcessorNode = UnwrapNode(subscribe=False)
        else:
            # Frames go from the source to the processor directly (no serialisation, no copy:
            # ProcessorNode.submit, processed on the shared executor); camera/image_raw is
            # still published when something else subscribes to it.
            target = ProcessorNode(subscribe=False)
        nodes.append(target)
        if opts.replay:
            gate = GatedFrames(target) if isinstance(target, UnwrapNode) else None
            replay = ReplayNode(sink=target.submit, frames=gate)
            nodes.append(replay)
            if gate is not None:
                gate.bind(replay)
        else:
            camera = CameraNode(sink=target.submit)  # a live camera never waits
            nodes.append(camera)
            if isinstance(target, UnwrapNode) and \
                    camera.params["bits"] != target.params["mono16_bits"]:
                target.get_logger().warning(
                    f"camera bits {camera.params['bits']} != unwrap mono16_bits "
                    f"{target.params['mono16_bits']}: the panorama's intensities are scaled "
                    "wrongly; set both (-p bits:=N -p mono16_bits:=N)")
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
        for n in nodes:
            if isinstance(n, UnwrapNode):
                n.cancel_wait()  # a replay thread waiting for a subscriber must stop first
        executor.shutdown()
        for n in reversed(nodes):
            n.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

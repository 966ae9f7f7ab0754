"""``replay_node``: frames from any frame source -> ``camera/image_raw``.

Sources are whatever :func:`ttimpact_ros.io.sources.open_source` opens (binary ``.ttrec``
recordings, bags, video), yielding ``(timestamp_s, frame)``. Frames are published as mono8
(uint8), mono16 (uint16) or 32FC1 (float) images, reliable QoS (REP-2003: a driver), with the
recorded timestamps (or the wall clock, ``restamp``) and the ``frame_id`` parameter.

Pacing (``pace``):

- ``rate``: the recorded intervals divided by ``rate_factor`` (a late frame is sent at once;
  more than 1 s behind, the schedule restarts rather than bursting);
- ``max``: as fast as possible (DDS drops what the subscriber's queue cannot hold);
- ``lockstep``: the next frame goes out when the processor's estimate for the previous one has
  arrived on ``lockstep_topic`` (as fast as the subscriber takes them; lossless with reliable
  QoS), or after ``lockstep_timeout_s``.

``max_frames`` stops after that many frames. ``loop`` starts again at the end, shifting the
timestamps so time keeps increasing (a ``use_sim_time`` graph never sees its clock jump
back; ``ros2 bag play --loop`` does send the clock back, which the processor handles as a
time reset -- starting the replay again shows it, ``test_nodes_faults``). ``publish_clock``
publishes ``/clock`` (``rosgraph_msgs/Clock``) with each frame's time. At the end of the
source the node logs it and publishes the number of frames on ``replay/end_of_file``
(``std_msgs/UInt64``, transient-local), then idles, or exits with code 0 when
``shutdown_on_end`` is set.
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable, Iterator, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import Header, UInt64

from ttimpact_msgs.msg import TimeToImpactArray
from ttimpact_ros.core.schema import typed_settings
from ttimpact_ros.io.image_codec import array_to_image_fields
from ttimpact_ros.io.sources import open_source
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID

from . import qos
from .node_params import REPLAY_PARAMS, ReplaySettings
from .param_bridge import ParamBridge
from .spin import run_node

EOF_TOPIC = "replay/end_of_file"


def open_frames(path: str, bag_topic: str = "") -> Callable[[], Iterator[tuple[float, Any]]]:
    """A factory of fresh ``(timestamp_s, frame)`` iterators over ``path`` (for looping);
    the source is opened once now, so a bad path fails at start-up."""
    if not path:
        raise ValueError("parameter 'source' is empty: give a recording, bag or video")
    kwargs = {"topic": bag_topic} if bag_topic else {}
    first: list[Any] = [open_source(path, **kwargs)]

    def gen() -> Iterator[tuple[float, Any]]:
        src = first.pop() if first else open_source(path, **kwargs)
        try:
            yield from src
        finally:
            src.close()
    return gen


def encoding_of(frame: np.ndarray) -> tuple[np.ndarray, str]:
    if frame.dtype == np.uint16:
        return frame, "mono16"
    if frame.dtype == np.uint8:
        return frame, "mono8"
    if frame.dtype.kind == "f":
        return frame.astype(np.float32, copy=False), "32FC1"
    raise ValueError(f"cannot publish frames of dtype {frame.dtype} (uint8, uint16 or float)")


def fill_image(msg: Image, frame: np.ndarray) -> Image:
    frame, enc = encoding_of(np.asarray(frame))
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    for key, value in array_to_image_fields(frame, enc, data_type="array").items():
        setattr(msg, key, value)
    return msg


def publish_image(pub: Any, sink: Any, header: Any, frame: np.ndarray, *,
                  copy: bool = False) -> None:
    """Publish ``frame`` on ``pub``; with an in-process ``sink`` (the composed processor) hand
    the array to it directly and build the message only for other subscribers."""
    if sink is not None:
        arr, enc = encoding_of(np.array(frame, copy=True) if copy else np.asarray(frame))
        sink(header, arr, enc)
        if pub.get_subscription_count() == 0:
            return
    msg = Image()
    fill_image(msg, frame)
    msg.header = header
    pub.publish(msg)


def to_stamp(t: float) -> Any:
    ns = int(round(t * 1e9))
    ns = max(ns, 0)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class ReplayNode(Node):
    """Replays a frame source on ``camera/image_raw`` from a worker thread."""

    def __init__(self, node_name: str = "replay_node", *,
                 frames: Callable[[], Iterator[tuple[float, Any]]] | None = None,
                 sink: Callable[[Any, np.ndarray, str], None] | None = None,
                 **kwargs: Any) -> None:
        """``frames``: a factory of ``(t, frame)`` iterators instead of ``source``; ``sink``:
        an in-process consumer (``ProcessorNode.submit``) that gets every frame directly."""
        super().__init__(node_name, **kwargs)
        self._sink = sink
        self.params = ParamBridge(self, REPLAY_PARAMS)
        #: the parameters in force (a new snapshot after each live change)
        self.settings = typed_settings(ReplaySettings, self.params.values)
        v = self.settings
        self._frames = frames if frames is not None else open_frames(v.source, v.bag_topic)
        self._pub = self.create_publisher(Image, qos.IMAGE_TOPIC, qos.reliable_qos(10),
                                          qos_overriding_options=qos.overridable())
        self._pub_clock = (self.create_publisher(Clock, "/clock", qos.reliable_qos(10),
                                                 qos_overriding_options=qos.overridable())
                           if v.publish_clock else None)
        self._pub_eof = self.create_publisher(UInt64, EOF_TOPIC, qos.latched_qos())
        self._ack = threading.Condition()
        self._acked_stamp: tuple[int, int] | None = None
        # always subscribed: ``pace`` may change to lockstep live
        self.create_subscription(TimeToImpactArray, v.lockstep_topic, self._on_ack,
                                 qos.reliable_qos(10))
        self.published = 0
        self.ack_timeouts = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    def _on_ack(self, msg: Any) -> None:
        with self._ack:
            self._acked_stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._ack.notify_all()

    def _wait_ack(self, stamp: Any, timeout: float) -> bool:
        key = (stamp.sec, stamp.nanosec)
        deadline = time.monotonic() + timeout
        with self._ack:
            while self._acked_stamp is None or self._acked_stamp < key:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return False
                self._ack.wait(min(left, 0.05))
        return True

    def _limit_reached(self) -> bool:
        limit = self.settings.max_frames
        return bool(limit) and self.published >= limit

    def _lockstep(self, stamp: Any) -> None:
        s = self.settings
        if not self._wait_ack(stamp, s.lockstep_timeout_s):
            self.ack_timeouts += 1
            self.get_logger().warning(
                f"lockstep: no estimate on '{s.lockstep_topic}' for the frame "
                f"stamped {stamp.sec}.{stamp.nanosec:09d} within "
                f"{s.lockstep_timeout_s:g} s ({self.ack_timeouts} so far); "
                "sending the next frame", throttle_duration_sec=5.0)

    def _sleep_until(self, deadline: float) -> None:
        while not self._stop.is_set():
            left = deadline - time.perf_counter()
            if left <= 0:
                return
            time.sleep(min(left, 0.05))  # no busy-wait: the cores are shared

    def _run(self) -> None:
        log = self.get_logger()
        v = self.settings          # the read-only parameters: a later snapshot keeps them
        try:
            self._sleep_until(time.perf_counter() + v.start_delay_s)
            if v.wait_for_subscriber and self._sink is None:
                while not self._stop.is_set() and self._pub.get_subscription_count() == 0:
                    time.sleep(0.02)
            offset = 0.0
            loops = 0
            while not self._stop.is_set() and not self._limit_reached():
                n, t_first, t_last, period = self._play_once(offset)
                if n == 0:
                    log.error(f"source '{v.source}' holds no frames")
                    break
                loops += 1
                if not self.settings.loop:
                    break
                offset += (t_last - t_first) + period
            if not self._stop.is_set():
                log.info(f"end of file: '{v.source}' ({self.published} frames published, "
                         f"{loops} pass{'es' if loops != 1 else ''})")
                self._pub_eof.publish(UInt64(data=self.published))
        except Exception as exc:  # noqa: BLE001 - report, do not hang silently
            log.error(f"replay failed: {exc!r}")
        finally:
            self.finished.set()
            if v.shutdown_on_end and not self._stop.is_set():
                time.sleep(0.5)  # let reliable delivery finish
                try:
                    self.context.try_shutdown()
                except Exception:  # noqa: BLE001
                    pass

    def _play_once(self, offset: float) -> tuple[int, float, float, float]:
        n = 0
        t_first = t_last = 0.0
        period = 0.01
        wall0 = rec0 = None
        last_stamp = None
        for t, frame in self._frames():
            if self._stop.is_set() or self._limit_reached():
                break
            if self.params.has_pending:
                self.params.take_pending()
                self.settings = typed_settings(ReplaySettings, self.params.values)
            p = self.settings
            t = float(t)
            if n == 0:
                t_first = t
            elif t > t_last:
                period = t - t_last
            t_last = t
            pace = p.pace
            if pace == "rate":
                now = time.perf_counter()
                if wall0 is None or (rec0 is not None and
                                     now - (wall0 + (t - rec0) / p.rate_factor) > 1.0):
                    wall0, rec0 = now, t
                self._sleep_until(wall0 + (t - rec0) / p.rate_factor)
            elif pace == "lockstep" and last_stamp is not None:
                self._lockstep(last_stamp)
            header = Header(frame_id=p.frame_id or DEFAULT_FRAME_ID,
                            stamp=to_stamp(time.time()) if p.restamp
                            else to_stamp(t + offset))
            if self._pub_clock is not None:
                self._pub_clock.publish(Clock(clock=to_stamp(t + offset)))
            publish_image(self._pub, self._sink, header, frame, copy=True)
            last_stamp = header.stamp
            n += 1
            self.published += 1
        if self.settings.pace == "lockstep" and last_stamp is not None:
            self._lockstep(last_stamp)
        return n, t_first, t_last, period

    def destroy_node(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ReplayNode, "replay_node", args)


if __name__ == "__main__":
    sys.exit(main())

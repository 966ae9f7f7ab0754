"""``unwrap_node``: full-resolution annular ``camera/image_raw`` -> the 36 x 180 working image
on ``camera/image_panorama`` (image_proc style: one input, one conversion, one output).

Why a node of its own: a 1936 x 1216 mono16 frame (4.7 MB) costs tens of milliseconds to cross
a process boundary in Python on two cores, and the processor then processed only about half of
a 100 Hz stream; the 36 x 180 32FC1 working image (26 KB) crosses in about a millisecond.
So the unwrap belongs in the camera's process, where the frame already is:

    ttimpact_composed --unwrap [--replay] --ros-args ...          # camera (or replay) + unwrap
    processor_node --ros-args -r camera/image_raw:=camera/image_panorama

In the composed process the source hands each frame to :meth:`UnwrapNode.submit` (no
serialisation, no copy) and ``camera/image_raw`` is still published whenever something
subscribes to it (a recorder). Run on its own (``unwrap_node``) the node subscribes to
``camera/image_raw`` -- for a driver from another package -- and the full-resolution hop is
then paid between the driver and this node.

Output: 32FC1 in [0, 1], 36 x 180, the input header (stamp = acquisition, ``frame_id``)
copied, reliable keep-last 10 (REP-2003, a driver-side publisher). 32FC1 rather than mono16:
the image is exactly what the processor's own front end makes of the raw frame (the same
:class:`~ttimpact_ros.optics.unwrap.FrontEnd`, the same ``float32`` intensity scale of
``mono16_bits``, the same clip), so the processor's estimates are bit-identical whether it
unwraps a raw frame itself or receives this panorama (tested); mono16 would requantise the
blurred image to 12 bits and make the processor's ``mono16_bits`` a second place to get the
scaling right.

Input: every encoding the processor takes (mono8, mono16 with ``mono16_bits`` significant
bits, 32FC1, and the colour, YUV 4:2:2 and Bayer encodings, decoded to their luminance by the
same code), as the processor's ``auto`` input mode takes them: a frame of the lens calibration's size is unwrapped, 36 x 180 is
converted, another panorama (width / height 3..12) is resampled; other sizes, encodings and
malformed images are rejected, counted by reason and logged (throttled). Integer data beyond
``mono16_bits`` are counted and clipped, as the processor does with raw frames; float data
are passed on as they are, so that the processor rejects NaN, inf and out-of-range values by
its own rules.

Diagnostics (``/diagnostics``, 1 s): frames received / published / rejected (by reason) /
dropped (gaps in the publication sequence of a subscribed input) / clipped, rates and the
unwrap time per frame (mean, p99, max).
"""
from __future__ import annotations

import sys
import threading
import time
from collections import Counter, deque
from typing import Any, Sequence

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image

from ttimpact_ros.core.geometry import N_COLS, N_ROWS
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.io.image_codec import array_to_image_fields
from ttimpact_ros.io.topics import PANORAMA_TOPIC
from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.optics.unwrap import FrontEnd
from ttimpact_ros.processing.frame_processor import MAX_INPUT_SHAPES, FrameProcessor, FrameRejected

from . import qos
from .log_throttle import LogThrottle
from .node_params import UNWRAP_PARAMS
from .param_bridge import ParamBridge
from .spin import run_node

#: Depth of the image subscription of a standalone node (``qos_overrides`` change it): as the
#: processor's, 100 ms at 100 Hz.
IMAGE_QUEUE_DEPTH = 10
#: Per-frame times kept for the diagnostics' mean / p99 / max.
TIMES_KEPT = 2000
#: Poll period (s) while an in-process replay waits for the panorama's first subscriber.
SUBSCRIBER_POLL_S = 0.02
_ACCEPTED = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.float32))


class PanoramaConverter:
    """A native frame -> the 36 x 180 float32 working image, as the processor's ``auto``
    front end computes it (no ROS here: the node wraps it).

    Parameters
    ----------
    lens : LensCalibration
        Calibration of the annular frames.
    mono16_bits : int
        Significant bits of uint16 data.

    Notes
    -----
    The result is a buffer reused by the next call (the node copies it into the message).
    ``clipped`` counts integer frames whose data exceeded ``mono16_bits`` (then clipped to 1).
    """

    def __init__(self, lens: LensCalibration, *, mono16_bits: int = 12) -> None:
        self.lens = lens
        self.mono16_bits = int(mono16_bits)
        self.clipped = 0
        self._front = FrontEnd(lens, input_kind="auto")
        self._shapes: set[tuple[int, int]] = set()
        self._out = np.empty((N_ROWS, N_COLS), np.float32)

    def check(self, arr: np.ndarray) -> None:
        """Raise :class:`FrameRejected` for what the processor's ``auto`` mode would reject
        before its front end (layout, pixel type, size)."""
        if arr.size == 0:
            raise FrameRejected("empty", f"zero-sized image {arr.shape}")
        if arr.ndim != 2:
            raise FrameRejected("unsupported_encoding",
                                f"expected one channel, got shape {arr.shape}")
        if arr.dtype.newbyteorder("=") not in _ACCEPTED:
            raise FrameRejected("unsupported_encoding", f"unsupported pixel type {arr.dtype} "
                                "(accepted: mono8, mono16, 32FC1)")
        rows, cols = arr.shape
        lens_shape = tuple(self.lens.shape)
        if (rows, cols) not in (lens_shape, (N_ROWS, N_COLS)) and not (
                rows >= N_ROWS and cols >= N_COLS and 3.0 <= cols / rows <= 12.0):
            raise FrameRejected(
                "wrong_size", f"image {cols} x {rows} is neither the lens calibration's "
                f"{lens_shape[1]} x {lens_shape[0]} annulus nor a panorama "
                f"(>= {N_COLS} x {N_ROWS}, width/height 3..12)")

    def __call__(self, arr: np.ndarray) -> np.ndarray:
        """The working image of ``arr`` (uint8, uint16 or float32); raises
        :class:`FrameRejected`."""
        arr = np.asarray(arr)
        self.check(arr)
        shape = (int(arr.shape[0]), int(arr.shape[1]))
        if shape not in self._shapes:
            if len(self._shapes) >= MAX_INPUT_SHAPES:  # a broken publisher: do not grow
                self._front = FrontEnd(self.lens, input_kind="auto")
                self._shapes.clear()
            self._shapes.add(shape)
        scale = intensity_scale(arr.dtype, mono16_bits=self.mono16_bits)
        try:
            work = self._front(arr, scale=scale, out=self._out)
        except ValueError as exc:
            raise FrameRejected("wrong_size", str(exc)) from None
        if arr.dtype.kind != "f":
            # Integer data: the processor counts data beyond mono16_bits and clips (its
            # rule); doing it here keeps the 32FC1 output in [0, 1] and the estimates
            # identical. Float data go on as they are: the processor rejects bad ones.
            if float(work.max()) > 1.0 + 1e-6:
                self.clipped += 1
            np.clip(work, 0.0, 1.0, out=work)
        return work

    def warm_up(self) -> float:
        """Build the unwrap tables and run every accepted pixel type through them once, so
        the first frame costs what every frame costs; returns the seconds spent."""
        t0 = time.perf_counter()
        for shape in (tuple(self.lens.shape), (N_ROWS, N_COLS)):
            ramp = np.linspace(0.2, 0.8, shape[0] * shape[1], dtype=np.float32).reshape(shape)
            for dtype in _ACCEPTED:
                top = {1: 255, 2: (1 << self.mono16_bits) - 1}.get(dtype.itemsize, 1)
                frame = ramp if dtype.kind == "f" else np.round(ramp * top).astype(dtype)
                self(frame)
        self.clipped = 0
        return time.perf_counter() - t0


def panorama_message(work: np.ndarray, header: Any) -> Image:
    """The 32FC1 Image of a working image with ``header`` (``array.array`` data: fast)."""
    msg = Image()
    msg.header = header
    for key, value in array_to_image_fields(work, "32FC1", data_type="array").items():
        setattr(msg, key, value)
    return msg


class UnwrapNode(Node):
    """``camera/image_raw`` (or frames handed over in-process) -> ``camera/image_panorama``."""

    def __init__(self, node_name: str = "unwrap_node", *, subscribe: bool = True,
                 **kwargs: Any) -> None:
        """``subscribe=False``: no ``camera/image_raw`` subscription; frames come from
        :meth:`submit` (a source in the same process)."""
        super().__init__(node_name, **kwargs)
        self.params = ParamBridge(self, UNWRAP_PARAMS)
        v = self.params.values
        if v["opencv_threads"]:
            cv2.setNumThreads(int(v["opencv_threads"]))
        lens = LensCalibration.from_yaml(v["lens_file"]) if v["lens_file"] else \
            LensCalibration.default()
        self.converter = PanoramaConverter(lens, mono16_bits=v["mono16_bits"])
        # Before anything can arrive: the unwrap tables (~0.1 s) are not built on frame 1.
        self.warm_up_s = self.converter.warm_up()
        self._lock = threading.Lock()    # submit() runs in the source's thread
        self._closing = threading.Event()
        self.total: Counter[str] = Counter()
        self._window: Counter[str] = Counter()
        self._window_start = time.monotonic()
        self.rejected: Counter[str] = Counter()
        self._times_ms: deque[float] = deque(maxlen=TIMES_KEPT)
        self._last_seq: int | None = None
        self._last_encoding = self._last_size = self._last_rejection = ""
        self._log_throttle = LogThrottle()
        self._pub = self.create_publisher(Image, PANORAMA_TOPIC, qos.reliable_qos(10),
                                          qos_overriding_options=qos.overridable())
        self._pub_diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                               qos.reliable_qos(10))
        self._sub = None
        if subscribe:
            self._sub = self.create_subscription(Image, qos.IMAGE_TOPIC, self._on_image,
                                                 qos.sensor_qos(IMAGE_QUEUE_DEPTH),
                                                 qos_overriding_options=qos.overridable())
        self._input = self._sub.topic_name if self._sub is not None else "(in-process)"
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        lh, lw = lens.shape
        self.get_logger().info(
            f"unwrapping '{self._input}' ({lw} x {lh} annulus) -> '{self._pub.topic_name}' "
            f"{N_COLS} x {N_ROWS} 32FC1; warmed up in {self.warm_up_s:.2f} s")

    # -- input -----------------------------------------------------------------------------
    def submit(self, header: Any, frame: np.ndarray, encoding: str) -> None:
        """A frame from a source in this process (its thread): unwrapped and published at
        once, in the caller's thread -- no queue, so nothing is dropped here and the panorama
        leaves ~2 ms after the frame; ``frame`` is not kept."""
        self._process(header, frame, encoding)

    def wait_for_subscriber(self) -> bool:
        """Block until the panorama has a subscriber (an in-process replay's
        ``wait_for_subscriber``: no recorded frame goes to nobody); False when the node or
        its context closed first."""
        while self._pub.get_subscription_count() == 0:
            if self._closing.is_set() or not self.context.ok():
                return False
            time.sleep(SUBSCRIBER_POLL_S)
        return True

    def cancel_wait(self) -> None:
        """End :meth:`wait_for_subscriber` (shutdown: a source's thread must be joinable)."""
        self._closing.set()

    def _on_image(self, msg: Image, info: Any) -> None:  # (msg, info): rclpy passes info
        self._track_sequence(info)
        try:
            arr = FrameProcessor.decode(msg, topic=self._input)
        except FrameRejected as r:
            with self._lock:
                self._count("received")
            self._reject(r)
            return
        self._process(msg.header, arr, msg.encoding)

    def _process(self, header: Any, frame: np.ndarray, encoding: str) -> None:
        t0 = time.perf_counter()
        rejection: FrameRejected | None = None
        with self._lock:   # the converter's output buffer is reused: one frame at a time
            self._count("received")
            if self.params.has_pending:
                self.converter.mono16_bits = int(self.params.take_pending().get(
                    "mono16_bits", self.converter.mono16_bits))
            arr = np.asarray(frame)
            if arr.ndim == 2:
                self._last_encoding, self._last_size = encoding, f"{arr.shape[1]}x{arr.shape[0]}"
            before = self.converter.clipped
            try:
                msg = panorama_message(self.converter(arr), header)
            except FrameRejected as r:
                rejection = r
            except Exception as exc:  # noqa: BLE001 - one frame must never stop the camera
                rejection = FrameRejected("internal_error", repr(exc))
            clipped = self.converter.clipped != before
        if rejection is not None:
            self._reject(rejection)
            return
        try:
            self._pub.publish(msg)
        except Exception:  # noqa: BLE001 - shutting down: the source's thread must end cleanly
            if self.context.ok():
                raise
            return
        with self._lock:
            self._count("published")
            if clipped:
                self._count("clipped")
            self._times_ms.append((time.perf_counter() - t0) * 1e3)
        if clipped:
            self._log_throttled("clipped", f"{encoding} data exceed {self.converter.mono16_bits}"
                                " bits; clipped: check mono16_bits")

    def _reject(self, r: FrameRejected) -> None:
        with self._lock:
            self._count("rejected")
            self.rejected[r.reason] += 1
            self._last_rejection = f"{r.reason}: {r.detail}"
        self._log_throttled(r.reason, f"frame rejected ({r.reason}): {r.detail}")

    def _count(self, key: str, n: int = 1) -> None:
        self.total[key] += n
        self._window[key] += n

    def _track_sequence(self, info: Any) -> None:
        """Frames lost before they reached this node (gaps in the publication sequence)."""
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if not seq:
            return
        last, self._last_seq = self._last_seq, seq
        if last is not None and last < seq and seq - last - 1 < 1_000_000 and seq - last > 1:
            with self._lock:
                self._count("dropped", seq - last - 1)

    def _log_throttled(self, key: str, text: str) -> None:
        text = self._log_throttle.text(key, text)
        if text is None:
            return
        self.get_logger().warning(text)

    # -- diagnostics -----------------------------------------------------------------------
    def diagnostics(self) -> DiagnosticStatus:
        """The current status (published on /diagnostics every second)."""
        now = time.monotonic()
        with self._lock:
            period = max(1e-6, now - self._window_start)
            w, t = dict(self._window), dict(self.total)
            times = np.fromiter(self._times_ms, float, len(self._times_ms))
            rejected = dict(self.rejected)
            last_rejection = self._last_rejection
        values = {
            "input": self._input,
            "input_rate_hz": f"{w.get('received', 0) / period:.2f}",
            "published_rate_hz": f"{w.get('published', 0) / period:.2f}",
            "unwrap_time_ms_mean": f"{times.mean():.3f}" if times.size else "nan",
            "unwrap_time_ms_p99": f"{np.percentile(times, 99):.3f}" if times.size else "nan",
            "unwrap_time_ms_max": f"{times.max():.3f}" if times.size else "nan",
            "frames_received": str(t.get("received", 0)),
            "frames_published": str(t.get("published", 0)),
            "frames_rejected": str(t.get("rejected", 0)),
            "frames_dropped": str(t.get("dropped", 0)),
            "frames_clipped": str(t.get("clipped", 0)),
            "last_rejection": last_rejection,
            "input_encoding": self._last_encoding,
            "input_size": self._last_size,
            "subscribers": str(self._pub.get_subscription_count()),
            "warm_up_s": f"{self.warm_up_s:.3f}",
        }
        for reason, n in sorted(rejected.items()):
            values[f"rejected.{reason}"] = str(n)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: unwrap",
                              hardware_id=self._input)
        st.values = [KeyValue(key=k, value=val) for k, val in values.items()]
        if not t.get("received"):
            st.level, st.message = DiagnosticStatus.WARN, "no input images yet"
        elif w.get("rejected") or w.get("dropped"):
            st.level = DiagnosticStatus.WARN
            st.message = f"{w.get('rejected', 0)} rejected, {w.get('dropped', 0)} dropped frames"
        else:
            st.level, st.message = DiagnosticStatus.OK, "unwrapping"
        return st

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray(status=[self.diagnostics()])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(arr)
        with self._lock:
            self._window.clear()
            self._window_start = time.monotonic()

    def destroy_node(self) -> None:
        self.cancel_wait()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(UnwrapNode, "unwrap_node", args)


if __name__ == "__main__":
    sys.exit(main())

"""``processor_node``: camera images -> the time-to-impact pipeline -> estimates.

Subscribes ``camera/image_raw`` (sensor-data QoS by default; ``qos_overrides.*`` parameters
override it), accepts mono8 / mono16 (``mono16_bits`` significant bits) / 32FC1 images that
are full-resolution annular sensor frames (unwrapped with the lens calibration), panoramas of
any size (resampled) or 36 x 180 working images, and publishes for every processed frame:

- ``tti/estimate`` (``ttimpact_msgs/TimeToImpactArray``): one entry per receptive field, the
  input image's header (stamp, frame_id);
- ``tti/lptc`` (``sensor_msgs/Image`` 32FC1): the LPTC map (``publish_lptc``);
- ``tti/stages/<stage>`` (32FC1): every pipeline stage (``publish_stages``, debugging);
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): input and processing rates,
  processing time, dropped and rejected frames by reason.

Every pipeline parameter of the schema and the node's own parameters
(:mod:`.node_params`) are ROS parameters; changes through SetParameters are validated (a bad
value is rejected with its reason) and applied at the next frame boundary (the executor is
single-threaded: service calls and frames never interleave). Bad input (unsupported encoding,
malformed or wrong-size images, NaN/inf, out-of-range data, stamps going backwards, repeated
or jumping) is rejected or handled, logged (throttled per reason) and counted; it never stops
the node.
"""
from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import Counter, deque
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import Image

from ttimpact_msgs.msg import TimeToImpact, TimeToImpactArray
from ttimpact_ros.core.schema import SCHEMA_BY_NAME
from ttimpact_ros.io.image_codec import array_to_image_fields
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected, FrameResult
from ttimpact_ros.processing.processor_schema import (PROCESSOR_PARAMS, check_processor_consistency,
                                                      processor_defaults)

from . import qos
from .param_bridge import ParamBridge
from .spin import run_node

#: Per-reason log throttle (s).
LOG_THROTTLE_S = 5.0


#: Frames queued by :meth:`ProcessorNode.submit` (in-process sources) before the oldest is
#: dropped (and counted), like a keep-last subscription of this depth.
INBOX_DEPTH = 10


class InProcessImage:
    """A frame handed over inside one process (:meth:`ProcessorNode.submit`): the decoded
    array with the fields of the Image it stands for. No serialisation, no copy."""

    __slots__ = ("header", "encoding", "array", "height", "width")

    def __init__(self, header: Any, encoding: str, array: np.ndarray) -> None:
        self.header, self.encoding, self.array = header, encoding, array
        self.height, self.width = (int(array.shape[0]), int(array.shape[1])) \
            if array.ndim == 2 else (0, 0)


def _stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def image_msg(arr: np.ndarray, encoding: str, header: Any) -> Image:
    """An Image message of ``arr`` (fast: ``array.array`` data)."""
    msg = Image()
    msg.header = header
    for key, value in array_to_image_fields(arr, encoding, data_type="array").items():
        setattr(msg, key, value)
    return msg


class _Stats:
    """Counters for /diagnostics: totals and the current window."""

    def __init__(self) -> None:
        self.total: Counter[str] = Counter()
        self.window: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.handled: Counter[str] = Counter()
        self.proc_ms: deque[float] = deque(maxlen=2000)
        self.window_start = time.monotonic()
        self.last_input = 0.0
        self.last_rejection = ""

    def count(self, key: str, n: int = 1) -> None:
        self.total[key] += n
        self.window[key] += n


class ProcessorNode(Node):
    """The processor as a node object (for ``processor_node`` and the composed process)."""

    def __init__(self, node_name: str = "processor_node", *, subscribe: bool = True,
                 **kwargs: Any) -> None:
        """``subscribe=False``: no ``camera/image_raw`` subscription; frames come from
        :meth:`submit` (the composed process)."""
        super().__init__(node_name, **kwargs)
        log = self.get_logger()
        # `algorithm` first: its preset supplies the pipeline parameters' defaults.
        algo_param = next(p for p in PROCESSOR_PARAMS if p.name == "algorithm")
        self._algo = ParamBridge(self, [algo_param])
        algorithm = self._algo["algorithm"]
        rest = [p for p in PROCESSOR_PARAMS if p.name != "algorithm"]
        schema = rest + [SCHEMA_BY_NAME[n] for n in SCHEMA_BY_NAME]
        defaults = processor_defaults(algorithm)
        self.params = ParamBridge(self, schema, defaults=defaults,
                                  check=lambda v: check_processor_consistency(
                                      {**v, "algorithm": algorithm}))
        v = self.params.values
        # The frame -> estimate logic is shared with offline processing (process-bag).
        self.frames = FrameProcessor({**v, "algorithm": algorithm})
        rfs = self.frames.receptive_fields
        self._last_seq: int | None = None
        self._log_times: dict[str, float] = {}
        self._log_suppressed: Counter[str] = Counter()
        self._warned_frame_id = False
        self._last_encoding = ""
        self._last_size = ""
        self._last_frame_id = ""
        self._stats = _Stats()

        self._pub_est = self.create_publisher(TimeToImpactArray, qos.ESTIMATE_TOPIC,
                                              qos.reliable_qos(10),
                                              qos_overriding_options=qos.overridable())
        self._pub_lptc = self.create_publisher(Image, qos.LPTC_TOPIC, qos.reliable_qos(10),
                                               qos_overriding_options=qos.overridable())
        self._pub_stages: dict[str, Any] = {}
        self._pub_diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                               qos.reliable_qos(10))
        self._inbox: deque[InProcessImage] = deque()
        self._inbox_lock = threading.Lock()
        self._inbox_dropped = 0
        self._guard = self.create_guard_condition(self._drain_inbox)
        self._sub = None
        if subscribe:
            self._sub = self.create_subscription(Image, qos.IMAGE_TOPIC, self._on_image,
                                                 qos.sensor_qos(5),
                                                 qos_overriding_options=qos.overridable())
        self._topic = self._sub.topic_name if self._sub is not None else "(in-process)"
        self._diag_timer = self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics)
        log.info(f"algorithm {algorithm}, receptive fields "
                 f"{[rf.spec() for rf in rfs]}, input '{self._topic}'")

    # -- parameters ------------------------------------------------------------------------
    def _apply_pending(self) -> None:
        """Apply accepted parameter changes (called at a frame boundary)."""
        changes = self.params.take_pending()
        if not changes:
            return
        self.frames.apply(changes)
        self.get_logger().info(f"parameters applied: {changes}")

    @property
    def pipeline(self) -> Any:
        return self.frames.pipeline

    # -- input -----------------------------------------------------------------------------
    def _decode(self, msg: Image) -> np.ndarray:
        """The native array of ``msg`` (or of an in-process frame), or :class:`FrameRejected`."""
        arr = msg.array if isinstance(msg, InProcessImage) else \
            self.frames.decode(msg, topic=self._topic)
        if arr.ndim == 2:
            self._last_encoding, self._last_size = msg.encoding, f"{arr.shape[1]}x{arr.shape[0]}"
        return arr

    # -- per frame -------------------------------------------------------------------------
    # -- in-process input (composed) ------------------------------------------------------
    def submit(self, header: Any, frame: np.ndarray, encoding: str) -> None:
        """Hand a frame over from a source in the same process (any thread): queued, and
        processed on this node's executor like a received image. The array must not be
        modified afterwards."""
        with self._inbox_lock:
            if len(self._inbox) >= INBOX_DEPTH:
                self._inbox.popleft()
                self._inbox_dropped += 1
            self._inbox.append(InProcessImage(header, encoding, frame))
        self._guard.trigger()

    def _drain_inbox(self) -> None:
        while True:
            with self._inbox_lock:
                if self._inbox_dropped:
                    self._stats.count("dropped", self._inbox_dropped)
                    self._inbox_dropped = 0
                if not self._inbox:
                    return
                img = self._inbox.popleft()
            self._on_image(img, None)

    def _on_image(self, msg: Image, info: Any) -> None:  # (msg, info): rclpy passes info
        t0 = time.perf_counter()
        st = self._stats
        st.count("received")
        st.last_input = time.monotonic()
        self._track_sequence(info)
        self._last_frame_id = msg.header.frame_id
        try:
            self._apply_pending()
            arr = self._decode(msg)
            try:
                res = self.frames.process(_stamp_s(msg.header.stamp), arr,
                                          stages=self.params["publish_stages"])
            finally:
                self._log_events()
            self._publish(msg, res)
        except FrameRejected as r:
            st.count("rejected")
            st.rejected[r.reason] += 1
            st.last_rejection = f"{r.reason}: {r.detail}"
            self._log_throttled(r.reason, f"frame rejected ({r.reason}): {r.detail}")
            return
        except Exception as exc:  # never let one frame kill the node
            st.count("rejected")
            st.rejected["internal_error"] += 1
            st.last_rejection = f"internal_error: {exc!r}"
            self._log_throttled("internal_error", "frame failed: "
                                + traceback.format_exc(limit=4), error=True)
            return
        st.count("processed")
        st.proc_ms.append((time.perf_counter() - t0) * 1e3)

    def _log_events(self) -> None:
        for reason, text in self.frames.events:
            if reason == "clipped":
                self._stats.count("clipped")
                self._log_throttled("clipped", f"{self._last_encoding} {text}")
            else:
                self._handled(reason, text)
        self.frames.events = []

    def _publish(self, msg: Image, res: FrameResult) -> None:
        if not msg.header.frame_id and not self._warned_frame_id:
            self._warned_frame_id = True
            self.get_logger().warning("input images have an empty frame_id; outputs copy it")
        arr = TimeToImpactArray()
        arr.header = msg.header
        arr.estimates = [TimeToImpact(**e) for e in res.estimates]
        self._pub_est.publish(arr)
        if self.params["publish_lptc"]:
            self._pub_lptc.publish(image_msg(res.lptc, "32FC1", msg.header))
        if self.params["publish_stages"]:
            for name, data in res.stages.items():
                pub = self._pub_stages.get(name)
                if pub is None:
                    pub = self.create_publisher(Image, f"{qos.STAGES_TOPIC}/{name}",
                                                qos.reliable_qos(5))
                    self._pub_stages[name] = pub
                pub.publish(image_msg(np.ascontiguousarray(data, np.float32), "32FC1",
                                      msg.header))

    def _track_sequence(self, info: Any) -> None:
        """Count frames lost before they reached us (gaps in the publication sequence)."""
        if not info:
            return
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if not seq:
            return
        last = self._last_seq
        self._last_seq = seq
        if last is not None and last < seq and seq - last - 1 < 1_000_000:
            if seq - last > 1:
                self._stats.count("dropped", seq - last - 1)

    # -- logging and diagnostics -----------------------------------------------------------
    def _handled(self, reason: str, text: str) -> None:
        self._stats.handled[reason] += 1
        self._log_throttled(reason, text)

    def _log_throttled(self, key: str, text: str, *, error: bool = False) -> None:
        now = time.monotonic()
        last = self._log_times.get(key)
        if last is not None and now - last < LOG_THROTTLE_S:
            self._log_suppressed[key] += 1
            return
        self._log_times[key] = now
        more = self._log_suppressed.pop(key, 0)
        if more:
            text += f" (and {more} more in the last {now - last:.0f} s)"
        (self.get_logger().error if error else self.get_logger().warning)(text)

    def diagnostics(self) -> DiagnosticStatus:
        """The current diagnostics status (also published on /diagnostics)."""
        st = self._stats
        now = time.monotonic()
        period = max(1e-6, now - st.window_start)
        w = st.window
        times = np.asarray(st.proc_ms, dtype=float)
        status = DiagnosticStatus()
        status.name = f"{self.get_fully_qualified_name()}: time-to-impact pipeline"
        status.hardware_id = self._last_frame_id
        values = {
            "input_rate_hz": f"{w['received'] / period:.2f}",
            "processed_rate_hz": f"{w['processed'] / period:.2f}",
            "processing_time_ms_mean": f"{times.mean():.3f}" if times.size else "nan",
            "processing_time_ms_p99": f"{np.percentile(times, 99):.3f}" if times.size
            else "nan",
            "processing_time_ms_max": f"{times.max():.3f}" if times.size else "nan",
            "frames_received": str(st.total["received"]),
            "frames_processed": str(st.total["processed"]),
            "frames_rejected": str(st.total["rejected"]),
            "frames_dropped": str(st.total["dropped"]),
            "frames_clipped": str(st.total["clipped"]),
            "last_rejection": st.last_rejection,
            "input_encoding": self._last_encoding,
            "input_size": self._last_size,
            "algorithm": str(self.pipeline.algorithm),
            "receptive_fields": ",".join(rf.name for rf in self.frames.receptive_fields),
        }
        for reason, n in sorted(st.rejected.items()):
            values[f"rejected.{reason}"] = str(n)
        for reason, n in sorted(st.handled.items()):
            values[f"handled.{reason}"] = str(n)
        status.values = [KeyValue(key=k, value=val) for k, val in values.items()]
        if st.rejected.get("internal_error") and w["rejected"]:
            status.level, status.message = DiagnosticStatus.ERROR, "frames failing"
        elif st.last_input == 0.0 or now - st.last_input > 3 * self.params[
                "diagnostics_period_s"]:
            status.level, status.message = DiagnosticStatus.WARN, "no input images"
        elif w["rejected"] or w["dropped"]:
            status.level = DiagnosticStatus.WARN
            status.message = f"{w['rejected']} rejected, {w['dropped']} dropped frames"
        else:
            status.level, status.message = DiagnosticStatus.OK, "processing"
        return status

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostics()]
        self._pub_diag.publish(arr)
        self._stats.window.clear()
        self._stats.window_start = time.monotonic()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ProcessorNode, "processor_node", args)


if __name__ == "__main__":
    sys.exit(main())

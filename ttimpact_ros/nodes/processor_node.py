"""``processor_node``: camera images -> the time-to-impact pipeline -> estimates.

Subscribes ``camera/image_raw`` (``sensor_msgs/Image``), or with ``image_transport:
compressed`` its ``camera/image_raw/compressed`` (``sensor_msgs/CompressedImage``, JPEG or
PNG), sensor-data QoS by default (``qos_overrides.*`` parameters override it). It accepts
mono8 / mono16 / 32FC1 and the colour, YUV 4:2:2 and Bayer encodings, 8 and 16 bit
(:data:`~ttimpact_ros.io.image_codec.LUMINANCE_ENCODINGS`, converted to their BT.601
luminance by :mod:`ttimpact_ros.io.image_codec`; 16-bit data hold ``mono16_bits``
significant bits), of full-resolution annular sensor frames (unwrapped with the lens
calibration), panoramas of any size (resampled) or 36 x 180 working images, and publishes
for every processed frame:

- ``tti/estimate`` (``ttimpact_msgs/TimeToImpactArray``): one entry per receptive field, the
  input image's header (stamp, frame_id);
- ``tti/lptc`` (``sensor_msgs/Image`` 32FC1): the LPTC map (``publish_lptc``);
- ``tti/stages/<stage>`` (32FC1): every pipeline stage (``publish_stages``, debugging);
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): input and processing rates,
  processing time, dropped and rejected frames by reason.

With ``rotation_source`` ``odom``, ``imu`` or ``auto`` it also subscribes ``odom_topic``
(``nav_msgs/Odometry``, ``twist.twist.angular.z``; default ``/odom``) and / or ``imu_topic``
(``sensor_msgs/Imu``, ``angular_velocity`` through the ``imu_mount_*`` rotation, its bias
learnt while still: :mod:`ttimpact_ros.processing.gyro`; default ``/imu/data``), sensor QoS:
the yaw rates are integrated (:mod:`ttimpact_ros.processing.yaw`) and each image is processed
with the camera's yaw at its stamp, which removes the camera's own rotation from the flow
(:mod:`ttimpact_ros.core.derotation`). A frame's turn since the previous frame comes from the
first source that covers both stamps (``auto``: the IMU, then the odometry); sources and
camera must stamp on one clock. A frame no source covers (its stamp more than
``max_imu_age_s`` / ``max_odom_age_s`` after the newest sample) keeps the previous frame's
yaw: no compensation for that frame, counted as ``frames_uncompensated``, logged (throttled)
and reported as WARN on /diagnostics; the estimates go on. A non-finite sample (or an Imu
without angular velocity, covariance[0] = -1) is rejected and counted.

Every pipeline parameter of the schema and the node's own parameters
(:mod:`ttimpact_ros.processing.processor_schema`) are ROS parameters; changes through
SetParameters / SetParametersAtomically are validated (a bad value is rejected with its
reason) and applied between frames, a whole request at once (the executor is single-threaded:
service calls and frames never interleave). Bad input (unsupported encoding, malformed or
wrong-size images, NaN/inf, out-of-range data, stamps going backwards, repeated or jumping)
is rejected or handled, logged (throttled per reason) and counted; it never stops the node.

Reliability:

- warm start: the pipeline, its kernels and the front end are built and exercised
  (:meth:`FrameProcessor.warm_up`) before the image subscription exists, so the first frame
  costs what every frame costs;
- a parameter change that builds new state (pipeline parameters, ``input_mode``) is prepared
  and warmed in a worker thread while frames go on with the previous values, then swapped in
  between two frames; receptive fields, calibration and levels apply at the next frame. New
  kernels are compiled in a child interpreter (numba's compile holds the GIL through full
  garbage collections; see
  :func:`~ttimpact_ros.processing.frame_processor.precompile_out_of_process`), the worker
  only loads them from numba's disk cache; what start-up built is frozen out of the
  collector's sight;
- the image queue is keep-last :data:`IMAGE_QUEUE_DEPTH` (best effort);
- a watchdog on the steady clock (independent of ``use_sim_time`` and of time jumps) reports
  a stale input on /diagnostics as ERROR within about 0.25 s at 100 Hz, and publishes
  diagnostics at once whenever the health changes. While the input is stale nothing is
  published on ``tti/estimate``: every estimate is the answer to one image and carries its
  stamp, never a fresher one.
"""
from __future__ import annotations

import gc
import sys
import threading
import time
import traceback
from collections import Counter, deque
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Mapping, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, Image, Imu

from ttimpact_msgs.msg import TimeToImpact, TimeToImpactArray
from ttimpact_ros.core.schema import SCHEMA_BY_NAME
from ttimpact_ros.io.image_codec import array_to_image_fields, payload_codec
from ttimpact_ros.processing.estimation import CalibrationChoice
from ttimpact_ros.processing.frame_processor import (FrameProcessor, FrameRejected, FrameResult,
                                                     Prepared)
from ttimpact_ros.processing.gyro import GyroYaw
from ttimpact_ros.processing.yaw import FrameYaw, YawIntegrator
from ttimpact_ros.processing.processor_schema import (PROCESSOR_PARAMS, check_processor_consistency,
                                                      processor_defaults, rotation_sources)

from . import qos
from .log_throttle import LogThrottle
from .param_bridge import ParamBridge
from .spin import run_node

#: Frames queued by :meth:`ProcessorNode.submit` (in-process sources) before the oldest is
#: dropped (and counted), like a keep-last subscription of this depth.
INBOX_DEPTH = 10

#: Depth of the best-effort image subscription (``qos_overrides`` change it). A keep-last
#: queue of N overflows when one callback holds the executor longer than N frame intervals:
#: 5 (rclpy's sensor-data default) gave 50 ms at 100 Hz, less than a cached-kernel load after
#: a parameter change (up to ~30 ms), a garbage collection or a few scheduler slices on shared
#: cores add up to. 10 frames (100 ms at 100 Hz, as the camera's publisher keeps) cost
#: latency only while the processor is slower than its camera (then up to 10 x the
#: processing time: lower it for such a setup) and 10 x 4.7 MB for full-resolution frames.
IMAGE_QUEUE_DEPTH = 10

#: Period of the stale-input watchdog (s, steady clock).
WATCHDOG_PERIOD_S = 0.05
#: The input is stale after this many expected frame intervals without an image ...
STALE_INTERVALS = 5.0
#: ... and never sooner than this (s): scheduling hiccups on loaded cores are not a stale
#: camera. At 100 Hz an image missing for 0.2 s is reported within 0.25 s.
STALE_MIN_S = 0.2
#: Recent frame intervals whose median is the expected interval.
INTERVAL_WINDOW = 50
#: Intervals needed before the median is trusted (else ``nominal_rate_hz``).
MIN_INTERVALS = 3
#: What :func:`check_processor_consistency` reads (levels, receptive fields, calibration and
#: the integration it was fitted for, warm-up; a test keeps this list complete). Changes to nothing else skip the check, which
#: reads the calibration file: ~8 ms a call with the shipped one, too slow to repeat for every
#: parameter of every request in a parameter storm.
CONSISTENCY_INPUTS: frozenset[str] = frozenset(
    {"algorithm", "receptive_fields", "level_alert_s", "level_warning_s", "level_monitor_s",
     "warmup_s", "calibration_file", "field_tau_s", "rotation_source", "yaw_compensation"}
    | {p.name for p in PROCESSOR_PARAMS if p.name.startswith("calibration.")})

#: The interpreter's thread switch interval (s) while a rebuild runs in the worker thread.
#: numba compiles in Python, holding the GIL; the frame callback re-takes the GIL after each
#: kernel or DDS call and waited up to the default 5 ms each time: frames took up to 17 ms
#: during a compile, 5 ms with 0.5 ms (measured on 2 cores). Restored when the rebuild ends.
REBUILD_SWITCH_INTERVAL_S = 0.0005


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
        self.by_encoding: Counter[str] = Counter()   # frames decoded, per input encoding
        self.proc_ms: deque[float] = deque(maxlen=2000)
        self.intervals: deque[float] = deque(maxlen=INTERVAL_WINDOW)
        self.window_start = time.monotonic()
        self.first_input = 0.0
        self.last_input = 0.0
        self.last_processed = 0.0
        self.last_rejection = ""
        self.last_parameter_error = ""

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
        algorithm = self._declare_params()
        v = self.params.values
        # The frame -> estimate logic is shared with offline processing (process-bag).
        self.frames = FrameProcessor({**v, "algorithm": algorithm})
        # Everything the first frame would build, built now: before the subscription exists
        # nothing can queue up behind it.
        self.warm_up_s = self.frames.warm_up()
        # What start-up built lives as long as the node: out of the collector's sight, a full
        # collection walks only newer objects (77 -> 13 ms measured during a rebuild's
        # compile, where one runs with the GIL held while frames wait).
        gc.collect()
        gc.freeze()
        self._init_state()
        self._create_io(subscribe, v)
        self._log_start(algorithm)

    def _declare_params(self) -> int:
        """Declare the parameters (``self._algo``, ``self.params``); returns the algorithm."""
        # `algorithm` first: its preset supplies the pipeline parameters' defaults.
        algo_param = next(p for p in PROCESSOR_PARAMS if p.name == "algorithm")
        self._algo = ParamBridge(self, [algo_param])
        algorithm = self._algo["algorithm"]
        rest = [p for p in PROCESSOR_PARAMS if p.name != "algorithm"]
        schema = rest + [SCHEMA_BY_NAME[n] for n in SCHEMA_BY_NAME]
        defaults = processor_defaults(algorithm)
        self.params = ParamBridge(self, schema, defaults=defaults,
                                  check=lambda v: check_processor_consistency(
                                      {**v, "algorithm": algorithm}),
                                  check_keys=CONSISTENCY_INPUTS,
                                  on_change=self._on_params_accepted)
        return algorithm

    def _init_state(self) -> None:
        """The node's bookkeeping: rebuilds, health, input description, counters."""
        self._rebuild: Future[Prepared] | None = None
        self._rebuild_changes: dict[str, Any] = {}
        self._pool: ThreadPoolExecutor | None = None
        self._switch_interval = sys.getswitchinterval()
        self.last_rebuild_ms = 0.0
        self._health = "waiting"
        self._last_seq: int | None = None
        self._log_throttle = LogThrottle()
        self._warned_frame_id = False
        self._last_encoding = ""
        self._last_size = ""
        self._last_frame_id = ""
        self._stats = _Stats()

    def _create_io(self, subscribe: bool, v: Mapping[str, Any]) -> None:
        """Publishers, the in-process inbox, subscriptions and timers, in that order."""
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
        self._param_guard = self.create_guard_condition(self._update_params)
        self._sub = None
        if subscribe:
            self._sub = self._subscribe_images(v["image_transport"])
        self._topic = self._sub.topic_name if self._sub is not None else "(in-process)"
        self._create_rotation_inputs(v)
        # Health runs on the steady clock: under use_sim_time a ROS-time timer stops with
        # /clock (exactly when the input is stale) and jumps back when a bag loops.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(v["diagnostics_period_s"], self._publish_diagnostics,
                                             clock=steady)
        self._watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._check_health, clock=steady)

    def _subscribe_images(self, transport: str) -> Any:
        """The image subscription, named as image_transport names its transports: ``raw``
        is ``camera/image_raw`` (``sensor_msgs/Image``), ``compressed`` the ``/compressed``
        subtopic of its remapped name (``sensor_msgs/CompressedImage``)."""
        kind, topic = Image, qos.IMAGE_TOPIC
        if transport == "compressed":
            kind, topic = CompressedImage, self.resolve_topic_name(qos.IMAGE_TOPIC) + \
                "/compressed"
        return self.create_subscription(kind, topic, self._on_image,
                                        qos.sensor_qos(IMAGE_QUEUE_DEPTH),
                                        qos_overriding_options=qos.overridable())

    def _create_rotation_inputs(self, v: Mapping[str, Any]) -> None:
        """Rotation compensation: the yaw-rate subscriptions of ``rotation_source`` and the
        per-frame yaw over them (processing/yaw.py, processing/gyro.py)."""
        sources = rotation_sources(v)
        if v["yaw_compensation"]:
            self.get_logger().warning("yaw_compensation is the former spelling of "
                                      "rotation_source 'odom': set rotation_source instead")
        self._yaw: YawIntegrator | None = None
        self._gyro: GyroYaw | None = None
        self._frame_yaw: FrameYaw | None = None
        self._odom_sub = self._imu_sub = None
        self.odometry_received = self.odometry_rejected = 0
        self.imu_received = self.imu_rejected = 0
        self._rotation_used: Counter[str] = Counter()
        if not sources:
            return
        # overridable like the image queue (a robot's odometry is often reliable; CI once lost
        # a sample of 350 at best effort while the test asked for reliable)
        if "odom" in sources:
            self._yaw = YawIntegrator(max_age_s=v["max_odom_age_s"])
            self._odom_sub = self.create_subscription(Odometry, v["odom_topic"], self._on_odom,
                                                      qos.sensor_qos(50),
                                                      qos_overriding_options=qos.overridable())
        if "imu" in sources:
            self._gyro = GyroYaw.from_values(v)
            self._imu_sub = self.create_subscription(Imu, v["imu_topic"], self._on_imu,
                                                     qos.sensor_qos(200),
                                                     qos_overriding_options=qos.overridable())
        inputs = {"imu": self._gyro, "odom": self._yaw}
        self._frame_yaw = FrameYaw({name: inputs[name] for name in sources})

    def _rotation_topics(self) -> str:
        """The rotation inputs' topics, preferred first ('' without compensation)."""
        return ", ".join(s.topic_name for s in (self._imu_sub, self._odom_sub) if s is not None)

    def _log_start(self, algorithm: int) -> None:
        """The start-up lines: what runs, and how far its seconds can be trusted."""
        log = self.get_logger()
        log.info(f"algorithm {algorithm}, receptive fields "
                 f"{[rf.spec() for rf in self.frames.receptive_fields]}, input "
                 f"'{self._topic}'; warmed up in "
                 f"{self.warm_up_s:.2f} s (backend {self.pipeline.backend})")
        calibration = self.frames.calibration
        # seconds a robot should not trust are said once, loudly, at start-up
        (log.info if calibration.source == "file" and not calibration.uncalibrated
         and not calibration.mismatch
         else log.warning)(f"calibration: {calibration.describe()}")
        self._mismatch_said = calibration.mismatch

    # -- parameters ------------------------------------------------------------------------
    def _on_params_accepted(self, _changes: dict[str, Any]) -> None:
        """Post-set callback (once per parameter of a SetParameters request): the request is
        still being served, so only wake :meth:`_update_params`, which then sees all of it."""
        self._param_guard.trigger()

    def _update_params(self) -> None:
        """Between frames (guard condition, and before each frame): commit a finished
        rebuild, then take the accepted changes -- cheap ones are applied now, ones that build
        state (:meth:`FrameProcessor.needs_warm_up`) are prepared and warmed in a worker
        thread while frames go on with the current values. One rebuild at a time; changes
        accepted meanwhile wait and are applied together after it, in order."""
        fut = self._rebuild
        if fut is not None:
            if not fut.done():
                return
            self._rebuild = None
            sys.setswitchinterval(self._switch_interval)
            try:
                self._commit(fut.result())
            except Exception as exc:  # noqa: BLE001 - a failed change must not stop the node
                self._parameter_failed(self._rebuild_changes, exc)
        changes = self.params.take_pending()
        if not changes:
            return
        if FrameProcessor.needs_warm_up(changes):
            if self._pool is None:
                self._pool = ThreadPoolExecutor(1, thread_name_prefix="ttimpact_rebuild")
            self._rebuild_changes = changes
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_interval, REBUILD_SWITCH_INTERVAL_S))
            self._rebuild = self._pool.submit(self.frames.prepare, changes, out_of_process=True)
            self._rebuild.add_done_callback(lambda _f: self._param_guard.trigger())
            return
        try:
            self._commit(self.frames.prepare(changes, warm=False))
        except Exception as exc:  # noqa: BLE001
            self._parameter_failed(changes, exc)

    def _commit(self, prep: Prepared) -> None:
        self.frames.commit(prep)
        self._stats.count("parameter_changes")
        if prep.warm_s:
            self.last_rebuild_ms = prep.warm_s * 1e3
        if prep.compile_error:
            self._stats.count("rebuild_compile_fallbacks")
            self.get_logger().warning(f"kernels compiled in-process (frames may have waited): "
                                      f"{prep.compile_error}")
        self.get_logger().info(f"parameters applied: {prep.changes}" + (
            f" (prepared in {prep.warm_s * 1e3:.1f} ms)" if prep.warm_s else ""))
        calibration = self.frames.calibration    # cached per file version: cheap
        if calibration.mismatch != self._mismatch_said:
            # said once per change of state, not per request of a parameter storm
            self._mismatch_said = calibration.mismatch
            (self.get_logger().warning if calibration.mismatch else self.get_logger().info)(
                f"calibration: {calibration.describe()}")

    def _parameter_failed(self, changes: Mapping[str, Any], exc: BaseException) -> None:
        """An accepted change that could not be built (e.g. its calibration file vanished
        after validation): nothing of it is live; the ROS parameters are set back to the
        values in effect so that get_parameters tells the truth."""
        st = self._stats
        st.count("parameter_errors")
        st.last_parameter_error = f"{sorted(changes)}: {exc!r}"
        self.get_logger().error(f"parameter change {dict(changes)} not applied: {exc!r}")
        self.params.restore({k: self.frames.values[k] for k in changes})

    @property
    def pipeline(self) -> Any:
        return self.frames.pipeline

    # -- input -----------------------------------------------------------------------------
    def _decode(self, msg: Image | CompressedImage | InProcessImage) -> np.ndarray:
        """The luminance of ``msg`` (the array of an in-process frame), counted by its
        encoding (a compressed one by its codec), or :class:`FrameRejected`."""
        if isinstance(msg, CompressedImage):
            arr = self.frames.decode_compressed(msg, topic=self._topic)
            encoding, label = msg.format, str(payload_codec(msg.data))  # jpeg / png
        else:
            arr = msg.array if isinstance(msg, InProcessImage) else \
                self.frames.decode(msg, topic=self._topic)
            encoding = label = msg.encoding
        if arr.ndim == 2:
            self._last_encoding, self._last_size = encoding, f"{arr.shape[1]}x{arr.shape[0]}"
            self._stats.by_encoding[label] += 1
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
        st = self._stats
        st.count("received")
        now = time.monotonic()
        if not st.first_input:
            st.first_input = now
        if st.last_input and self._health not in ("input_stale", "waiting"):
            st.intervals.append(now - st.last_input)  # a gap while stale is no frame interval
        st.last_input = now
        self._track_sequence(info)
        self._last_frame_id = msg.header.frame_id
        try:
            self._on_frame(msg)
        finally:
            if self._health != "ok":
                self._check_health()  # recovered: say so at once

    def _on_odom(self, msg: Odometry) -> None:
        try:
            self._yaw.add(_stamp_s(msg.header.stamp), msg.twist.twist.angular.z)
        except ValueError as exc:
            self.odometry_rejected += 1
            self._log_throttled("odometry_rejected", f"odometry rejected: {exc}")
            return
        self.odometry_received += 1

    def _on_imu(self, msg: Imu) -> None:
        w = msg.angular_velocity
        try:
            if msg.angular_velocity_covariance[0] == -1.0:   # REP-145: no angular velocity
                raise ValueError("angular_velocity_covariance[0] is -1 (no angular velocity)")
            self._gyro.add(_stamp_s(msg.header.stamp), (w.x, w.y, w.z))
        except ValueError as exc:
            self.imu_rejected += 1
            self._log_throttled("imu_rejected", f"IMU sample rejected: {exc}")
            return
        self.imu_received += 1

    def _yaw_at(self, stamp_s: float) -> float | None:
        """The camera's yaw for a frame (``None``: compensation off); a frame no source
        covers keeps the previous frame's yaw and is counted and logged."""
        if self._frame_yaw is None:
            return None
        values = self.frames.values
        if self._yaw is not None:
            self._yaw.max_age_s = float(values["max_odom_age_s"])
        if self._gyro is not None:
            self._gyro.max_age_s = float(values["max_imu_age_s"])
        reading = self._frame_yaw.at(stamp_s)
        if reading.source is None:
            self._stats.count("uncompensated")
            self._log_throttled("uncompensated", (
                f"no fresh rotation data ({self._rotation_topics()}) for the frame at "
                f"{stamp_s:.3f} s: processed without rotation compensation "
                f"({self._stats.total['uncompensated']} frames so far)"))
        else:
            self._rotation_used[reading.source] += 1
        return reading.yaw_rad

    def _on_frame(self, msg: Image) -> None:
        t0 = time.perf_counter()
        st = self._stats
        self._update_params()
        try:
            arr = self._decode(msg)
            stamp = _stamp_s(msg.header.stamp)
            try:
                res = self.frames.process(stamp, arr, yaw_rad=self._yaw_at(stamp),
                                          stages=self.frames.values["publish_stages"])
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
        st.last_processed = time.monotonic()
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
        if self.frames.values["publish_lptc"]:
            self._pub_lptc.publish(image_msg(res.lptc, "32FC1", msg.header))
        if self.frames.values["publish_stages"]:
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
        text = self._log_throttle.text(key, text)
        if text is None:
            return
        # one call site per severity: rclpy raises when one call site changes severity
        if error:
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)

    # -- health ------------------------------------------------------------------------
    def expected_interval_s(self) -> float:
        """The frame interval expected from the input (median of the recent ones; before
        there are enough, ``1 / nominal_rate_hz``)."""
        iv = self._stats.intervals
        if len(iv) >= MIN_INTERVALS:
            return float(np.median(np.fromiter(iv, float, len(iv))))
        return 1.0 / self.frames.values["nominal_rate_hz"]

    def stale_after_s(self) -> float:
        """Seconds without an image (or without a processed frame) after which the input
        counts as stale: :data:`STALE_INTERVALS` expected intervals, at least
        :data:`STALE_MIN_S`."""
        return max(STALE_MIN_S, STALE_INTERVALS * self.expected_interval_s())

    def health(self) -> str:
        """``waiting`` (no image yet), ``input_stale`` (images stopped), ``output_stale``
        (images arrive, none was processed for as long: all rejected) or ``ok``."""
        st = self._stats
        if not st.last_input:
            return "waiting"
        now = time.monotonic()
        limit = self.stale_after_s()
        if now - st.last_input > limit:
            return "input_stale"
        if now - (st.last_processed or st.first_input) > limit:
            return "output_stale"
        return "ok"

    def _check_health(self) -> None:
        """Watchdog (steady-clock timer, and after a frame while unhealthy): on a change of
        :meth:`health`, log it and publish /diagnostics now rather than at the next period."""
        h = self.health()
        if h == self._health:
            return
        old, self._health = self._health, h
        status = self.diagnostics()
        # (one logger call per severity: rclpy refuses a second severity at one call site)
        if h in ("input_stale", "output_stale"):
            self._stats.count("stale_events")
            self.get_logger().error(status.message)
        elif old != "waiting":
            self.get_logger().info(f"{status.message} again (was: {old.replace('_', ' ')})")
        self._publish_diagnostics(new_window=False, status=status)

    def diagnostics(self) -> DiagnosticStatus:
        """The current diagnostics status (also published on /diagnostics)."""
        st = self._stats
        now = time.monotonic()
        age = now - st.last_input if st.last_input else float("nan")
        status = DiagnosticStatus()
        status.name = f"{self.get_fully_qualified_name()}: time-to-impact pipeline"
        status.hardware_id = self._last_frame_id or self.get_fully_qualified_name()
        calibration = self.frames.calibration
        values = self._diagnostic_values(max(1e-6, now - st.window_start), age, calibration)
        status.values = [KeyValue(key=k, value=val) for k, val in values.items()]
        status.level, status.message = self._diagnostic_level(
            age, calibration, values["calibration_mismatch"])
        return status

    def _diagnostic_values(self, period: float, age: float,
                           calibration: CalibrationChoice) -> dict[str, str]:
        """The diagnostics' key/values: rates over the window of ``period`` s, counters, the
        input ``age`` s, parameters and ``calibration``."""
        st = self._stats
        w = st.window
        times = np.asarray(st.proc_ms, dtype=float)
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
            "input_age_s": f"{age:.3f}",
            "input_interval_ms": f"{self.expected_interval_s() * 1e3:.2f}",
            "stale_after_s": f"{self.stale_after_s():.3f}",
            "stale_events": str(st.total["stale_events"]),
            "warm_up_s": f"{self.warm_up_s:.3f}",
            "parameter_changes": str(st.total["parameter_changes"]),
            "parameter_errors": str(st.total["parameter_errors"]),
            "rebuild_compile_fallbacks": str(st.total["rebuild_compile_fallbacks"]),
            **self._rotation_diagnostics(),
            "last_parameter_error": st.last_parameter_error,
            "last_rebuild_ms": f"{self.last_rebuild_ms:.1f}",
            "algorithm": str(self.pipeline.algorithm),
            "receptive_fields": ",".join(rf.name for rf in self.frames.receptive_fields),
            "calibration": calibration.describe(),
            "calibration_source": calibration.source,
            "uncalibrated_receptive_fields": ",".join(calibration.uncalibrated),
            "no_flow_receptive_fields": ",".join(calibration.no_flow),
            "calibration_mismatch": ",".join(calibration.mismatched),
            # field-frames read WARNING for a view without texture (blank_contrast), and of
            # them those read MONITOR because the camera stood still (blank_needs_motion)
            "blank_view_field_frames": str(self.frames.blank_frames),
            "blank_view_still_field_frames": str(self.frames.still_blank_frames),
        }
        for encoding, n in sorted(st.by_encoding.items()):
            values[f"frames.{encoding}"] = str(n)
        for reason, n in sorted(st.rejected.items()):
            values[f"rejected.{reason}"] = str(n)
        for reason, n in sorted(st.handled.items()):
            values[f"handled.{reason}"] = str(n)
        return values

    def _rotation_diagnostics(self) -> dict[str, str]:
        """The rotation compensation's diagnostics: sources, samples, frames per source."""
        gyro = self._gyro
        return {
            "yaw_compensation": f"on ({self._rotation_topics()})" if self._frame_yaw else "off",
            "rotation_source": str(self.frames.values["rotation_source"]),
            "odometry_received": str(self.odometry_received),
            "odometry_rejected": str(self.odometry_rejected),
            "imu_received": str(self.imu_received),
            "imu_rejected": str(self.imu_rejected),
            "gyro_bias_rad_s": "nan" if gyro is None else f"{gyro.bias.bias_rad_s:.6f}",
            "gyro_still_s": "nan" if gyro is None else f"{gyro.bias.still_s:.2f}",
            "frames_rotation_imu": str(self._rotation_used["imu"]),
            "frames_rotation_odom": str(self._rotation_used["odom"]),
            "frames_uncompensated": str(self._stats.total["uncompensated"]),
        }

    def _diagnostic_level(self, age: float, calibration: CalibrationChoice,
                          mismatched: str) -> tuple[bytes, str]:
        """(level, message) of the diagnostics, the worst condition first; ``age`` is the
        input's age (s), ``mismatched`` the receptive fields fitted for other parameters."""
        st = self._stats
        w = st.window
        health = self.health()
        if st.rejected.get("internal_error") and w["rejected"]:
            return DiagnosticStatus.ERROR, "frames failing"
        if health == "waiting":
            return DiagnosticStatus.WARN, "no input images yet"
        if health == "input_stale":
            return DiagnosticStatus.ERROR, (
                f"input stale: no image for {age:.2f} s (expected every "
                f"{self.expected_interval_s() * 1e3:.0f} ms); no estimates")
        if health == "output_stale":
            return DiagnosticStatus.ERROR, (f"no frame processed for {self.stale_after_s():.2f}"
                                            f" s; last rejection: {st.last_rejection}")
        if w["rejected"] or w["dropped"]:
            return DiagnosticStatus.WARN, (f"{w['rejected']} rejected, {w['dropped']} dropped "
                                           "frames")
        if w["uncompensated"]:
            return DiagnosticStatus.WARN, (f"{w['uncompensated']} frames without rotation "
                                           "compensation: rotation data stale or missing")
        if st.total["parameter_errors"] and st.last_parameter_error and \
                w["parameter_errors"]:
            return (DiagnosticStatus.WARN,
                    f"parameter change not applied: {st.last_parameter_error}")
        if calibration.mismatch:
            return (DiagnosticStatus.WARN,
                    f"calibration fitted for other parameters ({mismatched}): seconds off")
        return DiagnosticStatus.OK, "processing"

    def _publish_diagnostics(self, new_window: bool = True,
                             status: DiagnosticStatus | None = None) -> None:
        """Publish /diagnostics; the periodic call also starts a new rate window (an
        immediate one on a health change leaves the window running)."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status if status is not None else self.diagnostics()]
        self._pub_diag.publish(arr)
        if new_window:
            self._stats.window.clear()
            self._stats.window_start = time.monotonic()

    def destroy_node(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
            sys.setswitchinterval(self._switch_interval)
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ProcessorNode, "processor_node", args)


if __name__ == "__main__":
    sys.exit(main())

"""``camera_node``: an OpenCV/V4L2 camera, or the simulator, -> ``camera/image_raw``.

Publishes mono16 images holding ``bits``-bit data (12 for the paper's sensor), reliable QoS
(REP-2003), ``frame_id`` from the parameter, stamped at acquisition (when the grab returned).

- ``device`` set (``0`` or ``/dev/video0``): frames from ``cv2.VideoCapture``; colour frames
  are converted to grey, 8-bit data is scaled to ``bits`` bits. A device that is missing or
  stops delivering is reported (log and ``/diagnostics``) and reopened every
  ``retry_period_s``; the node keeps running.
- ``device`` empty: the simulator (``sim_spec``, an :func:`ttimpact_ros.io.sources.open_source`
  spec; default a robot approaching textured posts), paced at ``rate_hz``, looping at its end.

A lifecycle node: ``configure`` opens the device (or simulator), ``activate`` starts
publishing, ``deactivate`` stops, ``cleanup`` releases the device. With ``autostart`` (the
default) it configures and activates itself; otherwise drive it through the standard
``~/change_state`` service.

Full-resolution sensors with the processor in another process: run the camera composed with
``unwrap_node`` (``ttimpact_composed --unwrap``). Each frame is then handed to the unwrap in
this process (``sink``: no serialisation, no copy) and only the 36 x 180 panorama crosses on
``camera/image_panorama``; ``camera/image_raw`` is published whenever something subscribes
to it (a recorder). A 4.7 MB frame across processes costs tens of milliseconds in Python
(docs/reliability_fullres.md).
"""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Iterator, Sequence

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from ttimpact_ros.io.sources import open_source

from . import qos
from .node_params import CAMERA_PARAMS
from .param_bridge import ParamBridge
from .replay_node import publish_image, to_stamp
from .spin import run_node


class DeviceError(RuntimeError):
    """The camera device cannot be opened or stopped delivering frames."""


class OpenCVDevice:
    """A ``cv2.VideoCapture`` frame grabber returning ``(acquisition_time_s, mono16 frame)``."""

    def __init__(self, device: str, *, width: int = 0, height: int = 0, fps: float = 0.0,
                 bits: int = 12) -> None:
        self._cv2 = cv2
        self.device = device
        self.bits = bits
        target: Any = int(device) if device.isdigit() else device
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            cap.release()
            raise DeviceError(f"cannot open camera device '{device}'")
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            cap.set(cv2.CAP_PROP_FPS, fps)
        self.cap = cap

    def read(self) -> tuple[float, np.ndarray]:
        cv2 = self._cv2
        if not self.cap.grab():
            raise DeviceError(f"camera device '{self.device}' delivered no frame")
        t = time.time()  # acquisition: the grab has returned
        ok, frame = self.cap.retrieve()
        if not ok or frame is None or frame.size == 0:
            raise DeviceError(f"camera device '{self.device}' returned an empty frame")
        if frame.ndim == 3:
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.shape[2] == 3 else \
                frame[:, :, 0]
        return t, to_mono16(frame, self.bits)

    def close(self) -> None:
        self.cap.release()


def to_mono16(frame: np.ndarray, bits: int) -> np.ndarray:
    """Frame as uint16 holding ``bits``-bit data (8-bit and float input rescaled)."""
    top = (1 << bits) - 1
    if frame.dtype == np.uint16:
        return frame
    if frame.dtype == np.uint8:
        return (frame.astype(np.uint32) * top // 255).astype(np.uint16)
    f = np.nan_to_num(np.asarray(frame, dtype=np.float32), nan=0.0)
    return (np.clip(f, 0.0, 1.0) * top + 0.5).astype(np.uint16)


class SimDevice:
    """The simulator as a camera, paced at ``rate_hz``.

    ``spec`` ``"posts"``: the robot driving its endless loop past textured posts
    (:func:`ttimpact_ros.sim.worlds.posts_world`), rendered frame by frame; any other spec is
    a ``sim`` frame source (:func:`ttimpact_ros.io.sources.open_source`, e.g. ``sim:rail``),
    restarted at its end. Frame ``k`` is acquired at simulated time ``k / rate_hz`` and
    stamped ``start + k / rate_hz`` (wall clock at the first frame): the world moves
    consistently with the stamps even when rendering cannot keep up with real time (it then
    falls behind the wall clock rather than skipping ahead).
    """

    def __init__(self, spec: str, *, rate_hz: float, bits: int, output: str) -> None:
        self.spec = spec
        self.rate_hz = float(rate_hz)
        self.bits = bits
        self.output = output
        self._k = 0
        self._start_wall = self._start_perf = 0.0
        self._it = self._frames()

    def _frames(self) -> Iterator[np.ndarray]:
        if self.spec in ("", "posts", "sim:posts"):
            # lazy: start-up time -- a camera driver with a device never needs the simulator
            from ttimpact_ros.sim.camera import AnnularCamera, PanoramicCamera
            from ttimpact_ros.sim.simulation import Simulation
            from ttimpact_ros.sim.worlds import posts_trajectory, posts_world

            cam = AnnularCamera() if self.output == "annular" else PanoramicCamera()
            sim = Simulation(posts_world(0), posts_trajectory(), n_frames=1 << 40,
                             fps=self.rate_hz, camera=cam)
            for f in sim.frames():
                yield f.raw
            return
        opts: dict[str, Any] = {"fps": self.rate_hz}
        if self.output == "annular":
            opts["raw"] = True
        src = open_source(self.spec, **opts)  # fails now on a bad spec
        while True:
            n = 0
            for _, frame in src:
                n += 1
                yield frame
            src.close()
            if n == 0:
                raise DeviceError(f"simulator '{self.spec}' produced no frames")
            src = open_source(self.spec, **opts)

    def read(self) -> tuple[float, np.ndarray]:
        frame = next(self._it)
        if self._k == 0:  # the clock starts with the first frame (scene set-up is slow)
            self._start_wall, self._start_perf = time.time(), time.perf_counter()
        t_sim = self._k / self.rate_hz
        self._k += 1
        left = self._start_perf + t_sim - time.perf_counter()
        if left > 0:
            time.sleep(left)
        return self._start_wall + t_sim, to_mono16(np.asarray(frame), self.bits)

    def close(self) -> None:
        self._it.close()


class CameraNode(LifecycleNode):
    """Camera driver as a lifecycle node; capture runs in a thread while active."""

    def __init__(self, node_name: str = "camera_node", *, sink: Any = None,
                 **kwargs: Any) -> None:
        """``sink``: an in-process consumer (``ProcessorNode.submit``) that gets every frame
        directly; the Image message is then built only for other subscribers."""
        super().__init__(node_name, **kwargs)
        self._sink = sink
        self.params = ParamBridge(self, CAMERA_PARAMS)
        self._device: Any = None
        self._pub: Any = None
        self._thread: threading.Thread | None = None
        self._run = threading.Event()
        self._lock = threading.Lock()
        self.published = 0
        self._errors = 0
        self._state = "unconfigured"
        self._last_error = ""
        self._diag = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS_TOPIC,
                                           qos.reliable_qos(10))
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self._window = (time.monotonic(), 0)
        if self.params["autostart"]:
            self.trigger_configure()
            self.trigger_activate()

    # -- lifecycle -------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._pub = self.create_lifecycle_publisher(
            Image, qos.IMAGE_TOPIC, qos.reliable_qos(10),
            qos_overriding_options=qos.overridable())
        self._open_device()  # a failure is retried by the capture loop, not fatal
        self._state = "configured"
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._run.set()
        self._thread = threading.Thread(target=self._capture, name="capture", daemon=True)
        self._thread.start()
        self._state = "active"
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_capture()
        self._state = "inactive"
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_capture()
        self._close_device()
        if self._pub is not None:
            self.destroy_lifecycle_publisher(self._pub)
            self._pub = None
        self._state = "unconfigured"
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_capture()
        self._close_device()
        self._state = "finalized"
        return TransitionCallbackReturn.SUCCESS

    # -- device ----------------------------------------------------------------------------
    def _open_device(self) -> bool:
        v = self.params.values
        with self._lock:
            if self._device is not None:
                return True
            try:
                if v["device"]:
                    self._device = OpenCVDevice(v["device"], width=v["width"],
                                                height=v["height"], fps=v["rate_hz"],
                                                bits=v["bits"])
                else:
                    self._device = SimDevice(v["sim_spec"], rate_hz=v["rate_hz"],
                                             bits=v["bits"], output=v["sim_output"])
                self.get_logger().info(f"camera opened: {v['device'] or v['sim_spec']}")
                self._last_error = ""
                return True
            except (DeviceError, OSError, ValueError) as exc:
                self._report(f"{exc}; retrying every {v['retry_period_s']:g} s")
                return False

    def _close_device(self) -> None:
        with self._lock:
            if self._device is not None:
                try:
                    self._device.close()
                finally:
                    self._device = None

    def _report(self, text: str) -> None:
        if text != self._last_error:
            self.get_logger().error(text)
        self._last_error = text
        self._errors += 1

    def _stop_capture(self) -> None:
        self._run.clear()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None

    def _capture(self) -> None:
        while self._run.is_set():
            if self._device is None and not self._open_device():
                self._run.wait(0)  # allow a prompt stop
                deadline = time.monotonic() + self.params["retry_period_s"]
                while self._run.is_set() and time.monotonic() < deadline:
                    time.sleep(0.02)
                continue
            try:
                t, frame = self._device.read()
            except (DeviceError, OSError, ValueError, StopIteration) as exc:
                self._report(f"camera lost: {exc}")
                self._close_device()
                continue
            header = Header(stamp=to_stamp(t), frame_id=self.params["frame_id"])
            pub = self._pub
            if pub is not None and self._run.is_set():
                publish_image(pub, self._sink, header, frame)
                self.published += 1
            if self.params.has_pending:
                self.params.take_pending()

    # -- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        t0, n0 = self._window
        now = time.monotonic()
        rate = (self.published - n0) / max(1e-6, now - t0)
        self._window = (now, self.published)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: camera",
                              hardware_id=self.params["device"] or "simulator")
        if self._last_error:
            st.level, st.message = DiagnosticStatus.ERROR, self._last_error
        elif self._state != "active":
            st.level, st.message = DiagnosticStatus.OK, self._state
        else:
            st.level, st.message = DiagnosticStatus.OK, "publishing"
        st.values = [KeyValue(key="state", value=self._state),
                     KeyValue(key="rate_hz", value=f"{rate:.2f}"),
                     KeyValue(key="frames_published", value=str(self.published)),
                     KeyValue(key="device_errors", value=str(self._errors))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(arr)

    def destroy_node(self) -> None:
        self._stop_capture()
        self._close_device()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(CameraNode, "camera_node", args)


if __name__ == "__main__":
    sys.exit(main())

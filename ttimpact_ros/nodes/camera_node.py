"""``camera_node``: an OpenCV/V4L2 camera, or the simulator, -> ``camera/image_raw``.

Publishes mono16 images holding ``bits``-bit data (12 for the paper's sensor), reliable QoS
(REP-2003), ``frame_id`` from the parameter, stamped at acquisition (when the grab returned).

- ``device`` set (``0`` or ``/dev/video0``): frames from ``cv2.VideoCapture``; colour frames
  are converted to grey, 8-bit data is scaled to ``bits`` bits. A device that is missing or
  stops delivering is reported (log and ``/diagnostics``) and reopened every
  ``retry_period_s``; the node keeps running.
- ``device`` empty: the simulator (``sim_spec``, an :func:`ttimpact_ros.io.sources.open_source`
  spec; default a robot approaching textured posts), paced at ``rate_hz``, looping at its end.
  With ``sim_spec: posts`` and ``sim_motion: cmd_vel`` the robot is a unicycle driven by
  ``geometry_msgs/Twist`` on ``cmd_vel`` (``linear.x``, ``angular.z``, clipped to
  ``sim_max_speed_m_s`` / ``sim_max_yaw_rate_rad_s``; it stops when no command is newer than
  ``cmd_vel_timeout_s`` of wall-clock time), integrated exactly over each frame interval of
  simulated time: the closed loop of ``ttimpact demo --closed-loop``. ``sim_odom_topic``
  publishes the simulated robot's true motion as ``nav_msgs/Odometry`` (one per frame, the
  frame's stamp; pose in ``sim_world`` in metres, twist in the camera frame), and
  ``sim_imu_topic`` (default ``/imu/data``) a simulated gyro on the robot as
  ``sensor_msgs/Imu`` (:mod:`ttimpact_ros.sim.imu`: bias and white noise; one sample per
  frame, averaging the turn over the frame interval and stamped at its middle). A step that
  would bring the camera closer than ``sim_robot_radius_m`` to a surface is a contact: the
  robot does not translate (a bumper), counted as ``sim_contacts`` in the diagnostics.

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

import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import Image, Imu
from std_msgs.msg import Header

from ttimpact_ros.core.schema import typed_settings
from ttimpact_ros.io.sources import open_source
from ttimpact_ros.io.topics import CMD_VEL_TOPIC

from . import qos
from .node_params import CAMERA_PARAMS, CameraSettings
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


@dataclass(frozen=True)
class SimState:
    """The simulated robot at one frame: planar pose (mm, rad) and twist (m/s, rad/s)."""

    x_mm: float
    y_mm: float
    heading_rad: float
    speed_m_s: float
    yaw_rate_rad_s: float


class UnicycleRobot:
    """A unicycle driven by velocity commands (thread-safe: commands arrive on the executor
    thread, :meth:`step` runs on the capture thread).

    A command holds until it is older than ``timeout_s`` (wall clock, ``time.monotonic``),
    then the robot stops: a dead controller must not leave it driving.
    """

    def __init__(self, x_mm: float, y_mm: float, heading_rad: float, *, timeout_s: float,
                 max_speed_m_s: float, max_yaw_rate_rad_s: float,
                 clearance_mm: Callable[[float, float], float] | None = None,
                 radius_mm: float = 0.0) -> None:
        """``clearance_mm(x, y)``: distance to the nearest surface; a step that would bring
        it below ``radius_mm`` (and lower than it is) is a contact: the robot does not
        translate (a bumper against a wall), it may still turn."""
        self.x_mm, self.y_mm, self.heading_rad = float(x_mm), float(y_mm), float(heading_rad)
        self._clearance = clearance_mm
        self.radius_mm = float(radius_mm)
        self.contacts = 0
        self.timeout_s = float(timeout_s)
        self.max_speed_m_s, self.max_yaw_rate_rad_s = float(max_speed_m_s), \
            float(max_yaw_rate_rad_s)
        self._cmd = (0.0, 0.0)
        self._cmd_t = -math.inf
        self._lock = threading.Lock()
        self.commands = 0

    def command(self, linear_m_s: float, angular_rad_s: float,
                received_s: float | None = None) -> None:
        v, w = float(linear_m_s), float(angular_rad_s)
        if not (math.isfinite(v) and math.isfinite(w)):
            return   # a NaN command is no command: the timeout stops the robot
        v = min(max(v, 0.0), self.max_speed_m_s)       # no reversing: the camera looks ahead
        w = min(max(w, -self.max_yaw_rate_rad_s), self.max_yaw_rate_rad_s)
        with self._lock:
            self._cmd = (v, w)
            self._cmd_t = time.monotonic() if received_s is None else float(received_s)
            self.commands += 1

    def current(self, now_s: float | None = None) -> tuple[float, float]:
        """The command in force (zero once it timed out)."""
        now = time.monotonic() if now_s is None else float(now_s)
        with self._lock:
            return self._cmd if now - self._cmd_t <= self.timeout_s else (0.0, 0.0)

    def step(self, dt_s: float, now_s: float | None = None) -> SimState:
        """Advance ``dt_s`` of simulated time under the current command (exact unicycle arc);
        returns the state at the start of the step (the pose the frame is rendered at)."""
        v, w = self.current(now_s)
        h = self.heading_rad
        d = v * 1000.0 * dt_s
        if abs(w) > 1e-9:
            r = d / (w * dt_s)
            x = self.x_mm + r * (math.sin(h + w * dt_s) - math.sin(h))
            y = self.y_mm - r * (math.cos(h + w * dt_s) - math.cos(h))
        else:
            x, y = self.x_mm + d * math.cos(h), self.y_mm + d * math.sin(h)
        if d > 0 and self._clearance is not None:
            after = self._clearance(x, y)
            if after < self.radius_mm and after < self._clearance(self.x_mm, self.y_mm):
                x, y, v = self.x_mm, self.y_mm, 0.0      # bumped: no translation
                self.contacts += 1
        state = SimState(self.x_mm, self.y_mm, self.heading_rad, v, w)
        self.x_mm, self.y_mm = x, y
        self.heading_rad = math.atan2(math.sin(h + w * dt_s), math.cos(h + w * dt_s))
        return state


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

    def __init__(self, spec: str, *, rate_hz: float, bits: int, output: str,
                 robot: UnicycleRobot | None = None) -> None:
        """``robot``: drive the posts world's robot by its commands instead of the loop."""
        self.spec = spec
        self.rate_hz = float(rate_hz)
        self.bits = bits
        self.output = output
        self.robot = robot
        self.state: SimState | None = None   # the robot at the last frame read (posts)
        if robot is not None and spec not in ("", "posts", "sim:posts"):
            raise ValueError(f"sim_motion 'cmd_vel' needs sim_spec 'posts', got '{spec}'")
        self._k = 0
        self._start_wall = self._start_perf = 0.0
        self._it = self._frames()

    def _frames(self) -> Iterator[np.ndarray]:
        if self.spec in ("", "posts", "sim:posts"):
            # lazy: start-up time -- a camera driver with a device never needs the simulator
            from ttimpact_ros.sim.camera import AnnularCamera, PanoramicCamera
            from ttimpact_ros.sim.simulation import Simulation
            from ttimpact_ros.sim.world_table import LIVE_WORLD, drive_world

            cam = AnnularCamera() if self.output == "annular" else PanoramicCamera()
            world = drive_world(LIVE_WORLD)
            traj = world.path()
            if self.robot is not None:
                # lazy: as above
                from ttimpact_ros.sim.motion import Pose2D
                from ttimpact_ros.sim.simulation import SimCamera

                capture = SimCamera(world.scene(0), camera=cam)
                dt = 1.0 / self.rate_hz
                k = 0
                while True:
                    st = self.robot.step(dt)
                    self.state = st
                    yield capture.capture(Pose2D(st.x_mm, st.y_mm, st.heading_rad), k * dt, k)
                    k += 1
            sim = Simulation(world.scene(0), traj, n_frames=1 << 40,
                             fps=self.rate_hz, camera=cam)
            for f in sim.frames():
                t, dt = f.capture_t_s, 1.0 / self.rate_hz
                h1 = traj.pose(t + dt).heading_rad
                turn = math.atan2(math.sin(h1 - f.pose.heading_rad),
                                  math.cos(h1 - f.pose.heading_rad))
                self.state = SimState(f.pose.x_mm, f.pose.y_mm, f.pose.heading_rad,
                                      traj.speed_mm_s(t) / 1000.0, turn / dt)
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
        #: the parameters in force (a new snapshot at the frame boundary after a live change)
        self.settings = typed_settings(CameraSettings, self.params.values)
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
        v = self.settings
        self.robot: UnicycleRobot | None = None
        self._cmd_sub = self._odom_pub = self._imu_pub = None
        if not v.device and v.sim_motion == "cmd_vel":
            # lazy: start-up time -- only the simulator's closed loop needs its world
            from ttimpact_ros.sim.clearance import clearance_mm
            from ttimpact_ros.sim.world_table import LIVE_WORLD, drive_world

            world = drive_world(LIVE_WORLD)
            start = world.path().pose(0.0)
            scene = world.scene(0)
            self.robot = UnicycleRobot(start.x_mm, start.y_mm, start.heading_rad,
                                       timeout_s=v.cmd_vel_timeout_s,
                                       max_speed_m_s=v.sim_max_speed_m_s,
                                       max_yaw_rate_rad_s=v.sim_max_yaw_rate_rad_s,
                                       clearance_mm=lambda x, y: clearance_mm(scene, x, y),
                                       radius_mm=v.sim_robot_radius_m * 1000.0)
            self._cmd_sub = self.create_subscription(Twist, CMD_VEL_TOPIC, self._on_cmd_vel,
                                                     qos.reliable_qos(10))
        if not v.device and v.sim_odom_topic:
            self._odom_pub = self.create_publisher(Odometry, v.sim_odom_topic,
                                                   qos.reliable_qos(10))
        if not v.device and v.sim_imu_topic:
            # lazy: start-up time -- as the world above
            from ttimpact_ros.sim.imu import SimGyro

            self._gyro = SimGyro()
            self._imu_pub = self.create_publisher(Imu, v.sim_imu_topic, qos.sensor_qos(50))
        if v.autostart:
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
        v = self.settings
        with self._lock:
            if self._device is not None:
                return True
            try:
                if v.device:
                    self._device = OpenCVDevice(v.device, width=v.width,
                                                height=v.height, fps=v.rate_hz,
                                                bits=v.bits)
                else:
                    self._device = SimDevice(v.sim_spec, rate_hz=v.rate_hz,
                                             bits=v.bits, output=v.sim_output,
                                             robot=self.robot)
                self.get_logger().info(f"camera opened: {v.device or v.sim_spec}")
                self._last_error = ""
                return True
            except (DeviceError, OSError, ValueError) as exc:
                self._report(f"{exc}; retrying every {v.retry_period_s:g} s")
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
                deadline = time.monotonic() + self.settings.retry_period_s
                while self._run.is_set() and time.monotonic() < deadline:
                    time.sleep(0.02)
                continue
            try:
                t, frame = self._device.read()
            except (DeviceError, OSError, ValueError, StopIteration) as exc:
                self._report(f"camera lost: {exc}")
                self._close_device()
                continue
            header = Header(stamp=to_stamp(t), frame_id=self.settings.frame_id)
            pub = self._pub
            if pub is not None and self._run.is_set():
                publish_image(pub, self._sink, header, frame)
                self.published += 1
                self._publish_odometry(header)
                self._publish_imu(header)
            if self.params.has_pending:
                self.params.take_pending()
                self.settings = typed_settings(CameraSettings, self.params.values)

    # -- simulated robot -------------------------------------------------------------------
    def _on_cmd_vel(self, msg: Twist) -> None:
        if self.robot is not None:
            self.robot.command(msg.linear.x, msg.angular.z)

    def _publish_odometry(self, header: Header) -> None:
        st = getattr(self._device, "state", None)
        if self._odom_pub is None or st is None:
            return
        odom = Odometry()
        odom.header.stamp = header.stamp
        odom.header.frame_id = "sim_world"
        odom.child_frame_id = header.frame_id
        odom.pose.pose.position.x = st.x_mm / 1000.0
        odom.pose.pose.position.y = st.y_mm / 1000.0
        odom.pose.pose.orientation.z = math.sin(st.heading_rad / 2.0)
        odom.pose.pose.orientation.w = math.cos(st.heading_rad / 2.0)
        odom.twist.twist.linear.x = st.speed_m_s
        odom.twist.twist.angular.z = st.yaw_rate_rad_s
        self._odom_pub.publish(odom)

    def _publish_imu(self, header: Header) -> None:
        """The simulated gyro's sample over the frame interval the state's twist holds for
        (from this frame to the next), stamped at its middle."""
        st = getattr(self._device, "state", None)
        if self._imu_pub is None or st is None:
            return
        dt = 1.0 / self.settings.rate_hz
        w = self._gyro.measure((0.0, 0.0, st.yaw_rate_rad_s), dt)
        msg = Imu()
        stamp_ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec + int(dt * 5e8)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = header.frame_id
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = \
            (float(x) for x in w)
        var = self._gyro.spec.noise_density ** 2 / dt
        msg.angular_velocity_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
        msg.orientation_covariance[0] = -1.0             # REP-145: no orientation
        msg.linear_acceleration_covariance[0] = -1.0     # nor acceleration
        self._imu_pub.publish(msg)

    # -- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        t0, n0 = self._window
        now = time.monotonic()
        rate = (self.published - n0) / max(1e-6, now - t0)
        self._window = (now, self.published)
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: camera",
                              hardware_id=self.settings.device or "simulator")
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
        if self.robot is not None:
            st.values += [KeyValue(key="sim_cmd_vel_received", value=str(self.robot.commands)),
                          KeyValue(key="sim_contacts", value=str(self.robot.contacts))]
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

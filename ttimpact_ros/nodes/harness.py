"""Multi-process harness for the node tests, the benchmark and the demo.

- :class:`NodeProcess`: one node (``processor``, ``replay``, ``camera``, ``composed``) as a
  child process of ``sys.executable`` (it inherits the environment: DDS loopback settings and
  ``ROS_DOMAIN_ID`` come from the caller, never from here), with a hard stop (SIGINT, then
  SIGKILL) that always reaps it.
- :class:`Probe`: an rclpy node on its own context and executor thread in the calling process,
  to publish images, collect messages and call parameter services of other processes
  (:class:`ParamClient` keeps its service clients, for calls at a high rate);
- :class:`ImageStream`: a camera stand-in, publishing frames at a steady rate from a thread,
  that can pause (a stalled camera) and records what it published when.
"""
from __future__ import annotations

import array
import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.srv import (DescribeParameters, GetParameters, SetParameters,
                                SetParametersAtomically)
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import qos_profile_parameters
from rclpy.signals import SignalHandlerOptions
from scipy.ndimage import gaussian_filter1d, map_coordinates
from sensor_msgs.msg import Image

from ttimpact_ros.io.recording import RecordingWriter
from ttimpact_ros.io.topics import DEFAULT_FRAME_ID
from ttimpact_ros.processing.processor_schema import yaml_value

REPO = Path(__file__).resolve().parents[2]
MODULES = {
    "processor": "ttimpact_ros.nodes.processor_node",
    "replay": "ttimpact_ros.nodes.replay_node",
    "camera": "ttimpact_ros.nodes.camera_node",
    "composed": "ttimpact_ros.nodes.composed",
    "scan": "ttimpact_ros.nodes.scan_node",
    "avoidance": "ttimpact_ros.nodes.avoidance_node",
}


def ros_args(params: Mapping[str, Any] | None = None, *, params_file: str | Path | None = None,
             remap: Mapping[str, str] | None = None, name: str | None = None,
             log_level: str | None = None) -> list[str]:
    """``--ros-args`` list: parameters file first, then ``-p`` (the later wins)."""
    out = ["--ros-args"]
    if name:
        out += ["-r", f"__node:={name}"]
    if params_file:
        out += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        out += ["-p", f"{k}:={yaml_value(v)}"]
    for k, v in (remap or {}).items():
        out += ["-r", f"{k}:={v}"]
    if log_level:
        out += ["--log-level", log_level]
    return out


def _die_with_parent() -> None:
    """In the child before exec: SIGKILL it when the parent dies (a test run killed with
    SIGKILL cannot tear its fixtures down; this leaves no orphan nodes behind)."""
    try:
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


class NodeProcess:
    """A node in a child process; use as a context manager (always stopped and reaped)."""

    def __init__(self, kind: str, params: Mapping[str, Any] | None = None, *,
                 params_file: str | Path | None = None, args: Sequence[str] = (),
                 extra_ros_args: Sequence[str] = (), env: Mapping[str, str] | None = None,
                 log_dir: str | Path | None = None) -> None:
        self.kind = kind
        self.cmd = [sys.executable, "-m", MODULES[kind], *args,
                    *ros_args(params, params_file=params_file), *extra_ros_args]
        self.env = {**os.environ, **(env or {})}
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        log_dir = Path(log_dir) if log_dir else Path(tempfile.gettempdir())
        self.log_path = log_dir / f"ttimpact_{kind}_{os.getpid()}_{id(self):x}.log"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> "NodeProcess":
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=self.env, cwd=str(REPO),
                                     start_new_session=True, preexec_fn=_die_with_parent)
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self, timeout: float) -> int | None:
        assert self.proc is not None
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGINT, wait ``timeout``, then SIGKILL the whole process group; returns the rc."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(5.0)
        # the group may hold grandchildren (none expected); reap them too
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def kill(self) -> int | None:
        """SIGKILL the process group at once (a crash: no shutdown, no cleanup) and reap it;
        returns the rc (``-9``)."""
        if self.proc is None:
            return None
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(5.0)
        return self.proc.returncode

    def output(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def close(self) -> int | None:
        """:meth:`stop` and remove the log file."""
        rc = self.stop()
        try:
            self.log_path.unlink()
        except OSError:
            pass
        return rc

    def __enter__(self) -> "NodeProcess":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()


class Collector:
    """Messages of one subscription (thread-safe), with receive times (``time.time()``)."""

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self.times: list[float] = []
        self.subscription: Any = None
        self._cond = threading.Condition()

    def __call__(self, msg: Any) -> None:
        now = time.time()
        with self._cond:
            self.messages.append(msg)
            self.times.append(now)
            self._cond.notify_all()

    def __len__(self) -> int:
        return len(self.messages)

    def clear(self) -> None:
        with self._cond:
            self.messages.clear()
            self.times.clear()

    def trim(self, keep: int) -> None:
        """Forget all but the last ``keep`` messages."""
        with self._cond:
            del self.messages[:-keep or None], self.times[:-keep or None]

    def wait_for(self, pred: Callable[[list[Any]], bool] | int, timeout: float) -> bool:
        """Wait until ``pred(messages)`` (or ``len >= pred`` for an int) holds."""
        if isinstance(pred, int):
            n = pred
            pred = lambda msgs: len(msgs) >= n  # noqa: E731
        deadline = time.monotonic() + timeout
        with self._cond:
            while not pred(self.messages):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))
            return True


class Probe:
    """An rclpy node on a private context, spun in a background thread."""

    def __init__(self, name: str = "ttimpact_probe", *, args: Sequence[str] | None = None
                 ) -> None:
        self.context = Context()
        rclpy.init(context=self.context, args=args,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):  # noqa: BLE001 - shutdown races
            pass

    # -- topics ----------------------------------------------------------------------------
    def subscribe(self, msg_type: Any, topic: str, qos: Any = 10) -> Collector:
        c = Collector()
        c.subscription = self.node.create_subscription(msg_type, topic, c, qos)
        return c

    def wait_matched(self, *collectors: "Collector", timeout: float = 20.0,
                     settle: float = 0.3) -> bool:
        """Wait until each collector's subscription has matched a publisher, then ``settle``
        seconds more (the publisher side matches the reader at about the same time)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(c.subscription.get_publisher_count() > 0 for c in collectors):
                time.sleep(settle)
                return True
            time.sleep(0.02)
        return False

    def publisher(self, msg_type: Any, topic: str, qos: Any = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for_subscribers(self, pub: Any, n: int = 1, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pub.get_subscription_count() >= n:
                return True
            time.sleep(0.02)
        return False

    # -- parameters of another node --------------------------------------------------------
    def _call(self, srv_type: Any, name: str, request: Any, timeout: float) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {name} not available")
            fut = client.call_async(request)
            done = threading.Event()
            fut.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise TimeoutError(f"service {name} did not answer in {timeout} s")
            return fut.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node: str, values: Mapping[str, Any], timeout: float = 5.0
                       ) -> list[Any]:
        """SetParameters on ``node``; returns the ``SetParametersResult`` list."""
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self._call(SetParameters, f"{node}/set_parameters", req, timeout).results)

    def param_client(self, node: str) -> "ParamClient":
        """Persistent parameter-service clients of ``node`` (no discovery per call)."""
        return ParamClient(self, node)

    def get_parameters(self, node: str, names: Iterable[str], timeout: float = 5.0
                       ) -> dict[str, Any]:
        names = list(names)
        req = GetParameters.Request(names=names)
        res = self._call(GetParameters, f"{node}/get_parameters", req, timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def describe_parameters(self, node: str, names: Iterable[str], timeout: float = 5.0
                            ) -> list[Any]:
        req = DescribeParameters.Request(names=list(names))
        return list(self._call(DescribeParameters, f"{node}/describe_parameters", req,
                               timeout).descriptors)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001
            pass
        try:
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
        self._thread.join(5.0)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class ParamClient:
    """SetParameters / SetParametersAtomically clients of one node, created once (a client
    per call costs a discovery round, far too slow for a parameter storm), with the parameter
    services' own QoS (keep-last 1000): rclpy's default client QoS keeps 10 requests, so a
    client more than 10 unanswered requests ahead silently loses the oldest."""

    def __init__(self, probe: Probe, node: str, timeout: float = 10.0) -> None:
        self._probe = probe
        self._set = probe.node.create_client(SetParameters, f"{node}/set_parameters",
                                             qos_profile=qos_profile_parameters)
        self._atomic = probe.node.create_client(SetParametersAtomically,
                                                f"{node}/set_parameters_atomically",
                                                qos_profile=qos_profile_parameters)
        for c in (self._set, self._atomic):
            if not c.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"parameter services of {node} not available")

    def set_async(self, values: Mapping[str, Any], *, atomic: bool = False) -> Any:
        """Send the request and return its future at once (a client that does not wait for
        the answer before the next request); ``results(future)`` reads it."""
        srv, req = (self._atomic, SetParametersAtomically.Request()) if atomic else \
            (self._set, SetParameters.Request())
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return srv.call_async(req)

    @staticmethod
    def results(future: Any, timeout: float = 10.0) -> list[Any]:
        """The ``SetParametersResult`` list of a :meth:`set_async` future."""
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise TimeoutError("parameter service did not answer")
            time.sleep(0.005)
        res = future.result()
        return [res.result] if hasattr(res, "result") else list(res.results)

    def _call(self, client: Any, values: Mapping[str, Any], req: Any, timeout: float) -> Any:
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        fut = client.call_async(req)
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise TimeoutError(f"{client.srv_name} did not answer in {timeout} s")
        return fut.result()

    def set(self, values: Mapping[str, Any], *, atomic: bool = False, timeout: float = 5.0
            ) -> list[Any]:
        """The ``SetParametersResult`` list (one per parameter; one for an atomic call)."""
        if atomic:
            return [self._call(self._atomic, values, SetParametersAtomically.Request(),
                               timeout).result]
        return list(self._call(self._set, values, SetParameters.Request(), timeout).results)

    def close(self) -> None:
        for c in (self._set, self._atomic):
            self._probe.node.destroy_client(c)


class ImageStream:
    """A camera stand-in: publishes ``frame(i)`` as ``encoding`` at ``rate_hz`` from a thread,
    stamped with the wall clock at publication (as a driver stamps acquisition), on an
    absolute schedule (no drift; no busy-wait: the cores are shared). :meth:`pause` stops
    publishing (a stalled camera) until :meth:`resume`. ``sent`` lists ``(stamp_key,
    time.time() at publication)``, ``stamp_key`` being ``(sec, nanosec)`` of the stamp."""

    def __init__(self, pub: Any, frame: Callable[[int], np.ndarray], *, rate_hz: float = 100.0,
                 encoding: str = "mono16", frame_id: str = DEFAULT_FRAME_ID) -> None:
        self._pub, self._frame, self.period = pub, frame, 1.0 / rate_hz
        self.encoding, self.frame_id = encoding, frame_id
        self.sent: list[tuple[tuple[int, int], float]] = []
        self._lock = threading.Lock()
        self._run = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="image_stream", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        i = 0
        next_t = None
        while not self._stop.is_set():
            if not self._run.wait(0.05):
                next_t = None
                continue
            now = time.perf_counter()
            if next_t is None:
                next_t = now
            if now < next_t:
                time.sleep(min(next_t - now, 0.05))
                continue
            if now - next_t > 0.5:        # fell far behind (the process stalled): restart
                next_t = now
            t = time.time()
            msg = image(self._frame(i), self.encoding, t, self.frame_id)
            self._pub.publish(msg)
            with self._lock:
                self.sent.append(((msg.header.stamp.sec, msg.header.stamp.nanosec), t))
            i += 1
            next_t += self.period

    def start(self) -> "ImageStream":
        self._run.set()
        return self

    resume = start

    def pause(self) -> float:
        """Stop publishing; returns ``time.time()`` after the last frame went out."""
        self._run.clear()
        time.sleep(self.period * 2)   # let a frame in progress go out
        with self._lock:
            return self.sent[-1][1] if self.sent else time.time()

    def snapshot(self) -> list[tuple[tuple[int, int], float]]:
        with self._lock:
            return list(self.sent)

    def close(self) -> None:
        self._stop.set()
        self._run.set()
        self._thread.join(5.0)


def stamp_key(stamp: Any) -> tuple[int, int]:
    """``(sec, nanosec)`` of a stamp: an exact key to match estimates to images."""
    return int(stamp.sec), int(stamp.nanosec)


def image(arr: np.ndarray, encoding: str, stamp_s: float, frame_id: str = DEFAULT_FRAME_ID
          ) -> Any:
    """A ``sensor_msgs/Image`` of ``arr`` (height, width[, channels]) stamped ``stamp_s``
    (little-endian, packed rows)."""
    arr = np.ascontiguousarray(arr)
    msg = Image()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp_msg(stamp_s)
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(arr[0].nbytes)     # one row: width x channels x value size
    msg.data = array.array("B", arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes())
    return msg


def stamp_msg(t: float) -> Any:
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(999_999_999, int(round((t - sec) * 1e9))))


def stamp_s(stamp: Any) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


class MovingTexture:
    """Deterministic test input: a smooth random texture drifting across the 360 deg
    panorama (towards REAR, as when the camera moves forwards) at a speed that may ramp up
    over time: the optic flow of an approach, with motion energy rising frame by frame.

    ``frame(i)`` is a 36 x 180 float64 image in [0.2, 0.8].
    """

    def __init__(self, n_frames: int = 400, speed0_px: float = 0.05, speed1_px: float = 0.45,
                 seed: int = 1) -> None:
        rng = np.random.default_rng(seed)
        tex = gaussian_filter1d(rng.random((36, 720)), 2.0, axis=1, mode="wrap")
        self.texture = 0.2 + 0.6 * (tex - tex.min()) / (tex.max() - tex.min())
        self.n = int(n_frames)
        speeds = speed0_px + (speed1_px - speed0_px) * np.arange(self.n) / max(1, self.n)
        self.phase = np.cumsum(speeds)

    def frame(self, i: int) -> np.ndarray:
        c = (np.arange(180)[None, :] + self.phase[i % self.n]) * 4.0 % 720.0
        rows = np.broadcast_to(np.arange(36)[:, None], (36, 180))
        return map_coordinates(self.texture, [rows, np.broadcast_to(c, (36, 180))], order=1,
                               mode="grid-wrap")

    def mono16(self, i: int, bits: int = 12) -> np.ndarray:
        return np.round(self.frame(i) * ((1 << bits) - 1)).astype(np.uint16)

    def write_recording(self, path: str | Path, t0: float = 100.0, fps: float = 100.0) -> Path:
        with RecordingWriter(path, 180, 36, pixel_format="mono16", fps=fps) as w:
            for i in range(self.n):
                w.write(self.mono16(i), t0 + i / fps)
        return Path(path)


def latched_outputs(*topics: str, depth: int = 1000) -> dict[str, Any]:
    """QoS override parameters making the given publishers transient-local with a deep
    history, so a subscriber that discovers the node late (DDS discovery can take seconds on
    loaded machines) still receives everything. Subscribe with ``qos.latched_qos(depth)``."""
    out: dict[str, Any] = {}
    for t in topics:
        t = t if t.startswith("/") else "/" + t
        out[f"qos_overrides.{t}.publisher.durability"] = "transient_local"
        out[f"qos_overrides.{t}.publisher.depth"] = depth
    return out

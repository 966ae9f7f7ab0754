"""camera_node in its own process: mono16 12-bit images with frame_id and acquisition stamps;
lifecycle start/stop; a missing or lost device is reported and retried, never a crash."""
from __future__ import annotations

import time

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import NodeProcess, Probe, stamp_s  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_camera_probe")
    yield p
    p.close()


def _camera_status(diag, name="camera_node"):
    for m in reversed(diag.messages):
        for st in m.status:
            if name in st.name:
                return st
    return None


def test_missing_device_is_reported_and_retried(probe):
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
    with NodeProcess("camera", {"device": "/dev/ttimpact_no_such_camera",
                                "retry_period_s": 0.1}) as cam:
        assert diag.wait_for(lambda ms: (s := _camera_status(diag)) is not None
                             and int({kv.key: kv.value for kv in s.values}
                                     ["device_errors"]) >= 3, 20), cam.output()
        st = _camera_status(diag)
        assert st.level == DiagnosticStatus.ERROR and "cannot open" in st.message
        assert cam.alive()
        out = cam.output()
    assert "retrying" in out
    assert out.count("cannot open camera device") == 1  # reported once, not every retry


def test_video_device_publishes_12bit_mono16_and_survives_its_end(tmp_path, probe):
    import cv2
    path = str(tmp_path / "cam.avi")
    w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 100.0, (64, 48))
    if not w.isOpened():
        pytest.skip("OpenCV cannot write MJPG video here")
    for i in range(15):
        frame = np.zeros((48, 64, 3), np.uint8)
        frame[:, (i * 3) % 64:] = 200
        w.write(frame)
    w.release()
    img = probe.subscribe(Image, "camera/image_raw", qos.reliable_qos(200))
    with NodeProcess("camera", {"device": path, "frame_id": "cam_optical",
                                "retry_period_s": 0.05}) as cam:
        # more frames than the file holds: the device "was lost" at its end and reopened
        assert img.wait_for(40, 30), f"{len(img)} images\n{cam.output()}"
        assert cam.alive()
        out = cam.output()
    m = img.messages[-1]
    assert (m.encoding, m.width, m.height, m.header.frame_id) == ("mono16", 64, 48,
                                                                  "cam_optical")
    data = np.frombuffer(bytes(m.data), "<u2")
    assert data.max() <= 4095 and data.max() > 2000          # 12-bit data in 16-bit words
    lag = np.array(img.times) - np.array([stamp_s(x.header.stamp) for x in img.messages])
    assert np.all(lag > -0.01) and np.median(lag) < 2.0      # stamped at acquisition
    assert "camera lost" in out


@pytest.mark.slow
def test_lifecycle_start_stop(probe):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    img = probe.subscribe(Image, "camera/image_raw", qos.sensor_qos(10))
    with NodeProcess("camera", {"autostart": False, "rate_hz": 50.0}) as cam:
        def change(tid):
            req = ChangeState.Request()
            req.transition.id = tid
            return probe._call(ChangeState, "camera_node/change_state", req, 20.0).success

        state = probe._call(GetState, "camera_node/get_state", GetState.Request(), 20.0)
        assert state.current_state.label == "unconfigured"
        time.sleep(0.5)
        assert len(img) == 0
        assert change(Transition.TRANSITION_CONFIGURE)
        assert change(Transition.TRANSITION_ACTIVATE)
        assert img.wait_for(10, 30), cam.output()
        assert img.messages[-1].encoding == "mono16" and img.messages[-1].width == 180
        assert change(Transition.TRANSITION_DEACTIVATE)
        time.sleep(0.3)
        n = len(img)
        time.sleep(0.5)
        assert len(img) == n, "still publishing after deactivate"
        assert change(Transition.TRANSITION_ACTIVATE)
        assert img.wait_for(n + 5, 20)
        assert cam.alive()
        assert cam.stop() == 0

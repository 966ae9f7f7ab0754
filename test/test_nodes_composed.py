"""The composed entry point: replay (or camera) and processor in one process, one executor."""
from __future__ import annotations

import numpy as np
import pytest


from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

from ttimpact_ros.nodes.harness import (MovingTexture, NodeProcess, Probe,  # noqa: E402
                                        latched_outputs, stamp_s)

pytestmark = pytest.mark.ros


def test_replay_exits_at_end_when_asked(tmp_path):
    rec = MovingTexture(10).write_recording(tmp_path / "e.ttrec")
    with NodeProcess("replay", {"source": str(rec), "pace": "max", "shutdown_on_end": True,
                                "wait_for_subscriber": False, "start_delay_s": 0.0}) as rep:
        rc = rep.wait(30)
        assert rc == 0, rep.output()
        assert "end of file" in rep.output()


def test_composed_replay_processes_every_frame(tmp_path):
    n = 120
    rec = MovingTexture(n, 0.1, 0.4).write_recording(tmp_path / "r.ttrec", t0=10.0)
    with Probe("test_composed_probe") as probe:
        est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
        eof = probe.subscribe(UInt64, "replay/end_of_file", qos.latched_qos())
        with NodeProcess("composed", {
                "source": str(rec), "pace": "lockstep",
                "start_delay_s": 0.5, "frame_id": "composed_cam",
                "qos_overrides./camera/image_raw.subscription.reliability": "reliable",
                "qos_overrides./camera/image_raw.subscription.depth": 50,
                **latched_outputs("tti/estimate")},
                args=["--replay"]) as proc:
            # transient-local outputs: all estimates reach us however late we discover it
            assert eof.wait_for(1, 60), proc.output()
            assert est.wait_for(n, 20), f"{len(est)} of {n}\n{proc.output()}"
            out = proc.output()
            assert proc.stop() == 0, out
    stamps = np.array([stamp_s(m.header.stamp) for m in est.messages])
    np.testing.assert_allclose(stamps, 10.0 + np.arange(n) / 100.0, atol=2e-9)
    assert {m.header.frame_id for m in est.messages} == {"composed_cam"}
    assert "end of file" in out


@pytest.mark.slow
def test_composed_camera_simulator(tmp_path):
    with Probe("test_composed_cam_probe") as probe:
        est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.reliable_qos(1000))
        with NodeProcess("composed", {"rate_hz": 50.0}) as proc:
            assert est.wait_for(20, 40), proc.output()
            nodes = set(probe.node.get_node_names())
            assert {"camera_node", "processor_node"} <= nodes
            assert proc.alive()
        m = est.messages[-1]
        assert m.header.frame_id == "ttimpact_camera"
        names = [e.receptive_field for e in m.estimates]
        assert len(names) == 17 and "ahead" in names and "left" in names and "right" in names   # the ring

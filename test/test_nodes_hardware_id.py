"""Every node's /diagnostics status names its hardware (``DiagnosticStatus.hardware_id``), from
the first report on, before any input has arrived: the processor, scan_node and
avoidance_node their input's frame (the node's name until one arrives), the camera its device
(or ``simulator``). The frames once input arrives are tested with each node
(test_nodes_avoidance.py)."""
from __future__ import annotations

import contextlib

import pytest

pytest.importorskip("ttimpact_msgs.msg", reason="ttimpact_msgs not built")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import NodeProcess, Probe  # noqa: E402

pytestmark = pytest.mark.ros

NS = "/test_hwid"
#: node kind -> (fully qualified node name, the hardware_id it reports before any input)
EXPECTED = {
    "processor": (f"{NS}/processor_node", f"{NS}/processor_node"),
    "scan": (f"{NS}/scan_node", f"{NS}/scan_node"),
    "avoidance": (f"{NS}/avoidance_node", f"{NS}/avoidance_node"),
    "camera": (f"{NS}_camera/camera_node", "simulator"),
}


def _ids(diag) -> dict[str, set[str]]:
    """hardware_id values seen per node (by the status name's node part)."""
    out: dict[str, set[str]] = {}
    for m in diag.messages:
        for st in m.status:
            out.setdefault(st.name.split(":")[0], set()).add(st.hardware_id)
    return out


def test_every_node_reports_a_hardware_id_before_any_input():
    probe = Probe("test_hardware_id_probe")
    try:
        diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(200))
        with contextlib.ExitStack() as stack:
            nodes = []
            for kind in EXPECTED:
                # the camera in its own namespace: the processor must stay without images
                ns = f"{NS}_camera" if kind == "camera" else NS
                params = {"rate_hz": 5.0} if kind == "camera" else None
                nodes.append(stack.enter_context(NodeProcess(
                    kind, params, extra_ros_args=["-r", f"__ns:={ns}"])))
            names = {name for name, _ in EXPECTED.values()}
            ok = diag.wait_for(lambda ms: names <= set(_ids(diag)), 60)
            assert ok, (sorted(_ids(diag)), [n.output()[-2000:] for n in nodes])
            ids = _ids(diag)
            for kind, (name, want) in EXPECTED.items():
                assert ids[name] == {want}, (kind, ids[name])
            assert all(n.alive() for n in nodes)
    finally:
        probe.close()

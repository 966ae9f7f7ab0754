"""ttimpact_msgs: the built interface package, its constants, and the rosbags typestore.

The same .msg text registered in rosbags must give the identical RIHS01 type hash as the
rosidl build (the generated type description and a live publisher's endpoint info), and CDR
bytes serialised by rclpy must deserialise in rosbags to the same values.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MSGS = ("TimeToImpact", "TimeToImpactArray")

import ttimpact_msgs.msg as msg_mod  # noqa: E402


def _generated_hash(name: str) -> str:
    """RIHS01 hash from the rosidl-generated type description installed in the prefix."""
    for prefix in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        path = Path(prefix) / "share" / "ttimpact_msgs" / "msg" / f"{name}.json"
        if path.is_file():
            doc = json.loads(path.read_text())
            for h in doc["type_hashes"]:
                if h["type_name"] == f"ttimpact_msgs/msg/{name}":
                    return h["hash_string"]
    pytest.fail(f"generated type description of {name} not found")


#: The fields of the first release, in order; the direction fields were appended after
#: them (a compatible extension: none removed, renamed, retyped or moved).
ORIGINAL_FIELDS = {
    "receptive_field": "string", "azimuth_deg": "float", "elevation_deg": "float",
    "time_to_impact_s": "float", "motion_energy": "float", "confidence": "float",
    "level": "uint8",
}
APPENDED_FIELDS = {"flow_direction_deg": "float", "direction_agreement": "float"}


def test_fields_and_types():
    t = msg_mod.TimeToImpact.get_fields_and_field_types()
    assert t == {**ORIGINAL_FIELDS, **APPENDED_FIELDS}
    assert list(t) == [*ORIGINAL_FIELDS, *APPENDED_FIELDS]
    a = msg_mod.TimeToImpactArray.get_fields_and_field_types()
    assert a == {"header": "std_msgs/Header",
                 "estimates": "sequence<ttimpact_msgs/TimeToImpact>"}


def test_level_constants_match_estimator():
    from ttimpact_ros.processing import estimation as estimate

    T = msg_mod.TimeToImpact
    assert (T.LEVEL_UNKNOWN, T.LEVEL_CLEAR, T.LEVEL_MONITOR, T.LEVEL_WARNING, T.LEVEL_ALERT) \
        == (estimate.LEVEL_UNKNOWN, estimate.LEVEL_CLEAR, estimate.LEVEL_MONITOR,
            estimate.LEVEL_WARNING, estimate.LEVEL_ALERT)
    # ordered by urgency
    assert T.LEVEL_CLEAR < T.LEVEL_MONITOR < T.LEVEL_WARNING < T.LEVEL_ALERT


def test_inf_and_nan_survive_float32_fields():
    e = msg_mod.TimeToImpact(time_to_impact_s=math.inf, motion_energy=math.nan,
                             flow_direction_deg=math.nan, direction_agreement=math.nan)
    assert math.isinf(e.time_to_impact_s) and math.isnan(e.motion_energy)
    assert math.isnan(e.flow_direction_deg) and math.isnan(e.direction_agreement)


def test_rosbags_fields_keep_the_original_order():
    """The rosbags definition (offline bags) has the original fields first, in order."""
    from ttimpact_ros.io.typestore import msg_types

    fields = msg_types()["ttimpact_msgs/msg/TimeToImpact"][1]
    names = [f[0] for f in fields]
    assert names == [*ORIGINAL_FIELDS, *APPENDED_FIELDS]


@pytest.mark.parametrize("name", MSGS)
def test_rosbags_typestore_hash_equals_rosidl(name):
    from ttimpact_ros.io.typestore import typestore

    ts = typestore()
    assert ts.hash_rihs01(f"ttimpact_msgs/msg/{name}") == _generated_hash(name)


def test_typestore_reads_the_source_msg_files():
    from ttimpact_ros.io.typestore import msg_dir

    d = msg_dir()
    for name in MSGS:
        assert (d / f"{name}.msg").read_text() == \
            (REPO / "ttimpact_msgs" / "msg" / f"{name}.msg").read_text()


def test_cdr_roundtrip_rclpy_to_rosbags():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    from ttimpact_ros.io.typestore import typestore

    T, A = msg_mod.TimeToImpact, msg_mod.TimeToImpactArray
    msg = A(header=Header(frame_id="cam"), estimates=[
        T(receptive_field="left", azimuth_deg=90.0, elevation_deg=0.0, time_to_impact_s=2.5,
          motion_energy=0.125, confidence=0.75, level=T.LEVEL_WARNING,
          flow_direction_deg=-12.5, direction_agreement=0.25),
        T(receptive_field="front", azimuth_deg=0.0, time_to_impact_s=math.inf,
          level=T.LEVEL_CLEAR)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    ts = typestore()
    back = ts.deserialize_cdr(serialize_message(msg), "ttimpact_msgs/msg/TimeToImpactArray")
    assert back.header.frame_id == "cam" and back.header.stamp.sec == 12 \
        and back.header.stamp.nanosec == 345
    assert [e.receptive_field for e in back.estimates] == ["left", "front"]
    assert back.estimates[0].time_to_impact_s == 2.5 and back.estimates[0].level == 3
    assert back.estimates[0].confidence == 0.75
    assert back.estimates[0].flow_direction_deg == -12.5
    assert back.estimates[0].direction_agreement == 0.25
    assert math.isinf(back.estimates[1].time_to_impact_s)
    # and back again: rosbags bytes deserialise in rclpy
    from rclpy.serialization import deserialize_message
    again = deserialize_message(bytes(ts.serialize_cdr(back, "ttimpact_msgs/msg/"
                                                             "TimeToImpactArray")), A)
    assert again == msg


@pytest.mark.ros
def test_live_topic_type_hash_equals_rosbags():
    """A live publisher's advertised type hash is the one rosbags computes."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from ttimpact_ros.io.typestore import typestore

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("ttimpact_hash_probe", context=ctx)
        node.create_publisher(msg_mod.TimeToImpactArray, "tti/hash_probe", 1)
        infos = node.get_publishers_info_by_topic("/tti/hash_probe")
        assert infos, "publisher not visible to its own node"
        live = str(infos[0].topic_type_hash)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert live == typestore().hash_rihs01("ttimpact_msgs/msg/TimeToImpactArray")


def test_build_script_is_idempotent():
    """A second run finds the build current and does nothing (fast path for setup)."""
    script = REPO / "scripts" / "build_msgs.sh"
    assert os.access(script, os.X_OK), "scripts/build_msgs.sh must be executable"
    env = {**os.environ, "VENV": str(Path(sys.prefix))}
    for _ in range(2):  # the first run rebuilds if msg/ changed since the last build
        res = subprocess.run([str(script)], env=env, capture_output=True, text=True,
                             timeout=180)
        assert res.returncode == 0, res.stderr
    assert "up to date" in res.stdout

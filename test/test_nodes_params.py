"""Processor parameters: declared from the one schema, config/ generated from it, and live
set/get/reject through the SetParameters service from another process with visible effect.
"""
from __future__ import annotations

import math
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import yaml

from ttimpact_ros.core.schema import ALGORITHMS, SCHEMA, preset, typed_settings
from ttimpact_ros.nodes.node_params import (CAMERA_PARAMS, REPLAY_PARAMS, CameraSettings,
                                            ReplaySettings)
from ttimpact_ros.processing.processor_schema import (PROCESSOR_SCHEMA, check_processor_consistency,
                                            processor_defaults, yaml_value)
from ttimpact_ros.tools.parameter_files import processor_yaml

REPO = Path(__file__).resolve().parents[1]


# -- no ROS ---------------------------------------------------------------------------------
@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_config_yaml_in_sync_with_schema(algorithm):
    path = REPO / "config" / f"algorithm{algorithm}.yaml"
    assert path.read_text() == processor_yaml(algorithm), \
        f"{path} is stale: run `ttimpact params --write-config`"
    doc = yaml.safe_load(path.read_text())
    values = doc["processor_node"]["ros__parameters"]
    assert values == processor_defaults(algorithm)
    assert {k: values[k] for k in preset(algorithm)} == preset(algorithm)
    # floats stay floats (ROS parameters are strictly typed)
    for p in SCHEMA:
        if p.kind == "float":
            assert isinstance(values[p.name], float), p.name


def test_every_schema_entry_is_a_processor_parameter():
    names = [p.name for p in PROCESSOR_SCHEMA]
    assert len(names) == len(set(names))
    assert {p.name for p in SCHEMA} <= set(names)
    for p in PROCESSOR_SCHEMA:
        assert p.description
        p.validate(p.default if p.kind != "string_array" else list(p.default))


@pytest.mark.parametrize("value", [0.001, 1e-9, 3.0, 12345678901.5, True, 7, "a:b", ["x:1", "y"]])
def test_yaml_values_read_back_with_their_type(value):
    back = yaml.safe_load(f"v: {yaml_value(value)}")["v"]
    assert back == value and type(back) is type(value)


def test_consistency_rules():
    v = processor_defaults()
    check_processor_consistency(v)
    with pytest.raises(ValueError, match="level thresholds"):
        check_processor_consistency({**v, "level_alert_s": 9.0})
    with pytest.raises(ValueError, match="receptive field"):
        check_processor_consistency({**v, "receptive_fields": ["bad spec with spaces:x"]})
    with pytest.raises(ValueError, match="unique"):
        check_processor_consistency({**v, "receptive_fields": ["a:0", "a:90"]})
    with pytest.raises(ValueError):
        check_processor_consistency({**v, "calibration.K": v["calibration.A"]})
    with pytest.raises(ValueError, match="calibration_file"):
        check_processor_consistency({**v, "calibration_file": "/nonexistent/cal.yaml"})


# -- a live processor in another process ----------------------------------------------------
NODE = "processor_node"


@pytest.fixture(scope="module")
def live():
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import NodeProcess, Probe, latched_outputs

    params = {"qos_overrides./camera/image_raw.subscription.reliability": "reliable",
              "qos_overrides./camera/image_raw.subscription.depth": 100,
              **latched_outputs("tti/estimate"),
              "warmup_s": 0.0,
              "calibration_file": ""}   # the calibration.* curve, which the test changes live
    probe = Probe("test_params_probe")
    proc = NodeProcess("processor", params,
                       params_file=REPO / "config" / "algorithm3.yaml").start()
    try:
        est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
        pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(100))
        assert probe.wait_for_subscribers(pub, 1, 20), proc.output()
        assert probe.wait_matched(est, timeout=30), proc.output()
        yield probe, proc, pub, est
    finally:
        proc.close()
        probe.close()


class Feeder:
    """Feeds the moving texture with increasing stamps; returns the estimates it caused."""

    def __init__(self) -> None:
        from ttimpact_ros.nodes.harness import MovingTexture

        self.tex = MovingTexture(1000, 0.3, 0.3)
        self.i = 0

    def feed(self, probe, pub, est, n: int) -> list:
        from ttimpact_ros.nodes.harness import image, stamp_s

        first = 1000.0 + self.i / 100.0
        for _ in range(n):
            pub.publish(image(self.tex.mono16(self.i), "mono16", 1000.0 + self.i / 100.0))
            self.i += 1
            time.sleep(0.004)
        last = 1000.0 + (self.i - 1) / 100.0
        assert est.wait_for(lambda ms: any(abs(stamp_s(m.header.stamp) - last) < 1e-6
                                           for m in ms), 10), "processor stopped answering"
        return [m for m in est.messages if first - 1e-6 <= stamp_s(m.header.stamp) <= last + 1e-6]


@pytest.fixture(scope="module")
def feeder():
    return Feeder()


@pytest.mark.ros
def test_descriptors_from_schema(live):
    from rcl_interfaces.msg import ParameterType

    probe, *_ = live
    names = [p.name for p in PROCESSOR_SCHEMA]
    descs = {d.name: d for d in probe.describe_parameters(NODE, names)}
    for p in PROCESSOR_SCHEMA:
        d = descs[p.name]
        assert p.description in d.description, p.name
        assert d.read_only == p.read_only, p.name
        if p.kind == "float":
            assert d.type == ParameterType.PARAMETER_DOUBLE
            r = d.floating_point_range[0]
            assert (r.from_value, r.to_value, r.step) == (p.low, p.high, 0.0), p.name
        elif p.kind == "int":
            r = d.integer_range[0]
            assert (r.from_value, r.to_value) == (p.low, p.high), p.name
        elif p.kind == "choice":
            assert all(str(c) in d.additional_constraints for c in p.choices), p.name
    assert descs["algorithm"].read_only


@pytest.mark.ros
def test_params_file_and_get(live):
    probe, *_ = live
    got = probe.get_parameters(NODE, ["algorithm", "contrast_adaptation_enabled",
                                      "motion_adaptation_enabled", "pr_tau_s", "warmup_s"])
    assert got["algorithm"] == 3                       # from config/algorithm3.yaml
    assert got["contrast_adaptation_enabled"] is False and got["motion_adaptation_enabled"]
    assert got["pr_tau_s"] == preset(3)["pr_tau_s"]
    assert got["warmup_s"] == 0.0                      # -p after --params-file wins


@pytest.mark.ros
@pytest.mark.parametrize("name,value,reason", [
    ("lptc_fwhm_px", 100.0, "range"),                       # descriptor range
    ("lptc_fwhm_px", "wide", "type"),                        # wrong type
    ("ca_normaliser", "bogus", "ca_normaliser"),             # not a choice
    ("level_alert_s", 50.0, "level thresholds"),             # cross-parameter rule
    ("receptive_fields", ["left:90:0:2:8", "left:0"], "unique"),
    ("receptive_fields", ["front:zero"], "non-numeric"),
    ("calibration_file", "/nonexistent/cal.yaml", "calibration_file"),
    ("calibration.Q", -1.0, "range"),
    ("algorithm", 1, "read-only"),
    ("lens_file", "/tmp/x.yaml", "read-only"),
])
def test_bad_values_rejected_with_reason(live, name, value, reason):
    probe, *_ = live
    before = probe.get_parameters(NODE, [name])[name]
    res = probe.set_parameters(NODE, {name: value})
    assert len(res) == 1 and not res[0].successful
    assert reason.lower() in res[0].reason.lower(), res[0].reason
    assert probe.get_parameters(NODE, [name])[name] == before


@pytest.mark.ros
def test_live_changes_take_effect_at_frame_boundary(live, feeder):
    from ttimpact_msgs.msg import TimeToImpact

    probe, proc, pub, est = live
    base = feeder.feed(probe, pub, est, 60)
    assert base and all(len(m.estimates) == 17 for m in base)     # the ring + ahead

    def left_energy(msgs):
        return np.mean([next(e for e in m.estimates if e.receptive_field == "left")
                        .motion_energy for m in msgs[-20:]])

    e_base = left_energy(base)

    # pipeline parameter: a much smaller lamina gain cuts the motion energy
    res = probe.set_parameters(NODE, {"lmc_gain": 0.05})
    assert res[0].successful, res[0].reason
    assert probe.get_parameters(NODE, ["lmc_gain"])["lmc_gain"] == 0.05
    after = feeder.feed(probe, pub, est, 60)
    e_after = left_energy(after)
    assert e_after < 0.5 * e_base, (e_base, e_after)

    # receptive fields: the very next frame carries the new set, in order
    res = probe.set_parameters(NODE, {"receptive_fields": ["left:90:0:2:8", "front:0:0:4:8"]})
    assert res[0].successful, res[0].reason
    msgs = feeder.feed(probe, pub, est, 5)
    assert all([e.receptive_field for e in m.estimates] == ["left", "front"] for m in msgs)
    assert msgs[0].estimates[1].azimuth_deg == 0.0

    # calibration and levels: a curve that puts these energies at short times -> ALERT
    e_now = msgs[-1].estimates[0].motion_energy
    res = probe.set_parameters(NODE, {"calibration.A": 0.0, "calibration.K": 4.0 * e_now,
                                      "calibration.B": -1.0, "calibration.Q": 3.0,
                                      "level_monitor_s": 30.0, "level_warning_s": 20.0,
                                      "level_alert_s": 10.0})
    assert all(r.successful for r in res), [r.reason for r in res]
    msgs = feeder.feed(probe, pub, est, 10)
    tti = msgs[-1].estimates[0].time_to_impact_s
    assert math.isfinite(tti) and tti < 10.0
    assert msgs[-1].estimates[0].level == TimeToImpact.LEVEL_ALERT
    assert proc.alive()


@pytest.mark.ros
def test_debug_stage_images_switch_on_live(live, feeder):
    from sensor_msgs.msg import Image

    from ttimpact_ros.nodes import qos

    probe, proc, pub, est = live
    stage = probe.subscribe(Image, "tti/stages/photoreceptor", qos.reliable_qos(100))
    feeder.feed(probe, pub, est, 5)
    assert len(stage) == 0                                 # off by default
    assert probe.set_parameters(NODE, {"publish_stages": True})[0].successful
    deadline = time.monotonic() + 20
    while not len(stage) and time.monotonic() < deadline:  # the topic appears on first use
        feeder.feed(probe, pub, est, 5)
    assert len(stage), proc.output()
    m = stage.messages[-1]
    assert (m.encoding, m.width, m.height) == ("32FC1", 180, 36)
    assert probe.set_parameters(NODE, {"publish_stages": False})[0].successful


def test_the_node_settings_mirror_the_node_parameters() -> None:
    assert [f.name for f in fields(ReplaySettings)] == [p.name for p in REPLAY_PARAMS]
    s = typed_settings(ReplaySettings, {p.name: p.default for p in REPLAY_PARAMS})
    assert s.pace == "rate" and s.rate_factor == 1.0 and s.wait_for_subscriber is True
    assert [f.name for f in fields(CameraSettings)] == [p.name for p in CAMERA_PARAMS]
    c = typed_settings(CameraSettings, {p.name: p.default for p in CAMERA_PARAMS})
    assert c.rate_hz == 100.0 and c.sim_spec == "posts" and c.autostart is True
    with pytest.raises(KeyError):
        typed_settings(CameraSettings, {})

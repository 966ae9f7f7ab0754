"""unwrap_node: full-resolution annular frames -> the 36 x 180 working image, in the camera's
process (``ttimpact_composed --unwrap``) or on its own, for a processor in another process.

The contract: the panorama is exactly what the processor's own front end makes of the raw
frame, so the processor's estimates do not depend on where the unwrap ran; bad input is
rejected by the processor's rules and counted; the header is copied; ``image_raw`` stays
available beside the panorama.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.io.image_codec import image_to_array  # noqa: E402
from ttimpact_ros.io.recording import RecordingReader  # noqa: E402
from ttimpact_ros.io.topics import IMAGE_TOPIC, PANORAMA_TOPIC  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (NodeProcess, Probe, image,  # noqa: E402
                                        latched_outputs, stamp_s)
from ttimpact_ros.nodes.node_bench import (PANORAMA_REMAP, full_recording,  # noqa: E402
                                           reliable_input)
from ttimpact_ros.nodes.unwrap_node import PanoramaConverter  # noqa: E402
from ttimpact_ros.optics.lens import LensCalibration  # noqa: E402
from ttimpact_ros.processing.frame_processor import (FrameProcessor,  # noqa: E402
                                                     FrameRejected)
from ttimpact_ros.processing.processor_schema import processor_defaults  # noqa: E402

N_FULL = 16


@pytest.fixture(scope="module")
def full_rec(tmp_path_factory) -> Path:
    return full_recording(tmp_path_factory.mktemp("unwrap") / "full.ttrec", n=N_FULL)


@pytest.fixture(scope="module")
def raw_frames(full_rec) -> list[tuple[float, np.ndarray]]:
    with RecordingReader(full_rec) as r:
        return [(float(t), np.array(f)) for t, f in r]


def _processor() -> FrameProcessor:
    return FrameProcessor(processor_defaults())


def _same_estimates(a: list[dict], b: list[dict], dtype: type = np.float64) -> None:
    """Bit-identical estimates (``dtype`` float32 for message fields)."""
    assert [e["receptive_field"] for e in a] == [e["receptive_field"] for e in b]
    for ea, eb in zip(a, b):
        assert ea["level"] == eb["level"]
        for f in ("time_to_impact_s", "motion_energy", "confidence"):
            x, y = dtype(ea[f]), dtype(eb[f])
            assert (math.isnan(x) and math.isnan(y)) or x.tobytes() == y.tobytes(), f


# -- the conversion (no ROS) -----------------------------------------------------------------
@pytest.mark.parametrize("kind", ["mono16", "mono8", "32FC1"])
def test_panorama_is_the_processors_working_image(raw_frames, kind) -> None:
    conv = PanoramaConverter(LensCalibration.default())
    raw = raw_frames[3][1]
    native = {"mono16": raw, "mono8": (raw >> 4).astype(np.uint8),
              "32FC1": raw.astype(np.float32) / np.float32(4095)}[kind]
    pano = conv(native).copy()
    assert pano.shape == (36, 180) and pano.dtype == np.float32
    assert 0.0 <= pano.min() and pano.max() <= 1.0 and pano.std() > 0.05  # real texture
    direct = _processor().working_image(native)
    assert pano.tobytes() == direct.tobytes()
    # ... and the processor takes the 32FC1 panorama unchanged
    assert _processor().working_image(pano).tobytes() == direct.tobytes()


def test_estimates_do_not_depend_on_where_the_unwrap_ran(raw_frames) -> None:
    conv = PanoramaConverter(LensCalibration.default())
    on_raw, on_pano = _processor(), _processor()
    finite = 0
    for t, raw in raw_frames:
        a = on_raw.process(t, raw).estimates
        b = on_pano.process(t, conv(raw).copy()).estimates
        _same_estimates(a, b)
        finite += sum(math.isfinite(e["motion_energy"]) for e in a)
    assert finite >= len(raw_frames)          # the comparison covers real values


def test_bad_data_follows_the_processors_rules(raw_frames) -> None:
    conv = PanoramaConverter(LensCalibration.default(), mono16_bits=12)
    raw = raw_frames[0][1]
    # 16-bit data read as 12-bit: counted and clipped, as the processor does with the raw frame
    loud = (raw.astype(np.uint32) * 16).clip(0, 65535).astype(np.uint16)
    pano = conv(loud).copy()
    assert conv.clipped == 1 and pano.max() == 1.0
    direct = _processor()
    assert direct.working_image(loud).tobytes() == pano.tobytes()
    # float data are passed on unclipped, so the processor rejects them by its own rule
    hot = raw.astype(np.float32) / np.float32(1000)
    for bad, reason in ((hot, "out_of_range"),
                        (np.where(raw > 3000, np.nan, raw / 4095).astype(np.float32),
                         "non_finite")):
        with pytest.raises(FrameRejected) as on_raw:
            _processor().working_image(bad)
        with pytest.raises(FrameRejected) as on_pano:
            _processor().working_image(conv(bad).copy())
        assert on_raw.value.reason == on_pano.value.reason == reason
    for bad, reason in ((np.zeros((100, 100), np.uint16), "wrong_size"),
                        (np.zeros((1216, 1936, 3), np.uint8), "unsupported_encoding"),
                        (np.zeros((36, 180), np.int32), "unsupported_encoding"),
                        (np.zeros((0, 180), np.uint16), "empty")):
        with pytest.raises(FrameRejected) as r:
            conv(bad)
        assert r.value.reason == reason
    # other panoramas are resampled as the processor resamples them
    wide = np.ascontiguousarray(np.tile(np.linspace(0, 4095, 360, dtype=np.uint16), (72, 1)))
    assert conv(wide).tobytes() == _processor().working_image(wide).tobytes()


# -- in the camera's process, processor in another ---------------------------------------------
@pytest.mark.slow
@pytest.mark.ros
def test_composed_unwrap_feeds_a_processor_in_another_process(full_rec, raw_frames) -> None:
    n = len(raw_frames)
    with Probe("test_unwrap_probe") as probe:
        est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
        eof = probe.subscribe(UInt64, "replay/end_of_file", qos.latched_qos())
        raw = probe.subscribe(Image, IMAGE_TOPIC, qos.reliable_qos(50))  # a recorder
        with NodeProcess("processor", {**reliable_input(PANORAMA_TOPIC, 50),
                                       **latched_outputs("tti/estimate")},
                         extra_ros_args=PANORAMA_REMAP) as proc, \
                NodeProcess("composed", {"source": str(full_rec), "pace": "lockstep",
                                         "frame_id": "unwrap_cam", "start_delay_s": 2.0},
                            args=["--replay", "--unwrap"]) as cam:
            assert eof.wait_for(1, 90), cam.output() + proc.output()
            assert est.wait_for(n, 20), f"{len(est)} of {n}\n{proc.output()}"
            assert int(eof.messages[0].data) == n
            got = probe.get_parameters("processor_node", [
                "qos_overrides./camera/image_panorama.subscription.reliability"])
            assert got == {"qos_overrides./camera/image_panorama.subscription.reliability":
                           "reliable"}     # the override names the remapped topic
            time.sleep(0.5)
            assert cam.stop() == 0, cam.output()
    stamps = [stamp_s(m.header.stamp) for m in est.messages]
    np.testing.assert_allclose(stamps, [t for t, _ in raw_frames], atol=2e-9)
    assert {m.header.frame_id for m in est.messages} == {"unwrap_cam"}
    # the processor's estimates are those of processing the raw frames directly
    offline = _processor()
    for m, (t, frame) in zip(est.messages, raw_frames):
        ref = offline.process(t, frame).estimates
        live = [{"receptive_field": e.receptive_field, "level": e.level,
                 "time_to_impact_s": e.time_to_impact_s, "motion_energy": e.motion_energy,
                 "confidence": e.confidence} for e in m.estimates]
        _same_estimates([{k: r[k] for k in live[0]} for r in ref], live, np.float32)
    # image_raw is still published beside the panorama (the recorder matched within the
    # replay's start delay: allow it to have missed the first frames)
    assert len(raw) >= n // 2
    m = raw.messages[-1]
    assert (m.encoding, m.height, m.width, m.header.frame_id) == \
        ("mono16", 1216, 1936, "unwrap_cam")
    by_stamp = {t: f for t, f in raw_frames}
    assert np.array_equal(image_to_array(m), by_stamp[stamp_s(m.header.stamp)])


@pytest.mark.ros
def test_composed_camera_unwrap_publishes_the_panorama_and_warns_about_bits() -> None:
    with Probe("test_unwrap_cam_probe") as probe:
        pano = probe.subscribe(Image, PANORAMA_TOPIC, qos.reliable_qos(200))
        raw = probe.subscribe(Image, IMAGE_TOPIC, qos.reliable_qos(200))
        with NodeProcess("composed", {"rate_hz": 50.0, "bits": 10},
                         args=["--unwrap"]) as cam:
            assert pano.wait_for(20, 60), cam.output()
            assert raw.wait_for(5, 10), cam.output()
            assert {"camera_node", "unwrap_node"} <= set(probe.node.get_node_names())
            assert "processor_node" not in probe.node.get_node_names()
            assert "camera bits 10 != unwrap mono16_bits 12" in cam.output()
    pan = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in pano.messages}
    pairs = [(pan[k], m) for m in raw.messages
             if (k := (m.header.stamp.sec, m.header.stamp.nanosec)) in pan]
    assert len(pairs) >= 3
    for p, r in pairs:
        assert (p.encoding, p.height, p.width) == ("32FC1", 36, 180)
        assert p.header.frame_id == r.header.frame_id == "ttimpact_camera"
        # a 36 x 180 camera frame: the panorama is its intensity (mono16_bits 12 scaling)
        expected = image_to_array(r).astype(np.float32) * np.float32(1 / 4095)
        assert image_to_array(p).tobytes() == np.clip(expected, 0, 1).tobytes()


# -- on its own (a driver from another package) ----------------------------------------------
@pytest.mark.ros
def test_standalone_unwrap_node_republishes_and_counts_bad_input(raw_frames) -> None:
    conv = PanoramaConverter(LensCalibration.default())
    with Probe("test_unwrap_alone_probe") as probe:
        pano = probe.subscribe(Image, PANORAMA_TOPIC, qos.reliable_qos(50))
        diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(50))
        pub = probe.publisher(Image, IMAGE_TOPIC, qos.reliable_qos(20))
        with NodeProcess("unwrap", reliable_input(IMAGE_TOPIC, 20)) as node:
            assert probe.wait_matched(pano, diag, timeout=30), node.output()
            assert probe.wait_for_subscribers(pub, 1, 30), node.output()
            time.sleep(0.5)
            good = raw_frames[:4]
            sent = []
            for i, (t, frame) in enumerate(good):
                pub.publish(image(frame, "mono16", 500.0 + i * 0.01, frame_id="cam_x"))
                sent.append(frame)
                time.sleep(0.05)
                if i == 1:   # bad input between good frames
                    bad = image(np.zeros((36, 180), np.uint8), "mono8", 600.0)
                    bad.encoding = "8UC3"
                    pub.publish(bad)
                    pub.publish(image(np.zeros((100, 100), np.uint16), "mono16", 601.0))
            assert pano.wait_for(len(good), 20), node.output()

            def status() -> dict[str, str]:
                for m in reversed(diag.messages):
                    for st in m.status:
                        if st.name.endswith("unwrap"):
                            return {kv.key: kv.value for kv in st.values}
                return {}
            assert diag.wait_for(lambda _m: status().get("frames_received") == "6", 10), \
                status()
            s = status()
            assert node.alive()
    assert (s["frames_published"], s["frames_rejected"], s["rejected.unsupported_encoding"],
            s["rejected.wrong_size"], s["frames_dropped"]) == ("4", "2", "1", "1", "0")
    assert float(s["unwrap_time_ms_max"]) > 0
    for i, (m, frame) in enumerate(zip(pano.messages, sent)):
        assert (m.encoding, m.height, m.width, m.header.frame_id) == \
            ("32FC1", 36, 180, "cam_x")
        assert stamp_s(m.header.stamp) == pytest.approx(500.0 + i * 0.01, abs=1e-9)
        assert image_to_array(m).tobytes() == conv(frame).tobytes()

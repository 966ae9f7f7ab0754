"""Every camera encoding through the processor node (a separate process on real DDS).

One processor subscribes ``camera/image_raw`` (raw): a few frames of a moving texture in each
encoding of sensor_msgs/image_encodings the codec converts (colour, YUV 4:2:2, Bayer, 8 and
16 bit) must each be answered with an estimate and counted as ``frames.<encoding>`` in
/diagnostics, with no rejection; an unsupported encoding is a counted, logged rejection and
the node goes on. A second processor with ``image_transport: compressed``, its input topic
remapped, subscribes ``<remapped>/compressed`` as image_transport names it and decodes JPEG
and PNG (``frames.jpeg`` / ``frames.png``); a corrupt payload is a counted rejection.
The luminance values themselves are checked in test_io_codec_encodings.py.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

pytest.importorskip("ttimpact_msgs.msg", reason="ttimpact_msgs not built")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402

from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.io.image_codec import COLOUR_ENCODINGS  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (MovingTexture, NodeProcess, Probe, image,  # noqa: E402
                                        latched_outputs, stamp_msg, stamp_s)

pytestmark = pytest.mark.ros
FRAMES_PER_ENCODING = 3
RAW = ["mono8", "mono16", *COLOUR_ENCODINGS]
COMPRESSED = ["mono8; jpeg compressed mono8", "bgr8; jpeg compressed bgr8",
              "mono8; png compressed mono8", "rgb8; png compressed bgr8",
              "mono16; png compressed mono16"]
REMAPPED = "/cam/image"


def encode(gray01: np.ndarray, encoding: str) -> np.ndarray:
    """A [0, 1] gray image in the layout of ``encoding``: R = G = B = gray (16 bit: 12-bit
    data, as mono16), Bayer the gray mosaic, YUV 4:2:2 Y = gray with neutral chroma."""
    if encoding in ("mono8", "mono16"):
        wide = encoding == "mono16"
    else:
        dtype, channels, _ = COLOUR_ENCODINGS[encoding]
        wide = dtype.itemsize == 2
    gray = np.round(gray01 * (4095 if wide else 255)).astype(np.uint16 if wide else np.uint8)
    if encoding.startswith(("mono", "bayer")):
        return gray
    if channels == 2:
        chroma = np.full_like(gray, 128)
        y_first = encoding in ("yuyv", "yuv422_yuy2")
        return np.stack([gray, chroma] if y_first else [chroma, gray], axis=2)
    planes = [gray] * 3 + ([np.full_like(gray, 7)] if channels == 4 else [])
    return np.stack(planes, axis=2)


class Rig:
    """A processor, a probe publishing ``kind`` images on ``topic``, estimates, diagnostics."""

    def __init__(self, name: str, kind: type, topic: str, params: dict, remap: str = "") -> None:
        self.probe = self.proc = None
        try:
            self._start(name, kind, topic, params, remap)
        except BaseException:
            self.close()
            raise

    def _start(self, name: str, kind: type, topic: str, params: dict, remap: str) -> None:
        self.probe = Probe(name)
        self.proc = NodeProcess("processor", {
            f"qos_overrides.{topic}.subscription.reliability": "reliable",
            f"qos_overrides.{topic}.subscription.depth": 100,
            **latched_outputs("tti/estimate"), "diagnostics_period_s": 0.2, **params},
            extra_ros_args=["-r", f"camera/image_raw:={remap}"] if remap else ()).start()
        self.est = self.probe.subscribe(TimeToImpactArray, "tti/estimate",
                                        qos.latched_qos(1000))
        self.diag = self.probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(50))
        self.pub = self.probe.publisher(kind, topic, qos.reliable_qos(100))
        assert self.probe.wait_for_subscribers(self.pub, 1, 30), self.proc.output()
        assert self.probe.wait_matched(self.est, self.diag, timeout=30), self.proc.output()
        self.tex = MovingTexture(1000, 0.3, 0.3)
        self.t, self.i = 3000.0, 0

    def next_frame(self) -> tuple[np.ndarray, float]:
        self.i += 1
        self.t += 0.01
        return self.tex.frame(self.i), self.t

    def expect_estimates(self, stamps: list[float], timeout: float = 20.0) -> None:
        def answered(ms):
            got = {round(stamp_s(m.header.stamp), 6) for m in ms}
            return all(round(s, 6) in got for s in stamps)
        assert self.est.wait_for(answered, timeout), \
            f"no estimate for {stamps}\n{self.proc.output()[-3000:]}"
        assert self.proc.alive()

    def diagnostics(self, timeout: float = 5.0) -> dict[str, str]:
        """Values of a /diagnostics message published after this call."""
        n = len(self.diag)
        assert self.diag.wait_for(n + 2, timeout), "no /diagnostics"
        return {kv.key: kv.value for kv in self.diag.messages[-1].status[0].values}

    def close(self) -> None:
        for part in (self.proc, self.probe):
            if part is not None:
                part.close()


@pytest.fixture(scope="class")
def raw_rig():
    rig = Rig("test_encodings_raw", Image, "/camera/image_raw", {})
    try:
        yield rig
    finally:
        rig.close()


@pytest.fixture(scope="class")
def compressed_rig():
    rig = Rig("test_encodings_compressed", CompressedImage, f"{REMAPPED}/compressed",
              {"image_transport": "compressed"}, remap=REMAPPED)
    try:
        yield rig
    finally:
        rig.close()


def _compressed(gray01: np.ndarray, fmt: str, t: float) -> CompressedImage:
    source, rest = fmt.split("; ")
    wide = source == "mono16"
    gray = np.round(gray01 * (4095 if wide else 255)).astype(np.uint16 if wide else np.uint8)
    img = gray if source.startswith("mono") else np.stack([gray] * 3, axis=2)
    ok, buf = cv2.imencode(".png" if " png " in f" {rest} " else ".jpg", img)
    assert ok
    msg = CompressedImage()
    msg.header.stamp, msg.header.frame_id = stamp_msg(t), "ttimpact_camera"
    msg.format, msg.data = fmt, buf.tobytes()
    return msg


class TestRaw:
    @pytest.mark.parametrize("encoding", RAW)
    def test_each_encoding_is_processed_and_counted(self, raw_rig, encoding):
        before = raw_rig.diagnostics()
        stamps = []
        for _ in range(FRAMES_PER_ENCODING):
            frame, t = raw_rig.next_frame()
            raw_rig.pub.publish(image(encode(frame, encoding), encoding, t))
            stamps.append(t)
        raw_rig.expect_estimates(stamps)
        after = raw_rig.diagnostics()
        assert after.get(f"frames.{encoding}") == str(FRAMES_PER_ENCODING), after
        assert after["frames_rejected"] == before["frames_rejected"], after["last_rejection"]
        assert after["input_encoding"] == encoding

    def test_an_unsupported_encoding_is_a_counted_logged_rejection(self, raw_rig):
        before = raw_rig.diagnostics()
        frame, t = raw_rig.next_frame()
        raw_rig.pub.publish(image(encode(frame, "bgr8"), "8UC3", t))
        frame, t = raw_rig.next_frame()
        raw_rig.pub.publish(image(encode(frame, "rgb8"), "rgb8", t))
        raw_rig.expect_estimates([t])
        after = raw_rig.diagnostics()
        assert int(after["rejected.unsupported_encoding"]) == \
            int(before.get("rejected.unsupported_encoding", 0)) + 1
        assert after["last_rejection"].startswith("unsupported_encoding: Raw image topic "
                                                  "'/camera/image_raw' has unsupported "
                                                  "encoding '8UC3'"), after["last_rejection"]
        assert "unsupported encoding '8UC3'" in raw_rig.proc.output()
        assert "frames.8UC3" not in after


class TestCompressed:
    def test_subscribes_the_compressed_subtopic_of_the_remapped_input_only(self,
                                                                           compressed_rig):
        raw = compressed_rig.probe.publisher(Image, REMAPPED, qos.reliable_qos(10))
        plain = compressed_rig.probe.publisher(Image, "/camera/image_raw", qos.reliable_qos(10))
        assert compressed_rig.pub.get_subscription_count() == 1
        assert not compressed_rig.probe.wait_for_subscribers(raw, 1, 1.0)
        assert plain.get_subscription_count() == 0

    @pytest.mark.parametrize("fmt", COMPRESSED)
    def test_jpeg_and_png_are_processed_and_counted(self, compressed_rig, fmt):
        before = compressed_rig.diagnostics()
        codec = "png" if " png " in fmt else "jpeg"
        stamps = []
        for _ in range(FRAMES_PER_ENCODING):
            frame, t = compressed_rig.next_frame()
            compressed_rig.pub.publish(_compressed(frame, fmt, t))
            stamps.append(t)
        compressed_rig.expect_estimates(stamps)
        after = compressed_rig.diagnostics()
        assert int(after[f"frames.{codec}"]) == \
            int(before.get(f"frames.{codec}", 0)) + FRAMES_PER_ENCODING
        assert after["frames_rejected"] == before["frames_rejected"], after["last_rejection"]
        assert after["input_encoding"] == fmt

    @pytest.mark.parametrize("damage", ["corrupt", "unsupported_encoding"])
    def test_a_bad_payload_is_a_counted_rejection(self, compressed_rig, damage):
        before = compressed_rig.diagnostics()
        frame, t = compressed_rig.next_frame()
        bad = _compressed(frame, "mono8; jpeg compressed mono8", t)
        if damage == "corrupt":
            bad.data = bad.data[:40]                       # the header, no image
        else:
            bad.format = "16UC1; compressedDepth png"
        compressed_rig.pub.publish(bad)
        frame, t = compressed_rig.next_frame()
        compressed_rig.pub.publish(_compressed(frame, "mono8; png compressed mono8", t))
        compressed_rig.expect_estimates([t])
        after = compressed_rig.diagnostics()
        assert int(after[f"rejected.{damage}"]) == int(before.get(f"rejected.{damage}", 0)) + 1
        assert after["last_rejection"].startswith(damage), after["last_rejection"]

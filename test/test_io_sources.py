"""Frame sources (raw dumps, bags, video), the info/convert CLI and intensity scaling."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.io.bag import BagError, BagWriter, one_line
from ttimpact_ros.io.image_codec import UnsupportedEncoding
from ttimpact_ros.io.recording import RecordingWriter
from ttimpact_ros.io.sources import (BagSource, FrameSource, detect_kind, intensity_scale,
                                     open_source, to_float01)

REPO = Path(__file__).resolve().parents[1]
W, H = 24, 16
T0 = 1_700_000_000.123456


def frames(n: int, encoding: str = "mono16") -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    out = []
    for _ in range(n):
        if encoding == "mono16":
            out.append(rng.integers(0, 4096, (H, W), dtype=np.uint16))
        elif encoding == "mono8":
            out.append(rng.integers(0, 256, (H, W), dtype=np.uint8))
        else:
            out.append(rng.random((H, W), dtype=np.float32))
    return out


def cli(*args: str) -> subprocess.CompletedProcess:
    code = "import sys; from ttimpact_ros.tools.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          cwd=REPO, timeout=60)


# ----------------------------------------------------------------------------- scaling
def test_intensity_scale_and_to_float01():
    assert intensity_scale("mono16") == 1 / 4095
    assert intensity_scale(np.uint16, 16) == 1 / 65535
    assert intensity_scale("mono8") == 1 / 255 and intensity_scale("32FC1") == 1.0
    f = to_float01(np.array([[0, 4095]], np.uint16))
    assert f.dtype == np.float32 and f.tolist() == [[0.0, 1.0]]
    assert to_float01(np.array([[255]], np.uint8))[0, 0] == 1.0
    x = np.array([[0.25]], np.float32)
    assert to_float01(x) is x
    with pytest.raises(ValueError, match="bit_depth"):
        intensity_scale(np.uint8, 12)


def test_one_scaling_rule_is_bit_identical_everywhere():
    """io, the evaluation and the processor's rule all give ``float32(raw) * float32(1 /
    (2**bits - 1))``: a calibration fitted offline applies to the live node exactly."""
    from ttimpact_ros.core import intensity
    from ttimpact_ros.evaluate.frames import SCALE_12BIT

    assert to_float01 is intensity.to_float01 and intensity_scale is intensity.intensity_scale
    raw = np.arange(4096, dtype=np.uint16)
    ref = raw * np.float32(1.0 / 4095.0)            # uint16 * float32 -> float32 product
    assert SCALE_12BIT.dtype == np.float32 and SCALE_12BIT == np.float32(1.0 / 4095.0)
    assert to_float01(raw).tobytes() == ref.tobytes()
    assert to_float01(raw.astype(">u2")).tobytes() == ref.tobytes()
    assert (raw * SCALE_12BIT).tobytes() == ref.tobytes()
    # The processor node's factor (mono8 / mono16 with N bits / 32FC1), as a float64.
    for bits in range(8, 17):
        assert intensity_scale(np.uint16, mono16_bits=bits) == 1.0 / float((1 << bits) - 1)
        assert intensity_scale(np.uint8, mono16_bits=bits) == 1.0 / 255.0
        assert intensity_scale(np.float32, mono16_bits=bits) == 1.0
    # Rounding the float64 product instead differs in the last bit: the order matters.
    assert (raw / 4095.0).astype(np.float32).tobytes() != ref.tobytes()


def test_scaling_keeps_invalid_values_visible_unless_clipped():
    over = np.array([0, 4095, 8190], np.uint16)        # 8190: 13-bit data read as 12-bit
    assert to_float01(over).tolist() == [0.0, 1.0, np.float32(8190 * np.float32(1 / 4095))]
    assert to_float01(over, clip=True).tolist() == [0.0, 1.0, 1.0]
    x = np.array([-0.5, 0.5, 2.0], np.float32)
    assert to_float01(x) is x and to_float01(x, clip=True).tolist() == [0.0, 0.5, 1.0]
    out = np.empty(3, np.float32)
    assert to_float01(over, 13, out=out) is out
    np.testing.assert_array_equal(out, over * np.float32(1 / 8191))
    got = to_float01(np.array([50, 100, 4095], np.uint16), black_level=100, clip=True)
    np.testing.assert_allclose(got, [0.0, 0.0, 1.0], rtol=1e-6)    # 3995 * f32(1/3995)
    with pytest.raises(ValueError, match="black_level"):
        intensity_scale(np.uint16, 12, black_level=4095)
    with pytest.raises(ValueError, match="dtype"):
        intensity_scale(np.int16)


# ----------------------------------------------------------------------------- raw
@pytest.mark.parametrize("dtype,wire", [("uint16", "<u2"), ("uint16be", ">u2"),
                                        ("uint8", "u1"), ("float32", "<f4")])
def test_raw_dump(tmp_path, dtype, wire):
    enc = {"u1": "mono8", "<u2": "mono16", ">u2": "mono16", "<f4": "32FC1"}[wire]
    fr = frames(5, enc)
    p = tmp_path / "dump.raw"
    p.write_bytes(b"".join(f.astype(wire).tobytes() for f in fr) + b"\x01\x02\x03")
    src = open_source(p, width=W, height=H, dtype=dtype, fps=50.0)
    assert (src.kind, src.frames, src.encoding, src.fps) == ("raw", 5, enc, 50.0)
    assert any("trailing" in w for w in src.info.warnings)
    got = list(src)
    assert [t for t, _ in got] == [0.0, 0.02, 0.04, 0.06, 0.08]
    for (_, a), b in zip(got, fr):
        assert a.dtype.isnative
        np.testing.assert_array_equal(a, b)


def test_raw_dump_needs_size_and_rejects_nonsense(tmp_path):
    p = tmp_path / "d.raw"
    p.write_bytes(b"\0" * 100)
    with pytest.raises(ValueError, match="width and height"):
        open_source(p)
    with pytest.raises(ValueError, match="no complete"):
        open_source(p, width=W, height=H)
    with pytest.raises(ValueError, match="impossible"):
        open_source(p, width=0, height=H)
    with pytest.raises(ValueError, match="dtype"):
        open_source(p, width=2, height=2, dtype="int7")


# ----------------------------------------------------------------------------- bags
@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
@pytest.mark.parametrize("encoding", ["mono8", "mono16", "32FC1"])
def test_bag_round_trip_stamps_and_encodings(tmp_path, storage, encoding):
    fr = frames(6, encoding)
    stamps = [T0 + i * 0.01 for i in range(6)]
    with BagWriter(tmp_path / "bag", storage=storage) as w:
        for t, f in zip(stamps, fr):
            w.write_image("/cam", t, f)
    src = open_source(tmp_path / "bag")
    assert (src.kind, src.encoding, src.frames, src.width, src.height) == \
        ("bag", encoding, 6, W, H)
    assert src.info.topics == {"/cam": {"type": "sensor_msgs/msg/Image", "count": 6}}
    got = list(src)
    for (t, a), t0, b in zip(got, stamps, fr):
        assert abs(t - t0) < 1e-6
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert src.info.fps == pytest.approx(100.0, rel=1e-3)
    src.close()


def _image(ts, frame_bytes: bytes, *, encoding, step, big, h=H, w=W, sec=5, nsec=250):
    t = ts.types
    return t["sensor_msgs/msg/Image"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=nsec), frame_id="cam"),
        height=h, width=w, encoding=encoding, is_bigendian=big, step=step,
        data=np.frombuffer(frame_bytes, np.uint8).copy())


def test_bag_honours_step_and_big_endian_and_skips_foreign_messages(tmp_path):
    f = frames(1)[0]
    pad = 8
    be = b"".join(f[r].astype(">u2").tobytes() + b"\0" * pad for r in range(H))
    with BagWriter(tmp_path / "b.mcap") as w:
        ts = w.typestore
        w.write("/cam", _image(ts, be, encoding="mono16", step=W * 2 + pad, big=True), 1)
        w.write("/cam", _image(ts, b"\0" * (H * W * 3), encoding="rgb8", step=W * 3,
                               big=False, nsec=500), 2)
        w.write("/cam", _image(ts, b"\0" * 4, encoding="mono16", step=4, big=False, h=1, w=2,
                               nsec=700), 3)
    src = BagSource(tmp_path / "b")          # NAME.mcap wrote directory NAME
    got = list(src)
    assert len(got) == 1 and got[0][0] == pytest.approx(5.00000025)
    np.testing.assert_array_equal(got[0][1], f)
    assert len(src.skipped) == 2
    assert "in rgb8, stream is mono16" in src.skipped[0] and "'/cam'" in src.skipped[0]


def test_bag_first_message_in_unsupported_encoding_is_rejected_by_name(tmp_path):
    with BagWriter(tmp_path / "c3") as w:
        w.write("/color", _image(w.typestore, b"\0" * (H * W * 3), encoding="8UC3",
                                 step=W * 3, big=False), 1)
    with pytest.raises(UnsupportedEncoding, match=r"'/color'.*'8UC3'"):
        open_source(tmp_path / "c3")
    res = cli("info", str(tmp_path / "c3"), "--json")
    assert res.returncode == 2 and "8UC3" in res.stderr and "/color" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize("encoding", ["bgr8", "rgb16", "bayer_rggb8", "yuyv"])
def test_a_colour_bag_yields_its_luminance_as_the_processor_converts_it(tmp_path, encoding):
    """A colour, 16-bit colour, Bayer or YUV topic replays as its luminance: the frames the
    live processor would compute (image_to_luminance), mono8 or mono16, the recorded
    encoding named in the info."""
    from ttimpact_ros.io.image_codec import image_to_luminance

    rng = np.random.default_rng(3)
    deep = encoding.endswith("16")
    full = 4095 if deep else 255
    rgb = rng.integers(0, full, (H, W, 3)).astype(np.uint16 if deep else np.uint8)
    if encoding == "bgr8":
        data, step = rgb[..., ::-1].tobytes(), W * 3
    elif encoding == "rgb16":
        data, step = rgb.astype("<u2").tobytes(), W * 6
    elif encoding == "bayer_rggb8":
        data, step = rgb[..., 0].tobytes(), W
    else:                                         # yuyv: Y U Y V per pixel pair
        data, step = rng.integers(0, 255, (H, W * 2)).astype(np.uint8).tobytes(), W * 2
    with BagWriter(tmp_path / "c") as w:
        msgs = [_image(w.typestore, data, encoding=encoding, step=step, big=False, nsec=k)
                for k in range(3)]
        for k, m in enumerate(msgs):
            w.write("/cam", m, k + 1)
    src = open_source(tmp_path / "c")
    got = list(src)
    assert len(got) == 3 and not src.skipped
    assert src.info.encoding == ("mono16" if deep else "mono8")
    assert src.info.recorded_encoding == encoding
    assert src.info.to_dict()["recorded_encoding"] == encoding
    expect = image_to_luminance(msgs[0])
    for _, frame in got:
        np.testing.assert_array_equal(frame, expect)
    assert frame.dtype == (np.uint16 if deep else np.uint8) and frame.std() > 0


def test_bag_with_several_topics_and_a_custom_message_type(tmp_path):
    defs = {"test_msgs/msg/Estimate": "std_msgs/Header header\nfloat64 tti_s\nbool valid\n"}
    with BagWriter(tmp_path / "multi", msg_definitions=defs) as w:
        Est = w.typestore.types["test_msgs/msg/Estimate"]
        for i, f in enumerate(frames(3)):
            w.write_image("/a/image", 1.0 + i, f)
            w.write_image("/b/image", 1.0 + i, f)
        w.write_image("/b/image", 9.0, f)
        hdr = w.image_msg(1.0, f).header
        w.write("/tti/estimate", Est(header=hdr, tti_s=2.5, valid=True), 1.0)
    with pytest.raises(BagError, match="--topic"):
        open_source(tmp_path / "multi")
    with pytest.raises(BagError, match="not sensor_msgs"):
        open_source(tmp_path / "multi", topic="/tti/estimate")
    with pytest.raises(BagError, match="no topic"):
        open_source(tmp_path / "multi", topic="/nope")
    res = cli("info", str(tmp_path / "multi"), "--json", "--topic", "/b/image")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["frames"] == 4 and info["topic"] == "/b/image"
    assert set(info["topics"]) == {"/a/image", "/b/image", "/tti/estimate"}
    assert info["topics"]["/tti/estimate"] == {"type": "test_msgs/msg/Estimate", "count": 1}
    for key in ("kind", "width", "height", "frames", "duration_s", "fps", "encoding"):
        assert key in info
    # The custom message deserialises from the bag with its own embedded definition.
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / "multi"]) as r:
        conn = [c for c in r.connections if c.topic == "/tti/estimate"]
        (_, _, raw), = list(r.messages(connections=conn))
        assert r.deserialize(raw, conn[0].msgtype).tti_s == 2.5


def test_unreadable_bags_exit_with_one_line(tmp_path):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    (tmp_path / "x.db3").write_bytes(b"not sqlite at all" * 10)
    for p in (tmp_path / "broken", tmp_path / "x.db3", tmp_path / "missing"):
        res = cli("info", str(p))
        assert res.returncode == 2, (p, res.stderr)
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


# ----------------------------------------------------------------------------- video
def test_video_source(tmp_path):
    import cv2

    p = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W * 2, H * 2))
    assert vw.isOpened()
    for i in range(8):
        vw.write(np.full((H * 2, W * 2, 3), 30 * i, np.uint8))
    vw.release()
    src = open_source(p)
    assert (src.kind, src.width, src.height, src.encoding, src.fps) == \
        ("video", W * 2, H * 2, "mono8", 25.0)
    got = list(src)
    assert len(got) == 8 and src.frames == 8
    assert [round(t, 3) for t, _ in got] == [round(i / 25, 3) for i in range(8)]
    assert abs(int(got[5][1].mean()) - 150) <= 3


# ----------------------------------------------------------------------------- kinds, CLI
def test_detect_kind_and_errors(tmp_path):
    RecordingWriter(tmp_path / "noext", 2, 2).close()
    assert detect_kind(tmp_path / "noext") == "binary"            # by magic
    (tmp_path / "x.mp4").write_bytes(b"")
    assert detect_kind(tmp_path / "x.mp4") == "video"
    (tmp_path / "x.weird").write_bytes(b"abc")
    with pytest.raises(ValueError, match="unknown input kind"):
        open_source(tmp_path / "x.weird")
    with pytest.raises(ValueError, match="cannot open|no decodable"):
        open_source(tmp_path / "x.mp4")
    with pytest.raises(FileNotFoundError):
        open_source(tmp_path / "nothing.ttrec")
    src = open_source(f"raw:{tmp_path / 'x.weird'}", width=1, height=1, dtype="uint8")
    assert isinstance(src, FrameSource) and src.frames == 3


@pytest.mark.slow
def test_convert_recording_to_bags_and_back(tmp_path):
    fr = frames(30)
    with RecordingWriter(tmp_path / "a.ttrec", W, H, fps=100.0) as w:
        for i, f in enumerate(fr):
            w.write(f, T0 + i * 0.01)
    res = cli("convert", str(tmp_path / "a.ttrec"), str(tmp_path / "b.mcap"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "b" / "metadata.yaml").is_file()
    res = cli("convert", str(tmp_path / "b"), str(tmp_path / "c"), "--storage", "sqlite3")
    assert res.returncode == 0, res.stderr
    res = cli("convert", str(tmp_path / "c"), str(tmp_path / "d.ttrec"))
    assert res.returncode == 0, res.stderr
    got = list(open_source(tmp_path / "d.ttrec"))
    assert len(got) == 30
    for i, (t, f) in enumerate(got):
        assert abs(t - (T0 + i * 0.01)) < 1e-6
        np.testing.assert_array_equal(f, fr[i])
    res = cli("convert", str(tmp_path / "a.ttrec"), str(tmp_path / "d.ttrec"))
    assert res.returncode == 2 and "exists" in res.stderr          # never overwrites
    res = cli("convert", str(tmp_path / "d.ttrec"), str(tmp_path / "e.raw"), "--max-frames",
              "4")
    assert res.returncode == 0 and "--width 24 --height 16" in res.stderr
    raw = list(open_source(tmp_path / "e.raw", width=W, height=H))
    assert len(raw) == 4
    np.testing.assert_array_equal(raw[3][1], fr[3])
    info = json.loads(cli("info", str(tmp_path / "b"), "--json").stdout)
    assert info["kind"] == "bag" and info["frames"] == 30 and info["encoding"] == "mono16"
    assert info["duration_s"] == pytest.approx(0.29, abs=1e-6)


# ----------------------------------------------------------------------------- simulator
def test_sim_source_rail_and_wrapped_stream():
    src = open_source("sim", duration_s=0.03, distance_mm=300.0, fps=100.0)
    assert (src.kind, src.width, src.height, src.encoding, src.frames, src.bit_depth) == \
        ("sim", 180, 36, "mono16", 4, 12)
    got = list(src)
    assert [round(t, 3) for t, _ in got] == [0.0, 0.01, 0.02, 0.03]
    assert got[0][1].dtype == np.uint16 and got[0][1].max() <= 4095
    wrapped = open_source("sim", stream=((i * 0.5, f) for i, f in enumerate(frames(3, "mono8"))),
                          fps=2.0, frames=3)
    assert (wrapped.width, wrapped.height, wrapped.encoding, wrapped.frames) == \
        (W, H, "mono8", 3)
    assert [t for t, _ in wrapped] == [0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="scenario"):
        open_source("sim:nope")


def test_one_line_keeps_the_file_name_of_an_os_error(tmp_path):
    missing = tmp_path / "nope" / "x.ttrec"
    try:
        open(missing, "rb")
    except OSError as exc:
        text = one_line(exc)
    assert text == f"[Errno 2] No such file or directory: '{missing}'"
    assert one_line(ValueError("first line\nsecond")) == "first line"
    assert one_line(RuntimeError()) == "RuntimeError"

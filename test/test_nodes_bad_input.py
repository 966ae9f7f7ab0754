"""Bad input never kills the processor (a separate process on real DDS).

Each case is sent on camera/image_raw, then a valid frame: the processor must answer it
with an estimate. The rejections and handled stream restarts are counted in /diagnostics by
reason. Also: every accepted input kind (mono8 / mono16 / 32FC1, 36 x 180, panoramas, full
1936 x 1216 annular frames) is processed.
"""
from __future__ import annotations

import array

import numpy as np
import pytest


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from ttimpact_msgs.msg import TimeToImpactArray  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (MovingTexture, NodeProcess, Probe, image,  # noqa: E402
                                        latched_outputs, stamp_s)

pytestmark = pytest.mark.ros
NODE = "processor_node"


class Rig:
    def __init__(self) -> None:
        self.probe = Probe("test_bad_input_probe")
        self.proc = NodeProcess("processor", {
            "qos_overrides./camera/image_raw.subscription.reliability": "reliable",
            "qos_overrides./camera/image_raw.subscription.depth": 100,
            **latched_outputs("tti/estimate"),
            "diagnostics_period_s": 0.2}).start()
        self.est = self.probe.subscribe(TimeToImpactArray, "tti/estimate",
                                        qos.latched_qos(1000))
        self.diag = self.probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(50))
        self.pub = self.probe.publisher(Image, "camera/image_raw", qos.reliable_qos(200))
        assert self.probe.wait_for_subscribers(self.pub, 1, 20), self.proc.output()
        assert self.probe.wait_matched(self.est, self.diag, timeout=30), self.proc.output()
        assert self.diag.wait_for(1, 30), self.proc.output()
        self.tex = MovingTexture(1000, 0.3, 0.3)
        self.t = 2000.0
        self.i = 0

    def next_stamp(self) -> float:
        self.t += 0.01
        return self.t

    def valid(self, stamp: float | None = None) -> Image:
        self.i += 1
        return image(self.tex.mono16(self.i), "mono16",
                     self.next_stamp() if stamp is None else stamp)

    def send(self, msg: Image) -> None:
        self.pub.publish(msg)

    def expect_estimate(self, stamp: float, timeout: float = 10.0) -> TimeToImpactArray:
        ok = self.est.wait_for(lambda ms: any(abs(stamp_s(m.header.stamp) - stamp) < 1e-6
                                              for m in ms), timeout)
        assert ok, f"no estimate for stamp {stamp}: processor not answering\n" \
                   f"{self.proc.output()[-3000:]}"
        assert self.proc.alive()
        return next(m for m in self.est.messages if abs(stamp_s(m.header.stamp) - stamp) < 1e-6)

    def estimated(self, stamp: float) -> bool:
        return any(abs(stamp_s(m.header.stamp) - stamp) < 1e-6 for m in self.est.messages)

    def diagnostics(self, timeout: float = 5.0) -> dict[str, str]:
        """Values of a /diagnostics message published after this call."""
        n = len(self.diag)
        assert self.diag.wait_for(n + 2, timeout), "no /diagnostics"
        st = self.diag.messages[-1].status[0]
        return {kv.key: kv.value for kv in st.values} | {"_level": st.level,
                                                         "_message": st.message}

    def close(self) -> None:
        if self.proc is not None:
            self.proc.close()
        if self.probe is not None:
            self.probe.close()


@pytest.fixture(scope="module")
def rig():
    r = Rig.__new__(Rig)
    r.proc = r.probe = None
    try:
        r.__init__()
        for _ in range(5):  # warm: a valid stream is running
            m = r.valid()
            r.send(m)
        r.expect_estimate(r.t)
        yield r
    finally:
        r.close()


def _img(rig, arr, encoding, stamp=None, **fields):
    msg = image(arr, encoding, rig.next_stamp() if stamp is None else stamp)
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


def _case(rig, name):
    """Build the bad message of case ``name``; returns (message, expected counter key)."""
    good = rig.tex.mono16(rig.i + 1)
    if name == "unsupported_encoding":
        rgb = np.repeat(good[:, :, None].astype(np.uint8), 3, axis=2)
        m = _img(rig, good, "mono16")
        m.encoding, m.step = "8UC3", 180 * 3     # no channel order: not read as bgr8
        m.data = array.array("B", rgb.tobytes())
        return m, "rejected.unsupported_encoding"
    if name == "wrong_size":
        return _img(rig, np.zeros((50, 50), np.uint16), "mono16"), "rejected.wrong_size"
    if name == "malformed":
        m = _img(rig, good, "mono16")
        m.data = m.data[: len(m.data) // 2]         # data shorter than height x step
        return m, "rejected.malformed"
    if name == "step_too_small":
        return _img(rig, good, "mono16", step=100), "rejected.malformed"
    if name == "zero_sized":
        m = _img(rig, good, "mono16")
        m.height = m.width = m.step = 0
        m.data = array.array("B")
        return m, "rejected.empty"
    if name == "nan":
        f = rig.tex.frame(rig.i + 1).astype(np.float32)
        f[10, 20] = np.nan
        return _img(rig, f, "32FC1"), "rejected.non_finite"
    if name == "inf":
        f = rig.tex.frame(rig.i + 1).astype(np.float32)
        f[3, 3] = np.inf
        return _img(rig, f, "32FC1"), "rejected.non_finite"
    if name == "float_out_of_range":
        f = rig.tex.frame(rig.i + 1).astype(np.float32) * 3.0
        return _img(rig, f, "32FC1"), "rejected.out_of_range"
    if name == "duplicate_stamp":
        return _img(rig, good, "mono16", stamp=rig.t), "rejected.duplicate_stamp"
    if name == "time_backwards":
        return _img(rig, good, "mono16", stamp=rig.t - 0.05), "rejected.time_backwards"
    raise AssertionError(name)


@pytest.mark.parametrize("case", [
    "unsupported_encoding", "wrong_size", "malformed", "step_too_small", "zero_sized", "nan",
    "inf", "float_out_of_range", "duplicate_stamp", "time_backwards"])
def test_bad_frame_rejected_counted_and_next_frame_processed(rig, case):
    before = rig.diagnostics()
    bad, key = _case(rig, case)
    bad_stamp = stamp_s(bad.header.stamp)
    rig.send(bad)
    good = rig.valid()
    rig.send(good)
    rig.expect_estimate(stamp_s(good.header.stamp))
    after = rig.diagnostics()
    assert int(after.get(key, 0)) == int(before.get(key, 0)) + 1, (key, after)
    assert after["last_rejection"].startswith(key.split(".")[1]), after["last_rejection"]
    # rejections warn, they are not errors (between these sporadic frames the input is
    # stale, which is an error of its own: the processor is blind then)
    assert after["_level"] != b"\x02" or after["_message"].startswith("input stale"), after
    if case not in ("duplicate_stamp", "time_backwards"):  # (those stamps were used before)
        assert not rig.estimated(bad_stamp)


@pytest.mark.parametrize("jump", [+5.0, -5.0037])  # off the 10 ms grid: no stamp reused
def test_time_jump_restarts_the_pipeline(rig, jump):
    before = rig.diagnostics()
    rig.t += jump
    m = rig.valid()
    rig.send(m)
    first = rig.expect_estimate(stamp_s(m.header.stamp))
    after = rig.diagnostics()
    key = "handled.time_jump" if jump > 0 else "handled.time_reset"
    assert int(after.get(key, 0)) == int(before.get(key, 0)) + 1, after
    # a restart: warm-up starts again (confidence back to ~0)
    assert next(e for e in first.estimates if e.receptive_field == "left").confidence < 0.05
    m2 = rig.valid()
    rig.send(m2)
    rig.expect_estimate(stamp_s(m2.header.stamp))


def test_burst_of_frames(rig):
    """200 frames published back to back into a keep-last queue of 100: what DDS had to
    drop is counted as dropped, the newest frames are all processed, and the processor
    keeps answering."""
    before = rig.diagnostics()
    stamps = []
    for _ in range(200):
        m = rig.valid()
        stamps.append(stamp_s(m.header.stamp))
        rig.send(m)
    rig.expect_estimate(stamps[-1], timeout=30)
    after = rig.diagnostics()
    got = [s for s in stamps if rig.estimated(s)]
    dropped = int(after["frames_dropped"]) - int(before["frames_dropped"])
    received = int(after["frames_received"]) - int(before["frames_received"])
    missing = [i for i, s in enumerate(stamps) if not rig.estimated(s)]
    assert len(got) + dropped >= len(stamps) - 1, (received, dropped, missing)
    assert all(rig.estimated(s) for s in stamps[-100:]), missing
    assert dropped == len(stamps) - len(got)
    m = rig.valid()
    rig.send(m)
    rig.expect_estimate(stamp_s(m.header.stamp))


@pytest.mark.parametrize("kind", ["mono8", "mono16_padded_bigendian", "32FC1", "panorama",
                                  "annular"])
def test_accepted_input_kinds(rig, kind):
    f = rig.tex.frame(rig.i + 1)
    if kind == "mono8":
        m = _img(rig, np.round(f * 255).astype(np.uint8), "mono8")
    elif kind == "mono16_padded_bigendian":
        a = np.round(f * 4095).astype(">u2")
        padded = np.zeros((36, 200), ">u2")
        padded[:, :180] = a
        m = _img(rig, a.astype(np.uint16), "mono16")
        m.is_bigendian, m.step = 1, 400
        m.data = array.array("B", padded.tobytes())
    elif kind == "32FC1":
        m = _img(rig, f.astype(np.float32), "32FC1")
    elif kind == "panorama":
        big = np.kron(f, np.ones((2, 2)))          # 72 x 360
        m = _img(rig, np.round(big * 4095).astype(np.uint16), "mono16")
    else:
        from ttimpact_ros.optics.lens import LensCalibration

        h, w = LensCalibration.default().shape
        raw = np.full((h, w), 2000, np.uint16)
        raw[::7, :] = 3000
        m = _img(rig, raw, "mono16")
    before = rig.diagnostics()
    rig.send(m)
    got = rig.expect_estimate(stamp_s(m.header.stamp), timeout=20)
    assert len(got.estimates) == 17          # the default ring + the looming field
    after = rig.diagnostics()
    assert int(after["frames_rejected"]) == int(before["frames_rejected"])
    assert after["input_encoding"] == m.encoding


def test_diagnostics_overview(rig):
    d = rig.diagnostics()
    for key in ("input_rate_hz", "processed_rate_hz", "processing_time_ms_mean",
                "processing_time_ms_p99", "frames_received", "frames_processed",
                "frames_rejected", "frames_dropped"):
        assert key in d, key
    assert int(d["frames_received"]) >= int(d["frames_processed"]) + int(d["frames_rejected"])
    assert float(d["processing_time_ms_mean"]) > 0
    assert rig.proc.alive()

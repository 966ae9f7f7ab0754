"""The ttimpact recording format: round trip, interrupted writers, corrupt files, fuzzing."""
from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ttimpact_ros.io.recording import (HEADER_SIZE, MAGIC, RecordingError, RecordingHeader,
                                       RecordingReader, RecordingWriter, parse_header)
from ttimpact_ros.io.sources import open_source

REPO = Path(__file__).resolve().parents[1]
W, H = 40, 30


def frame_of(i: int, dtype=np.uint16) -> np.ndarray:
    """Frame i: every pixel distinct and a function of i, so misplaced bytes show."""
    base = (np.arange(H * W).reshape(H, W) * 7 + i * 131) % 4096
    return base.astype(dtype) if np.dtype(dtype).kind != "f" else (base / 4095).astype(dtype)


def write_recording(path: Path, n: int = 10, *, fps: float = 100.0, t0: float = 1.7e9,
                    pixel_format: str = "mono16") -> Path:
    dtype = {"mono16": np.uint16, "mono8": np.uint8, "32FC1": np.float32}[pixel_format]
    with RecordingWriter(path, W, H, pixel_format=pixel_format, fps=fps) as w:
        for i in range(n):
            f = frame_of(i, dtype) if dtype != np.uint8 else (frame_of(i) % 256).astype(np.uint8)
            w.write(f, t0 + i / fps)
    return path


def cli(*args: str) -> subprocess.CompletedProcess:
    """Run the ``ttimpact`` entry point in a child process (as a user would)."""
    code = "import sys; from ttimpact_ros.tools.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args],
                          capture_output=True, text=True, cwd=REPO, timeout=60)


@pytest.mark.parametrize("pixel_format", ["mono16", "mono8", "32FC1"])
def test_round_trip_memory_mapped(tmp_path, pixel_format):
    p = write_recording(tmp_path / "r.ttrec", 12, pixel_format=pixel_format)
    with RecordingReader(p) as r:
        assert len(r) == 12 and r.warnings == []
        assert r.header.frame_count == 12 and r.header.pixel_format == pixel_format
        frames = list(r)
        assert isinstance(r.frame(3), np.memmap)            # zero-copy view of the file
        assert not r.frame(3).flags.writeable
    ts = [t for t, _ in frames]
    np.testing.assert_allclose(np.diff(ts), 0.01, atol=1e-6)
    if pixel_format == "mono16":
        for i, (_, f) in enumerate(frames):
            np.testing.assert_array_equal(f, frame_of(i))
    src = open_source(p)
    assert (src.kind, src.width, src.height, src.frames, src.encoding) == \
        ("binary", W, H, 12, pixel_format)
    assert src.info.duration_s == pytest.approx(0.11)


def test_header_layout_is_as_documented(tmp_path):
    p = write_recording(tmp_path / "r.ttrec", 3)
    raw = p.read_bytes()
    assert raw[:8] == MAGIC
    version, hsize, width, height, bits, fmt = struct.unpack_from("<HHIIHH", raw, 8)
    fps, count = struct.unpack_from("<dQ", raw, 24)
    assert (version, hsize, width, height, bits, fmt, fps, count) == \
        (1, 64, W, H, 12, 1, 100.0, 3)
    t, seq = struct.unpack_from("<dQ", raw, HEADER_SIZE)
    assert (t, seq) == (1.7e9, 0)
    px = np.frombuffer(raw, "<u2", count=W * H, offset=HEADER_SIZE + 16).reshape(H, W)
    np.testing.assert_array_equal(px, frame_of(0))
    assert len(raw) == HEADER_SIZE + 3 * (16 + W * H * 2)


def test_writer_refuses_wrong_frames(tmp_path):
    with RecordingWriter(tmp_path / "w.ttrec", W, H) as w:
        with pytest.raises(ValueError, match="shape"):
            w.write(np.zeros((H + 1, W), np.uint16), 0.0)
        with pytest.raises(ValueError, match="dtype"):
            w.write(np.zeros((H, W), np.uint8), 0.0)
        w.write(frame_of(0), 5.0)
        with pytest.raises(ValueError, match="backwards"):
            w.write(frame_of(1), 4.0)
        with pytest.raises(ValueError, match="finite"):
            w.write(frame_of(1), float("nan"))
    assert len(RecordingReader(tmp_path / "w.ttrec")) == 1
    with pytest.raises(ValueError, match="bit_depth"):
        RecordingWriter(tmp_path / "x.ttrec", W, H, bit_depth=17)


WRITER_SCRIPT = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {repo!r})
    from ttimpact_ros.io.recording import RecordingWriter
    w = RecordingWriter(sys.argv[1], {w}, {h}, fps=100.0)
    i = 0
    while True:              # until killed
        f = ((np.arange({h} * {w}).reshape({h}, {w}) * 7 + i * 131) % 4096).astype(np.uint16)
        w.write(f, 1000.0 + i * 0.01)
        i += 1
""")


def test_reader_recovers_recording_of_a_killed_writer(tmp_path):
    path = tmp_path / "killed.ttrec"
    script = tmp_path / "writer.py"
    script.write_text(WRITER_SCRIPT.format(repo=str(REPO), w=W, h=H))
    proc = subprocess.Popen([sys.executable, str(script), str(path)])
    record = 16 + W * H * 2
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > HEADER_SIZE + 50 * record:
                break
            time.sleep(0.02)
        else:
            pytest.fail("writer produced no frames")
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    # Also cut the last record in half, as a crash in the middle of a write would.
    size = path.stat().st_size
    n_complete = (size - HEADER_SIZE) // record
    with open(path, "r+b") as f:
        f.truncate(HEADER_SIZE + n_complete * record - record // 2)
    r = RecordingReader(path)
    assert r.header.frame_count is None                        # never finalised
    assert len(r) == n_complete - 1 >= 49
    assert any("not finalised" in w and "partial frame" in w for w in r.warnings)
    for i, (t, f) in enumerate(r):
        assert t == pytest.approx(1000.0 + i * 0.01)
        np.testing.assert_array_equal(f, frame_of(i))
    with pytest.raises(RecordingError, match="not finalised"):
        RecordingReader(path, strict=True)
    res = cli("info", str(path), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["frames"] == n_complete - 1
    assert "warning" in res.stderr


def _corrupt(tmp_path: Path, offset: int, fmt: str, value) -> Path:
    p = write_recording(tmp_path / "c.ttrec", 5)
    data = bytearray(p.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    p.write_bytes(bytes(data))
    return p


@pytest.mark.parametrize("offset,fmt,value,message", [
    (0, "<8s", b"NOTAREC!", "bad magic"),
    (8, "<H", 7, "version 7"),
    (12, "<I", 0, "impossible frame size"),
    (16, "<I", 1 << 20, "impossible frame size"),
    (12, "<I", 60000, "impossible frame size"),        # with height 60000 below: > 2 GiB
    (20, "<H", 13 + 4, "bit_depth 17"),
    (22, "<H", 9, "pixel_format code 9"),
    (24, "<d", -100.0, "fps"),
    (24, "<d", float("nan"), "fps"),
    (10, "<H", 12, "header_size"),
])
def test_corrupt_headers_give_clear_errors(tmp_path, offset, fmt, value, message):
    p = _corrupt(tmp_path, offset, fmt, value)
    if offset == 12 and value == 60000:
        data = bytearray(p.read_bytes())
        struct.pack_into("<I", data, 16, 60000)
        p.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=message):
        RecordingReader(p)
    res = cli("info", str(p), "--json")
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert message.split()[0] in res.stderr


def test_truncated_file_reads_complete_frames_and_reports(tmp_path):
    p = write_recording(tmp_path / "t.ttrec", 8)
    record = 16 + W * H * 2
    with open(p, "r+b") as f:
        f.truncate(HEADER_SIZE + 5 * record + 100)           # frame 6 cut after 100 bytes
    r = RecordingReader(p)
    assert len(r) == 5 and r.header.frame_count == 8
    assert any("truncated" in w and "8 frames" in w for w in r.warnings)
    for i, (_, f) in enumerate(r):
        np.testing.assert_array_equal(f, frame_of(i))
    with pytest.raises(RecordingError, match="truncated"):
        RecordingReader(p, strict=True)
    with open(p, "r+b") as f:
        f.truncate(40)                                        # inside the header
    with pytest.raises(RecordingError, match="too short"):
        RecordingReader(p)
    res = cli("info", str(p))
    assert res.returncode == 2 and "Traceback" not in res.stderr


def test_timestamps_going_backwards_are_skipped_and_reported(tmp_path):
    p = write_recording(tmp_path / "b.ttrec", 6, t0=10.0)
    record = 16 + W * H * 2
    data = bytearray(p.read_bytes())
    struct.pack_into("<d", data, HEADER_SIZE + 3 * record, 9.0)       # frame 3 jumps back
    struct.pack_into("<d", data, HEADER_SIZE + 5 * record, float("inf"))
    p.write_bytes(bytes(data))
    r = RecordingReader(p)
    got = list(r)
    assert [round(t, 3) for t, _ in got] == [10.0, 10.01, 10.02, 10.04]
    np.testing.assert_array_equal(got[3][1], frame_of(4))             # the right frame
    assert any("backwards" in w and "frame 3" in w for w in r.warnings)
    assert any("non-finite" in w for w in r.warnings)
    assert r.frames_valid == 4 and open_source(p).frames == 4
    with pytest.raises(RecordingError, match="backwards|non-finite"):
        RecordingReader(p, strict=True)


def test_extra_bytes_after_finalised_frames_reported(tmp_path):
    p = write_recording(tmp_path / "e.ttrec", 3)
    with open(p, "ab") as f:
        f.write(b"junk")
    r = RecordingReader(p)
    assert len(r) == 3 and any("ignored" in w for w in r.warnings)


def _valid_header(**kw) -> bytes:
    d = dict(version=1, header_size=64, width=W, height=H, bit_depth=12,
             pixel_format="mono16", fps=100.0, frame_count=3)
    d.update(kw)
    return RecordingHeader(**d).pack()


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=80))
def test_fuzz_header_parser_random_bytes(data):
    try:
        h = parse_header(data)
    except RecordingError:
        return
    assert 1 <= h.width <= 1 << 16 and 1 <= h.height <= 1 << 16   # pragma: no cover


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 63), st.integers(0, 255)), min_size=1, max_size=6))
def test_fuzz_header_parser_mutations(edits):
    data = bytearray(_valid_header())
    for pos, byte in edits:
        data[pos] = byte
    try:
        h = parse_header(bytes(data))
    except RecordingError as exc:
        assert "\n" not in str(exc)
        return
    # Whatever parses is self-consistent: sizes possible, bit depth within the container.
    assert h.frame_bytes <= 1 << 31 and h.fps > 0
    assert h.dtype.kind == "f" or 1 <= h.bit_depth <= h.dtype.itemsize * 8
    assert parse_header(h.pack()) == h


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=0, max_size=3000))
def test_fuzz_whole_file_never_crashes(tmp_path_factory, body):
    p = tmp_path_factory.mktemp("fz") / "f.ttrec"
    p.write_bytes(_valid_header(frame_count=2, width=4, height=4) + body)
    r = RecordingReader(p)                     # a valid header: never raises
    assert len(r) == min(2, len(body) // (16 + 32))
    for t, f in r:
        assert f.shape == (4, 4)


def test_write_simulation_keeps_the_simulators_frames_and_times(tmp_path):
    """The io layer writes simulations (the simulator itself imports no io)."""
    from ttimpact_ros import sim
    from ttimpact_ros.io.recording import write_simulation

    s = sim.RailRecording(200.0, 127.98, sim.BACKGROUNDS[-1], True,
                          decimated_timestamps="capture").simulation(noise=False)
    calls = []
    n = write_simulation(s, tmp_path / "clip.ttrec", start=3, stop=9, progress=calls.append)
    assert n == 6 and calls == [1] * 6
    with RecordingReader(tmp_path / "clip.ttrec") as r:
        assert (r.header.width, r.header.height) == (180, 36)
        assert r.header.bit_depth == s.sensor.bit_depth and r.header.fps == s.recording_fps
        got = list(r)
    assert [t for t, _ in got] == [s.timestamp(k) for k in range(3, 9)]   # original times
    for k, (_, f) in zip(range(3, 9), got):
        np.testing.assert_array_equal(f, s.frame(k))

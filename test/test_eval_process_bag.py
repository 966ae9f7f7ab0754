"""``ttimpact process-bag``: the offline path equals the live processor node, frame for frame.

The real ``ProcessorNode`` runs in this process (its own rclpy context, real DDS on
loopback) with the same parameter file; each frame of a recording is published to it and
its estimate awaited (lockstep), and its messages are compared field by field -- float32
values bit for bit, LPTC maps byte for byte -- with what ``process-bag`` wrote into the bag.
The stream contains a repeated stamp (rejected) and a 1 s jump (pipeline restart), so the
node's rejection and restart rules are compared too.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.nodes.harness import MovingTexture

N = 120
T0 = 100.0
PARAMS_YAML = """\
processor_node:
  ros__parameters:
    algorithm: 4
    calibration.A: 0.0
    calibration.K: 1.0
    calibration.B: -1.5
    calibration.C: 1.0
    calibration.Q: 0.4
    calibration.V: 1.0
    calibration.max_tti_s: 20.0
    warmup_s: 0.5
    lmc_gain: 5.0
    qos_overrides:
      /camera/image_raw:
        subscription:
          reliability: reliable
          depth: 50
"""


def _stamps() -> np.ndarray:
    t = T0 + np.arange(N) / 100.0
    t[40] = t[39]            # a repeated stamp: the node rejects the frame
    t[80:] += 1.0            # a jump beyond max_frame_gap_s: the pipeline restarts
    return t


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, Path]:
    from ttimpact_ros.io.recording import RecordingWriter

    d = tmp_path_factory.mktemp("process_bag")
    tex = MovingTexture(N, 0.05, 0.45)
    path = d / "approach.ttrec"
    with RecordingWriter(path, 180, 36, pixel_format="mono16", fps=100.0) as w:
        for i, t in enumerate(_stamps()):
            w.write(tex.mono16(i), float(t))
    params = d / "params.yaml"
    params.write_text(PARAMS_YAML)
    return path, params


def _run_cli(*argv: str) -> int:
    from ttimpact_ros.tools.cli import main

    return main(list(argv))


def _bag_messages(bag: Path) -> tuple[list, list]:
    from rosbags.highlevel import AnyReader

    from ttimpact_ros.io.typestore import typestore

    est, lptc = [], []
    with AnyReader([bag], default_typestore=typestore()) as r:
        for conn, _t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            (est if conn.topic == "/tti/estimate" else lptc).append(msg)
    return est, lptc


def _live_node(recording: Path, params: Path) -> tuple[list, list]:
    """Feed every frame the source yields to the real node, one at a time."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.io.sources import open_source
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import image
    from ttimpact_ros.nodes.processor_node import ProcessorNode

    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "--params-file", str(params)],
               signal_handler_options=SignalHandlerOptions.NO)
    node = feeder = None
    est: list = []
    lptc: list = []
    try:
        node = ProcessorNode(context=ctx)
        feeder = rclpy.create_node("feeder", context=ctx, use_global_arguments=False)
        pub = feeder.create_publisher(Image, qos.IMAGE_TOPIC, qos.reliable_qos(50))
        feeder.create_subscription(TimeToImpactArray, qos.ESTIMATE_TOPIC, est.append,
                                   qos.reliable_qos(200))
        feeder.create_subscription(Image, qos.LPTC_TOPIC, lptc.append, qos.reliable_qos(200))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(feeder)
        deadline = time.monotonic() + 20
        while (pub.get_subscription_count() < 1 or feeder.count_publishers(
                "/" + qos.ESTIMATE_TOPIC) < 1) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(10):
            ex.spin_once(timeout_sec=0.02)
        with open_source(str(recording)) as src:
            frames = list(src)
        for t, frame in frames:
            before = node._stats.total["received"]
            pub.publish(image(frame, "mono16", t, frame_id="ttimpact_camera"))
            deadline = time.monotonic() + 10
            while node._stats.total["received"] == before and time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.05)
            assert node._stats.total["received"] == before + 1, "the node missed a frame"
        n_out = node._stats.total["processed"]
        deadline = time.monotonic() + 10
        while (len(est) < n_out or len(lptc) < n_out) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert node._stats.rejected == {"duplicate_stamp": 1}
        assert node._stats.handled == {"time_jump": 1}
        ex.shutdown()
    finally:
        for n in (feeder, node):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return est, lptc


def _same_f32(a: float, b: float) -> bool:
    a32, b32 = np.float32(a), np.float32(b)
    return (math.isnan(a32) and math.isnan(b32)) or a32.tobytes() == b32.tobytes()


@pytest.mark.ros
def test_process_bag_equals_live_node(recording, tmp_path) -> None:
    rec, params = recording
    out = tmp_path / "out.mcap"
    assert _run_cli("process-bag", str(rec), str(out), "--params-file", str(params),
                    "--csv", str(tmp_path / "est.csv"), "--no-progress") == 0
    bag_est, bag_lptc = _bag_messages(tmp_path / "out")
    live_est, live_lptc = _live_node(rec, params)
    assert len(bag_est) == len(live_est) == N - 1          # one frame rejected
    assert len(bag_lptc) == len(live_lptc) == N - 1
    finite = 0
    for b, n in zip(bag_est, live_est):
        assert (b.header.stamp.sec, b.header.stamp.nanosec) == \
            (n.header.stamp.sec, n.header.stamp.nanosec)
        assert b.header.frame_id == n.header.frame_id == "ttimpact_camera"
        assert len(b.estimates) == len(n.estimates) == 17      # the ring + looming
        for eb, en in zip(b.estimates, n.estimates):
            assert eb.receptive_field == en.receptive_field
            assert eb.level == en.level
            for f in ("azimuth_deg", "elevation_deg", "time_to_impact_s", "motion_energy",
                      "confidence", "flow_direction_deg", "direction_agreement"):
                assert _same_f32(getattr(eb, f), getattr(en, f)), (f, b.header.stamp)
            if eb.receptive_field == "left":
                finite += math.isfinite(eb.time_to_impact_s)
    assert finite > N // 2                   # the comparison covers real estimates
    for b, n in zip(bag_lptc, live_lptc):
        assert (b.encoding, b.height, b.width) == (n.encoding, n.height, n.width) == \
            ("32FC1", 36, 180)
        assert bytes(b.data) == bytes(n.data)
    rows = (tmp_path / "est.csv").read_text().splitlines()
    assert rows[0].startswith("stamp_s,receptive_field") and len(rows) == 1 + 17 * (N - 1)


def test_process_bag_never_leaves_a_partial_bag(recording, tmp_path) -> None:
    """A failing run leaves nothing at OUT (and no visible partial directory)."""
    from ttimpact_ros.processing.offline import OfflineProcessor, process_source

    rec, _ = recording

    def frames():
        from ttimpact_ros.io.sources import open_source

        with open_source(str(rec)) as src:
            for i, (t, f) in enumerate(src):
                if i == 30:
                    raise RuntimeError("disk on fire")
                yield t, f

    out = tmp_path / "bag.db3"
    with pytest.raises(RuntimeError):
        process_source(frames(), out, processor=OfflineProcessor(), csv_path=tmp_path / "x.csv")
    assert list(tmp_path.iterdir()) == []
    # sqlite3 storage; an existing output is refused and kept, or replaced with overwrite
    from ttimpact_ros.processing.offline import iter_estimates
    from ttimpact_ros.io.sources import open_source

    with open_source(str(rec)) as src:
        s = process_source(src, out, processor=OfflineProcessor(), max_frames=10, lptc=False)
    assert s.storage == "sqlite3" and s.processed == 10
    assert sorted(p.suffix for p in (tmp_path / "bag").iterdir()) == [".db3", ".yaml"]
    assert len(list(iter_estimates(tmp_path / "bag"))) == 10
    with pytest.raises(FileExistsError):
        process_source(iter(()), out, processor=OfflineProcessor())
    with open_source(str(rec)) as src:
        process_source(src, out, processor=OfflineProcessor(), max_frames=5, overwrite=True)
    assert len(list(iter_estimates(tmp_path / "bag"))) == 5
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]


def test_parameter_file_and_cli_errors(recording, tmp_path, capsys) -> None:
    from ttimpact_ros.processing.processor_schema import processor_values, read_parameter_file

    _, params = recording
    v = read_parameter_file(params)
    assert v["calibration.Q"] == 0.4 and "qos_overrides./camera/image_raw.subscription." \
        "reliability" not in v
    full = processor_values(v)
    assert full["algorithm"] == 4 and full["lmc_gain"] == 5.0 and full["warmup_s"] == 0.5
    with pytest.raises(ValueError, match="unknown processor parameter"):
        processor_values({"no_such_param": 1})
    with pytest.raises(ValueError, match="out of range"):
        processor_values({"lmc_gain": -1.0})
    rc = _run_cli("process-bag", str(recording[0]), str(tmp_path / "o"), "-p",
                  "level_alert_s:=9.0", "--no-progress")
    assert rc == 2 and "level thresholds" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_process_bag_warns_when_its_seconds_come_from_a_calibration_of_other_energies(
        recording, tmp_path, capsys) -> None:
    """The shipped calibration records the pipeline it was fitted for: processing with
    another EMD time constant writes estimates, but says first that their seconds are off;
    the defaults say nothing."""
    rc = _run_cli("process-bag", str(recording[0]), str(tmp_path / "a"), "--max-frames", "5",
                  "--no-progress")
    assert rc == 0 and "warning: calibration" not in capsys.readouterr().err
    rc = _run_cli("process-bag", str(recording[0]), str(tmp_path / "b"), "--max-frames", "5",
                  "-p", "emd_tau_s:=0.1", "--no-progress")
    err = capsys.readouterr().err
    assert rc == 0 and (tmp_path / "b").is_dir()
    line = next(s for s in err.splitlines() if "warning: calibration" in s)
    assert "calibration_algorithm5.yaml" in line
    assert "MISMATCH: fitted with another pipeline: emd_tau_s 0.04127 (running 0.1)" in line

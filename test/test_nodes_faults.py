"""Fault tests: a real ``processor_node`` in another process, driven and
observed by a real rclpy client (DDS on loopback), and ``ttimpact process-bag`` on damaged bags.

- ``test_camera_stops_for_2_s``: /diagnostics goes to ERROR ("input stale") within 0.5 s of
  the last image, ``tti/estimate`` stops (no estimate claims a fresher stamp than an image
  had), processing resumes on the next frame with a restarted pipeline (confidence from 0)
  and the diagnostics say OK again at once;
- ``test_processor_killed_and_restarted_mid_stream``: SIGKILL while a 100 Hz stream runs; the
  new process answers within 1 s of its first frame and then >= 99 % of the frames;
- ``test_parameter_storm``: 100 SetParameters / SetParametersAtomically calls a second while
  streaming: no frame lost, no estimate computed with part of a request, invalid atomic
  requests leave no trace; ``test_a_change_that_cannot_be_built_is_set_back``;
- ``test_use_sim_time_with_replay_clock_and_a_clock_reset``: use_sim_time with /clock from
  replay_node, a looping replay, then the bag played again from its start (the clock jumps
  back, as with ``ros2 bag play --loop``): clean restart, sim-time diagnostics stamps, health
  still reported while /clock stands still;
- ``test_process_bag_with_a_truncated_last_chunk`` / ``..._with_a_corrupt_message`` /
  ``..._fails_only_when_nothing_is_readable``: sqlite3 and MCAP.
"""
from __future__ import annotations

import contextlib
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.io.topics import DEFAULT_FRAME_ID
from ttimpact_ros.nodes.harness import MovingTexture

NODE = "processor_node"
#: Every test stream draws on these frames (a texture drifting at a constant speed).
_TEX = MovingTexture(200, 0.3, 0.3)
FRAMES = [_TEX.mono16(i) for i in range(200)]
#: The calibration.* curve (calibration_file '' selects it) on which these energies give
#: finite times, so confidence = warm-up factor x conditioning is > 0 once warm.
CURVE = {"calibration_file": "", "calibration.A": 0.0, "calibration.K": 1.0,
         "calibration.B": -1.5, "calibration.C": 1.0, "calibration.Q": 0.4,
         "calibration.V": 1.0, "calibration.max_tti_s": 20.0}


def _left(msg):
    """The ``left`` estimate of a TimeToImpactArray (the ring's paper field)."""
    return next(e for e in msg.estimates if e.receptive_field == "left")


def _ros():
    import ttimpact_msgs.msg  # noqa: F401  (required: an import error fails, never skips)


@pytest.fixture(scope="module")
def probe():
    _ros()
    from ttimpact_ros.nodes.harness import Probe

    p = Probe("test_faults_probe")
    yield p
    p.close()


def _frame(i: int) -> np.ndarray:
    return FRAMES[i % len(FRAMES)]


def _diag(msg) -> dict:
    st = msg.status[0]
    return {kv.key: kv.value for kv in st.values} | {"_level": st.level[0] if isinstance(
        st.level, bytes) else st.level, "_message": st.message}


WARN, ERROR = 1, 2


# -- the camera stops -------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.ros
def test_camera_stops_for_2_s(probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import ImageStream, NodeProcess, latched_outputs, \
        stamp_key, stamp_s

    # the default diagnostics period (1 s) and input QoS: the watchdog, not the period, must
    # catch the stop
    params = {"algorithm": 4, "warmup_s": 0.5, "publish_lptc": False, **CURVE,
              **latched_outputs("tti/estimate")}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(2000))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(200))
    pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(10))
    with NodeProcess("processor", params) as proc:
        assert probe.wait_for_subscribers(pub, 1, 60), proc.output()
        assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
        stream = ImageStream(pub, _frame).start()
        try:
            time.sleep(1.0)
            t_stop = stream.pause()
            time.sleep(2.0)
            t_resume = time.time()
            stream.resume()
            time.sleep(1.0)
            stream.pause()
        finally:
            stream.close()
        sent = stream.snapshot()
        est.wait_for(len(sent), 5)
        diag.wait_for(lambda ms: any(stamp_s(m.header.stamp) > t_resume + 0.5 for m in ms), 5)
        assert proc.alive(), proc.output()
        log = proc.output()

    d = [(stamp_s(m.header.stamp), _diag(m)) for m in diag.messages]
    stale = [(t, v) for t, v in d if t > t_stop and v["_level"] == ERROR
             and v["_message"].startswith("input stale")]
    assert stale, [v["_message"] for _, v in d]
    latency = stale[0][0] - t_stop
    print(f"\nstale camera: ERROR {latency * 1e3:.0f} ms after the last image "
          f"({stale[0][1]['_message']})")
    # within 0.5 s (the watchdog: 0.2 s + one 50 ms period at 100 Hz; the rest is margin for
    # a loaded machine); the stamp is the node's clock when it published, so DDS delivery
    # to this process does not count
    assert 0.0 < latency <= 0.5, latency
    # ERROR throughout the gap, at the periodic publications too
    assert all(v["_level"] == ERROR for t, v in d if stale[0][0] <= t < t_resume)
    # /tti/estimate stops: every estimate answers one sent image, once, with its stamp (no
    # heartbeat, no old estimate re-sent with a fresh time), and none arrived in the gap
    # (1 s margin: delivery of the last frames' estimates to this process on loaded cores)
    sent_keys = {k for k, _ in sent}
    got = {stamp_key(m.header.stamp) for m in est.messages}
    assert got <= sent_keys and len(got) == len(est.messages)
    in_gap = [t for t in est.times if t_stop + 1.0 < t < t_resume]
    assert not in_gap, f"{len(in_gap)} estimates while the camera was stopped"
    # processing resumes on the next frame: a restart (2 s > max_frame_gap_s) ...
    after = [k for k, t in sent if t >= t_resume]
    lost = [k for k in after if k not in got]
    assert len(lost) <= 0.01 * len(after), (len(lost), len(after))
    by_key = {stamp_key(m.header.stamp): m for m in est.messages}
    conf = [_left(by_key[k]).confidence for k in after if k in by_key]
    assert conf[0] < 0.05, conf[:5]                          # ... warming up from 0 again
    assert max(conf[60:]) > conf[0] + 0.1, conf[::10]       # (warmup_s 0.5: ramped up)
    # ... and the diagnostics say so at once
    back = [(t, v) for t, v in d if t > t_resume]
    assert back and back[0][1]["_level"] == 0 and back[0][0] - t_resume < 0.5, back[:2]
    last = d[-1][1]
    assert last["handled.time_jump"] == "1" and last["stale_events"] == "1", last
    assert "input stale" in log and "processing again" in log


# -- the processor is killed and restarted ----------------------------------------------------
@pytest.mark.slow
@pytest.mark.ros
def test_processor_killed_and_restarted_mid_stream(probe):
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import ImageStream, NodeProcess, latched_outputs, \
        stamp_key, stamp_s

    params = {"algorithm": 4, "warmup_s": 0.5, "publish_lptc": False, **CURVE,
              **latched_outputs("tti/estimate")}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(3000))
    pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(10))
    stream = ImageStream(pub, _frame)
    try:
        with NodeProcess("processor", params) as first:
            assert probe.wait_for_subscribers(pub, 1, 60), first.output()
            assert probe.wait_matched(est, timeout=30, settle=0.5), first.output()
            stream.start()
            assert est.wait_for(50, 20), first.output()
            t_kill = time.time()
            assert first.kill() == -9
        with NodeProcess("processor", params) as second:
            t_start = time.time()
            assert est.wait_for(lambda ms: any(stamp_s(m.header.stamp) > t_kill
                                               for m in ms), 60), second.output()
            time.sleep(1.5)     # 150 more frames
            stream.pause()
            sent = stream.snapshot()
            est.wait_for(lambda ms: any(stamp_key(m.header.stamp) == sent[-1][0]
                                        for m in ms), 5)
            assert second.alive(), second.output()
    finally:
        stream.close()

    sent_at = dict(sent)
    new = [(stamp_s(m.header.stamp), stamp_key(m.header.stamp), t, m)
           for m, t in zip(est.messages, est.times) if stamp_s(m.header.stamp) > t_kill]
    new.sort(key=lambda x: x[0])
    s0, k0, t_recv, m0 = new[0]
    latency = t_recv - sent_at[k0]
    print(f"\nrestart: first estimate {t_recv - t_start:.2f} s after the new process started, "
          f"{latency * 1e3:.0f} ms after its image was sent")
    assert latency < 1.0, latency                  # answers within 1 s of its first frame
    assert _left(m0).confidence < 0.05             # a fresh pipeline, warming up
    # and from then on, every frame (>= 99 %): a cold first frame used to lose ~12
    answered = {k for _, k, _, _ in new}
    later = [k for k, t in sent if stamp_s_key(k) >= s0]
    lost = [k for k in later if k not in answered]
    assert len(later) >= 100 and len(lost) <= 0.01 * len(later), (len(lost), len(later))


def stamp_s_key(k: tuple[int, int]) -> float:
    return k[0] + k[1] * 1e-9


# -- parameter storm --------------------------------------------------------------------------
def _storm_set(k: int, atomic: bool) -> dict:
    """Request ``k``: set A (even k) or B, every parameter tagged with k where possible.
    Non-atomic requests are validated parameter by parameter, so their level thresholds are
    ordered to stay nested at each step; atomic ones use the order that is only valid as a
    whole (alert first when the levels go up)."""
    up = k % 2 == 0
    levels = {"level_alert_s": 10.0, "level_warning_s": 20.0, "level_monitor_s": 50.0} if up \
        else {"level_alert_s": 1.0, "level_warning_s": 2.0, "level_monitor_s": 5.0}
    order = list(levels)
    if up and not atomic:
        order.reverse()                       # monitor, warning, alert
    values = {"receptive_fields": [f"{'a' if up else 'b'}{k}:90:0:2:8"],
              "publish_lptc": up,
              "lmc_gain": 4.0 if up else 4.5}  # a pipeline parameter: a warmed rebuild
    values.update({name: levels[name] for name in order})
    return values


@pytest.mark.slow
@pytest.mark.ros
def test_parameter_storm(probe):
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import ImageStream, NodeProcess, latched_outputs, \
        stamp_key

    n_calls = 200
    # (CURVE: the calibration.* curve; validating a shipped calibration file reads it, ~8 ms
    # per parameter set, which alone would hold the storm to ~20 non-atomic requests a second)
    params = {"algorithm": 4, "warmup_s": 0.0, **CURVE,
              # reliable and deep (1000 frames, 10 s): a loaded machine delays frames, it must
              # not drop them; a frame lost here is the processor's doing
              "qos_overrides./camera/image_raw.subscription.reliability": "reliable",
              "qos_overrides./camera/image_raw.subscription.depth": 1000,
              **latched_outputs("tti/estimate", "tti/lptc", depth=2000)}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(2000))
    lptc = probe.subscribe(Image, "tti/lptc", qos.latched_qos(2000))
    pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(1000))
    calls, bad_calls = [], []
    with NodeProcess("processor", params) as proc:
        assert probe.wait_for_subscribers(pub, 1, 60), proc.output()
        assert probe.wait_matched(est, lptc, timeout=30, settle=0.5), proc.output()
        client = probe.param_client(NODE)
        stream = ImageStream(pub, _frame).start()
        try:
            time.sleep(0.3)
            t0 = time.perf_counter()
            # 100 calls a second, each sent without waiting for the previous answer (as
            # independent clients would); the node serves them in order
            for k in range(n_calls):
                delay = t0 + k * 0.01 - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                atomic = k % 3 == 0
                calls.append(client.set_async(_storm_set(k, atomic), atomic=atomic))
                if k % 10 == 5:   # an invalid atomic request: must leave no trace
                    bad_calls.append(client.set_async({"receptive_fields": [f"x{k}:0"],
                                                       "publish_lptc": True,
                                                       "level_alert_s": 100.0}, atomic=True))
            rate = (n_calls + len(bad_calls)) / (time.perf_counter() - t0)
            results = [client.results(f) for f in calls]
            rejected = [client.results(f) for f in bad_calls]
            t_answered = time.perf_counter() - t0
            time.sleep(0.3)
            stream.pause()
        finally:
            stream.close()
            client.close()
        sent = stream.snapshot()
        est.wait_for(len(sent), 20)
        time.sleep(0.2)      # the last LPTC maps
        final = probe.get_parameters(NODE, list(_storm_set(n_calls - 1, False)))
        out = proc.output()
        assert proc.alive(), out

    print(f"\nparameter storm: {rate:.0f} calls/s sent, all {len(calls) + len(bad_calls)} "
          f"answered after {t_answered:.2f} s; {len(sent)} frames")
    assert rate > 80, rate   # a storm at all (100/s asked; a loaded machine may lag a little)
    assert all(r.successful for res in results for r in res), \
        [r.reason for res in results for r in res if not r.successful][:3]
    assert all(not r[0].successful and "level thresholds" in r[0].reason for r in rejected)
    # no frame lost: every frame in has its estimate out, once
    got = [stamp_key(m.header.stamp) for m in est.messages]
    assert sorted(got) == sorted({k for k, _ in sent}) and len(got) == len(sent)
    # no torn set: each estimate's receptive field (request k's name) and whether an LPTC map
    # went out with it (request k's publish_lptc) come from the same request
    with_lptc = {stamp_key(m.header.stamp) for m in lptc.messages}
    names = [(m.estimates[0].receptive_field, stamp_key(m.header.stamp) in with_lptc)
             for m in est.messages]
    # (before the first request: the default ring, first field right157, LPTC on)
    torn = [(n, has) for n, has in names if has != (not n.startswith("b"))]
    assert not torn, torn[:5]
    assert not [n for n, _ in names if n.startswith("x")]    # rejected: never applied
    applied = {n for n, _ in names}
    assert len(applied) > 20 and {n[0] for n in applied} >= {"a", "b"}, sorted(applied)[:5]
    # the node ends with all of one request's values: the last one served -- each service
    # serves its requests in order, but SetParameters and SetParametersAtomically requests
    # waiting together may be served in either order
    last_plain = max(k for k in range(n_calls) if k % 3)
    last_atomic = max(k for k in range(n_calls) if k % 3 == 0)
    assert final in (_storm_set(last_plain, False), _storm_set(last_atomic, True)), final
    assert "Traceback" not in out


def test_consistency_inputs_cover_what_the_check_reads():
    """The node skips the (costly) consistency check for changes outside CONSISTENCY_INPUTS:
    that list must hold every value the check reads, or a storm could slip a bad set in."""
    _ros()
    from collections.abc import Mapping

    from ttimpact_ros.nodes.processor_node import CONSISTENCY_INPUTS
    from ttimpact_ros.processing.processor_schema import (check_processor_consistency,
                                                          processor_defaults)

    read: set[str] = set()

    class Recording(Mapping):
        def __init__(self, d):
            self.d = d

        def __getitem__(self, k):
            read.add(k)
            return self.d[k]

        def __iter__(self):
            return iter(self.d)

        def __len__(self):
            return len(self.d)

    for algorithm in (1, 4):
        for cal in ("auto", ""):
            check_processor_consistency(Recording({**processor_defaults(algorithm),
                                                   "calibration_file": cal}))
    assert read and read <= CONSISTENCY_INPUTS, sorted(read - CONSISTENCY_INPUTS)


@pytest.mark.ros
def test_a_change_that_cannot_be_built_is_set_back():
    """An accepted change whose state cannot be built (here: prepare() made to fail) leaves
    all of its request unapplied, and the ROS parameters are set back to what is live."""
    _ros()
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from ttimpact_ros.nodes.processor_node import ProcessorNode

    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "-p", "algorithm:=4"],
               signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = ProcessorNode(context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        real = node.frames.prepare

        def failing(changes, **kw):
            if "lmc_gain" in changes:
                raise ValueError("cannot build (test)")
            return real(changes, **kw)

        node.frames.prepare = failing
        gain, warm = node.get_parameter("lmc_gain").value, node.get_parameter("warmup_s").value
        res = node.set_parameters([Parameter("lmc_gain", value=gain * 2),
                                   Parameter("warmup_s", value=warm + 1.0)])
        assert all(r.successful for r in res)
        deadline = time.monotonic() + 10
        while node._stats.total["parameter_errors"] == 0 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert node._stats.total["parameter_errors"] == 1
        # nothing of the request is live, and the parameters say so
        assert node.frames.values["lmc_gain"] == gain == node.pipeline.params["lmc_gain"]
        assert node.frames.values["warmup_s"] == warm
        assert node.get_parameter("lmc_gain").value == gain
        assert node.get_parameter("warmup_s").value == warm
        status = node.diagnostics()
        values = {kv.key: kv.value for kv in status.values}
        assert values["parameter_errors"] == "1" and "cannot build" in \
            values["last_parameter_error"]
        # a later change goes through
        assert node.set_parameters([Parameter("warmup_s", value=warm + 2.0)])[0].successful
        for _ in range(5):
            ex.spin_once(timeout_sec=0.05)
        assert node.frames.values["warmup_s"] == warm + 2.0
        ex.shutdown()
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- clock: use_sim_time, /clock from the replay, a reset --------------------------------------
@pytest.mark.slow
@pytest.mark.ros
def test_use_sim_time_with_replay_clock_and_a_clock_reset(probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import NodeProcess, latched_outputs, stamp_s

    n = 80
    rec = MovingTexture(n, 0.3, 0.3).write_recording(tmp_path / "loop.ttrec", t0=5.0)
    params = {"use_sim_time": True, "diagnostics_period_s": 0.2, "warmup_s": 0.3,
              "algorithm": 4, **CURVE, "publish_lptc": False,
              "qos_overrides./camera/image_raw.subscription.reliability": "reliable",
              "qos_overrides./camera/image_raw.subscription.depth": 1000,
              **latched_outputs("tti/estimate")}
    replay = {"source": str(rec), "pace": "rate", "rate_factor": 2.0, "publish_clock": True,
              "start_delay_s": 0.0, "shutdown_on_end": True,
              "qos_overrides./camera/image_raw.publisher.depth": 1000,
              **latched_outputs("/clock")}
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(500))
    with NodeProcess("processor", params) as proc:
        assert probe.wait_matched(est, diag, timeout=30), proc.output()
        # a replay looping twice (time keeps increasing across the loop) ...
        with NodeProcess("replay", {**replay, "loop": True, "max_frames": 2 * n}) as a:
            assert a.wait(60) == 0, a.output()
        assert est.wait_for(2 * n, 20), f"{len(est)} estimates\n{proc.output()}"
        t_pause = time.time()
        time.sleep(1.0)       # /clock stands still: health must still be reported
        t_replay = time.time()
        # ... then the bag played again from its start: /clock and stamps jump back 1.6 s
        with NodeProcess("replay", replay) as b:
            assert b.wait(60) == 0, b.output()
        assert est.wait_for(3 * n, 20), f"{len(est)} estimates\n{proc.output()}"
        time.sleep(0.5)
        assert proc.alive(), proc.output()
        log = proc.output()

    stamps = np.array([stamp_s(m.header.stamp) for m in est.messages])
    grid = 5.0 + np.arange(2 * n) / 100.0
    np.testing.assert_allclose(stamps, np.concatenate([grid, grid[:n]]), atol=2e-6)
    conf = [_left(m).confidence for m in est.messages]
    assert conf[2 * n] < 0.05 < max(conf[2 * n + 40:])   # restarted after the reset, ramps
    assert conf[n] > 0.05                                 # the loop itself did not restart
    # diagnostics are stamped in sim time (not wall time) and follow the reset back
    d = [(t, stamp_s(m.header.stamp), _diag(m)) for m, t in zip(diag.messages, diag.times)]
    sim = [s for _, s, _ in d if s > 0]
    assert sim and max(sim) < 7.0, sim[-5:]
    assert any(b < a - 0.5 for a, b in zip(sim, sim[1:])), "no diagnostics after the reset"
    # while /clock stood still, the steady-clock watchdog still published: ERROR, stale,
    # stamped with the frozen sim time
    paused = [(s, v) for t, s, v in d if t_pause + 0.5 < t < t_replay]
    assert paused and all(v["_level"] == ERROR and v["_message"].startswith("input stale")
                          for _, v in paused), paused[:2]
    assert all(abs(s - 6.59) < 0.02 for s, _ in paused), [s for s, _ in paused]
    last = d[-1][2]
    assert last["handled.time_reset"] == "1" and "handled.time_jump" not in last, last
    assert "Traceback" not in log and "time went back" in log


# -- damaged bags -----------------------------------------------------------------------------
N_BAG = 200


def _write_bag(path: Path, storage: str, n: int = N_BAG) -> tuple[Path, list[bytes]]:
    """A bag of ``n`` 36 x 180 mono16 images on /camera/image_raw; returns its storage file
    and each message's serialised bytes (to find them in the file)."""
    from ttimpact_ros.io.bag import BagWriter

    raw = []
    with BagWriter(path, storage=storage) as w:
        for i in range(n):
            t = 10.0 + i / 100.0
            raw.append(w.typestore.serialize_cdr(w.image_msg(t, _frame(i), encoding="mono16"),
                                                  "sensor_msgs/msg/Image"))
            w.write_image("/camera/image_raw", t, _frame(i), encoding="mono16")
    f = next(path.glob("*.db3" if storage == "sqlite3" else "*.mcap"))
    return f, raw


def _offset(buf: bytes, msg: bytes) -> int:
    """Where a message's bytes start in the storage file (its first 64 bytes, stamp
    included, are unique; the sqlite3 storage keeps them in the row's first page)."""
    off = buf.find(msg[:64])
    assert off > 0 and buf.find(msg[:64], off + 1) < 0
    return off


def _corrupt(f: Path, msg: bytes) -> None:
    """Overwrite the length of the message's ``encoding`` string (CDR: encapsulation,
    stamp, frame_id, height, width, then it) with 2**31 - 1: it cannot be deserialised."""
    buf = bytearray(f.read_bytes())
    off = _offset(bytes(buf), msg)
    fid = len(DEFAULT_FRAME_ID) + 1             # the writer's default frame_id
    enc = 4 + 8 + 4 + fid
    enc += (-enc) % 4
    enc += 8
    assert buf[off + enc:off + enc + 4] == bytes([7, 0, 0, 0])     # len("mono16") + NUL
    buf[off + enc:off + enc + 4] = b"\xff\xff\xff\x7f"
    f.write_bytes(bytes(buf))


def _process(src: Path, out: Path, capsys) -> tuple[int, str]:
    from ttimpact_ros.tools.cli import main

    rc = main(["process-bag", str(src), str(out), "--no-progress", "--no-lptc"])
    return rc, capsys.readouterr().err


def _estimate_stamps(bag: Path) -> list[float]:
    from ttimpact_ros.processing.offline import iter_estimates

    return [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in iter_estimates(bag)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_process_bag_with_a_truncated_last_chunk(tmp_path, storage, capsys):
    f, raw = _write_bag(tmp_path / "in", storage)
    data = f.read_bytes()
    if storage == "mcap":
        # the writer closes a chunk every ~1 MB (80 of these frames): cut the last chunk
        # inside message 180; 160..179 are complete in it
        cut = _offset(data, raw[180]) + 100
        expect = 180
    else:
        cut = int(len(data) * 0.9) + 123     # off the page grid: a torn last page
        expect = None
    os.truncate(f, cut)
    rc, err = _process(tmp_path / "in", tmp_path / "out.mcap", capsys)
    assert rc == 0, err
    stamps = _estimate_stamps(tmp_path / "out")
    n = len(stamps)
    if expect is not None:
        assert n == expect, err
    else:
        assert 150 < n < N_BAG, err            # ~90 % of the file: ~90 % of the frames
    # everything readable is processed, in order, with its stamp
    np.testing.assert_allclose(stamps, 10.0 + np.arange(n) / 100.0, atol=1e-6)
    assert "damaged bag" in err and "truncated" in err, err
    assert f"processed {n} of {n} frames" in err, err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_process_bag_with_a_corrupt_message(tmp_path, storage, capsys):
    f, raw = _write_bag(tmp_path / "in", storage)
    _corrupt(f, raw[57])
    rc, err = _process(tmp_path / "in", tmp_path / "out.db3", capsys)
    assert rc == 0, err
    stamps = _estimate_stamps(tmp_path / "out")
    expect = np.delete(10.0 + np.arange(N_BAG) / 100.0, 57)
    np.testing.assert_allclose(stamps, expect, atol=1e-6)
    assert "cannot deserialise the message at 10570000000 ns" in err, err
    assert f"processed {N_BAG - 1} of {N_BAG - 1} frames" in err and "1 report(s)" in err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_process_bag_fails_only_when_nothing_is_readable(tmp_path, storage, capsys):
    # every message corrupt: nothing readable -> exit 2, nothing written
    f, raw = _write_bag(tmp_path / "all_bad", storage, n=5)
    for m in raw:
        _corrupt(f, m)
    rc, err = _process(tmp_path / "all_bad", tmp_path / "o1.mcap", capsys)
    assert rc == 2 and "no readable message" in err, err
    assert not (tmp_path / "o1").exists()
    # cut inside the file header / first record: nothing readable either
    f, _ = _write_bag(tmp_path / "stub", storage, n=5)
    os.truncate(f, 50)
    rc, err = _process(tmp_path / "stub", tmp_path / "o2.mcap", capsys)
    assert rc == 2 and "error" in err, err
    assert not (tmp_path / "o2").exists()
    # one readable message is enough to succeed
    f, raw = _write_bag(tmp_path / "one_good", storage, n=5)
    for m in raw[1:]:
        _corrupt(f, m)
    rc, err = _process(tmp_path / "one_good", tmp_path / "o3.mcap", capsys)
    assert rc == 0 and "processed 1 of 1 frames" in err, err


def _mcap_chunks(data: bytes) -> list[tuple[int, int]]:
    """``(offset, record length)`` of each chunk record of an MCAP file."""
    import struct

    out, pos = [], 8
    while pos + 9 <= len(data):
        op, n = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:
            out.append((pos, n))
        if op in (0x02, 0x0F):
            break
        pos += 9 + n
    return out


def test_salvage_reads_compressed_chunks_and_reads_through_a_checksum_mismatch(tmp_path):
    import struct
    from binascii import crc32

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    from ttimpact_ros.io.bag import stamp_of_seconds
    from ttimpact_ros.io.image_codec import array_to_image_fields
    from ttimpact_ros.io.sources.bag_source import BagSource

    # zstd-compressed chunks (rosbag2's storage compression; BagWriter writes none), the last
    # one cut short
    store = get_typestore(Stores.ROS2_JAZZY)
    Img, Header, Time = (store.types[t] for t in (
        "sensor_msgs/msg/Image", "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    w = Writer(tmp_path / "z", version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=store)
    rng = np.random.default_rng(0)    # noise: zstd cannot shrink it below one chunk per ~80
    for i in range(N_BAG):
        sec, nsec = stamp_of_seconds(10 + i / 100)
        m = Img(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="cam"),
                **array_to_image_fields((rng.random((36, 180)) * 4095).astype(np.uint16),
                                        "mono16"))
        w.write(conn, sec * 10**9 + nsec, store.serialize_cdr(m, "sensor_msgs/msg/Image"))
    w.close()
    f = tmp_path / "z" / "z.mcap"
    chunks = _mcap_chunks(f.read_bytes())
    assert len(chunks) >= 3
    last, n = chunks[-1]
    os.truncate(f, last + 9 + n // 2)
    src = BagSource(tmp_path / "z")
    got = [t for t, _ in src]
    assert 100 < len(got) < N_BAG
    np.testing.assert_allclose(got, 10.0 + np.arange(len(got)) / 100.0, atol=1e-6)
    assert any("truncated" in w for w in src.info.warnings), src.info.warnings

    # a chunk with a checksum (as rosbag2's writer sets them) whose data went bad: rosbags
    # stops there; the rest is read from the storage file, each message checked on decoding
    f, raw = _write_bag(tmp_path / "crc", "mcap")
    data = bytearray(f.read_bytes())
    (pos, n), = [c for c in _mcap_chunks(bytes(data))][1:2]
    clen, = struct.unpack_from("<I", data, pos + 9 + 28)
    body = pos + 9 + 28 + 4 + clen + 8
    end = pos + 9 + n
    struct.pack_into("<I", data, pos + 9 + 24, crc32(bytes(data[body:end])))
    off = _offset(bytes(data), raw[100]) + 2000          # a pixel of message 100
    data[off] ^= 0xFF
    f.write_bytes(bytes(data))
    src = BagSource(tmp_path / "crc")
    got = [t for t, _ in src]
    np.testing.assert_allclose(got, 10.0 + np.arange(N_BAG) / 100.0, atol=1e-6)  # none twice
    assert any("rosbags stopped reading" in s for s in src.skipped), src.skipped
    assert any("fails its checksum" in s for s in src.skipped), src.skipped


# -- calibrated defaults ------------------------------------------------------------
@contextlib.contextmanager
def _streaming_processor(probe, params: dict):
    """A processor node with ``params`` (its estimates latched), matched to the probe and fed
    ``_frame`` images until the block ends: yields ``(process, estimates, diagnostics)``."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import ImageStream, NodeProcess, latched_outputs

    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(500))
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(50))
    pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(10))
    with NodeProcess("processor", {**params, **latched_outputs("tti/estimate")}) as proc:
        assert probe.wait_for_subscribers(pub, 1, 60), proc.output()
        assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
        stream = ImageStream(pub, _frame).start()
        try:
            assert est.wait_for(20, 20), proc.output()
            yield proc, est, diag
        finally:
            stream.close()


@pytest.mark.ros
def test_processor_node_defaults_are_calibrated_and_say_so(probe):
    """A processor started with no calibration parameters runs the default algorithm: ring
    fields read from the geometry (the interpolation readout), looming fields through the fit
    shipped for it. Both are reported in /diagnostics and at start-up, and a looming field
    the fit does not name is reported as uncalibrated (UNKNOWN), never given seconds."""
    from ttimpact_ros.core.presets import DEFAULT_ALGORITHM

    # "wide" is a looming field the file has no curve for; "front" is at the heading (no
    # estimate whatever the readout)
    params = {"receptive_fields": ["left:90:0:2:8", "front:0:0:4:8", "looming/ahead:0:0:16:8",
                                   "looming/wide:0:0:24:10"]}
    with _streaming_processor(probe, params) as (proc, est, diag):
        assert diag.wait_for(
            lambda ms: any("calibration" in _diag(m) and _diag(m)["frames_processed"]
                           != "0" for m in ms), 10), proc.output()
        log = proc.output()
    d = next(_diag(m) for m in reversed(diag.messages) if "calibration" in _diag(m))
    assert d["algorithm"] == str(DEFAULT_ALGORITHM) and d["calibration_source"] == "file"
    assert d["calibration"].startswith("1 ring field from the geometry")
    assert f"calibration_algorithm{DEFAULT_ALGORITHM}.yaml" in d["calibration"]
    assert d["uncalibrated_receptive_fields"] == "wide"
    assert d["no_flow_receptive_fields"] == "front"
    assert d["calibration_mismatch"] == ""                # the file's own pipeline
    assert d["blank_view_field_frames"] == "0"            # a textured stream is never blank
    assert d["blank_view_still_field_frames"] == "0"      # ... so never blank and still
    assert "uncalibrated (UNKNOWN): wide" in log           # said at start-up too
    assert "heading/tail (UNKNOWN, no translational flow): front" in log
    for m in est.messages:
        left, front, ahead, wide = m.estimates
        assert [e.receptive_field for e in m.estimates] == ["left", "front", "ahead", "wide"]
        for e in (front, wide):
            assert math.isnan(e.time_to_impact_s) and e.level == 0 and e.confidence == 0
        assert not math.isnan(ahead.time_to_impact_s)       # fitted: seconds or +inf
    # the interpolation readout reports from its first full gap on: seconds or +inf
    assert not math.isnan(est.messages[-1].estimates[0].time_to_impact_s)


@pytest.mark.ros
def test_processor_node_says_when_its_calibration_was_fitted_for_other_energies(probe):
    """Another EMD time constant than the shipped fit's: estimates go on, and the start-up
    log, the diagnostics (level WARN, the parameter named) and a live change back say so."""
    from ttimpact_ros.processing.processor_schema import processor_values

    params = {"receptive_fields": ["left:90:0:2:8"], "emd_tau_s": 0.1, "readout": "energy"}
    with _streaming_processor(probe, params) as (proc, est, diag):
        said = "calibration fitted for other parameters (emd_tau_s): seconds off"
        assert diag.wait_for(lambda ms: any(
            _diag(m).get("calibration_mismatch") == "emd_tau_s"
            and _diag(m)["_level"] == WARN and _diag(m)["_message"] == said
            for m in ms), 15), [_diag(m) for m in diag.messages[-3:]]
        assert "MISMATCH: fitted with another pipeline: emd_tau_s" in proc.output()
        # back to the fitted value, live: the warning is lifted
        n = len(diag.messages)
        res = probe.set_parameters("processor_node",
                                   {"emd_tau_s": processor_values()["emd_tau_s"]}, 10.0)
        assert res[0].successful, res
        assert diag.wait_for(lambda ms: any(_diag(m).get("calibration_mismatch") == ""
                                            for m in ms[n:]), 15), proc.output()
        log = proc.output()
    assert "calibration: fitted" in log.split("parameters applied")[-1], log[-2000:]

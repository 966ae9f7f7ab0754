"""replay_node -> processor_node -> a test subscriber, each in its own process, real DDS on
loopback (the environment comes from conftest: loopback profile, per-session domain).

- every frame of a recording gets an estimate (reliable QoS, lockstep pacing), in order, with
  the image's stamp and frame_id, plus an LPTC map per frame;
- a simulated approach (optic flow speeding up) shows motion energy rising and time to impact
  falling, and the alert level rising;
- rate pacing, looping and /clock.
"""
from __future__ import annotations


import numpy as np
import pytest


from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

from ttimpact_msgs.msg import TimeToImpact, TimeToImpactArray  # noqa: E402
from ttimpact_ros.core.receptive_field import energy_receptive_field_specs  # noqa: E402
from ttimpact_ros.core.schema import preset  # noqa: E402
from ttimpact_ros.nodes import qos  # noqa: E402
from ttimpact_ros.nodes.harness import (MovingTexture, NodeProcess, Probe,  # noqa: E402
                                        latched_outputs, stamp_s)

pytestmark = pytest.mark.ros

N = 300
T0 = 100.0
#: Reliable, deep subscription: every frame is processed.
RELIABLE_INPUT = {"qos_overrides./camera/image_raw.subscription.reliability": "reliable",
                  "qos_overrides./camera/image_raw.subscription.depth": 1000,
                  # deep, transient-local outputs: this process may discover the processor
                  # late or stall on 2 shared cores, and still gets every estimate
                  **latched_outputs("tti/estimate", "tti/lptc")}
#: The replay's image writer keeps every frame until acknowledged (no loss when the
#: processor stalls on loaded cores).
DEEP_REPLAY = {"qos_overrides./camera/image_raw.publisher.depth": 1000,
               **latched_outputs("/clock")}
#: A calibration whose range covers the synthetic approach's energies (~0.05 .. 0.5):
#: E = 1 / (1 + 0.4 t^1.5), i.e. 8 s at E = 0.1, 1.5 s at E = 0.58.
TEST_CALIBRATION = {"calibration.A": 0.0, "calibration.K": 1.0, "calibration.B": -1.5,
                    "calibration.C": 1.0, "calibration.Q": 0.4, "calibration.V": 1.0,
                    "calibration.max_tti_s": 20.0, "warmup_s": 0.5,
                    "calibration_file": "",   # the curve above, not the shipped fit ...
                    "readout": "energy",      # ... for every field of the energy readout's ring
                    "receptive_fields": energy_receptive_field_specs()}
#: ... and the pipeline values whose energies it was matched to: the schema defaults of #4
#: (the tuned preset responds on another scale; this test is about the node, not the tuning)
UNTUNED_4 = {k: v for k, v in preset(4, tuned=False).items() if v != preset(4)[k]}


@pytest.fixture(scope="module")
def approach(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "approach.ttrec"
    return MovingTexture(N, 0.05, 0.45).write_recording(path, t0=T0)


@pytest.fixture(scope="module")
def probe():
    p = Probe("test_pipeline_probe")
    yield p
    p.close()


def _wait_graph(probe, proc, *collectors):
    assert probe.wait_matched(*collectors), f"processor did not come up:\n{proc.output()}"


def test_every_frame_estimated_with_stamps_and_falling_tti(approach, probe):
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    lptc = probe.subscribe(Image, "tti/lptc", qos.latched_qos(1000))
    eof = probe.subscribe(UInt64, "replay/end_of_file", qos.latched_qos())
    params = {**RELIABLE_INPUT, **TEST_CALIBRATION, **UNTUNED_4}
    with NodeProcess("processor", params) as proc:
        _wait_graph(probe, proc, est, lptc)
        with NodeProcess("replay", {"source": str(approach), "pace": "lockstep",
                                    "frame_id": "test_cam", "start_delay_s": 0.0,
                                    **DEEP_REPLAY}) as rep:
            assert eof.wait_for(1, 60), f"no end of file:\n{rep.output()}\n{proc.output()}"
            assert est.wait_for(N, 10), f"{len(est)} of {N} estimates; missing " + str(
                sorted(set(range(N)) - {round((stamp_s(m.header.stamp) - T0) * 100)
                                        for m in est.messages}))
            assert lptc.wait_for(N, 10), f"{len(lptc)} of {N} LPTC maps"
            assert eof.messages[0].data == N
            assert "end of file" in rep.output()
        assert proc.alive(), proc.output()

    msgs = est.messages
    assert len(msgs) == N  # exactly one per frame, no duplicates
    stamps = np.array([stamp_s(m.header.stamp) for m in msgs])
    np.testing.assert_allclose(stamps, T0 + np.arange(N) / 100.0, atol=2e-9)
    assert {m.header.frame_id for m in msgs} == {"test_cam"}
    # the ring: 16 fields and the frontal looming field, in the same order in every message
    names = [e.receptive_field for e in msgs[0].estimates]
    assert len(names) == 17 and {"left", "right", "front", "rear", "ahead"} <= set(names)
    assert all([e.receptive_field for e in m.estimates] == names for m in msgs)
    by_name = [{e.receptive_field: e for e in m.estimates} for m in msgs]
    e0 = by_name[0]["left"]
    assert (e0.azimuth_deg, e0.elevation_deg) == (90.0, 0.0)
    # the LPTC maps carry the same stamps, 36 x 180 32FC1
    assert [stamp_s(m.header.stamp) for m in lptc.messages] == list(stamps)
    assert {(m.width, m.height, m.encoding) for m in lptc.messages} == {(180, 36, "32FC1")}

    energy = np.array([m["left"].motion_energy for m in by_name])
    tti = np.array([m["left"].time_to_impact_s for m in by_name])
    level = np.array([m["left"].level for m in by_name])
    conf = np.array([m["left"].confidence for m in by_name])
    assert np.all(np.isfinite(energy))
    q = N // 4
    # motion energy rises and time to impact falls as the flow speeds up
    assert energy[3 * q:].mean() > 1.5 * energy[q:2 * q].mean()
    late, mid = tti[3 * q:], tti[q:2 * q]
    assert np.isfinite(late).all(), late
    assert np.median(late) < 0.8 * np.median(mid), (np.median(late), np.median(mid))
    from scipy.stats import spearmanr

    ok = np.isfinite(tti[q:])
    rho = spearmanr(np.arange(N)[q:][ok], tti[q:][ok]).statistic
    assert rho < -0.5, f"time to impact not falling: Spearman rho {rho:.2f}"
    assert level[3 * q:].max() >= TimeToImpact.LEVEL_MONITOR
    assert level[3 * q:].mean() >= level[q:2 * q].mean()
    # confidence: 0..1, ramps up over warmup_s after the start
    assert ((conf >= 0) & (conf <= 1)).all()
    assert conf[0] < 0.1 and conf[3 * q:].max() > 0.5
    # direction: the texture drifts towards increasing azimuth all round (as a forward
    # translation on the left half, against it on the right half)
    def field(name, attr):
        return np.array([getattr(m[name], attr) for m in by_name[q:]])

    assert np.median(np.abs(field("left", "flow_direction_deg"))) < 45.0
    assert np.median(field("left", "direction_agreement")) > 0.7
    assert np.median(field("right", "direction_agreement")) < -0.7
    right_tti, right_conf = field("right", "time_to_impact_s"), field("right", "confidence")
    assert np.all(right_conf[np.isfinite(right_tti)] <= 0.3)
    # heading and tail: never seconds
    for name in ("front", "rear"):
        assert np.isnan(field(name, "time_to_impact_s")).all()
        assert np.isnan(field(name, "direction_agreement")).all()
        assert (field(name, "level") == TimeToImpact.LEVEL_UNKNOWN).all()
        assert (field(name, "confidence") == 0.0).all()


def test_rate_pacing_loop_and_clock(tmp_path, probe):
    n = 40
    rec = MovingTexture(n, 0.3, 0.3).write_recording(tmp_path / "short.ttrec", t0=5.0)
    clock = probe.subscribe(Clock, "/clock", qos.latched_qos(1000))
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    with NodeProcess("processor", RELIABLE_INPUT) as proc:
        _wait_graph(probe, proc, est)
        with NodeProcess("replay", {"source": str(rec), "pace": "rate", "rate_factor": 2.0,
                                    "loop": True, "publish_clock": True,
                                    "start_delay_s": 0.0, **DEEP_REPLAY}) as rep:
            assert est.wait_for(2 * n + 5, 30), f"{len(est)} estimates\n{rep.output()}"
            # our /clock reader may discover the replay process only after a while
            assert clock.wait_for(2 * n, 30), f"{len(clock)} /clock messages"
        handled = proc.output()
    # looping keeps time increasing: no stamp goes back, the pipeline never restarts
    stamps = np.array([stamp_s(m.header.stamp) for m in est.messages])
    assert np.all(np.diff(stamps) > 0)
    assert stamps[2 * n - 1] - stamps[0] == pytest.approx((2 * n - 1) / 100.0, abs=1e-6)
    assert "time went back" not in handled
    # /clock: increasing, on the frames' time grid, past the end of the first pass
    c = np.array([stamp_s(m.clock) for m in clock.messages])
    assert np.all(np.diff(c) > 0)
    k = (c - 5.0) * 100.0
    np.testing.assert_allclose(k, np.round(k), atol=1e-4)
    assert c.min() >= 5.0 - 1e-9 and c.max() > 5.0 + n / 100.0


def test_replay_from_a_bag_topic(tmp_path, probe):
    from ttimpact_ros.io.sinks import FrameSink

    n = 30
    tex = MovingTexture(n, 0.2, 0.2)
    bag = tmp_path / "run.mcap"
    sink = FrameSink(bag, width=180, height=36, encoding="mono16", bit_depth=12, fps=100.0,
                     topic="/cam/front/image")
    for i in range(n):
        sink.write(20.0 + i / 100.0, tex.mono16(i))
    sink.close()
    est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(1000))
    with NodeProcess("processor", RELIABLE_INPUT) as proc:
        _wait_graph(probe, proc, est)
        with NodeProcess("replay", {"source": str(sink.path), "bag_topic": "/cam/front/image",
                                    "pace": "lockstep", "start_delay_s": 0.0,
                                    **DEEP_REPLAY}) as rep:
            assert est.wait_for(lambda ms: sum(20.0 <= stamp_s(m.header.stamp) < 21.0
                                               for m in ms) >= n, 30), rep.output()
    stamps = sorted(stamp_s(m.header.stamp) for m in est.messages
                    if 20.0 <= stamp_s(m.header.stamp) < 21.0)
    np.testing.assert_allclose(stamps, 20.0 + np.arange(n) / 100.0, atol=2e-6)

"""Warm start: the processor builds and warms its pipeline before it
subscribes, and again on a parameter change that rebuilds state, so a 100 Hz stream is
answered from its first frame and right after such a change.

- without ROS: :meth:`FrameProcessor.warm_up` changes no result bit (it runs on a scratch
  pipeline); after it, processing frames of every input kind loads no further numba kernel and
  builds no further unwrap table; the same holds after :meth:`FrameProcessor.prepare` of a
  change that switches a stage on;
- a fresh ``processor_node`` answers >= 99 % of a 100 Hz best-effort stream from the first
  frame published, and >= 99 % right after a change that needs kernels it never used
  (compiled in the background: its numba cache holds only its own algorithm's kernels).

Before this issue a fresh node lost its first 0.1-0.35 s of frames with the kernels cached
(frames 2 to 13-35) and ~all of its first 4 s with them not cached; a change needing new
kernels stalled it 1-3 s (measured by running this file against the previous
``processor_node``: it fails there).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.nodes.harness import MovingTexture
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import processor_values

REPO = Path(__file__).resolve().parents[1]


# -- without ROS ----------------------------------------------------------------------------
def _stamps(n: int) -> np.ndarray:
    t = 50.0 + np.arange(n) / 100.0
    t[20] = t[19]          # a repeated stamp: rejected
    t[35:] += 2.0          # a jump beyond max_frame_gap_s: restart
    return t


def _run(fp: FrameProcessor, frames: list[np.ndarray], stamps: np.ndarray) -> list:
    out = []
    for t, f in zip(stamps, frames):
        try:
            r = fp.process(float(t), f)
        except Exception as exc:  # noqa: BLE001 - compared like results
            out.append(("rejected", type(exc).__name__, getattr(exc, "reason", "")))
            continue
        out.append((r.stamp_s, r.restarted, r.lptc.tobytes(),
                    [tuple(e.items()) for e in r.estimates]))
    return out


@pytest.mark.parametrize("algorithm", [2, 4])
def test_warm_up_changes_no_result_bit(algorithm):
    """The first real frame after warm_up() starts exactly as without it (the offline
    process-bag == live node test relies on this too)."""
    tex = MovingTexture(60, 0.1, 0.4)
    frames = [tex.mono16(i) for i in range(60)]
    values = processor_values({"warmup_s": 0.3}, algorithm=algorithm)
    cold = _run(FrameProcessor(values), frames, _stamps(60))
    warm_fp = FrameProcessor(values)
    assert warm_fp.warm_up() > 0.0
    warm = _run(warm_fp, frames, _stamps(60))
    assert warm == cold
    assert sum(r[0] == "rejected" for r in warm) == 1
    assert [r[1] for r in warm if r[0] != "rejected"].count(True) == 2   # start + jump
    assert warm_fp.handled == {"time_jump": 1}


def test_warm_up_of_annular_input_changes_no_result_bit():
    from ttimpact_ros.optics.lens import LensCalibration

    h, w = LensCalibration.default().shape
    rng = np.random.default_rng(3)
    frames = [np.clip(2000 + 300 * rng.standard_normal((h, w)), 0, 4095).astype(np.uint16)
              for _ in range(3)]
    values = processor_values({}, algorithm=4)
    cold = _run(FrameProcessor(values), frames, 10.0 + np.arange(3) / 100.0)
    warm_fp = FrameProcessor(values)
    warm_fp.warm_up()
    assert _run(warm_fp, frames, 10.0 + np.arange(3) / 100.0) == cold


#: Runs in a fresh interpreter (numba kernels load once per process, so the test process,
#: where other tests ran, cannot show what a first frame loads): counts the compiled or
#: cache-loaded overloads of every numba kernel, and the unwrap tables built, around frames.
_PROBE = r"""
import importlib, json, sys
import numpy as np
from ttimpact_ros.core import _kernels
# (import_module: the optics package exports a function named unwrap)
unwrap = importlib.import_module("ttimpact_ros.optics.unwrap")
from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.nodes.harness import MovingTexture

if not _kernels.AVAILABLE:
    print(json.dumps(None)); sys.exit(0)
built = []
_init = unwrap.Unwrapper.__init__
def counting_init(self, *a, **kw):
    built.append(1)
    _init(self, *a, **kw)
unwrap.Unwrapper.__init__ = counting_init

def loaded():
    return sum(len(getattr(k, "signatures", ())) for k in vars(_kernels).values()
               if hasattr(k, "signatures"))

tex = MovingTexture(20)
lens_frame = np.full(LensCalibration.default().shape, 1500, np.uint16)
lens_frame[::5] = 2500
def frames(fp, t0, stages=False):
    '''mono16 working images (20: past the readout's first full buffer, whose window sums
    take a kernel of their own), mono8, 32FC1, and an annular sensor frame'''
    for i in range(20):
        fp.process(t0 + i / 100, tex.mono16(i), stages=stages and i == 19)
    fp.process(t0 + 0.20, np.round(tex.frame(20) * 255).astype(np.uint8))
    fp.process(t0 + 0.21, tex.frame(1).astype(np.float32))
    fp.process(t0 + 0.22, lens_frame)

out = {}
# warm_up() before the first frame of this process: nothing is loaded or built by the frames
# (first, so that no earlier stream has loaded a kernel the warm-up should have)
fp = FrameProcessor(processor_values({}, algorithm=4))
a, b = loaded(), len(built)
fp.warm_up()
out["warm_up_built"] = [loaded() - a, len(built) - b]
a, b = loaded(), len(built)
frames(fp, 20.0, stages=True)
out["after_warm_up"] = [loaded() - a, len(built) - b]
# control: without a warm-up the first frames of another algorithm load its kernels and
# build the unwrap tables
fp = FrameProcessor(processor_values({}, algorithm=1))
a, b = loaded(), len(built)
frames(fp, 10.0)
out["control"] = [loaded() - a, len(built) - b]
# a change switching contrast adaptation on (algorithm 2 runs without it): prepare() warms
fp = FrameProcessor(processor_values({}, algorithm=2))
fp.warm_up()
frames(fp, 30.0)
prep = fp.prepare({"contrast_adaptation_enabled": True, "ca_source": 1,
                   "mli_output": "opponent"})
a, b = loaded(), len(built)
fp.commit(prep)
frames(fp, 31.0)
out["after_prepare"] = [loaded() - a, len(built) - b]
print(json.dumps(out))
"""


def test_warm_up_loads_every_kernel_and_table_the_first_frames_use():
    # (numba's disk cache as it is: a kernel loaded from it counts like a compiled one)
    env = {k: v for k, v in os.environ.items() if k != "TTIMPACT_NUMBA"}
    res = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         env=env, cwd=str(REPO), timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if out is None:
        pytest.skip("numba is not installed: no kernels to warm")
    # the check can fail: the warm-up loads kernels and builds the tables, frames without a
    # warm-up build them (without _kernels.warm_field_means in the warm-up, the frames after
    # it loaded one kernel: the readout's window sums, at its first full buffer)
    assert out["warm_up_built"][0] > 0 and out["warm_up_built"][1] == 1, out
    assert out["control"][1] == 1, out
    assert out["after_warm_up"] == [0, 0], out
    assert out["after_prepare"] == [0, 0], out


_PRECOMPILE_PROBE = r"""
import json, os, sys
from ttimpact_ros.core import _kernels
from ttimpact_ros.processing.frame_processor import FrameProcessor, precompile_out_of_process
from ttimpact_ros.processing.processor_schema import processor_values

if not _kernels.AVAILABLE:
    print(json.dumps(None)); sys.exit(0)
kernels = [k for k in vars(_kernels).values() if hasattr(k, "stats")]
def compiled():  # kernels compiled in this process: numba's cache misses
    return sum(sum(k.stats.cache_misses.values()) for k in kernels)
out = {}
fp = FrameProcessor(processor_values({}, algorithm=2))
fp.warm_up()
a = compiled()
prep = fp.prepare({"contrast_adaptation_enabled": True, "mli_output": "opponent"},
                  out_of_process=sys.argv[1] == "child")
out["compiled"] = compiled() - a
out["compile_s"], out["compile_error"] = prep.compile_s, prep.compile_error
if sys.argv[1] == "child":
    # a change that needs no other kernel (a gain) starts no child
    prep = fp.prepare({"lmc_gain": 2.5}, out_of_process=True)
    out["gain_compile_s"] = prep.compile_s
    # a child that cannot start: the prepare compiles in-process and says why
    sys.executable = "/nonexistent/python"
    prep = fp.prepare({"nonlinearity_enabled": True}, out_of_process=True)
    out["broken_child_error"] = prep.compile_error
    out["broken_child_value"] = prep.values["nonlinearity_enabled"]
    sys.executable = os.environ["REAL_PYTHON"]
    try:
        precompile_out_of_process({**fp.values, "algorithm": "not a number"})
    except RuntimeError as exc:
        out["bad_values"] = str(exc)
print(json.dumps(out))
"""


@pytest.mark.slow
def test_a_rebuild_compiles_its_kernels_in_a_child_and_only_loads_them(tmp_path):
    out = {}
    for mode in ("control", "child"):     # each in a fresh process on an empty numba cache
        env = {k: v for k, v in os.environ.items() if k != "TTIMPACT_NUMBA"}
        env.update(NUMBA_CACHE_DIR=str(tmp_path / mode), REAL_PYTHON=sys.executable)
        res = subprocess.run([sys.executable, "-c", _PRECOMPILE_PROBE, mode],
                             capture_output=True, text=True, env=env, cwd=str(REPO),
                             timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        out[mode] = json.loads(res.stdout.strip().splitlines()[-1])
        if out[mode] is None:
            pytest.skip("numba is not installed: no kernels to compile")
    # control: the change needs kernels algorithm 2 never used, compiled by the prepare
    assert out["control"]["compiled"] > 0 and out["control"]["compile_s"] == 0, out
    # with a child: it compiled them, this process only loaded them from the cache
    child = out["child"]
    assert child["compiled"] == 0 and child["compile_s"] > 0 and child["compile_error"] == "", \
        out
    assert child["gain_compile_s"] == 0, out
    assert "nonexistent" in child["broken_child_error"], out
    assert child["broken_child_value"] is True, out
    assert "kernel compile child exited 1" in child["bad_values"], out


def test_which_changes_are_warmed():
    assert FrameProcessor.needs_warm_up({"contrast_adaptation_enabled": True})
    assert FrameProcessor.needs_warm_up({"input_mode": "annular", "warmup_s": 1.0})
    assert FrameProcessor.needs_warm_up({"lmc_gain": 2.0})
    assert not FrameProcessor.needs_warm_up({"receptive_fields": ["a:0"], "level_alert_s": 0.5,
                                             "calibration.K": 2.0, "publish_lptc": False})


def test_prepare_touches_nothing_until_commit_and_fails_whole():
    fp = FrameProcessor(processor_values({"receptive_fields": ["left:90:0:2:8"]}, algorithm=4))
    tex = MovingTexture(10)
    fp.process(1.0, tex.mono16(0))
    before = (dict(fp.values), fp.pipeline.params.values, fp.receptive_fields, fp.readout.estimators)
    prep = fp.prepare({"receptive_fields": ["a:0:0:4:8", "b:180:0:4:8"], "lmc_gain": 2.0,
                       "level_alert_s": 0.5})
    assert (dict(fp.values), fp.pipeline.params.values, fp.receptive_fields,
            fp.readout.estimators) == before
    r = fp.process(1.01, tex.mono16(1))
    assert [e["receptive_field"] for e in r.estimates] == ["left"]
    fp.commit(prep)
    r = fp.process(1.02, tex.mono16(2))
    assert [e["receptive_field"] for e in r.estimates] == ["a", "b"]
    assert fp.pipeline.params["lmc_gain"] == 2.0 and fp.values["level_alert_s"] == 0.5
    assert not r.restarted                            # a change does not restart the stream
    # a change that cannot be built leaves everything as it was (apply is all or nothing)
    state = (dict(fp.values), fp.pipeline.params.values, fp.receptive_fields)
    with pytest.raises(ValueError):
        fp.apply({"receptive_fields": ["c:90"], "lmc_gain": -5.0})
    assert (dict(fp.values), fp.pipeline.params.values, fp.receptive_fields) == state


# -- a live processor (another process, real DDS on loopback) -------------------------------
@pytest.fixture(scope="module")
def algorithm2_cache(tmp_path_factory) -> Path:
    """A numba cache holding algorithm 2's kernels only (compiled here, once): a processor of
    algorithm 2 starts from it as from a warm cache, and switching contrast adaptation on then
    needs kernels compiled -- the costly kind of rebuild."""
    d = tmp_path_factory.mktemp("numba_algorithm2")
    code = ("from ttimpact_ros.processing.frame_processor import FrameProcessor\n"
            "from ttimpact_ros.processing.processor_schema import processor_values\n"
            "FrameProcessor(processor_values({}, algorithm=2)).warm_up()\n")
    env = {k: v for k, v in os.environ.items() if k != "TTIMPACT_NUMBA"}
    subprocess.run([sys.executable, "-c", code], env={**env, "NUMBA_CACHE_DIR": str(d)},
                   cwd=str(REPO), check=True, timeout=300)
    return d


@pytest.mark.slow
@pytest.mark.ros
def test_fresh_processor_answers_a_100hz_stream_from_its_first_frame_and_after_a_rebuild(
        tmp_path, algorithm2_cache):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image

    from ttimpact_msgs.msg import TimeToImpactArray
    from ttimpact_ros.nodes import qos
    from ttimpact_ros.nodes.harness import (ImageStream, NodeProcess, Probe, latched_outputs,
                                            stamp_key)

    tex = MovingTexture(200, 0.3, 0.3)
    frames = [tex.mono16(i) for i in range(200)]
    # default input QoS (best effort, keep-last IMAGE_QUEUE_DEPTH): what a robot runs
    params = {"algorithm": 2, **latched_outputs("tti/estimate"), "publish_lptc": False}
    cache = shutil.copytree(algorithm2_cache, tmp_path / "numba")
    env = {"NUMBA_CACHE_DIR": str(cache)}
    with Probe("test_warm_start_probe") as probe, \
            NodeProcess("processor", params, env=env) as proc:
        est = probe.subscribe(TimeToImpactArray, "tti/estimate", qos.latched_qos(2000))
        diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.reliable_qos(100))
        pub = probe.publisher(Image, "camera/image_raw", qos.reliable_qos(10))
        # the subscription exists only once the processor is warm
        assert probe.wait_for_subscribers(pub, 1, 60), proc.output()
        assert probe.wait_matched(est, diag, timeout=30, settle=0.5), proc.output()
        # (settle: the processor's reader matches this writer about when this writer matches
        # it; frames sent before are lost to discovery, not to the processor)
        client = probe.param_client("processor_node")
        stream = ImageStream(pub, lambda i: frames[i % 200]).start()
        try:
            time.sleep(2.0)
            t_change = time.time()
            # a rebuild needing kernels algorithm 2 never ran (compiled in the background
            # while frames go on with the old values), and new receptive fields with it
            res = client.set({"contrast_adaptation_enabled": True,
                              "receptive_fields": ["front:0:0:4:8"]})
            assert all(r.successful for r in res), [r.reason for r in res]
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not any(
                    [e.receptive_field for e in m.estimates] == ["front"]
                    for m in est.messages[-5:]):
                time.sleep(0.1)
            time.sleep(1.5)          # and 150 frames after it took effect
            stream.pause()
        finally:
            stream.close()
            client.close()
        sent = stream.snapshot()
        est.wait_for(lambda ms: len(ms) >= len(sent), 5)
        answered = {stamp_key(m.header.stamp): m for m in est.messages}
        figures = {kv.key: kv.value for kv in diag.messages[-1].status[0].values}
        assert proc.alive(), proc.output()

    before = [k for k, t in sent if t < t_change]
    after = [k for k, t in sent if t >= t_change]
    lost_before = [i for i, k in enumerate(before) if k not in answered]
    lost_after = [i for i, k in enumerate(after) if k not in answered]
    print(f"\nwarm start: warm-up {figures.get('warm_up_s')} s, rebuild "
          f"{figures.get('last_rebuild_ms')} ms; answered {len(before) - len(lost_before)} of "
          f"{len(before)} from the first frame, {len(after) - len(lost_after)} of "
          f"{len(after)} after the change")
    assert len(before) >= 150 and len(after) >= 100
    # >= 99 %: building state on the first frame lost frames 2 to 13-35 (the first frame's 0.25-0.35 s)
    assert len(lost_before) <= 0.01 * len(before), f"lost frames {lost_before}"
    assert len(lost_after) <= 0.01 * len(after), f"lost frames {lost_after}"
    # the change is all or nothing, and in order: the default ring's estimates, then "front"
    names = [tuple(e.receptive_field for e in answered[k].estimates) for k, _ in sent
             if k in answered]
    switch = names.index(("front",))
    assert len(set(names[:switch])) == 1 and len(names[0]) == 17 and "left" in names[0]
    assert set(names[switch:]) == {("front",)}
    assert float(figures["last_rebuild_ms"]) > 0
    assert figures["rebuild_compile_fallbacks"] == "0"    # the kernels compiled in a child

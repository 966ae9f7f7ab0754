"""Node latency benchmark: end-to-end latency from image stamp to estimate, and the fraction
of frames processed, over real DDS on loopback.

Cases (each ``duration_s`` at ``rate_hz``):

- ``small/processes``: 36 x 180 mono16, replay_node -> processor_node (separate processes),
  the processor's default sensor-data QoS;
- ``full/composed``: 1936 x 1216 mono16 annular frames, replay and processor composed in one
  process (``ttimpact_composed --replay``);
- ``full/processes``: the usual ROS layout -- the camera's process (here the replay) and the
  processor in another: the frames are unwrapped in the camera's process
  (``ttimpact_composed --replay --unwrap``) and only the 36 x 180 panorama crosses, on
  ``camera/image_panorama`` (reliable, depth 10), to ``processor_node`` remapped to it;
- ``full/raw-processes``: the raw frames across two processes, replay_node -> processor_node
  (reliable, depth 10 -- best effort loses most 4.7 MB frames): the layout before
  ``unwrap_node``, kept for comparison;
- ``full/unwrap-node``: three processes, replay_node -> unwrap_node -> processor_node: the
  layout with a camera driver from another package (the raw hop is still paid, now to
  unwrap_node).

The replay stamps each frame when it publishes it (``restamp``); latency is the time from
that stamp to the estimate's arrival in this (the benchmark's) process, so it includes one
small-message hop; the first ``WARMUP_S`` (0.5 s) of each run is left out of it (steady
state). The fraction processed counts every frame published (distinct stamps estimated /
frames the replay published): the processor warms up before it subscribes.
Frames come from a short recording played in a loop (``max_frames``
limits the run). Each result carries the 1-minute load average at its end (the machine's
cores are shared). Environment (DDS loopback, domain) is the caller's.

``python -m ttimpact_ros.nodes.node_bench [--duration S] [--cases full/composed,full/processes]``
prints the figures; :func:`node_latency_bench` returns them.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np
from scipy.ndimage import map_coordinates
from std_msgs.msg import UInt64

from ttimpact_msgs.msg import TimeToImpactArray
from ttimpact_ros.core import geometry
from ttimpact_ros.io.recording import RecordingWriter
from ttimpact_ros.io.topics import IMAGE_TOPIC, PANORAMA_TOPIC, absolute
from ttimpact_ros.optics.lens import LensCalibration

from . import harness, qos
from .harness import MovingTexture, NodeProcess, Probe, latched_outputs, stamp_s

# harness.MODULES does not list unwrap_node yet (harness.py is edited elsewhere; reported):
# until it does, NodeProcess("unwrap") finds its module here.
harness.MODULES.setdefault("unwrap", "ttimpact_ros.nodes.unwrap_node")

#: ``layout``: ``raw`` replay_node -> processor_node; ``composed`` one process;
#: ``unwrap-composed`` replay + unwrap_node in one process -> processor_node on the panorama;
#: ``unwrap-node`` replay_node -> unwrap_node -> processor_node.
CASES: dict[str, dict[str, Any]] = {
    "small/processes": {"full": False, "layout": "raw"},
    "full/composed": {"full": True, "layout": "composed"},
    "full/processes": {"full": True, "layout": "unwrap-composed"},
    "full/raw-processes": {"full": True, "layout": "raw"},
    "full/unwrap-node": {"full": True, "layout": "unwrap-node"},
}
#: Left out of the statistics at the start of each case (s).
WARMUP_S = 0.5
TARGETS = {"small/processes": "p99 <= 5 ms", "full/composed": ">= 99% processed",
           "full/processes": ">= 99% processed, p99 <= 10 ms",
           "full/raw-processes": "(before unwrap_node: reported)",
           "full/unwrap-node": "(driver from another package: reported)"}
#: The processor's input remapped to the panorama; its QoS override parameters then name
#: the panorama topic (they use the resolved topic name).
PANORAMA_REMAP = ["-r", f"{IMAGE_TOPIC}:={PANORAMA_TOPIC}"]


def reliable_input(topic: str, depth: int = 10) -> dict[str, Any]:
    """QoS override parameters making a node's subscription to ``topic`` reliable with
    ``depth`` (the resolved name: after a remap, the new one)."""
    t = absolute(topic)
    return {f"qos_overrides.{t}.subscription.reliability": "reliable",
            f"qos_overrides.{t}.subscription.depth": depth}


def small_recording(path: Path, n: int = 200) -> Path:
    """``n`` 36 x 180 mono16 frames of a texture drifting in azimuth."""
    return MovingTexture(n, 0.3, 0.3).write_recording(path, t0=1.0)


def full_recording(path: Path, n: int = 16) -> Path:
    """``n`` annular 1936 x 1216 frames of a texture drifting in azimuth, through the lens
    model (so the processor's unwrap sees real motion)."""
    lens = LensCalibration.default()
    az, el = lens.pixel_directions(np.float32)
    inside = np.isfinite(az) & np.isfinite(el)
    col = np.where(inside, geometry.column_of_azimuth(np.where(inside, az, 0.0)), 0.0)
    row = np.clip(np.where(inside, geometry.row_of_elevation(np.where(inside, el, 0.0)), 0.0),
                  0, 35)
    tex = MovingTexture(n, 0.3, 0.3)
    h, w = lens.shape
    with RecordingWriter(path, w, h, pixel_format="mono16", fps=100.0) as wr:
        for i in range(n):
            c = (col + tex.phase[i]) * 4.0 % 720.0
            v = map_coordinates(tex.texture, [row * (tex.texture.shape[0] - 1) / 35.0, c],
                                order=1, mode="grid-wrap")
            frame = np.where(inside, np.round(v * 4095), 0).astype(np.uint16)
            wr.write(frame, 1.0 + i / 100.0)
    return path


def run_case(name: str, *, duration_s: float = 10.0, rate_hz: float = 100.0,
             workdir: Path | None = None, log: Any = None) -> dict[str, Any]:
    """Run one case; returns a dict of figures."""
    spec = CASES[name]
    layout = spec["layout"]
    workdir = Path(workdir or tempfile.mkdtemp(prefix="ttimpact_bench_"))
    rec = workdir / ("full.ttrec" if spec["full"] else "small.ttrec")
    if not rec.exists():
        (full_recording if spec["full"] else small_recording)(rec)
    n = int(round(duration_s * rate_hz))
    replay = {"source": str(rec), "pace": "rate", "rate_factor": rate_hz / 100.0,
              "loop": True, "restamp": True, "max_frames": n, "start_delay_s": 1.0}
    proc_params: dict[str, Any] = {**latched_outputs(qos.ESTIMATE_TOPIC, depth=n + 100),
                                   "publish_lptc": False}
    proc_args: list[str] = []
    if layout in ("unwrap-composed", "unwrap-node"):
        proc_params.update(reliable_input(PANORAMA_TOPIC))
        proc_args = PANORAMA_REMAP
    elif spec["full"]:
        proc_params.update(reliable_input(IMAGE_TOPIC))
    procs: list[NodeProcess] = []
    probe = Probe("ttimpact_bench_probe")
    try:
        est = probe.subscribe(TimeToImpactArray, qos.ESTIMATE_TOPIC, qos.latched_qos(n + 100))
        eof = probe.subscribe(UInt64, "replay/end_of_file", qos.latched_qos())
        if layout == "composed":
            procs.append(NodeProcess("composed", {**proc_params, **replay},
                                     args=["--replay"]).start())
        else:
            procs.append(NodeProcess("processor", proc_params,
                                     extra_ros_args=proc_args).start())
            probe.wait_matched(est, timeout=30)
            if layout == "unwrap-composed":
                # the replay's first frame waits for the processor's panorama subscription
                procs.append(NodeProcess("composed", replay,
                                         args=["--replay", "--unwrap"]).start())
            else:
                if layout == "unwrap-node":
                    procs.append(NodeProcess("unwrap", reliable_input(IMAGE_TOPIC)).start())
                    # the replay waits for unwrap_node's subscription, not for the
                    # processor's to the panorama: let that match first
                    _wait_for_graph(probe, PANORAMA_TOPIC, timeout=30)
                procs.append(NodeProcess("replay", replay).start())
        if not eof.wait_for(1, duration_s * 3 + 60):
            raise RuntimeError(f"{name}: replay did not finish\n"
                               + "\n".join(p.output()[-2000:] for p in procs))
        published = int(eof.messages[0].data)
        est.wait_for(published, 5.0)
        time.sleep(0.5)
    finally:
        for p in procs:
            p.close()
        probe.close()
    seen: dict[float, float] = {}
    for m, t in zip(est.messages, est.times):
        s = stamp_s(m.header.stamp)
        seen.setdefault(s, t - s)
    # The fraction counts every frame published: the processor warms up before it
    # subscribes, so the first frames must be processed too. The latency is the steady
    # state's: the first WARMUP_S of stamps are left out.
    first = min(seen) if seen else 0.0
    lat = np.array([v for s, v in seen.items() if s >= first + WARMUP_S]) * 1e3
    res = {"case": name, "frames": published, "processed": len(seen),
           "fraction": len(seen) / max(1, published), "rate_hz": rate_hz,
           "p50_ms": float(np.percentile(lat, 50)) if lat.size else float("nan"),
           "p99_ms": float(np.percentile(lat, 99)) if lat.size else float("nan"),
           "max_ms": float(lat.max()) if lat.size else float("nan"),
           "target": TARGETS[name], "load_avg_1min": os.getloadavg()[0]}
    if log:
        log(format_result(res))
    return res


def _wait_for_graph(probe: Probe, topic: str, timeout: float, settle: float = 1.0) -> None:
    """Until the probe sees a publisher and a subscriber of ``topic``, then ``settle`` s
    (the two see each other at about the same time)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if probe.node.count_publishers(topic) and probe.node.count_subscribers(topic):
            break
        time.sleep(0.05)
    time.sleep(settle)


def format_result(r: dict[str, Any]) -> str:
    return (f"{r['case']:<18} {r['rate_hz']:>5.0f} Hz  frames {r['frames']:>5}  processed "
            f"{100 * r['fraction']:6.2f}%  latency p50 {r['p50_ms']:7.2f} ms  p99 "
            f"{r['p99_ms']:7.2f} ms  max {r['max_ms']:7.2f} ms  (load {r['load_avg_1min']:.2f})"
            f"   target: {r['target']}")


def require_loopback() -> None:
    """Refuse to start ROS processes unless the caller put DDS on loopback
    (``config/loopback.env``, as ``make bench`` / ``make demo`` / the tests do)."""
    if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
        raise OSError("DDS is not restricted to loopback: run through `make bench` / "
                           "`make demo`, or `set -a; . config/loopback.env; set +a` first")


def node_latency_bench(duration_s: float = 10.0, rate_hz: float = 100.0,
                       cases: Iterable[str] | None = None, log: Any = print
                       ) -> list[dict[str, Any]]:
    """Run the cases (default all) and return their figures; ``log`` prints each line."""
    require_loopback()
    with tempfile.TemporaryDirectory(prefix="ttimpact_bench_") as d:
        out = []
        for name in (list(cases) if cases else list(CASES)):
            out.append(run_case(name, duration_s=duration_s, rate_hz=rate_hz,
                                workdir=Path(d), log=log))
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ttimpact_ros.nodes.node_bench",
                                description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=10.0, help="seconds per case")
    p.add_argument("--rate", type=float, default=100.0, help="frame rate (Hz)")
    p.add_argument("--cases", default=",".join(CASES),
                   help=f"comma-separated subset of {', '.join(CASES)}")
    args = p.parse_args(argv)
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        p.error(f"unknown case(s) {unknown}")
    node_latency_bench(args.duration, args.rate, cases)
    return 0


if __name__ == "__main__":
    sys.exit(main())

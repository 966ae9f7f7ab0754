"""Soak benchmark: a long 100 Hz stream through the processor across processes --
drops, latency and resident-memory growth, what hours on a robot would show.

Layouts (``frames``):

- ``full`` (default): 1936 x 1216 mono16 annular frames, unwrapped in the camera's process
  (``ttimpact_composed --replay --unwrap``: replay + unwrap_node) -> ``camera/image_panorama``
  -> ``processor_node`` in another process (docs/reliability_fullres.md);
- ``small``: 36 x 180 mono16 frames, ``replay_node`` -> ``processor_node``.

QoS: reliable, keep-last :data:`DEPTH` at both ends of the image hop and of the estimates to
this process -- every frame must produce an estimate, so a drop is a fault, not congestion.
The replay loops a short recording, restamped (stamp = wall clock at publication, so latency
= estimate arrival - stamp), at ``speed`` x the recorded 100 Hz: ``speed`` > 1 compresses
time (the processor then sees a faster stream; drops and memory per frame keep their
meaning).

Figures (:func:`soak`):

- frames published (``replay/end_of_file``), estimates received (distinct stamps) and
  ``drops`` = published - estimated; the processor's own counters from ``/diagnostics``
  (received, processed, dropped, rejected) and the unwrap node's;
- latency stamp -> estimate after the warm-up: p50 / p99 / max, and p99 of each quarter of
  the run (a latency that creeps up shows there);
- resident memory of the processor and of the camera-side process (``VmRSS`` and
  ``RssAnon`` from ``/proc/<pid>/status``, sampled every :data:`SAMPLE_PERIOD_S`): at the end
  of the warm-up, at the end, the growth between them (MB) and the slope of a least-squares
  line through all samples after the warm-up (MB/h) -- two samples are at the mercy of the
  allocator's momentary state, the slope much less. The camera-side process maps the looped
  recording, whose file pages come and go with the page cache: there ``RssAnon`` is the
  figure a leak would grow.

The warm-up (:func:`warmup_s`) is left out of latency and memory figures (not of drops):
allocator arenas, DDS buffers and Python caches fill during the first seconds.

``python -m ttimpact_ros.nodes.soak_bench [--minutes M] [--speed F] [--frames full|small]``,
or ``ttimpact bench --suite soak [--minutes M]``. Environment (DDS loopback, domain) is the
caller's.
"""
from __future__ import annotations

import argparse
import array
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import UInt64

from ttimpact_msgs.msg import TimeToImpactArray
from ttimpact_ros.io.topics import ESTIMATE_TOPIC, IMAGE_TOPIC, PANORAMA_TOPIC, absolute

from . import qos
from .harness import NodeProcess, Probe, stamp_s
from .node_bench import (PANORAMA_REMAP, full_recording, reliable_input, require_loopback,
                         small_recording)

#: Keep-last depth of the image hop and of the estimates (reliable): 1 s of frames at 100 Hz,
#: so a scheduling stall of the loaded cores, a garbage collection or a page-cache miss
#: delays frames instead of overwriting them.
DEPTH = 100
#: Depth of the probe's estimate subscription and the processor's estimate history (10 s).
ESTIMATE_DEPTH = 1000
#: Recorded frame rate of the looped recordings (Hz).
STREAM_HZ = 100.0
#: Resident memory is read this often (s).
SAMPLE_PERIOD_S = 1.0
#: The processor's /diagnostics period (s): its counters are read from there at the end.
DIAGNOSTICS_PERIOD_S = 0.5
#: Samples of each memory course kept in the result (evenly spaced after the warm-up).
TRAJECTORY_POINTS = 61
#: Progress lines this often (s of wall time).
LOG_PERIOD_S = 60.0
FRAMES = ("full", "small")


def warmup_s(duration_s: float) -> float:
    """Seconds left out at the start: a quarter of the run, at most 60 s (RSS settled within
    about 20 s in every measured run; 30 s of a 2-minute run)."""
    return min(60.0, 0.25 * duration_s)


def rss_kb(pid: int) -> dict[str, int]:
    """``VmRSS``, ``RssAnon``, ``RssFile``, ``RssShmem`` (kB) of a process, from
    ``/proc/<pid>/status`` ({} when it has gone)."""
    out: dict[str, int] = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key in ("VmRSS", "RssAnon", "RssFile", "RssShmem"):
                    out[key] = int(rest.split()[0])
    except OSError:
        return {}
    return out


class _Estimates:
    """Streaming estimate statistics (an hour at 100 Hz is 360 000 messages: keep arrays of
    numbers, not the messages)."""

    def __init__(self) -> None:
        self.stamps = array.array("d")
        self.latency_s = array.array("d")
        self._lock = threading.Lock()

    def __call__(self, msg: Any) -> None:
        now = time.time()
        s = stamp_s(msg.header.stamp)
        with self._lock:
            self.stamps.append(s)
            self.latency_s.append(now - s)

    def __len__(self) -> int:
        return len(self.stamps)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return np.frombuffer(self.stamps, float).copy(), \
                np.frombuffer(self.latency_s, float).copy()


class _Diagnostics:
    """The latest status of each node on /diagnostics, as ``{key: value}``."""

    def __init__(self) -> None:
        self.latest: dict[str, dict[str, str]] = {}

    def __call__(self, msg: Any) -> None:
        for st in msg.status:
            self.latest[st.name] = {kv.key: kv.value for kv in st.values}

    def find(self, word: str) -> dict[str, str]:
        for name, values in self.latest.items():
            if word in name:
                return values
        return {}


def _memory(samples: list[tuple[float, dict[str, int]]], t_warm: float) -> dict[str, Any]:
    """Memory figures of one process from ``(t, rss_kb(...))`` samples."""
    steady = [(t, m) for t, m in samples if t >= t_warm and m]
    if len(steady) < 2:
        return {"samples": len(steady)}
    t = np.array([s[0] for s in steady])
    rss = np.array([s[1]["VmRSS"] for s in steady], float) / 1024.0
    anon = np.array([s[1].get("RssAnon", 0) for s in steady], float) / 1024.0

    def slope(y: np.ndarray) -> float:
        return float(np.polyfit(t - t[0], y, 1)[0]) * 3600.0 if t[-1] > t[0] else 0.0
    # the course, not only its ends: a step (an allocator arena, a pool) reads differently
    # from a steady per-frame leak
    marks = np.unique(np.linspace(0, len(t) - 1, min(len(t), TRAJECTORY_POINTS)).astype(int))
    return {"trajectory_s": [round(float(t[i]), 1) for i in marks],
            "rss_mb_trajectory": [round(float(rss[i]), 3) for i in marks],
            "anon_mb_trajectory": [round(float(anon[i]), 3) for i in marks],
            "samples": len(steady), "rss_start_mb": float(rss[0]), "rss_end_mb": float(rss[-1]),
            "rss_max_mb": float(rss.max()), "rss_growth_mb": float(rss[-1] - rss[0]),
            "rss_slope_mb_per_h": slope(rss), "anon_start_mb": float(anon[0]),
            "anon_growth_mb": float(anon[-1] - anon[0]), "anon_slope_mb_per_h": slope(anon),
            "measured_over_s": float(t[-1] - t[0])}


def _node_params(frames: str, rec: Path, n: int, speed: float
                 ) -> tuple[dict[str, Any], dict[str, Any], list[str], tuple[str, list[str]]]:
    """(camera-side parameters, processor parameters, processor ROS arguments, camera-side
    node and its arguments) for the ``frames`` layout, looping ``rec`` for ``n`` frames."""
    replay = {"source": str(rec), "pace": "rate", "rate_factor": float(speed),
              "loop": True, "restamp": True, "max_frames": n, "start_delay_s": 1.0}
    est_out = {f"qos_overrides.{absolute(ESTIMATE_TOPIC)}.publisher.depth": ESTIMATE_DEPTH,
               "publish_lptc": False, "diagnostics_period_s": DIAGNOSTICS_PERIOD_S}
    if frames == "full":
        image_topic, proc_args = PANORAMA_TOPIC, PANORAMA_REMAP
        source = ("composed", ["--replay", "--unwrap"])
    else:
        image_topic, proc_args = IMAGE_TOPIC, []
        source = ("replay", [])
    replay[f"qos_overrides.{absolute(image_topic)}.publisher.depth"] = DEPTH
    proc_params = {**est_out, **reliable_input(image_topic, DEPTH)}
    return replay, proc_params, proc_args, source


def _wait_for_processor(est_sub: Any, processor: NodeProcess) -> None:
    """Block until the processor publishes estimates (they must not go to nobody)."""
    deadline = time.monotonic() + 60
    while est_sub.get_publisher_count() == 0:
        if time.monotonic() > deadline or not processor.alive():
            raise RuntimeError("soak: processor did not start\n"
                               + processor.output()[-3000:])
        time.sleep(0.05)


def _sample_until_eof(eof: Any, procs: dict[str, NodeProcess],
                      samples: dict[str, list[tuple[float, dict[str, int]]]], wall_s: float,
                      estimates: _Estimates, say: Callable[[str], None]) -> float:
    """Sample the processes' resident memory until the replay's end of file; returns the
    run's duration (s). Raises when a process exits or the end of file does not come."""
    t0 = time.monotonic()
    next_log = t0 + LOG_PERIOD_S
    timeout = wall_s * 1.5 + 120
    while not eof.wait_for(1, SAMPLE_PERIOD_S):
        now = time.monotonic()
        for name, p in procs.items():
            if not p.alive():
                raise RuntimeError(f"soak: the {name} process exited\n"
                                   + p.output()[-3000:])
            samples[name].append((now - t0, rss_kb(p.proc.pid)))
        if now - t0 > timeout:
            raise RuntimeError(f"soak: no end of file after {timeout:.0f} s\n"
                               + procs["camera"].output()[-3000:])
        if now >= next_log:
            next_log += LOG_PERIOD_S
            say(f"soak: {(now - t0) / 60:5.1f} min  estimates {len(estimates):>8}  "
                f"processor RSS {samples['processor'][-1][1].get('VmRSS', 0) / 1024:.1f}"
                f" MB  load {os.getloadavg()[0]:.2f}")
    t_end = time.monotonic() - t0
    for name, p in procs.items():
        samples[name].append((t_end, rss_kb(p.proc.pid)))
    return t_end


def _drain(eof: Any, estimates: _Estimates) -> tuple[int, tuple[float, float, float]]:
    """(frames published, load average) once the last estimates and counters are in."""
    published = int(eof.messages[0].data)
    deadline = time.monotonic() + 10.0
    while len(estimates) < published and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(DIAGNOSTICS_PERIOD_S + 1.1)  # the nodes' last counts are published
    return published, os.getloadavg()


def _figures(frames: str, minutes: float, speed: float, estimates: _Estimates,
             diags: _Diagnostics, samples: dict[str, list[tuple[float, dict[str, int]]]],
             published: int, t_end: float, load: tuple[float, float, float]
             ) -> dict[str, Any]:
    """The soak's figures (module doc) from what the run collected."""
    stamps, lat = estimates.arrays()
    distinct = int(np.unique(stamps).size)
    first = float(stamps.min()) if stamps.size else 0.0
    t_warm = warmup_s(t_end)
    # frames per second of stamps (restamped at publication: what the replay achieved)
    span = float(stamps.max() - stamps.min()) if stamps.size > 1 else 0.0
    achieved = (stamps.size - 1) / span if span > 0 else float("nan")
    steady = lat[stamps >= first + t_warm] * 1e3  # restamped: stamps follow the wall clock
    quarters = [float(np.percentile(q, 99)) for q in np.array_split(steady, 4) if q.size]
    proc_diag, unwrap_diag = diags.find("pipeline"), diags.find("unwrap")
    keys = ("frames_received", "frames_processed", "frames_published", "frames_dropped",
            "frames_rejected", "processing_time_ms_p99", "unwrap_time_ms_p99")
    return {
        "frames": frames, "minutes": minutes, "speed": speed, "rate_hz": STREAM_HZ * speed,
        "wall_s": t_end, "achieved_rate_hz": achieved, "warmup_s": t_warm,
        "published": published, "estimated": distinct,
        "drops": published - distinct,
        "latency_p50_ms": float(np.percentile(steady, 50)) if steady.size else float("nan"),
        "latency_p99_ms": float(np.percentile(steady, 99)) if steady.size else float("nan"),
        "latency_max_ms": float(steady.max()) if steady.size else float("nan"),
        "latency_p99_ms_by_quarter": quarters,
        "processor": {**_memory(samples["processor"], t_warm),
                      **{k: proc_diag[k] for k in keys if k in proc_diag}},
        "camera_process": {**_memory(samples["camera"], t_warm),
                           **{k: unwrap_diag[k] for k in keys if k in unwrap_diag}},
        "load_avg": list(load),
    }


def soak(minutes: float = 60.0, *, speed: float = 1.0, frames: str = "full",
         log: Callable[[str], None] | None = print, workdir: str | Path | None = None
         ) -> dict[str, Any]:
    """Run ``minutes`` of a 100 Hz stream (``minutes / speed`` of wall time) through the
    processor in its own process; returns the figures (see the module doc)."""
    if frames not in FRAMES:
        raise ValueError(f"frames={frames!r} is not one of {FRAMES}")
    if not minutes > 0 or not speed > 0:
        raise ValueError(f"minutes={minutes} and speed={speed} must be > 0")
    require_loopback()
    say = log or (lambda _line: None)
    n = int(round(minutes * 60.0 * STREAM_HZ))
    wall_s = n / (STREAM_HZ * speed)
    with tempfile.TemporaryDirectory(prefix="ttimpact_soak_", dir=workdir) as d:
        rec = Path(d) / f"{frames}.ttrec"
        replay, proc_params, proc_args, source = _node_params(frames, rec, n, speed)
        say(f"soak: {minutes:g} min of {STREAM_HZ:g} Hz {frames} frames ({n} frames, "
            f"{wall_s / 60:.1f} min at speed {speed:g}), processor across processes; "
            f"load {os.getloadavg()[0]:.2f}")
        estimates, diags = _Estimates(), _Diagnostics()
        probe = Probe("ttimpact_soak_probe")
        procs: list[NodeProcess] = []
        samples: dict[str, list[tuple[float, dict[str, int]]]] = {"processor": [], "camera": []}
        try:
            est_sub = probe.node.create_subscription(
                TimeToImpactArray, ESTIMATE_TOPIC, estimates, qos.reliable_qos(ESTIMATE_DEPTH))
            probe.node.create_subscription(DiagnosticArray, qos.DIAGNOSTICS_TOPIC, diags,
                                           qos.reliable_qos(100))
            eof = probe.subscribe(UInt64, "replay/end_of_file", qos.latched_qos())
            processor = NodeProcess("processor", proc_params, extra_ros_args=proc_args).start()
            procs.append(processor)
            # written while the processor starts (both take seconds)
            (full_recording if frames == "full" else small_recording)(rec)
            _wait_for_processor(est_sub, processor)
            camera = NodeProcess(source[0], replay, args=source[1]).start()
            procs.append(camera)
            t_end = _sample_until_eof(eof, {"processor": processor, "camera": camera},
                                      samples, wall_s, estimates, say)
            published, load = _drain(eof, estimates)
        finally:
            for p in reversed(procs):
                p.close()
            probe.close()
    res = _figures(frames, minutes, speed, estimates, diags, samples, published, t_end, load)
    say(format_result(res))
    return res


def format_result(r: dict[str, Any]) -> str:
    p, c = r["processor"], r["camera_process"]
    q = ", ".join(f"{x:.1f}" for x in r["latency_p99_ms_by_quarter"])
    return (f"soak {r['frames']}: {r['published']} frames at {r['rate_hz']:g} Hz in "
            f"{r['wall_s'] / 60:.1f} min ({r['achieved_rate_hz']:.1f} Hz achieved): "
            f"{r['drops']} dropped; latency p50 "
            f"{r['latency_p50_ms']:.2f} ms, p99 {r['latency_p99_ms']:.2f} ms (by quarter {q}), "
            f"max {r['latency_max_ms']:.1f} ms; processor RSS {p.get('rss_start_mb', 0):.1f} -> "
            f"{p.get('rss_end_mb', 0):.1f} MB ({p.get('rss_growth_mb', 0):+.2f} MB, slope "
            f"{p.get('rss_slope_mb_per_h', 0):+.2f} MB/h); camera process anonymous "
            f"{c.get('anon_growth_mb', 0):+.2f} MB ({c.get('anon_slope_mb_per_h', 0):+.2f} MB/h);"
            f" load {r['load_avg'][0]:.2f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ttimpact_ros.nodes.soak_bench",
                                description=__doc__.split("\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="minutes of 100 Hz stream")
    p.add_argument("--speed", type=float, default=1.0,
                   help="replay speed (> 1 compresses time)")
    p.add_argument("--frames", choices=FRAMES, default="full", help="frame layout")
    args = p.parse_args(argv)
    res = soak(args.minutes, speed=args.speed, frames=args.frames,
               log=lambda line: print(line, file=sys.stderr, flush=True))
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

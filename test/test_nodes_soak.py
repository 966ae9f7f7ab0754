"""Soak: two minutes of a 100 Hz full-resolution stream through the processor across processes
(the camera's process unwraps, ``ttimpact_composed --replay --unwrap``; the processor runs on
the panorama in its own process) -- no frame lost, no memory growth.

The hour-long version is ``ttimpact bench --suite soak``; this is its two-minute form, with
the same figures (printed: run ``pytest -s`` to see them).

Memory threshold: the processor's resident memory may grow by less than
:data:`MAX_GROWTH_MB` between the end of the warm-up (30 s) and the end (90 s and 9 000 frames
later). 5 MB per hour, the goal, is 0.17 MB over these 90 s -- below the steps in which the
allocator and DDS grow their pools, so it cannot be asserted pro rata. 1 MB over 9 000 frames
is 116 bytes per frame: anything a leak would keep per frame (a message, an array, a dict
entry with its key) is larger, while the measured runs grew by 0.00-0.01 MB (load 4-5). The
slope through the one-second samples must stay below :data:`MAX_SLOPE_MB_PER_H` as well, so
that a leak cannot hide behind a lucky last sample.
"""
from __future__ import annotations

import json

import pytest


from ttimpact_ros.nodes.soak_bench import soak  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MINUTES = 2.0
#: Resident-memory growth allowed after the warm-up (MB, absolute; see the module doc).
MAX_GROWTH_MB = 1.0
#: Least-squares slope of resident memory after the warm-up (MB per hour): a leak of 116
#: bytes per frame at 100 Hz is 40 MB/h; allocator noise measured up to 0.2 MB/h.
MAX_SLOPE_MB_PER_H = 20.0


def test_soak_two_minutes_full_resolution_across_processes(tmp_path) -> None:
    res = soak(MINUTES, frames="full", log=print, workdir=tmp_path)
    print(json.dumps(res, indent=2))
    n = int(round(MINUTES * 60 * 100))
    assert res["published"] == n
    assert res["drops"] == 0 and res["estimated"] == n
    proc, cam = res["processor"], res["camera_process"]
    # the processor's own view: every frame received and processed, none lost or rejected
    assert (proc["frames_received"], proc["frames_processed"], proc["frames_dropped"],
            proc["frames_rejected"]) == (str(n), str(n), "0", "0")
    assert (cam["frames_published"], cam["frames_rejected"]) == (str(n), "0")
    assert proc["samples"] >= 60 and proc["measured_over_s"] >= 60
    assert proc["rss_growth_mb"] < MAX_GROWTH_MB, proc
    assert proc["rss_slope_mb_per_h"] < MAX_SLOPE_MB_PER_H, proc
    # the camera's process maps the looped recording (file pages come and go with the page
    # cache): its anonymous memory is what a leak would grow
    assert cam["anon_growth_mb"] < MAX_GROWTH_MB, cam
    assert cam["anon_slope_mb_per_h"] < MAX_SLOPE_MB_PER_H, cam
    # the processor keeps up: no standing queue (a backlog of 25 frames would be 250 ms); on
    # the loaded shared cores p99 was 30-45 ms
    assert res["latency_p99_ms"] < 250.0, res

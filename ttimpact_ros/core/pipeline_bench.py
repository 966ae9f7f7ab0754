"""Throughput benchmark of the pipeline (``ttimpact bench``; prints figures, never a unit test).

Targets, one core of the 2-core development machine: algorithm #4 single stream
>= 2000 frames/s; batches >= 5000 frames/s aggregate. OpenCV's DIS optical flow (ultrafast
preset) on the same frames is the conventional-vision reference. The figures are those of one
backend (:data:`ttimpact_ros.core.backend.BACKENDS`; default as ``Pipeline()`` chooses), which
the report names.
"""
from __future__ import annotations

import contextlib
import os
import time
from typing import Any, Iterator, Sequence

import cv2
import numpy as np

from .backend import resolve_backend
from .pipeline import Pipeline
from .schema import ALGORITHMS
from .stimuli import drift, natural_texture

SINGLE_STREAM_TARGET_FPS: float = 2000.0
BATCH_TARGET_FPS: float = 5000.0


@contextlib.contextmanager
def one_core() -> Iterator[int | None]:
    """Run the body on one CPU core: process affinity narrowed to one core and OpenCV's thread
    pool set to 1 (so library threads cannot borrow the other core); restored afterwards."""
    old_aff = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    old_threads = cv2.getNumThreads()
    core = max(old_aff) if old_aff else None
    try:
        if old_aff:
            os.sched_setaffinity(0, {core})
        cv2.setNumThreads(1)
        yield core
    finally:
        cv2.setNumThreads(old_threads)
        if old_aff:
            os.sched_setaffinity(0, old_aff)


def cpu_rate(fn: Any, items: Sequence[Any], per_item: int, seconds: float) -> float:
    """Best-of-3 items per second of CPU time (CPU time, not wall time: the figure must not
    depend on what else the shared machine is doing)."""
    best = 0.0
    for _ in range(3):
        n = 0
        t0 = time.process_time()
        while True:
            for it in items:
                fn(it)
                n += 1
            el = time.process_time() - t0
            if el >= seconds / 3:
                break
        best = max(best, n * per_item / el)
    return best


def bench_frames(n: int = 32, contrast: float = 0.3, speed: float = 0.25) -> list[np.ndarray]:
    """A short drifting natural texture (gravel) at 36 x 180."""
    return list(drift(natural_texture("gravel"), speed, n, contrast=contrast))


def pipeline_fps(algorithms: Sequence[int] = ALGORITHMS, batches: Sequence[int] = (1, 32, 360),
                 seconds: float = 1.5, backend: str | None = None) -> dict[str, Any]:
    """Frames per second (aggregate over the batch) per algorithm and batch size, one core,
    with the stage implementations of ``backend`` (``Pipeline``'s choice when ``None``)."""
    frames = bench_frames()
    results: dict[str, Any] = {}
    chosen = resolve_backend(backend)
    with one_core() as core:
        for alg in algorithms:
            row: dict[str, float] = {}
            for b in batches:
                items = frames if b == 1 else [np.stack([f] * b) for f in frames[:8]]
                p = Pipeline(alg, backend=chosen)
                p.step(items[0], 0.01)
                row["single" if b == 1 else f"batch{b}"] = round(
                    cpu_rate(lambda f: p.step(f, 0.01), items, b, seconds), 1)
            results[str(alg)] = row
        results["dis_optical_flow"] = round(dis_fps(frames, seconds), 1)
    single4 = results.get("4", {}).get("single")
    batch4 = [v for k, v in results.get("4", {}).items() if k.startswith("batch")]
    return {
        "unit": "frames/s (CPU time, one core)", "core": core, "frame_shape": [36, 180],
        "backend": chosen,
        "algorithms": {k: v for k, v in results.items() if k != "dis_optical_flow"},
        "dis_optical_flow_ultrafast": results["dis_optical_flow"],
        "targets": {"single_stream_alg4": SINGLE_STREAM_TARGET_FPS,
                    "batch_aggregate": BATCH_TARGET_FPS},
        "meets_targets": {
            "single_stream_alg4": bool(single4 and single4 >= SINGLE_STREAM_TARGET_FPS),
            "batch_aggregate_alg4": bool(batch4 and min(batch4) >= BATCH_TARGET_FPS),
        },
        "ratio_alg4_single_to_dis": round(single4 / results["dis_optical_flow"], 2)
        if single4 else None,
    }


def dis_fps(frames: Sequence[np.ndarray], seconds: float = 1.5) -> float:
    """Frames per second of OpenCV DIS optical flow (ultrafast preset) on 8-bit copies."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    u8 = [np.clip(f * 255.0, 0, 255).astype(np.uint8) for f in frames]
    pairs = list(zip(u8[:-1], u8[1:]))
    return cpu_rate(lambda pr: dis.calc(pr[0], pr[1], None), pairs, 1, seconds)

"""Throughput benchmark of the pipeline (``ttimpact bench``; prints figures, never a unit test).

Targets, one core of the 2-core development machine: algorithm #4 single stream >= 2000
frames/s; batches >= 5000 frames/s aggregate. OpenCV's DIS optical flow (ultrafast preset) on
the same frames is the conventional-vision reference. The figures are those of one backend
(:data:`ttimpact_ros.core.backend.BACKENDS`; default as ``Pipeline()`` chooses), which the
report names.

Per stage (:func:`stage_fps`): each algorithm's single-stream step split into the time of
each biological stage, of the receptive-field means (with the field-flow low-pass), of the
rest of the step (``other``: validation, the outputs) and of the gradient-interpolation
readout beside it, each as the frames per second that stage alone would allow.
"""
from __future__ import annotations

import contextlib
import os
import time
from typing import Any, Iterator, Sequence

import cv2
import numpy as np

from .backend import STAGE_ORDER, resolve_backend
from .interpolation import GradientFlow
from .pipeline import Pipeline
from .receptive_field import default_receptive_field_specs, parse_receptive_fields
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
        stages = {str(alg): stage_fps(alg, frames, seconds / 3, chosen) for alg in algorithms}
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
        "stages_single": stages,
    }


#: The parts of a step :func:`stage_fps` reports, in processing order (``None`` for a stage
#: the algorithm switches off).
STAGE_PARTS: tuple[str, ...] = (*STAGE_ORDER, "receptive_fields", "other", "readout")


def stage_fps(algorithm: int, frames: Sequence[np.ndarray], seconds: float = 0.5,
              backend: str | None = None) -> dict[str, float | None]:
    """Frames per second of each part of a single-stream step (:data:`STAGE_PARTS`): the
    median over the steps of the time spent in it, inverted (a median, so a moment the shared
    machine takes the core away does not count). Each stage's ``step`` (and the
    receptive-field means with the field-flow low-pass) runs under a wall clock while the
    pipeline steps through ``frames`` for about ``seconds`` of CPU time; ``other`` is the rest
    of the step; the readout is :class:`~.interpolation.GradientFlow` on the default ring
    (the processor's default readout) reading each step's photoreceptor output."""
    p = Pipeline(algorithm, backend=backend)
    spent = dict.fromkeys(STAGE_PARTS, 0.0)
    for stage in p.stages:
        stage.step = _timed(stage.step, spent, stage.name)      # type: ignore[method-assign]
    p.lptc.field_flow = _timed(p.lptc.field_flow, spent, "receptive_fields")  # type: ignore
    p._means = _TimedMeans(p._means, spent)                      # type: ignore[assignment]
    readout = GradientFlow(parse_receptive_fields(default_receptive_field_specs()))
    for f in frames:                                 # warm: compiled, buffers of this shape
        readout.step(p.step(f, 0.01).photoreceptor, 0.01)
    per_step: list[list[float]] = []
    t_cpu = time.process_time()
    while time.process_time() - t_cpu < seconds:
        for f in frames:
            spent.update(dict.fromkeys(spent, 0.0))
            t0 = time.perf_counter()
            out = p.step(f, 0.01)
            t1 = time.perf_counter()
            readout.step(out.photoreceptor, 0.01)
            spent["readout"] = time.perf_counter() - t1
            spent["other"] = max(t1 - t0 - sum(spent[k] for k in STAGE_PARTS[:-2]), 0.0)
            per_step.append([spent[k] for k in STAGE_PARTS])
    medians = np.median(np.array(per_step), axis=0)
    return {k: (round(1.0 / float(v), 1) if v > 0 else None)
            for k, v in zip(STAGE_PARTS, medians)}


def _timed(fn: Any, spent: dict[str, float], key: str) -> Any:
    """``fn`` adding its wall time to ``spent[key]``."""
    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[key] += time.perf_counter() - t0
    return timed


class _TimedMeans:
    """A pipeline's :class:`~.receptive_field.FieldMeans` under the clock of
    :func:`stage_fps` (``receptive_fields``)."""

    def __init__(self, means: Any, spent: dict[str, float]) -> None:
        self._call = _timed(means, spent, "receptive_fields")
        self.pair = _timed(means.pair, spent, "receptive_fields")

    def __call__(self, maps: np.ndarray) -> np.ndarray:
        return self._call(maps)


def dis_fps(frames: Sequence[np.ndarray], seconds: float = 1.5) -> float:
    """Frames per second of OpenCV DIS optical flow (ultrafast preset) on 8-bit copies."""
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    u8 = [np.clip(f * 255.0, 0, 255).astype(np.uint8) for f in frames]
    pairs = list(zip(u8[:-1], u8[1:]))
    return cpu_rate(lambda pr: dis.calc(pr[0], pr[1], None), pairs, 1, seconds)

"""Render throughput of the simulator (a benchmark, not a test): ``render_fps()``.

Measured on one core: the process is pinned to a single CPU for the measurement (Linux
``sched_setaffinity``) and restored afterwards, so BLAS or OpenCV threads cannot help.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from .camera import PanoramicCamera
from .experiment import RailRecording, TABLE3, BACKGROUNDS
from .motion import Pose2D
from .sensor import SensorModel, frame_rng


def _pin_one_core() -> set[int] | None:
    if not hasattr(os, "sched_getaffinity"):
        return None
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(old)})
    return old


def _best_rate(fn, n_items: int, seconds: float, repeats: int) -> tuple[float, float]:
    """Items per second, by wall clock and by this process's CPU time: the best of
    ``repeats`` timed runs of about ``seconds`` each. On a shared machine the CPU-time figure
    is what one core of our own delivers; the wall-clock one includes time other processes
    took from us."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-6)
    loops = max(1, int(seconds / once))
    best_wall = best_cpu = 0.0
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(loops):
            fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best_wall = max(best_wall, loops * n_items / wall)
        best_cpu = max(best_cpu, loops * n_items / max(cpu, 1e-9))
    return best_wall, best_cpu


def render_fps(seconds: float = 0.5, repeats: int = 3, batch: int = 8,
               verbose: bool = False) -> dict[str, Any]:
    """Frames per second of the 36 x 180 renderer on one core, in the paper's scene.

    Parameters
    ----------
    seconds : float
        Duration of each timed run (s).
    repeats : int
        Timed runs per figure; the best is reported (other processes only slow runs down).
    batch : int
        Poses per :meth:`PanoramicCamera.render_batch` call for the batched figure.
    verbose : bool
        Also print the figures.

    Returns
    -------
    dict
        ``render_fps`` (one pose per call, as in a closed loop), ``render_batch_fps``
        (``batch`` poses per call, as recordings stream), ``render_sensor_batch_fps`` (plus
        the sensor model: noise, quantisation), each also as ``*_cpu_fps`` (frames per CPU
        second of this process: the figure that does not depend on other load),
        ``samples_per_frame``, ``build_s`` (scene lighting and packing, once per scene),
        ``cores``.
    """
    old = _pin_one_core()
    try:
        rec = RailRecording.from_entry(TABLE3[0], BACKGROUNDS[7])
        t0 = time.perf_counter()
        scene = rec.scene()
        cs = scene.compiled
        build_s = time.perf_counter() - t0
        cam = PanoramicCamera()
        xs = np.linspace(900.0, 2100.0, 64)
        poses = [Pose2D(float(x), -rec.distance_mm, 0.0) for x in xs]
        i = [0]

        def one() -> None:
            cam.render(cs, poses[i[0] % 64])
            i[0] += 1

        def many() -> None:
            j = (i[0] * batch) % (64 - batch)
            cam.render_batch(cs, poses[j:j + batch])
            i[0] += 1

        sensor = SensorModel()

        def many_sensor() -> None:
            j = (i[0] * batch) % (64 - batch)
            imgs = cam.render_batch(cs, poses[j:j + batch])
            for k, img in enumerate(imgs):
                sensor.expose(img, frame_rng(1, j + k), t_s=0.0)
            i[0] += 1

        out: dict[str, Any] = {}
        for key, fn, n in (("render", one, 1), ("render_batch", many, batch),
                           ("render_sensor_batch", many_sensor, batch)):
            wall, cpu = _best_rate(fn, n, seconds, repeats)
            out[f"{key}_fps"] = round(wall, 1)
            out[f"{key}_cpu_fps"] = round(cpu, 1)
        out.update({
            "batch": batch,
            "shape": list(cam.shape),
            "samples_per_frame": cam.n_samples,
            "build_s": round(build_s, 3),
            "cores": 1 if old is not None else None,
        })
    finally:
        if old is not None:
            os.sched_setaffinity(0, old)
    if verbose:
        for k, v in out.items():
            print(f"{k}: {v}")
    return out


if __name__ == "__main__":  # pragma: no cover
    render_fps(verbose=True)

"""Benchmark of the optics front end (wired into ``ttimpact bench``; not a unit test).

The requirement: a 1936 x 1216 mono16 frame to the 36 x 180 float working image in
<= 2 ms on one core.
"""
from __future__ import annotations

import json
import os
import time
from typing import Any

import cv2
import numpy as np

from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.optics.unwrap import Unwrapper

#: Per-frame budget of the unwrap (milliseconds, one core).
UNWRAP_BUDGET_MS: float = 2.0


def unwrap_ms(n_frames: int = 200, *, lens: Any = None, pin_core: bool = True,
              seed: int = 0) -> dict[str, Any]:
    """Time :class:`~ttimpact_ros.optics.unwrap.Unwrapper` on random 12-bit mono16 frames.

    Parameters
    ----------
    n_frames : int
        Timed calls (after 10 warm-up calls).
    lens : LensCalibration, optional
        Default ``config/lens.yaml``.
    pin_core : bool
        Run on one CPU core: the process's affinity is narrowed to one core (so OpenCV and
        BLAS threads share it) and OpenCV's thread count set to 1; both are restored after.
    seed : int
        Seed of the random frames.

    Returns
    -------
    dict
        ``median_ms``, ``p90_ms``, ``min_ms`` (per frame), ``build_s`` (map construction),
        ``frame_shape``, ``out_shape``, ``intermediate_shape``, ``plan``, ``cores``,
        ``budget_ms`` and ``within_budget`` (median <= budget).
    """
    lens = lens if lens is not None else LensCalibration.default()
    old_aff = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    old_threads = cv2.getNumThreads()
    try:
        if pin_core:
            if old_aff:
                os.sched_setaffinity(0, {max(old_aff)})
            cv2.setNumThreads(1)
        t0 = time.perf_counter()
        unwrapper = Unwrapper(lens)
        build_s = time.perf_counter() - t0
        rng = np.random.default_rng(seed)
        frames = [rng.integers(0, 4096, size=lens.shape, dtype=np.uint16) for _ in range(4)]
        out = np.empty(unwrapper.out_shape, np.float32)
        for i in range(10):
            unwrapper(frames[i % 4], scale=1.0 / 4095.0, out=out)
        times = np.empty(n_frames)
        for i in range(n_frames):
            f = frames[i % 4]
            t = time.perf_counter()
            unwrapper(f, scale=1.0 / 4095.0, out=out)
            times[i] = time.perf_counter() - t
    finally:
        cv2.setNumThreads(old_threads)
        if pin_core and old_aff:
            os.sched_setaffinity(0, old_aff)
    ms = times * 1e3
    median = float(np.median(ms))
    return {
        "median_ms": median,
        "p90_ms": float(np.percentile(ms, 90)),
        "min_ms": float(ms.min()),
        "build_s": build_s,
        "frame_shape": list(lens.shape),
        "out_shape": list(unwrapper.out_shape),
        "intermediate_shape": list(unwrapper.intermediate_shape),
        "plan": {"rows_per_px": unwrapper.plan.rows_per_px,
                 "cols_per_px": unwrapper.plan.cols_per_px,
                 "bands": [list(b) for b in unwrapper.plan.bands]},
        "cores": 1 if pin_core else (len(old_aff) if old_aff else os.cpu_count()),
        "budget_ms": UNWRAP_BUDGET_MS,
        "within_budget": median <= UNWRAP_BUDGET_MS,
    }


if __name__ == "__main__":  # pragma: no cover

    print(json.dumps(unwrap_ms(), indent=1))

"""Throughput of the processor per readout (``ttimpact bench --suite processor``; prints
figures, never a unit test).

What a node pays per frame for its seconds: :class:`~.frame_processor.FrameProcessor` on one
36 x 180 mono16 stream (the working-image path, the pipeline, every receptive field, the
estimates), one core, with #5's default readout (``interpolation``: the ring of 6 x 12 windows
by gradient interpolation, the looming field through its curve) against its energy readout
(``config/processor_energy.yaml``: every field through its curve). The ratio is the price of
the readout; both must leave a 100 Hz camera most of its 10 ms.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.core.pipeline_bench import bench_frames, cpu_rate, one_core

from .frame_processor import FrameProcessor
from .processor_schema import processor_values, read_parameter_file

#: A 100 Hz camera's frame budget (s), for the share each readout uses.
FRAME_BUDGET_S: float = 0.01


def readout_fps(seconds: float = 2.0) -> dict[str, Any]:
    """Frames per second of the processor per readout, single stream, one core."""
    frames = [np.clip(np.rint(f * 4095), 0, 4095).astype(np.uint16) for f in bench_frames()]
    configs = {"interpolation": {},
               "energy": read_parameter_file(find_config("processor_energy.yaml"))}
    fps: dict[str, float] = {}
    with one_core() as core:
        for name, overrides in configs.items():
            proc = FrameProcessor(processor_values(overrides))
            proc.warm_up()
            clock = [0.0]

            def step(frame: np.ndarray, p: FrameProcessor = proc) -> None:
                clock[0] += 0.01
                p.process(clock[0], frame)

            for f in frames:               # past the first gap: the readout reads every frame
                step(f)
            fps[name] = round(cpu_rate(step, frames, 1, seconds), 1)
    return {
        "unit": "frames/s (CPU time, one core), FrameProcessor on one 36 x 180 mono16 stream",
        "core": core, "default_readout": processor_values()["readout"], "fps": fps,
        "ms_per_frame": {k: round(1e3 / v, 3) for k, v in fps.items()},
        "share_of_100hz_budget": {k: round(1.0 / (v * FRAME_BUDGET_S), 3)
                                  for k, v in fps.items()},
        "ratio_interpolation_to_energy_time": round(fps["energy"] / fps["interpolation"], 2),
    }

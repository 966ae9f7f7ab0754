"""How blank the view ahead is in front of each surface kind: the looming field's RMS
contrast (:func:`~ttimpact_ros.processing.frame_processor.window_contrast`, what
``blank_contrast`` compares) rendered head-on at a range of distances from the partition of
the benchmark's ``walls`` worlds (docs/results/closed_loop.md, "A blank wall ahead").

``ttimpact blank-view [--seeds 0 1 2] [--json OUT]`` (:mod:`ttimpact_ros.tools.blank_view`)
prints, per texture and distance, the range of the contrast over the worlds.
"""
from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Sequence

import numpy as np

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.closed_loop.benchmark import benchmark_values
from ttimpact_ros.processing.frame_processor import (FrameProcessor, to_lowest_row,
                                                    window_contrast)
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import make_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng

#: Distances from the partition (mm) the camera is rendered at, head-on at its middle.
DISTANCES_MM: tuple[float, ...] = (4000.0, 2500.0, 1500.0, 1000.0, 700.0, 450.0)


def survey(seeds: Sequence[int] = (0, 1, 2), worlds: Sequence[int] = range(1, 30, 3),
           distances_mm: Sequence[float] = DISTANCES_MM, field: str | None = None,
           to_floor: bool = False) -> dict[str, Any]:
    """Per texture and distance: a field's window contrast in one noisy frame in front of
    the first partition of each world of ``worlds`` (the ``walls`` kind: every third world
    from 1) for each seed. ``field``: the receptive field's name (default the looming
    field); the camera turns so that its centre ray is square to the partition, at the
    partition's middle, ``distances_mm`` along the ray. ``to_floor``: the window stretched
    down to the image's lowest row, as ``blank_to_floor`` reads it
    (:func:`~ttimpact_ros.processing.frame_processor.to_lowest_row`)."""
    values = benchmark_values()
    fp = FrameProcessor(values)
    rfs = parse_receptive_fields(values["receptive_fields"])
    ahead = next(rf for rf in rfs if (rf.name == field if field is not None
                                      else not rf.needs_translational_flow))
    heading = math.radians(-float(ahead.azimuth_deg))
    window = to_lowest_row(ahead) if to_floor else ahead
    cam, sensor = PanoramicCamera(), SensorModel()
    by: dict[tuple[str, float], list[float]] = defaultdict(list)
    for seed in seeds:
        for idx in worlds:
            w = make_world(int(seed), int(idx))
            if not w.scene.panels:
                continue
            panel = w.scene.panels[0]
            texture = w.textures[len(w.scene.cylinders)]
            y_mid = 0.5 * (panel.y0_mm + panel.y1_mm)
            for d in distances_mm:
                radiance = cam.render(w.scene, Pose2D(panel.x0_mm - float(d), y_mid, heading))
                raw = sensor.expose(radiance, frame_rng(w.noise_seed, 0), t_s=0.0)
                by[(texture, float(d))].append(window_contrast(window, fp.working_image(raw)))
    rows = [{"texture": t, "distance_mm": d, "n": len(v), "min": float(np.min(v)),
             "median": float(np.median(v)), "max": float(np.max(v))}
            for (t, d), v in sorted(by.items())]
    return {"seeds": list(map(int, seeds)), "field": ahead.name, "to_floor": bool(to_floor),
            "blank_contrast": float(values["blank_contrast"]), "rows": rows}

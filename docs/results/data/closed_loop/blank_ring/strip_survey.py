"""A study script (not package code): the blank-view contrast of the looming window and of
the 22.5 deg ring window, each alone and stretched down to the image's lowest row
(``blank_to_floor``, ``frame_processor.to_lowest_row``), square to the first partition of the
design worlds' ``walls`` (seeds 0-2, every third world from 1, as ``evaluate.blank_view``),
on the plain surfaces (uniform, the paper's cloth) at 0.45-2.5 m.

    python docs/results/data/closed_loop/blank_ring/strip_survey.py OUT.json
"""
from __future__ import annotations

import json
import math
import sys
from collections import defaultdict

import numpy as np

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.blank_view import benchmark_values
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.frame_processor import to_lowest_row, window_contrast
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import make_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng

DISTANCES_MM = (450.0, 700.0, 1000.0, 1500.0, 2500.0)


def main(out: str) -> None:
    values = benchmark_values()
    fp = FrameProcessor(values)
    rfs = {rf.name: rf for rf in parse_receptive_fields(values["receptive_fields"])}
    cam, sensor = PanoramicCamera(), SensorModel()
    rows = []
    for name in ("ahead", "left22"):
        rf = rfs[name]
        heading = math.radians(-rf.azimuth_deg)
        by: dict[tuple[str, float], list[tuple[float, float]]] = defaultdict(list)
        for seed in (0, 1, 2):
            for idx in range(1, 30, 3):
                w = make_world(seed, idx)
                if not w.scene.panels:
                    continue
                panel = w.scene.panels[0]
                tex = w.textures[len(w.scene.cylinders)]
                if tex not in ("uniform", "fabric"):
                    continue
                y_mid = 0.5 * (panel.y0_mm + panel.y1_mm)
                for d in DISTANCES_MM:
                    radiance = cam.render(w.scene, Pose2D(panel.x0_mm - d, y_mid, heading))
                    work = fp.working_image(sensor.expose(radiance, frame_rng(w.noise_seed, 0),
                                                          t_s=0.0))
                    by[(tex, d)].append((window_contrast(rf, work),
                                         window_contrast(to_lowest_row(rf), work)))
        for (tex, d), v in sorted(by.items()):
            a = np.array(v)
            rows.append({"field": name, "texture": tex, "distance_mm": d, "n": len(v),
                         "window": [float(x) for x in np.percentile(a[:, 0], [0, 50, 100])],
                         "to_lowest_row": [float(x) for x in
                                           np.percentile(a[:, 1], [0, 50, 100])]})
    with open(out, "w") as fh:
        json.dump({"command": f"python {sys.argv[0]} {out}",
                   "columns": "min, median, max over the worlds", "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])

"""The ring windows' contrast in front of the design worlds' partitions (the choice of
``blank_ring_contrast``; docs/results/closed_loop.md, "A blank wall beside the heading").

As ``ttimpact blank-view`` (``evaluate/blank_view.py``) for the looming window, but for the
fields ``ahead``, ``left22`` and ``left45``: the camera turned so that the field's centre ray
is square to the first partition of every third world from 1 (the ``walls`` kind), at its
middle, 0.45-4 m along the ray; one noisy frame each; per field, texture and distance the
minimum, median and maximum over the worlds.

Command (about 30 s; from the repository root, the venv active):
    python docs/results/data/closed_loop/blank_ring/survey.py 0,1,2 \
        docs/results/data/closed_loop/blank_ring/survey.json
"""
import json
import math
import sys
from collections import defaultdict

import numpy as np

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.closed_loop.benchmark import benchmark_values
from ttimpact_ros.processing.frame_processor import FrameProcessor, window_contrast
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import make_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng

FIELDS, DISTANCES = ("ahead", "left22", "left45"), (4000.0, 2500.0, 1500.0, 1000.0, 700.0, 450.0)
values = benchmark_values()
fp = FrameProcessor(values)
rfs = {rf.name: rf for rf in parse_receptive_fields(values["receptive_fields"])}
cam, sensor = PanoramicCamera(), SensorModel()
seeds = [int(s) for s in sys.argv[1].split(",")]
by = defaultdict(list)
for seed in seeds:
    for idx in range(1, 30, 3):
        w = make_world(seed, idx)
        if not w.scene.panels:
            continue
        panel = w.scene.panels[0]
        texture = w.textures[len(w.scene.cylinders)]
        y_mid = 0.5 * (panel.y0_mm + panel.y1_mm)
        for name in FIELDS:
            for d in DISTANCES:
                # heading -azimuth: the field's centre ray along +x, square to the partition
                pose = Pose2D(panel.x0_mm - d, y_mid, math.radians(-rfs[name].azimuth_deg))
                raw = sensor.expose(cam.render(w.scene, pose), frame_rng(w.noise_seed, 0),
                                    t_s=0.0)
                by[(name, texture, d)].append(window_contrast(rfs[name],
                                                              fp.working_image(raw)))
rows = [{"field": f, "texture": t, "distance_mm": d, "n": len(v), "min": float(np.min(v)),
         "median": float(np.median(v)), "max": float(np.max(v))}
        for (f, t, d), v in sorted(by.items())]
report = {"command": "python docs/results/data/closed_loop/blank_ring/survey.py "
                     + " ".join(sys.argv[1:]), "seeds": seeds, "rows": rows}
json.dump(report, open(sys.argv[2], "w"), indent=1)
for f in FIELDS:
    print(f)
    for t in ("uniform", "fabric", "bark", "photo"):
        cells = [f"{r['distance_mm'] / 1000:g} m {r['min']:.3f}-{r['median']:.3f}-{r['max']:.3f}"
                 for r in sorted((r for r in rows if r["field"] == f and r["texture"] == t),
                                 key=lambda r: -r["distance_mm"])]
        print(f"  {t:8s} " + " | ".join(cells))

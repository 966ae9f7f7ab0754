"""Replays one benchmark episode of `tti` (the defaults, --gate off --derotate) and records,
per driving step, the controller's state and every considered field (|azimuth| <= 45 deg)
that reported WARNING or ALERT: its name, its seconds, the truth along its centre ray
(distance over the robot's speed) and the texture there.

    python replay.py SEED INDEX OUT.json [OVERRIDES_JSON]

OVERRIDES_JSON: processor parameters over the defaults, e.g. '{"interp_min_t": 2.0}' (the
default of the day these were replayed for).

The worlds are `ttimpact avoid`'s own (`sim.courses.make_world(SEED, INDEX)`), so a replay
drives exactly the episode the benchmark drove.
"""
import json
import math
import sys

from ttimpact_ros.evaluate.closed_loop import episode as E
from ttimpact_ros.evaluate.closed_loop.benchmark import benchmark_values
from ttimpact_ros.evaluate.closed_loop.methods import ring_fields
from ttimpact_ros.processing.estimation import LEVEL_WARNING
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import make_world

seed, index, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
overrides = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
world = make_world(seed, index)
values = benchmark_values(overrides)
names = [rf.name for rf in ring_fields(values)]
height = float(PanoramicCamera().height_mm)
rows = []
steer = E._Drive.steer


def recording_steer(self, t, cmd):
    c, w = steer(self, t, cmd)
    r, warn = self.robot, []
    for name, e in zip(names, self.seen or ()):
        if e.level >= LEVEL_WARNING and abs(e.azimuth_deg) <= 45.0:
            d, which = world.scene.hit_at(r.x_mm, r.y_mm,
                                          math.degrees(r.heading_rad) + e.azimuth_deg, height)
            truth = d / (r.v_m_s * 1000.0) if r.v_m_s > 0 else math.inf
            warn.append((name, e.time_to_impact_s, truth,
                         "photo" if which < 0 else world.textures[which]))
    rows.append((t, c.state, warn))
    return c, w


E._Drive.steer = recording_steer
ep = E.run_episode(world, "tti", values,
                   episode=E.EpisodeConfig(gate_mode="off", derotate=True))
json.dump({"world": world.name, "outcome": ep.outcome, "overrides": overrides, "rows": rows},
          open(out, "w"))
print(world.name, ep.outcome)

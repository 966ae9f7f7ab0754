"""The ring windows' contrast in front of the design worlds' partitions (the choice of
``blank_ring_contrast``; docs/results/closed_loop.md, "A blank wall beside the heading").

``evaluate.blank_view.survey`` (what ``ttimpact blank-view`` runs for the looming window)
for the fields ``ahead``, ``left22`` and ``left45``: the camera turned so that the field's
centre ray is square to the first partition of every third world from 1 (the ``walls``
kind), at its middle, 0.45-4 m along the ray; one noisy frame each; per field, texture and
distance the minimum, median and maximum over the worlds.

Command (about 30 s; from the repository root, the venv active):
    python docs/results/data/closed_loop/blank_ring/survey.py 0,1,2 \
        docs/results/data/closed_loop/blank_ring/survey.json
"""
import json
import sys

from ttimpact_ros.evaluate.blank_view import DISTANCES_MM, survey

FIELDS = ("ahead", "left22", "left45")
seeds = [int(s) for s in sys.argv[1].split(",")]
rows = [dict(r, field=f) for f in FIELDS for r in survey(seeds, field=f)["rows"]]
rows.sort(key=lambda r: (r["field"], r["texture"], r["distance_mm"]))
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
assert {r["distance_mm"] for r in rows} == set(DISTANCES_MM)

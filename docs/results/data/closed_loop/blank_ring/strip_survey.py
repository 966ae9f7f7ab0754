"""A study script (not package code): the blank-view contrast of the looming window and of
the 22.5 deg ring window, each alone and stretched down to the image's lowest row
(``blank_to_floor``), square to the first partition of the design worlds' ``walls`` (seeds
0-2), on the plain surfaces (uniform, the paper's cloth) at 0.45-2.5 m:
``evaluate.blank_view.survey`` with ``field`` and ``to_floor``.

    python docs/results/data/closed_loop/blank_ring/strip_survey.py OUT.json
"""
from __future__ import annotations

import json
import sys

from ttimpact_ros.evaluate.blank_view import survey

DISTANCES_MM = (450.0, 700.0, 1000.0, 1500.0, 2500.0)

if __name__ == "__main__":
    out = sys.argv[1]
    rows = [dict(r, field=f, to_lowest_row=to_floor)
            for f in ("ahead", "left22") for to_floor in (False, True)
            for r in survey((0, 1, 2), distances_mm=DISTANCES_MM, field=f,
                            to_floor=to_floor)["rows"]
            if r["texture"] in ("uniform", "fabric")]
    with open(out, "w") as fh:
        json.dump({"command": f"python {sys.argv[0]} {out}", "seeds": [0, 1, 2], "rows": rows},
                  fh, indent=1)

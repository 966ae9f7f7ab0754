"""What started each manoeuvre (a `turn` or `stop` after neither) in replayed episodes
(replay.py): the fields at WARNING or above then, and the shortest truth among them.

    python triggers.py REPLAY.json ... > triggers.json

triggers.json: the six design `walls` worlds that timed out (seeds 0 / 1: wall-s0-w4, -w16,
-w19, -w46, wall-s1-w31, -w40), each replayed with the t gate of the day (2) by
`python replay.py SEED INDEX replay_SEED_INDEX.json '{"interp_min_t": 2.0}'` (about a minute
each; the replays themselves are not kept).
"""
import json
import math
import sys
from collections import Counter

onsets = []
for path in sys.argv[1:]:
    d = json.load(open(path))
    before = None
    for t, state, warn in d["rows"]:
        if state in ("turn", "stop") and before not in ("turn", "stop"):
            names = sorted({n + (" (blank)" if s is None or math.isnan(s) else "")
                            for n, s, _, _ in warn})
            truth = min((tr for _, _, tr, _ in warn), default=math.nan)
            onsets.append({"world": d["world"], "t_s": round(t, 2),
                           "fields": names, "min_truth_s": truth})
        before = state
bins = {"under 2 s": 0, "2-4 s": 0, "4 s or more": 0, "no field": 0}
by_field = {}
for o in onsets:
    m = o["min_truth_s"]
    b = "no field" if math.isnan(m) else "under 2 s" if m < 2 else "2-4 s" if m < 4 \
        else "4 s or more"
    bins[b] += 1
    by_field.setdefault(", ".join(o["fields"]), Counter())[b] += 1
json.dump({"episodes": sorted({o["world"] for o in onsets}), "onsets": len(onsets),
           "by_truth": bins, "by_trigger": {k: dict(v) for k, v in by_field.items()},
           "command": "python triggers.py " + " ".join(sys.argv[1:])},
          sys.stdout, indent=1, default=lambda x: None)

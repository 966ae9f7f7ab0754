"""The rail families' bias with and without the base-line mask (interp_skip_horizontal_edges).

The processor's default readout (the matched pair in two parts, on the log intensity) read
from one stream of the processor's pipeline per recording, once as it ships and once with the
pixels whose gradient lies near the vertical counted again; every recording of each family.
Writes the per-recording peaks and medians and each family's median signed errors
(``evaluate.bias_study.family_bias`` / ``summarize_family``).

Command (about 10 min on one core, the recordings rendered on the way):
    python docs/results/data/bias_edges/run.py \
        grass,pink,dim3,near200,brick,ridges,coarse,dim10,noise2x,far800,short3s \
        docs/results/data/bias_edges/families.json

families.json was made while the processor's t gate (interp_min_t) was 2, families_gate1.json
by the same command (its last argument changed) once it was 1.
"""
import json
import sys
import time
from dataclasses import replace

import ttimpact_ros.evaluate.bias_study as B
from ttimpact_ros.core.interpolation import InterpolationSettings

fams = sys.argv[1].split(",")
# both read the log of the photoreceptor's input, as the processor's default does
B.LOG_INTENSITY = frozenset({"default", "default_noedge"})
est = {"default": InterpolationSettings(),
       "default_noedge": replace(InterpolationSettings(), skip_horizontal_edges=False)}
out = {}
for f in fams:
    t0 = time.time()
    rows = B.family_bias(f, est, quick=False)
    out[f] = {"summary": B.summarize_family(rows, list(est)), "recordings": rows}
    print(f, round(time.time() - t0), {k: round(v, 4) for k, v in out[f]["summary"].items()
                                       if k.startswith(("peak", "inside"))}, flush=True)
    json.dump(out, open(sys.argv[2], "w"), indent=1)

"""The paper's statistics of the interpolation readout on the paper grid (360 recordings).

``ttimpact reproduce`` scores the motion energy; this scores #5's default readout instead: the
processor's ``left`` field (or ``--field SPEC``) read by gradient interpolation, each segment
through a fresh ``FrameProcessor`` (``evaluate.families.readout_traces``), the response being
the field's rate (1 / seconds). It reports Gadj, Spearman's rho, the separation, the target
medians per TTI group, the no-motion rates and, since the seconds come from the geometry, the
per-frame and peak accuracy without any calibration. About 14 core-minutes with the paper
grid's frames cached (they are rendered first otherwise)::

    .venv/bin/python scripts/paper_grid_readout.py --json docs/evaluation/paper_grid_interpolation.json
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ttimpact_ros.evaluate import families as F
from ttimpact_ros.evaluate.fitness import GridEvaluation

KEYS = ("receptive_field", "gadj", "g_raw", "spearman_mean", "spearman_ci95", "separation",
        "overlap_free", "monotonic", "no_motion_median", "no_motion_max",
        "weakest_target_median", "tti_groups", "target_medians", "stationary_clear_rate",
        "within_25pct", "cover_frames", "peak_within_25pct", "peak_median_abs_error", "seconds")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--field", default=None, metavar="SPEC",
                    help="window read instead of the processor's default left field")
    ap.add_argument("--grid", default="paper", help="recording grid (default: paper)")
    ap.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the report")
    args = ap.parse_args()
    readout = F.FieldReadout.default(spec=args.field)
    t0 = time.perf_counter()
    ev = GridEvaluation(args.grid, receptive_fields=(readout.receptive_field,))
    report = F.evaluate_family(ev, 5, readout=readout)
    report.update(seconds=round(time.perf_counter() - t0, 1), grid=args.grid,
                  receptive_field=readout.receptive_field.spec())
    print(json.dumps({k: report.get(k) for k in KEYS}, indent=1, default=float))
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

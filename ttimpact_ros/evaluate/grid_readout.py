"""The paper's statistics of the interpolation readout on a recording grid (by default the
paper grid's 360 recordings; ``ttimpact grid-readout``).

``ttimpact reproduce`` scores the motion energy; this scores #5's default readout instead: the
processor's ``left`` field (or another window) read by gradient interpolation, each segment
through a fresh ``FrameProcessor`` (:func:`ttimpact_ros.evaluate.families.readout_traces`), the
response being the field's rate (1 / seconds). The report holds Gadj, Spearman's rho, the
separation, the target medians per TTI group, the no-motion rates and, since the seconds come
from the geometry, the per-frame and peak accuracy without any calibration
(:func:`ttimpact_ros.evaluate.families.evaluate_family`).
"""
from __future__ import annotations

import time
from typing import Any, Mapping

from ttimpact_ros.evaluate import GridEvaluation, families

#: The algorithm whose default readout is scored (#5's: the interpolation readout).
ALGORITHM = 5
#: The report's headline figures, in the order they are printed.
SUMMARY_KEYS = ("receptive_field", "gadj", "g_raw", "spearman_mean", "spearman_ci95",
                "separation", "overlap_free", "monotonic", "no_motion_median",
                "no_motion_max", "weakest_target_median", "tti_groups", "target_medians",
                "stationary_clear_rate", "within_25pct", "cover_frames", "peak_within_25pct",
                "peak_median_abs_error", "seconds")


def grid_readout(grid: str = "paper", field_spec: str | None = None, *, progress: bool = False
                 ) -> dict[str, Any]:
    """The interpolation readout's report on ``grid`` (``quick``, ``paper`` or a directory of
    ``ttimpact simulate`` recordings), reading ``field_spec`` (default: the processor's
    ``left`` field); with ``seconds`` (wall time), ``grid`` and ``receptive_field``.
    ``progress``: bars on stderr while rendering and processing."""
    readout = families.FieldReadout.default(spec=field_spec)
    t0 = time.perf_counter()
    ev = GridEvaluation(grid, receptive_fields=(readout.receptive_field,), progress=progress)
    report = families.evaluate_family(ev, ALGORITHM, readout=readout)
    report.update(seconds=round(time.perf_counter() - t0, 1), grid=grid,
                  receptive_field=readout.receptive_field.spec())
    return report


def summary(report: Mapping[str, Any]) -> dict[str, Any]:
    """The headline figures of a :func:`grid_readout` report (:data:`SUMMARY_KEYS`)."""
    return {k: report.get(k) for k in SUMMARY_KEYS}

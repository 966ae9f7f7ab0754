"""The DIS reference's calibration: the shipped file, loading one (with the flow settings it
was fitted for, :class:`~ttimpact_ros.evaluate.dis.DisSettings`) and the paper-grid fit of
the original per-frame magnitude (``ttimpact accuracy --fit-dis-calibration``). The
closed-loop fit, the procedure of the processor's own calibration, is
:func:`~.calibration_fit.fit_closed_loop_calibration` with ``method="dis"``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from ttimpact_ros.core.calibration import (LogisticCalibration, fit_logistic,
                                           load_calibration_file)
from ttimpact_ros.core.config_files import REPO_CONFIG_DIR, find_config
from ttimpact_ros.core.receptive_field import paper_receptive_field

from ..dis import DisSettings, dis_settings_of

__all__ = ["DIS_CALIBRATION_NAME", "default_dis_calibration_path", "fit_dis_calibration",
           "load_dis_calibration"]

#: File name of the shipped DIS calibration (``config/``): the closed-loop fit of the ring
#: and the looming field, the procedure the processor's own calibration was made with
#: (``ttimpact calibrate --closed-loop --method dis``; ``config/calibration_dis.yaml`` is the
#: paper-grid fit of the per-frame flow magnitude, ``--fit-dis-calibration``).
DIS_CALIBRATION_NAME = "calibration_dis_ring.yaml"


def default_dis_calibration_path() -> Path:
    """The shipped ``calibration_dis_ring.yaml``
    (:func:`~ttimpact_ros.core.config_files.find_config`: the source tree's ``config/``
    first, then the ament share directories); the source tree's path when none is found (so
    the error names it)."""
    return find_config(DIS_CALIBRATION_NAME) or REPO_CONFIG_DIR / DIS_CALIBRATION_NAME


def load_dis_calibration(path: str | os.PathLike[str], preset: str = "medium"
                         ) -> tuple[dict[str, LogisticCalibration], DisSettings]:
    """A DIS calibration file's curves and the DIS settings it was fitted for
    (:func:`~ttimpact_ros.evaluate.dis.dis_settings_of`). ``preset`` is the caller's: a
    file fitted with another preset is an error (its curves map another flow)."""
    cals, meta = load_calibration_file(path)
    flow = dis_settings_of(meta)
    if flow.preset != preset:
        raise ValueError(f"{path} was fitted for DIS preset {flow.preset!r}, not {preset!r}")
    return cals, flow


def fit_dis_calibration(grid: str | os.PathLike[str] = "paper", *, preset: str = "medium",
                        cache_dir: str | os.PathLike[str] | None = None,
                        jobs: int | None = None, seed: int = 0,
                        fixed: Mapping[str, float] | None = None,
                        mirror: Sequence[str] = ("right",), progress: bool = False
                        ) -> tuple[dict[str, LogisticCalibration], dict[str, Any]]:
    """Fit eq. 18 to DIS responses the way the pipeline's shipped calibration was fitted.

    ``config/calibration_algorithm4.yaml`` came from ``ttimpact reproduce --grid paper``
    followed by ``ttimpact calibrate --responses report.json``: the target peak per recording
    of the paper's receptive field (:class:`~ttimpact_ros.evaluate.fitness.GridEvaluation`,
    section 4.2) against ground-truth TTI, sigma-weighted least squares on the group means
    with ``C = 1`` (:func:`~ttimpact_ros.core.calibration.fit_logistic`). This does the same
    with ``GridEvaluation.responses("dis")`` (:mod:`ttimpact_ros.evaluate.dis`) on ``grid``
    (``"quick"``, ``"paper"`` or a ``ttimpact simulate`` manifest directory); the fields in
    ``mirror`` get the left field's curve, as the shipped file's ``right`` does. ``fixed``
    defaults to ``C = 1`` (``ttimpact calibrate``'s default).

    Returns
    -------
    (calibrations, metadata)
        Receptive-field name -> curve, and the metadata for the file (fit residuals and the
        Table 4 rows per field).
    """
    from ..fitness import GridEvaluation   # lazy: start-up time (the frame cache and grid)

    fixed = dict({"C": 1.0} if fixed is None else fixed)
    ev = GridEvaluation(grid, cache_dir=cache_dir, jobs=jobs, grid_kw={"seed": seed},
                        receptive_fields=(paper_receptive_field(),), progress=progress)
    t0 = time.perf_counter()
    resp = ev.responses("dis", {"preset": preset})
    tti = [p.tti_s for p in ev.plans]
    cals: dict[str, LogisticCalibration] = {}
    fits: dict[str, Any] = {}
    for name, r in resp.items():
        fit = fit_logistic(tti, r.target, fixed=fixed, name=name)
        cals[name] = fit.calibration
        fits[name] = {"rms_residual": fit.rms_residual, "chi2": fit.chi2,
                      "residuals": fit.residuals.tolist(),
                      "table4": [row.to_dict() for row in fit.table4]}
    left = next(iter(cals.values()))
    for m in mirror:
        if m not in cals:
            cals[m] = LogisticCalibration(**left.params, tti_min=left.tti_min,
                                          tti_max=left.tti_max, name=m)
    meta = {"method": "dis", "preset": preset, "fixed": fixed, "grid": str(grid), "seed": seed,
            "recordings": len(ev.plans), "frames": ev.n_frames,
            "warmup_s": ev.warmup_s, "lag_s": ev.lag_s,
            "response": "mean DIS flow magnitude (pixels per frame) in the receptive field's "
                        "window; target peak per recording (section 4.2)",
            "mirrored": [m for m in mirror], "seconds": time.perf_counter() - t0,
            "fits": fits}
    return cals, meta


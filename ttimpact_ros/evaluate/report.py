"""``ttimpact reproduce``: algorithms #1-#4 and the DIS reference on a grid, the paper's
statistics beside ours (``report.json``, ``report.md``) and the figures (:mod:`.figures`).

``report.json``::

    {"algorithms": {"1": {...}, "2": ..., "3": ..., "4": ..., "dis": ...},
     "paper": {...}, "grid": ..., "recordings": [...], "settings": {...}, "timing": {...}}

Each algorithm entry holds ``gadj``, ``g_raw``, ``g_upper``, ``g_lower``, ``spearman_mean``,
``spearman_ci95``, ``overlap_free`` (and ``overlaps``), ``separation``,
``target_above_background``, ``table4`` (one row per TTI: the eq. 19 estimate at the mean
target response and at mean +/- sigma, :class:`ttimpact_ros.core.calibration.Table4Row`),
``fit`` (the eq. 18 parameters and residuals), ``responses`` (per recording: no motion,
background, target) and ``spearman`` (rho per configuration).
"""
from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Mapping, Sequence

import cv2
import numpy as np

from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.schema import ALGORITHMS, ParamSet, preset, tuned_provenance
from ttimpact_ros.sim.experiment import TABLE3, RailRecording, background_by_name

from . import figures as figs
from .figures import FIG11_STAGES
from .fitness import DIS, GridEvaluation
from .frames import SCALE_12BIT

__all__ = ["METHODS", "PAPER", "PAPER_TABLE4", "markdown_report", "reproduce",
           "stage_traces"]

#: What a report can compare: the pipeline's algorithm presets (by number) and the DIS
#: optical-flow reference.
METHODS: tuple[str, ...] = tuple(str(a) for a in ALGORITHMS) + (DIS,)

#: The paper's headline numbers (section 4.2, 4.3; Fig. 7, 8).
PAPER: dict[str, dict[str, float]] = {
    "1": {"gadj": 0.888, "spearman_mean": 0.998, "spearman_ci95": 0.001},
    "2": {"gadj": 1.786, "spearman_mean": -0.987, "spearman_ci95": 0.006},
    "3": {"gadj": 3.427, "spearman_mean": -0.443, "spearman_ci95": 0.243},
    "4": {"gadj": 14.910, "spearman_mean": -0.336, "spearman_ci95": 0.151},
}
_NAN = math.nan
#: Table 4: TTI -> algorithm -> (+sigma, mean, -sigma) estimates (s).
PAPER_TABLE4: dict[float, dict[str, tuple[float, float, float]]] = {
    1.563: {"1": (_NAN, 1.582, _NAN), "2": (0.983, 1.593, 3.173), "3": (1.159, 1.555, 2.877),
            "4": (1.438, 1.549, 1.679)},
    1.875: {"1": (_NAN, 1.820, _NAN), "2": (1.158, 1.786, 3.852), "3": (1.401, 1.839, 3.273),
            "4": (1.745, 1.865, 2.019)},
    2.344: {"1": (_NAN, 2.425, _NAN), "2": (1.522, 2.401, 4.643), "3": (1.769, 2.394, 3.681),
            "4": (2.212, 2.371, 2.546)},
    3.125: {"1": (_NAN, 3.131, _NAN), "2": (2.049, 3.155, 6.360), "3": (2.392, 3.160, 4.576),
            "4": (2.913, 3.138, 3.363)},
    4.688: {"1": (_NAN, 4.469, _NAN), "2": (3.154, 4.629, 9.877), "3": (3.680, 4.701, 6.104),
            "4": (4.381, 4.722, 5.119)},
    6.251: {"1": (_NAN, 5.903, _NAN), "2": (4.130, 6.275, 14.206), "3": (4.691, 6.136, 8.172),
            "4": (5.854, 6.177, 6.521)},
    9.376: {"1": (_NAN, 12.511, _NAN), "2": (6.208, 9.382, 22.528),
            "3": (6.733, 9.471, 17.358), "4": (8.473, 9.569, 11.518)},
}
#: Fig. 11: Table 3's first configuration (200 mm, 127.98 mm/s, 1.563 s) on three backgrounds.
FIG11_BACKGROUNDS: tuple[str, ...] = ("black", "orange", "white")


#: Evaluation order, slowest first (measured on the quick grid: #3 and #4/#5 run every stage).
_SLOWEST_FIRST: dict[str, int] = {"3": 0, "4": 1, "5": 1, DIS: 2, "2": 3, "1": 4}


def _evaluate_one(job: tuple[GridEvaluation, str, Mapping[str, Any] | None]) -> dict[str, Any]:
    ev, algo, params = job
    cv2.setNumThreads(1)  # one process per evaluation: OpenCV threads would oversubscribe
    a: int | str = algo if algo == DIS else int(algo)
    return ev.evaluate(a, params, details=True, fit=True)


def stage_traces(ev: GridEvaluation, params: Mapping[str, Any] | None = None, *,
                 algorithm: int = 4, indices: Sequence[int] | None = None) -> dict[str, Any]:
    """Receptive-field mean of every stage over the target segment (the clip) of the plans
    ``indices`` (default all) of ``ev`` (Fig. 11): ``{"frames": [[...] per plan], "entry":
    [...], "backgrounds": [...], "stages": {stage: [[...] per plan]}}``."""
    rf = ev.receptive_fields[0]
    idx = list(range(len(ev.plans))) if indices is None else list(indices)
    plans = [ev.plans[i] for i in idx]
    arrs = [ev.frames(i, "target") for i in idx]
    lens = [a.shape[0] for a in arrs]
    T = max(lens)
    pipe = Pipeline(algorithm, ParamSet.for_algorithm(algorithm, params), [rf],
                    record_stages=True)
    x = np.empty((len(arrs),) + arrs[0].shape[1:], np.float32)
    names = [s for s, _ in FIG11_STAGES]
    traces = {s: np.full((T, len(arrs)), np.nan) for s in names}
    for t in range(T):
        for b, a in enumerate(arrs):
            np.multiply(a[min(t, lens[b] - 1)], SCALE_12BIT, out=x[b], casting="unsafe")
        out = pipe.step(x, plans[0].dt)
        traces["input"][t] = rf.mean(x)
        for s in names[1:]:
            if s in out.stages:
                traces[s][t] = rf.mean(out.stages[s])
    return {"frames": [list(range(p.segments["target"][0], p.segments["target"][0] + n))
                       for p, n in zip(plans, lens)],
            "entry": [p.segments["target"][0] + p.windows["target"][0] for p in plans],
            "backgrounds": [p.background for p in plans],
            "recordings": [p.name for p in plans],
            "stages": {s: [traces[s][:n, b].tolist() for b, n in enumerate(lens)]
                       for s in names}}


def fig11_selection(ev: GridEvaluation, grid_kw: Mapping[str, Any] | None = None
                    ) -> tuple[GridEvaluation, list[int]]:
    """The Fig. 11 recordings: for a named grid, Table 3's first configuration (200 mm,
    127.98 mm/s) on black, orange and white (rendered into the same cache when the grid lacks
    them); otherwise the shortest-TTI configuration of ``ev`` on its darkest, a middle and its
    brightest background."""
    if ev.source_name in ("quick", "paper"):
        recs = [RailRecording.from_entry(TABLE3[0], background_by_name(b),
                                         **dict(grid_kw or {})) for b in FIG11_BACKGROUNDS]
        names = {r.name for r in recs}
        idx = [i for i, p in enumerate(ev.plans) if p.name in names]
        if len(idx) == len(recs):
            return ev, idx
        sub = GridEvaluation(recs, cache_dir=ev.store.cache_dir, warmup_s=ev.warmup_s,
                             lag_s=ev.lag_s, receptive_fields=ev.receptive_fields,
                             jobs=ev.jobs, progress=ev.progress)
        return sub, list(range(len(recs)))
    tmin = min(p.tti_s for p in ev.plans)
    cfg = next(p.configuration for p in ev.plans if p.tti_s == tmin)
    idx = sorted((i for i, p in enumerate(ev.plans) if p.configuration == cfg),
                 key=lambda i: ev.plans[i].intensity)
    if len(idx) > 3:
        idx = [idx[0], idx[len(idx) // 2], idx[-1]]
    return ev, idx


def reproduce(ev: GridEvaluation, out_dir: str | os.PathLike[str], *,
              algorithms: Sequence[str] = METHODS,
              params: Mapping[str, Mapping[str, Any]] | None = None, jobs: int = 1,
              figures: bool = True, grid_kw: Mapping[str, Any] | None = None,
              render_s: float = 0.0, log: Any = None) -> dict[str, Any]:
    """Evaluate ``algorithms`` on ``ev`` and write ``report.json``, ``report.md`` and the
    figures into ``out_dir``; returns the report."""
    t_start = time.perf_counter()
    params = dict(params or {})
    algos = [str(a) for a in algorithms]
    unknown = sorted(set(algos) - set(METHODS))
    if unknown:
        raise ValueError(f"unknown algorithm(s) {unknown}; choose from {', '.join(METHODS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # slowest first, so two workers finish together (a method not ranked: first)
    order = sorted(algos, key=lambda a: _SLOWEST_FIRST.get(a, -1))
    jobs_list = [(ev, a, params.get(a)) for a in order]
    results: dict[str, dict[str, Any]] = {}
    if jobs > 1 and len(jobs_list) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(jobs_list))) as pool:
            for (_, a, _), res in zip(jobs_list, pool.map(_evaluate_one, jobs_list)):
                results[a] = res
                if log:
                    log(f"algorithm {a}: Gadj {res['gadj']:.3f}, rho "
                        f"{res['spearman_mean']:.3f} ({res['seconds']:.0f} s)")
    else:
        for job in jobs_list:
            res = _evaluate_one(job)
            results[job[1]] = res
            if log:
                log(f"algorithm {job[1]}: Gadj {res['gadj']:.3f}, rho "
                    f"{res['spearman_mean']:.3f} ({res['seconds']:.0f} s)")
    evaluate_s = time.perf_counter() - t_start
    recordings = None
    entries = {}
    for a in algos:
        r = dict(results[a])
        recordings = r.pop("recordings", recordings)
        r["params"] = dict(params.get(a) or {})
        r["preset"] = _preset_origin(a, params.get(a))
        r["paper"] = PAPER.get(a)
        entries[a] = r
    report: dict[str, Any] = {
        "algorithms": entries,
        "paper": {"algorithms": PAPER,
                  "table4": {str(k): v for k, v in PAPER_TABLE4.items()}},
        "grid": ev.source_name,
        "n_recordings": len(ev.plans),
        "frames_per_algorithm": ev.n_frames,
        "recordings": recordings,
        "settings": {"warmup_s": ev.warmup_s, "lag_s": ev.lag_s,
                     "receptive_field": ev.receptive_fields[0].spec(),
                     "grid_kw": dict(grid_kw or {}), "cache_dir": str(ev.store.cache_dir)},
    }
    t_fig = time.perf_counter()
    fig_files: list[str] = []
    if figures and recordings:
        stages = None
        if "4" in algos:
            ev11, idx = fig11_selection(ev, grid_kw)
            stages = stage_traces(ev11, params.get("4"), indices=idx)
            report["fig11"] = stages
        fig_files = figs.write_all(report, out, stages=stages)
    report["figures"] = fig_files
    report["timing"] = {"render_s": render_s, "evaluate_s": evaluate_s,
                        "figures_s": time.perf_counter() - t_fig,
                        "total_s": render_s + time.perf_counter() - t_start,
                        "per_algorithm_s": {a: entries[a]["seconds"] for a in algos}}
    _write_json(out / "report.json", report)
    (out / "report.md").write_text(markdown_report(report))
    return report


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _clean(x: Any) -> Any:
    """Strict JSON, recursively: NaN -> null, +/-inf -> "inf" / "-inf" (eq. 19's "nothing
    approaching" is information, not a missing value)."""
    if isinstance(x, float):
        if math.isnan(x):
            return None
        return x if math.isfinite(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


def _write_json(path: Path, doc: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_clean(doc), indent=1, default=_json_default) + "\n")
    os.replace(tmp, path)


def _f(x: Any, fmt: str = ".3f") -> str:
    if isinstance(x, str) and x in ("inf", "-inf"):
        return x
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "NaN"
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return format(x, fmt)


def _preset_origin(algorithm: str, params: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """Which parameter values an algorithm ran with: its tuned preset (and how it was tuned),
    the untuned schema defaults, or the preset under user overrides."""
    if algorithm == DIS:
        return None

    n = int(algorithm)
    prov = tuned_provenance(n)
    if params:
        untuned = preset(n, tuned=False)
        if all(params.get(k) == v for k, v in untuned.items()):
            return {"values": "untuned schema defaults"}
        tuned = preset(n)
        return {"values": "preset with overrides",
                "overridden": sorted(k for k in params if params[k] != tuned.get(k)),
                "tuned": prov}
    if prov is None:
        return {"values": "schema defaults (algorithm not tuned yet)"}
    return {"values": "tuned preset", "tuned": prov}


def _preset_line(a: str, origin: Mapping[str, Any] | None) -> str | None:
    if not origin:
        return None
    prov = origin.get("tuned")
    how = (f"; tuned on the {prov['grid']} grid, {prov['evaluations']} evaluations, Gadj "
           f"{_f(prov['gadj_start'])} -> {_f(prov['gadj'])} there" if prov else "")
    extra = f" ({', '.join(origin['overridden'])})" if origin.get("overridden") else ""
    return f"- #{a}: {origin['values']}{extra}{how}"


def markdown_report(report: Mapping[str, Any]) -> str:
    """The headline table (ours beside the paper's) and Table 4 in Markdown."""
    algos = report["algorithms"]
    lines = [f"# Reproduction on the `{report['grid']}` grid ({report['n_recordings']} "
             "recordings)", "",
             "| algorithm | Gadj (ours) | Gadj (paper) | G_raw | D_i <= 0 | rho (ours) | "
             "rho (paper) | 5-95% overlap-free | separation |",
             "|---|---|---|---|---|---|---|---|---|"]
    for a, r in algos.items():
        p = PAPER.get(a, {})
        rho = f"{_f(r.get('spearman_mean'))} ± {_f(r.get('spearman_ci95'))}"
        prho = f"{_f(p['spearman_mean'])} ± {_f(p['spearman_ci95'])}" if p else "—"
        name = "DIS optical flow" if a == DIS else f"#{a}"
        nd = len(r.get("d") or [])
        npos = f"{r.get('n_non_positive', 0)} of {nd}" if nd else "—"
        lines.append(f"| {name} | {_f(r.get('gadj'))} | {_f(p['gadj']) if p else '—'} | "
                     f"{_f(r.get('g_raw'))} | {npos} | {rho} | {prho} | "
                     f"{'yes' if r.get('overlap_free') else 'no'} | "
                     f"{_f(r.get('separation'), '.2f')} |")
    origins = [_preset_line(a, r.get("preset")) for a, r in algos.items()]
    if any(origins):
        lines += ["", "Parameter values:", "", *[o for o in origins if o]]
    lines += ["", "## Table 4: eq. 19 estimate at mean +σ / mean / mean −σ (s)", ""]
    shown = [a for a in algos]
    lines.append("| TTI (s) | " + " | ".join(
        ("DIS" if a == DIS else f"#{a} ours") + (f" | #{a} paper" if a in PAPER else "")
        for a in shown) + " |")
    lines.append("|---" * (1 + sum(2 if a in PAPER else 1 for a in shown)) + "|")
    ttis = sorted({row["tti"] for a in shown for row in algos[a].get("table4", [])})
    for t in ttis:
        cells = [f"{t:.3f}"]
        for a in shown:
            row = next((r for r in algos[a].get("table4", []) if abs(r["tti"] - t) < 1e-6),
                       None)
            cells.append("—" if row is None else " / ".join(
                _f(row[k]) for k in ("estimate_plus_sigma", "estimate_mean",
                                     "estimate_minus_sigma")))
            if a in PAPER:
                pt = next((v for k, v in PAPER_TABLE4.items() if abs(k - t) < 2e-3), None)
                cells.append("—" if pt is None else " / ".join(_f(x) for x in pt[a]))
        lines.append("| " + " | ".join(cells) + " |")
    timing = report.get("timing", {})
    if timing:
        lines += ["", f"Timing: render {timing.get('render_s', 0):.0f} s, evaluation "
                  f"{timing.get('evaluate_s', 0):.0f} s, figures {timing.get('figures_s', 0):.0f}"
                  f" s, total {timing.get('total_s', 0):.0f} s."]
    if report.get("figures"):
        lines += [""] + [f"![{f}]({f})" for f in report["figures"]]
    return "\n".join(lines) + "\n"

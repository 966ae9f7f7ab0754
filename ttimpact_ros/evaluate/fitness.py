"""Fast, picklable evaluation of one parameter set on a recording grid (paper sections 3.7,
3.8, 4.2): the fitness the tuner maximises and what ``ttimpact reproduce`` reports.

::

    from ttimpact_ros.evaluate import GridEvaluation
    ev = GridEvaluation("quick", cache_dir="out/cache", jobs=2)   # renders once, then cached
    r = ev.evaluate(4, {"lmc_gain": 6.0})
    r["gadj"], r["g_raw"], r["spearman_mean"], r["overlap_free"], r["separation"]

How it runs
-----------
Each recording contributes three *segments* (:mod:`.frames`: frames 0-300, the clip, the
final no-motion stretch with its warm-up), each processed from a cold start exactly as the
paper processes its full and clipped recordings. Segments with the same frame interval are
sorted by length and run through the core as batches of up to ``batch`` independent streams
(``Pipeline.step`` on ``(B, 36, 180)``): a stream that ends before the longest of its batch
keeps receiving its last frame, whose outputs are discarded (streams of a batch never
interact). For the quick grid (21 recordings, ~37,000 frames) one evaluation of algorithm #4
takes about 10 s on one core.

Statistics (on the first receptive field's responses)
-----------------------------------------------------
* ``gadj``, ``g_raw``, ``g_upper``, ``g_lower``: eq. 20-23 on the target peaks grouped by
  ground-truth TTI (:func:`ttimpact_ros.core.statistics.geometric_score`; its rule for
  ``D_i <= 0`` is documented there).
* ``overlap_free``: no two TTI groups' 5th-95th percentile ranges intersect (section 4.5).
* ``spearman_mean``, ``spearman_ci95``: Spearman's rho of background-intensity rank vs the
  target peak per configuration (distance, velocity, decimation), mean and 95% CI half-width
  over configurations (eq. 24-25). ``abs_spearman`` is ``|spearman_mean|``.
* ``separation``: the eq. 20 distinctiveness between the background responses of all
  recordings and the target peaks of the longest-TTI group (the weakest target):
  ``(P50_target - P50_bg) / ((P50_target - P5_target) + (P95_bg - P50_bg))``. Above 1 the
  two 5th-95th percentile ranges are disjoint; 0 when their medians coincide; negative
  when the target responds less than the plain background. ``target_above_background`` is
  the fraction of recordings whose target peak exceeds their own background response.
* ``fitness``: ``gadj`` (what the tuner maximises); NaN when the responses are not finite
  (``error`` then says why).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from ttimpact_ros.core import statistics as st
from ttimpact_ros.core.calibration import fit_logistic
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import ReceptiveField, paper_receptive_field
from ttimpact_ros.core.responses import segment_response
from ttimpact_ros.core.schema import ParamSet
from ttimpact_ros.sim.experiment import grid

from .dis import dis_traces
from .frames import (NO_MOTION_WARMUP_S, SCALE_12BIT, SEGMENTS, TARGET_LAG_S, FrameStore,
                     RecordingPlan, plans_from_manifest, plans_from_recordings)

__all__ = ["DEFAULT_BATCH", "GridEvaluation", "Responses", "separation", "statistics"]

#: Streams per batch through the core (the core splits batches into cache-sized chunks).
DEFAULT_BATCH: int = 48
#: Reference method name for the conventional-vision comparison (:mod:`.dis`).
DIS = "dis"


@dataclass
class Responses:
    """Per-recording responses of one receptive field (arrays in plan order)."""

    no_motion: np.ndarray
    background: np.ndarray
    target: np.ndarray

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [float(v) for v in getattr(self, k)] for k in SEGMENTS}


def separation(background: np.ndarray, target_weakest: np.ndarray) -> float:
    """eq. 20 distinctiveness (without PPD) of a target group over the background responses
    (module docstring); NaN for non-finite input."""
    bg = np.asarray(background, float)
    tg = np.asarray(target_weakest, float)
    if bg.size == 0 or tg.size == 0 or not (np.all(np.isfinite(bg)) and np.all(np.isfinite(tg))):
        return math.nan
    b5, b50, b95 = np.percentile(bg, (5, 50, 95))
    t5, t50, t95 = np.percentile(tg, (5, 50, 95))
    num = t50 - b50
    den = (t50 - t5) + (b95 - b50)
    if den <= 0:
        return float(np.sign(num) * st.D_CAP) if num else 0.0
    return float(num / den)


def statistics(plans: Sequence[RecordingPlan], resp: Responses) -> dict[str, Any]:
    """The paper's statistics of one response set (module docstring); never raises on
    non-finite responses (NaN scores and an ``error`` entry instead)."""
    tti = np.array([p.tti_s for p in plans])
    target = np.asarray(resp.target, float)
    out: dict[str, Any] = {"n_recordings": len(plans)}
    finite = bool(np.all(np.isfinite(target)) and np.all(np.isfinite(resp.background))
                  and np.all(np.isfinite(resp.no_motion)))
    nan_keys = ("gadj", "g_raw", "g_upper", "g_lower", "spearman_mean", "spearman_ci95",
                "abs_spearman", "separation", "target_above_background", "fitness")
    if not finite:
        out.update({k: math.nan for k in nan_keys})
        out.update(overlap_free=False, overlaps=[], error="non-finite responses")
        return out
    t_g, groups = st.group_by_tti(tti, target)
    try:
        gs = st.geometric_score(groups, t_g)
        out.update(gadj=gs.gadj, g_raw=gs.g_raw, g_upper=gs.g_upper, g_lower=gs.g_lower,
                   d=gs.d.tolist(), n_non_positive=gs.n_non_positive)
        overlaps = st.percentile_overlaps(groups, t_g)
        out.update(overlap_free=not overlaps, overlaps=[list(o) for o in overlaps])
    except ValueError as exc:      # fewer than 2 TTI groups
        out.update(gadj=math.nan, g_raw=math.nan, g_upper=math.nan, g_lower=math.nan,
                   overlap_free=False, overlaps=[], error=str(exc))
    ranks = [p.rank if p.rank is not None else p.intensity for p in plans]
    sp = st.spearman_summary([p.configuration for p in plans], ranks, target)
    out.update(spearman_mean=sp.mean, spearman_ci95=sp.ci95, abs_spearman=abs(sp.mean),
               spearman_n=sp.summary.n)
    longest = groups[-1]
    out["separation"] = separation(resp.background, longest)
    out["target_above_background"] = float(np.mean(target > resp.background))
    out["fitness"] = out["gadj"]
    return out


class GridEvaluation:
    """Responses and statistics of parameter sets on one recording grid.

    Parameters
    ----------
    source : str, path or sequence of RailRecording
        ``"quick"`` / ``"paper"`` (:func:`ttimpact_ros.sim.experiment.grid`), a
        ``ttimpact simulate`` output directory (or its ``manifest.json``), or recordings.
    cache_dir : path, optional
        Frame cache root (:func:`~.frames.default_cache_dir` by default). Rendered frames are
        kept under ``cache_dir/frames`` keyed by recording and simulator version.
    warmup_s : float
        Seconds processed before the last 50 frames for the no-motion response (:mod:`.frames`).
    lag_s : float
        The target peak is searched until this long after the target leaves the receptive
        field.
    receptive_fields : sequence of ReceptiveField, optional
        Default: the paper's (left, 2 x 8 on the horizon). Statistics use the first.
    jobs : int
        Processes used to render missing frames (default: CPU count).
    preload : bool
        Hold every segment in memory (``uint16``: half the memory of float32; converted per
        step like the node does) instead of memory-mapping the cache files.
    batch : int
        Streams per batch through the core.
    grid_kw : mapping, optional
        Keyword arguments for the named grid (e.g. ``{"seed": 1}``).
    progress : bool
        Progress bars (tqdm) while rendering and processing.

    Notes
    -----
    Pickling keeps the plans and settings, not the frames: a copy in another process (a
    tuner worker, a Ray task) reloads them from the cache on its first evaluation.
    """

    def __init__(self, source: str | os.PathLike[str] | Sequence[Any] = "quick", *,
                 cache_dir: str | os.PathLike[str] | None = None,
                 warmup_s: float = NO_MOTION_WARMUP_S, lag_s: float = TARGET_LAG_S,
                 receptive_fields: Iterable[ReceptiveField] | None = None,
                 jobs: int | None = None, preload: bool = False,
                 batch: int = DEFAULT_BATCH, grid_kw: Mapping[str, Any] | None = None,
                 progress: bool = False) -> None:
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.source_name = _source_name(source)
        self.plans: list[RecordingPlan] = _plans(source, warmup_s, lag_s, grid_kw)
        if not self.plans:
            raise ValueError("the grid holds no recordings")
        self.warmup_s = float(warmup_s)
        self.lag_s = float(lag_s)
        self.receptive_fields = tuple(receptive_fields) if receptive_fields is not None \
            else (paper_receptive_field(),)
        if not self.receptive_fields:
            raise ValueError("at least one receptive field is needed")
        self.store = FrameStore(cache_dir)
        self.jobs = int(jobs) if jobs else (os.cpu_count() or 1)
        self.preload = bool(preload)
        self.batch = int(batch)
        self.progress = bool(progress)
        self._frames: dict[tuple[int, str], np.ndarray] | None = None
        self.rendered_frames = self.prepare()

    # -- frames ----------------------------------------------------------------------------
    def prepare(self) -> int:
        """Render what the cache lacks (returns frames rendered) and load the segments."""
        n = 0
        missing = self.store.missing(self.plans)
        if missing:
            total = sum(p.frames_needed for p in missing)
            with tqdm(total=total, unit="frame", desc="render", disable=not self.progress,
                      leave=False) as bar:
                n = self.store.ensure(missing, jobs=self.jobs, progress=bar.update)
        self._load()
        return n

    def _load(self) -> None:
        frames = {}
        for i, p in enumerate(self.plans):
            for s in SEGMENTS:
                arr = self.store.segment(p, s, mmap=not self.preload)
                frames[(i, s)] = np.ascontiguousarray(arr) if self.preload else arr
        self._frames = frames

    def frames(self, index: int, segment: str) -> np.ndarray:
        """Native ``uint16`` frames of one segment of plan ``index``."""
        if self._frames is None:
            self._load()
        assert self._frames is not None
        return self._frames[(index, segment)]

    @property
    def n_frames(self) -> int:
        """Frames processed per evaluation."""
        return sum(b - a for p in self.plans for a, b in p.segments.values())

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_frames"] = None
        state["progress"] = False
        return state

    # -- processing ------------------------------------------------------------------------
    def _streams(self, kinds: Sequence[str] = SEGMENTS) -> list[tuple[int, str]]:
        return [(i, s) for i in range(len(self.plans)) for s in kinds]

    def traces(self, algorithm: int, params: Mapping[str, Any] | None = None, *,
               segments: Sequence[str] = SEGMENTS, indices: Sequence[int] | None = None,
               ) -> dict[tuple[int, str], np.ndarray]:
        """Receptive-field traces ``(T, n_rf)`` per (plan index, segment), batched."""
        pset = ParamSet.for_algorithm(algorithm, params)   # validate once, up front
        keys = [(i, s) for i in (indices if indices is not None else range(len(self.plans)))
                for s in segments]
        groups: dict[float, list[tuple[int, str]]] = {}
        for k in keys:
            groups.setdefault(round(self.plans[k[0]].dt, 12), []).append(k)
        out: dict[tuple[int, str], np.ndarray] = {}
        names = [rf.name for rf in self.receptive_fields]
        bar = None
        if self.progress:
            bar = tqdm(total=sum(self.frames(*k).shape[0] for k in keys), unit="frame",
                       desc=f"algorithm {algorithm}", leave=False)
        for dt, ks in groups.items():
            ks = sorted(ks, key=lambda k: -self.frames(*k).shape[0])
            for c in range(0, len(ks), self.batch):
                chunk = ks[c:c + self.batch]
                arrs = [self.frames(*k) for k in chunk]
                lens = [a.shape[0] for a in arrs]
                T = max(lens)
                pipe = Pipeline(algorithm, pset, self.receptive_fields)
                x = np.empty((len(chunk),) + arrs[0].shape[1:], np.float32)
                tr = np.empty((T, len(chunk), len(names)))
                for t in range(T):
                    for b, a in enumerate(arrs):
                        np.multiply(a[min(t, lens[b] - 1)], SCALE_12BIT, out=x[b],
                                    casting="unsafe")
                    res = pipe.step(x, dt).receptive_fields
                    for j, n in enumerate(names):
                        tr[t, :, j] = res[n]
                    if bar is not None:
                        bar.update(sum(1 for n_ in lens if t < n_))
                for b, k in enumerate(chunk):
                    out[k] = tr[:lens[b], b]
        if bar is not None:
            bar.close()
        return out

    def responses(self, algorithm: int | str, params: Mapping[str, Any] | None = None
                  ) -> dict[str, Responses]:
        """Per-recording responses per receptive field (``algorithm`` 1-4 or ``"dis"``)."""
        if algorithm == DIS:
            tr = dis_traces(self, params)
        else:
            tr = self.traces(int(algorithm), params)
        out = {}
        for j, rf in enumerate(self.receptive_fields):
            vals: dict[str, list[float]] = {s: [] for s in SEGMENTS}
            for i, p in enumerate(self.plans):
                for s in SEGMENTS:
                    vals[s].append(float(segment_response(tr[(i, s)][:, j], s, p.windows[s])))
            out[rf.name] = Responses(no_motion=np.array(vals["no_motion"]),
                                     background=np.array(vals["background"]),
                                     target=np.array(vals["target"]))
        return out

    def evaluate(self, algorithm: int | str, params: Mapping[str, Any] | None = None, *,
                 details: bool = False, fit: bool = False) -> dict[str, Any]:
        """Statistics of one parameter set (module docstring).

        Parameters
        ----------
        algorithm : 1-4 (the paper's presets; ``params`` override their values) or ``"dis"``
            (the OpenCV DIS optical-flow reference, :mod:`.dis`; ``params`` are its options).
        params : mapping, optional
        details : bool
            Also return per-recording responses and ground truth (``recordings``,
            ``responses``) and the Spearman rho per configuration.
        fit : bool
            Also fit eq. 18 to the target peaks (``fit``, ``table4``; see
            :func:`ttimpact_ros.core.calibration.fit_logistic`).

        Returns
        -------
        dict
            ``gadj``, ``g_raw``, ``g_upper``, ``g_lower``, ``spearman_mean``,
            ``spearman_ci95``, ``abs_spearman``, ``overlap_free``, ``overlaps``,
            ``separation``, ``target_above_background``, ``fitness``, ``seconds``,
            ``frames``, ``algorithm``, ``receptive_field``; plus the optional parts.
        """
        t0 = time.perf_counter()
        resp_all = self.responses(algorithm, params)
        rf = self.receptive_fields[0].name
        resp = resp_all[rf]
        out: dict[str, Any] = {"algorithm": algorithm, "receptive_field": rf}
        out.update(statistics(self.plans, resp))
        if fit:
            out.update(fit_report(self.plans, resp.target))
        if details:
            out["recordings"] = [recording_row(p) for p in self.plans]
            out["responses"] = {k: v.to_dict() for k, v in resp_all.items()}
            ranks = [p.rank if p.rank is not None else p.intensity for p in self.plans]
            if np.all(np.isfinite(resp.target)):
                sp = st.spearman_summary([p.configuration for p in self.plans], ranks,
                                         resp.target)
                out["spearman"] = sp.to_dict()
        out["frames"] = self.n_frames
        out["seconds"] = time.perf_counter() - t0
        return out

    def __call__(self, algorithm: int, params: Mapping[str, Any] | None = None
                 ) -> dict[str, Any]:
        return self.evaluate(algorithm, params)


def fit_report(plans: Sequence[RecordingPlan], target: np.ndarray) -> dict[str, Any]:
    """eq. 18 fit of target peaks vs TTI: ``fit`` (parameters, residuals) and ``table4``."""
    tti = [p.tti_s for p in plans]
    n_groups = len(st.group_by_tti(tti, np.zeros(len(tti)))[0])
    fixed = fixed_for_groups(n_groups)
    try:
        f = fit_logistic(tti, target, fixed=fixed)
    except ValueError as exc:
        return {"fit": {"error": str(exc), "fixed": fixed}, "table4": []}
    d = f.to_dict()
    fit = {k: d[k] for k in ("params", "tti_range", "free", "tti", "mean", "sigma", "n",
                             "fitted", "residuals", "rms_residual", "chi2")}
    fit["fixed"] = fixed
    return {"fit": fit, "table4": d["table4"]}


def fixed_for_groups(n_groups: int) -> dict[str, float]:
    """eq. 18 parameters held fixed for a fit to ``n_groups`` TTI groups: ``C = 1`` (the
    paper's "typically 1.0") with 5 or more groups; also ``V = 1`` with 4; also ``A = 0``
    (no energy at infinite TTI) with 3 -- never more free parameters than groups."""
    if n_groups >= 5:
        return {"C": 1.0}
    if n_groups == 4:
        return {"C": 1.0, "V": 1.0}
    return {"C": 1.0, "V": 1.0, "A": 0.0}


def recording_row(p: RecordingPlan) -> dict[str, Any]:
    return {"name": p.name, "background": p.background, "intensity": p.intensity,
            "rank": p.rank, "distance_mm": p.distance_mm, "velocity_mm_s": p.velocity_mm_s,
            "decimated": p.decimated, "tti_s": p.tti_s}


def _source_name(source: Any) -> str:
    if isinstance(source, (str, os.PathLike)):
        return str(source)
    return f"{len(source)} recordings"


def _plans(source: Any, warmup_s: float, lag_s: float,
           grid_kw: Mapping[str, Any] | None) -> list[RecordingPlan]:
    if isinstance(source, str) and source in ("quick", "paper"):
        return plans_from_recordings(grid(source, **dict(grid_kw or {})), warmup_s=warmup_s,
                                     lag_s=lag_s)
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if not p.exists():
            raise FileNotFoundError(f"{source}: neither a grid name (quick, paper) nor an "
                                    "existing manifest directory")
        return plans_from_manifest(p, warmup_s=warmup_s, lag_s=lag_s)
    return plans_from_recordings(list(source), warmup_s=warmup_s, lag_s=lag_s)

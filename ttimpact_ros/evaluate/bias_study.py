"""Where the interpolation readout's seconds err, factor by factor (docs/bias.md).

The interpolation readout (:mod:`ttimpact_ros.core.interpolation`) reads a field's rate
``1 / seconds`` from the image speed and the geometry. Its systematic error is measured here
in two settings:

* **A drifting texture of known speed** (:func:`drift_ratio`): a smooth random texture of
  correlation length ``sigma_px`` moves at a constant speed around the panorama (exact Fourier
  shifts, :func:`ttimpact_ros.core.stimuli.drift`), through #5's photoreceptor (or not); the
  ratio of the field's mean rate to the true ``omega / |sin azimuth|`` is the estimator's
  bias. One factor is changed at a time (:func:`factor_rows`): the spatial derivative, the
  two-frame difference, the blur, the photoreceptor, the low-pass on a speed ramp, the
  window.
* **The rail families** (:func:`family_bias`, docs/results/families.md): each recording's target peak
  (the statistic the families report) and the median rate while the target's axis is inside
  the field, for several estimators from one photoreceptor stream, against ``L / v`` (the
  paper's ground truth, ``L`` to the target's axis) and ``(L - R) / v`` (the pipe's nearest
  surface, radius ``R``).
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ttimpact_ros.core.derotation import shift_columns
from ttimpact_ros.core.geometry import N_COLS, N_ROWS
from ttimpact_ros.core.interpolation import (MATCHED, GradientFlow, InterpolationSettings,
                                             log_intensity)
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.core.responses import segment_response
from ttimpact_ros.sim.worlds import PAPER_GEOMETRY

__all__ = ["ESTIMATORS", "FAMILY_ESTIMATORS", "LOG_INTENSITY", "drift_ratio", "factor_rows",
           "family_bias", "ramp_ratio", "smooth_texture", "summarize_family"]

#: The estimators compared: with the 1 px blur the study was made with, on the whole window
#: the central difference alone (``interp_derivative: central``, the processor's default
#: before the parts), each fix alone, and both (``interp_derivative: matched``), then both
#: fixes with each window also read in two parts (``interp_subwindows: 2``); and the
#: processor's default as it ships (its settings: the parts, a 0.5 px blur).
ESTIMATORS: dict[str, InterpolationSettings] = {
    "central": replace(MATCHED, derivative="central", displacement_correction=False),
    "central+corr": replace(MATCHED, derivative="central"),
    "matched": replace(MATCHED, displacement_correction=False),
    "matched+corr": MATCHED,
    "parts": replace(MATCHED, subwindows=2),
    # the processor's readout as it ships: its settings, on the log intensity (below)
    "default": InterpolationSettings(),
}
#: The estimators that read the log of the photoreceptor's input (the processor's
#: ``interp_signal: log_intensity``) where the families are read; the others, and the
#: drifting textures, read the photoreceptor's output.
LOG_INTENSITY: frozenset[str] = frozenset({"default"})
#: The estimators the families' table and figure show, side by side.
FAMILY_ESTIMATORS: tuple[str, ...] = ("central", "matched+corr", "parts", "default")
#: The processor's default ``left`` field (6 x 12 at 90 deg) and the paper's 2 x 8.
FIELD = "left:90:0:6:12"
NARROW_FIELD = "left:90:0:2:8"
FPS = 100.0


def smooth_texture(sigma_px: float, seed: int = 0,
                   shape: tuple[int, int] = (N_ROWS, N_COLS)) -> np.ndarray:
    """White noise under a Gaussian of ``sigma_px`` (circular in azimuth), zero mean,
    ``max |t| = 1`` (the form :func:`~ttimpact_ros.core.stimuli.drift` takes)."""
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be > 0, got {sigma_px!r}")
    x = np.random.default_rng(seed).standard_normal(shape)
    x = gaussian_filter1d(gaussian_filter1d(x, sigma_px, axis=1, mode="wrap"), sigma_px,
                          axis=0, mode="wrap")
    x -= x.mean()
    return x / np.abs(x).max()


def _frames(texture: np.ndarray, shifts: np.ndarray, photoreceptor: bool,
            contrast: float = 0.5, mean: float = 0.3) -> list[np.ndarray]:
    """The texture shifted by ``shifts`` columns (towards decreasing columns: an approach on
    the LEFT field), as intensities about ``mean``, through #5's photoreceptor or not."""
    frames = [np.clip(mean * (1.0 + contrast * shift_columns(texture, s)), 0.0, 1.0)
              .astype(np.float32) for s in shifts]
    if not photoreceptor:
        return frames
    pipe = Pipeline(algorithm=5)
    return [pipe.step(f, 1.0 / FPS).photoreceptor for f in frames]


def _rates(frames: Sequence[np.ndarray], settings: InterpolationSettings,
           field: str = FIELD) -> np.ndarray:
    flow = GradientFlow(parse_receptive_fields([field]), settings)
    return np.array([flow.step(f, 1.0 / FPS)[0][0] for f in frames])


def _true_rate(speed_px_per_frame: float | np.ndarray, field: str = FIELD) -> Any:
    az = float(parse_receptive_fields([field])[0].azimuth_deg)
    return speed_px_per_frame * (2.0 * math.pi / N_COLS) * FPS / abs(math.sin(math.radians(az)))


def drift_ratio(sigma_px: float, speed_px_per_frame: float,
                settings: InterpolationSettings | None = None, *, photoreceptor: bool = True,
                n_frames: int = 300, skip: int = 100, seed: int = 0,
                field: str = FIELD, peak: bool = False) -> float:
    """The field's mean rate over frames ``skip..n_frames`` over the true rate, for a
    texture of correlation ``sigma_px`` drifting at ``speed_px_per_frame`` (1: unbiased);
    ``peak``: the largest rate of those frames instead (the families' statistic)."""
    if not speed_px_per_frame > 0:
        raise ValueError(f"speed_px_per_frame must be > 0, got {speed_px_per_frame!r}")
    frames = _frames(smooth_texture(sigma_px, seed), speed_px_per_frame * np.arange(n_frames),
                     photoreceptor)
    rate = _rates(frames, settings or MATCHED, field)[skip:]
    return float((np.nanmax(rate) if peak else np.nanmean(rate))
                 / _true_rate(speed_px_per_frame, field))


def ramp_ratio(sigma_px: float, settings: InterpolationSettings | None = None, *,
               start_px: float = 0.05, rise_per_s: float = 1.0, n_frames: int = 300,
               skip: int = 100, seed: int = 0) -> float:
    """As :func:`drift_ratio` on a speed that grows by ``rise_per_s`` of itself per second
    (``speed = start (1 + rise t)``: the rate of an approach rises so), each frame's rate
    over that frame's true rate: the low-pass's lag (``-tau * rise / (1 + rise t)``)."""
    t = np.arange(n_frames) / FPS
    speed = start_px * (1.0 + rise_per_s * t)
    shifts = np.concatenate([[0.0], np.cumsum(speed[1:])])
    rate = _rates(_frames(smooth_texture(sigma_px, seed), shifts, True),
                  settings or MATCHED)
    return float(np.nanmedian(rate[skip:] / _true_rate(speed[skip:])))


def factor_rows(sigmas: Iterable[float] = (0.7, 1.0, 1.5, 3.0),
                speeds: Iterable[float] = (0.03, 0.1, 0.2, 0.4),
                n_frames: int = 300) -> list[dict[str, Any]]:
    """One row per (factor, texture, speed): the drifting texture's rate ratio with the
    factor on and off, every other setting the readout's (module docstring)."""
    base = ESTIMATORS["matched+corr"]
    pairs = {
        # factor: (setting on, setting off, photoreceptor on/off for on and off)
        "central difference (vs matched)": (ESTIMATORS["central"],
                                            ESTIMATORS["matched"], True, True),
        "two-frame difference (uncorrected vs corrected)": (ESTIMATORS["matched"], base,
                                                            True, True),
        "blur 1 px (vs none)": (base, replace(base, blur_px=0.0), True, True),
        "photoreceptor (vs its input)": (base, base, True, False),
        "gap 5 frames (vs 1)": (base, replace(base, gap_frames=1), True, True),
    }
    rows = []
    for sigma in sigmas:
        for speed in speeds:
            cache = {}
            for factor, (on, off, pr_on, pr_off) in pairs.items():
                vals = []
                for s, pr in ((on, pr_on), (off, pr_off)):
                    key = (s, pr)
                    if key not in cache:
                        cache[key] = drift_ratio(sigma, speed, s, photoreceptor=pr,
                                                 n_frames=n_frames)
                    vals.append(cache[key])
                rows.append({"factor": factor, "sigma_px": sigma, "speed_px_per_frame": speed,
                             "with": vals[0], "without": vals[1],
                             "effect": vals[0] / vals[1] - 1.0})
            for name in ("central", "matched+corr"):
                key = (ESTIMATORS[name], True)
                rows.append({"factor": f"estimator {name}", "sigma_px": sigma,
                             "speed_px_per_frame": speed, "with": cache.get(key) or
                             drift_ratio(sigma, speed, ESTIMATORS[name], n_frames=n_frames),
                             "without": 1.0, "effect": math.nan})
    return rows


# =========================================================================== the families
def _axis_inside(rec: Any, start: int, n: int, half_width_deg: float) -> np.ndarray:
    """Frames ``start..start+n-1`` in which the target's axis is inside the field."""
    k = np.arange(start, start + n)
    az = rec.target_azimuth_deg(rec.rail.x_at(rec.capture_time(k)))
    return np.abs(az - 90.0) <= half_width_deg


def family_bias(family: str, estimators: Mapping[str, InterpolationSettings] | None = None,
                *, quick: bool = True, field: str = FIELD,
                cache_dir: str | None = None) -> list[dict[str, Any]]:
    """Per recording of ``family`` (:mod:`ttimpact_ros.evaluate.families`): ``L``, ``v``,
    the ground truth ``L / v``, and per estimator the target peak's rate (the families'
    response) and the median rate while the target's axis is inside the field -- each
    estimator fed the same stream of the processor's pipeline (its photoreceptor output, or
    the log of its input for those in :data:`LOG_INTENSITY`). A rate the
    processor would report as ``+inf`` (gated, or beyond ``calibration.max_tti_s``) is 0."""
    # lazy: the family evaluation pulls in the renderer and the processor stack
    from ttimpact_ros.evaluate.families import family_evaluation
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.processing.processor_schema import processor_values

    est = dict(estimators or ESTIMATORS)
    ev = family_evaluation(family, quick=quick, cache_dir=cache_dir)
    values = processor_values({"receptive_fields": [field]}, algorithm=5)
    max_rate = 1.0 / float(values["calibration.max_tti_s"])
    rf = parse_receptive_fields([field])[0]
    rows = []
    for i, p in enumerate(ev.plans):
        frames = ev.frames(i, "target")
        proc = FrameProcessor(dict(values))
        flows = {n: GradientFlow([rf], s) for n, s in est.items()}
        rates = {n: np.empty(frames.shape[0]) for n in est}
        for k in range(frames.shape[0]):
            out = proc.pipeline.step(proc.working_image(np.asarray(frames[k])), p.dt)
            lg = log_intensity(out.intensity) if LOG_INTENSITY & est.keys() else None
            for n, fl in flows.items():
                rates[n][k] = fl.step(lg if n in LOG_INTENSITY else out.photoreceptor,
                                      p.dt)[0][0]
        rec = p.recording
        inside = _axis_inside(rec, p.segments["target"][0], frames.shape[0],
                              0.5 * rf.width_px * 360.0 / N_COLS)
        row: dict[str, Any] = {"recording": rec.name, "distance_mm": rec.distance_mm,
                               "velocity_mm_s": rec.velocity_mm_s, "tti_s": p.tti_s,
                               "background": rec.background.slug}
        for n, r in rates.items():
            r = np.where(r >= max_rate, r, 0.0)
            row[f"peak_{n}"] = float(segment_response(r, "target", p.windows["target"]))
            row[f"inside_{n}"] = float(np.nanmedian(r[inside])) if inside.any() else math.nan
        rows.append(row)
    return rows


def summarize_family(rows: Sequence[Mapping[str, Any]],
                     estimators: Iterable[str] | None = None) -> dict[str, Any]:
    """Median signed errors of the seconds (``(read - truth) / truth``, read = ``1 /
    rate``) over a family's recordings, per estimator: at the target peak and while the axis
    is inside the field, against ``L / v``; and what a perfect reading of the nearest surface
    would score against ``L / v`` (``-R / L``)."""
    names = list(estimators or ESTIMATORS)
    tti = np.array([r["tti_s"] for r in rows])
    radius = PAPER_GEOMETRY["target_radius_mm"]
    out: dict[str, Any] = {"recordings": len(rows), "surface_vs_axis": float(np.median(
        [-radius / r["distance_mm"] for r in rows]))}
    for n in names:
        for stat in ("peak", "inside"):
            rate = np.array([r[f"{stat}_{n}"] for r in rows])
            with np.errstate(divide="ignore"):
                err = np.where(rate > 0, 1.0 / rate, math.inf) / tti - 1.0
            out[f"{stat}_{n}"] = float(np.nanmedian(err))
    return out


# ============================================================================ the report
def study(families: Sequence[str] = (), *, quick: bool = True,
          sigmas: Sequence[float] = (0.7, 1.0, 1.5, 3.0),
          speeds: Sequence[float] = (0.03, 0.1, 0.2, 0.4), n_frames: int = 300,
          cache_dir: str | None = None,
          progress: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """The whole study: the drifting texture's factors (:func:`factor_rows`), the low-pass
    on a speed ramp (:func:`ramp_ratio`), the window's noise on the peak (the same drift,
    the paper's 2 x 8 against 6 x 12), and per family of ``families`` the recordings and
    their summary (:func:`family_bias`, :func:`summarize_family`); ``progress`` is called
    with the name of each part as it is done."""
    report: dict[str, Any] = {
        "drift": factor_rows(sigmas, speeds, n_frames),
        "ramp": {str(tau): ramp_ratio(1.0, replace(ESTIMATORS["matched+corr"], tau_s=tau))
                 for tau in (0.0, 0.2)},
        "window": {f: {stat: drift_ratio(1.0, 0.03, field=f, peak=stat == "peak",
                                         n_frames=n_frames)
                       for stat in ("mean", "peak")} for f in (FIELD, NARROW_FIELD)},
        "families": {},
    }
    if progress is not None:
        progress("drifting texture")
    for name in families:
        rows = family_bias(name, quick=quick, cache_dir=cache_dir)
        report["families"][name] = {"summary": summarize_family(rows), "recordings": rows}
        if progress is not None:
            progress(f"family {name}")
    return report


def _plt():
    import matplotlib  # lazy: only figures need matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: after choosing the backend
    return plt


def figure(report: Mapping[str, Any], path: str) -> None:
    """Two panels: the drifting texture's rate ratio against its speed (central
    difference / the readout's estimator), and each family's median signed error of the peak
    seconds (the same two, ±5 %)."""
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(8.0, 3.2), dpi=100)
    rows = [r for r in report["drift"] if r["factor"].startswith("estimator ")]
    speeds = sorted({r["speed_px_per_frame"] for r in rows})
    for i, sigma in enumerate(sorted({r["sigma_px"] for r in rows})):
        for name, ls in (("central", "--"), ("matched+corr", "-")):
            pts = sorted((r["speed_px_per_frame"], r["with"]) for r in rows
                         if r["factor"] == f"estimator {name}" and r["sigma_px"] == sigma)
            a.plot(*zip(*pts), ls, color=f"C{i}", marker="o", ms=3,
                   label=f"σ {sigma:g} px" if name == "central" else None)
    a.axhspan(0.95, 1.05, color="0.9", zorder=0)
    a.set_xscale("log")
    a.set_xticks(speeds, [f"{v:g}" for v in speeds])
    a.minorticks_off()
    a.set(xlabel="speed (px/frame)", ylabel="rate read / true",
          title="drifting texture: central (--), matched+corr (—)")
    a.title.set_fontsize(9)
    a.legend(fontsize=7)
    fams = list(report["families"])
    x = np.arange(len(fams))
    width = 0.8 / len(FAMILY_ESTIMATORS)
    for i, name in enumerate(FAMILY_ESTIMATORS):
        off = (i - (len(FAMILY_ESTIMATORS) - 1) / 2) * width
        b.bar(x + off, [100 * report["families"][f]["summary"].get(f"peak_{name}", np.nan)
                        for f in fams], width, label=name, zorder=2)
    b.axhspan(-5, 5, color="0.9", zorder=0)
    b.axhline(0, color="k", lw=0.5, zorder=1)
    b.set_xticks(x, fams, rotation=60, fontsize=7)
    b.set(ylabel="peak seconds: median signed error (%)", title="rail families")
    b.title.set_fontsize(9)
    b.legend(fontsize=7, ncol=4, loc="upper center")  # above the bars, clear of near200
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

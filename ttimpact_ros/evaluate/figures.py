"""The paper's result figures from a ``report.json`` (matplotlib, Agg backend).

- ``fig7_responses.png``: per algorithm, box plots per TTI of the no-motion (orange),
  background (white) and target (purple) responses; boxes 25-50-75%, whiskers 5-95%,
  outliers beyond; locally normalised (the comparison is statistical, not by magnitude).
- ``fig8_spearman.png``: Spearman's rho per configuration for each algorithm (violins with
  median and extrema ticks) and the mean +/- 95% CI.
- ``fig9_fit.png``: target responses per TTI on log-log axes (mean, 5th-95th percentile
  error bars) with the fitted eq. 18 curve, one panel per algorithm.
- ``fig10_by_distance.png``: algorithm #4 target responses per TTI against distance to
  target, coloured by background intensity, with the P5 / P50 / P95 lines; last panel the
  background intensities.
- ``fig11_stages.png``: receptive-field mean of each stage (optical input, PR, LMC, EMD
  horizontal and vertical, MLI, LPTC) over the clip for three backgrounds, locally normalised.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ttimpact_ros.core.calibration import generalised_logistic
from ttimpact_ros.core.statistics import group_by_tti
from ttimpact_ros.sim.experiment import BACKGROUNDS

__all__ = ["write_all"]

COLORS = {"no_motion": "#f28e2b", "background": "#ffffff", "target": "#7b3294"}
LABELS = {"no_motion": "no motion", "background": "background", "target": "target"}


#: Fig. 11's rows: stage output (a ``Pipeline`` stage name, or the optical input) and label.
FIG11_STAGES: tuple[tuple[str, str], ...] = (
    ("input", "optical input"), ("photoreceptor", "PR"), ("lamina", "LMC"),
    ("emd_h", "EMD horizontal"), ("emd_v", "EMD vertical"), ("mli_magnitude", "MLI"),
    ("lptc", "LPTC"))


def _plt():
    import matplotlib  # lazy: start-up time (matplotlib is only needed for figures)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: start-up time, and after choosing the backend

    return plt


def _name(a: str) -> str:
    return "DIS optical flow" if a == "dis" else f"Algorithm #{a}"


def _groups(tti: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    return group_by_tti(tti, values)


def _finite(x: Any) -> np.ndarray:
    a = np.asarray([np.nan if v is None else v for v in x], dtype=float)
    return a


def fig7(report: Mapping[str, Any], path: Path) -> None:
    plt = _plt()
    algos = list(report["algorithms"])
    recs = report["recordings"]
    tti = np.array([r["tti_s"] for r in recs])
    fig, axes = plt.subplots(len(algos), 1, figsize=(10, 2.6 * len(algos)), squeeze=False)
    for ax, a in zip(axes[:, 0], algos):
        resp = next(iter(report["algorithms"][a]["responses"].values()))
        scale = np.nanmax(np.abs(np.concatenate([_finite(resp[k]) for k in COLORS]))) or 1.0
        t_g = None
        pos, data, cols = [], [], []
        for j, k in enumerate(("no_motion", "background", "target")):
            t_g, gs = _groups(tti, _finite(resp[k]) / scale)
            for i, g in enumerate(gs):
                pos.append(i * 4 + j)
                data.append(g[np.isfinite(g)])
                cols.append(COLORS[k])
        bp = ax.boxplot(data, positions=pos, whis=(5, 95), widths=0.8, patch_artist=True,
                        flierprops=dict(marker=".", markersize=3))
        for patch, c in zip(bp["boxes"], cols):
            patch.set_facecolor(c)
            patch.set_edgecolor("black")
        for med in bp["medians"]:
            med.set_color("black")
        assert t_g is not None
        ax.set_xticks([i * 4 + 1 for i in range(len(t_g))])
        ax.set_xticklabels([f"{t:.3f}" for t in t_g])
        g = report["algorithms"][a].get("gadj")
        ax.set_title(f"{_name(a)}: Gadj = {g:.3f}" if g is not None else _name(a),
                     fontsize=10)
        ax.set_ylabel("normalised energy")
        ax.grid(axis="y", alpha=0.3)
    axes[-1, 0].set_xlabel("time to impact (s)")
    handles = [plt.Rectangle((0, 0), 1, 1, fc=COLORS[k], ec="black") for k in COLORS]
    axes[0, 0].legend(handles, [LABELS[k] for k in COLORS], loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig8(report: Mapping[str, Any], path: Path) -> None:
    plt = _plt()
    algos = list(report["algorithms"])
    fig, ax = plt.subplots(figsize=(7, 4))
    paper_labelled = False
    for i, a in enumerate(algos):
        r = report["algorithms"][a]
        rho = _finite([c["rho"] for c in r.get("spearman", {}).get("rho", [])])
        rho = rho[np.isfinite(rho)]
        if rho.size >= 2 and np.ptp(rho) > 0:
            ax.violinplot([rho], positions=[i], showmedians=True, showextrema=True,
                          widths=0.7)
        elif rho.size:
            ax.plot([i] * rho.size, rho, "_", color="C0", markersize=14)
        m, ci = r.get("spearman_mean"), r.get("spearman_ci95")
        if m is not None:
            ax.errorbar([i + 0.25], [m], yerr=[[ci or 0.0], [ci or 0.0]], fmt="o", color="k",
                        capsize=4, markersize=4, label="mean ± 95% CI" if i == 0 else None)
        p = (report.get("paper", {}).get("algorithms", {}) or {}).get(a)
        if p:
            ax.errorbar([i + 0.4], [p["spearman_mean"]], yerr=[[p["spearman_ci95"]],
                        [p["spearman_ci95"]]], fmt="s", color="C3", capsize=4, markersize=4,
                        label=None if paper_labelled else "paper")
            paper_labelled = True
    ax.axhline(0.0, color="grey", lw=0.8)
    ax.set_xticks(range(len(algos)))
    ax.set_xticklabels([("DIS" if a == "dis" else f"#{a}") for a in algos])
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("Spearman's ρ (background intensity rank)")
    ax.legend(fontsize=8, loc="lower left")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig9(report: Mapping[str, Any], path: Path) -> None:
    plt = _plt()
    algos = list(report["algorithms"])
    recs = report["recordings"]
    tti = np.array([r["tti_s"] for r in recs])
    fig, axes = plt.subplots(1, len(algos), figsize=(3.3 * len(algos), 3.4), squeeze=False)
    for ax, a in zip(axes[0], algos):
        r = report["algorithms"][a]
        resp = next(iter(r["responses"].values()))
        t_g, gs = _groups(tti, _finite(resp["target"]))
        mean = np.array([np.mean(g) for g in gs])
        p5 = np.array([np.percentile(g, 5) for g in gs])
        p95 = np.array([np.percentile(g, 95) for g in gs])
        ax.errorbar(t_g, mean, yerr=[mean - p5, p95 - mean], fmt="o", color="#7b3294",
                    capsize=3, label="target (mean, P5-P95)")
        fit = r.get("fit", {})
        if "params" in fit:
            tt = np.geomspace(t_g.min() * 0.9, t_g.max() * 1.1, 200)
            ax.plot(tt, generalised_logistic(tt, **fit["params"]), "-", color="k",
                    label="eq. 18 fit")
        from matplotlib.ticker import (FixedLocator,  # lazy: start-up time, see _plt
                                       FormatStrFormatter, LogLocator, NullFormatter)

        ax.set_xscale("log")
        if np.all(np.concatenate([p5, mean]) > 0):
            ax.set_yscale("log")
            ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(FormatStrFormatter("%.2g"))
            ax.yaxis.set_minor_formatter(NullFormatter())
        ax.xaxis.set_major_locator(FixedLocator(list(t_g)))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticklabels([f"{t:.2f}" for t in t_g], rotation=60, fontsize=7)
        ax.set_title(_name(a), fontsize=10)
        ax.set_xlabel("time to impact (s)")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("LPTC energy")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig10(report: Mapping[str, Any], path: Path, algorithm: str = "4") -> None:
    plt = _plt()
    r = report["algorithms"][algorithm]
    recs = report["recordings"]
    tti = np.array([x["tti_s"] for x in recs])
    dist = np.array([x["distance_mm"] for x in recs])
    dec = np.array([bool(x["decimated"]) for x in recs])
    inten = np.array([x["intensity"] for x in recs], dtype=float)
    target = _finite(next(iter(r["responses"].values()))["target"])
    scale = np.nanmax(np.abs(target)) or 1.0
    t_g, _ = _groups(tti, target)
    n = len(t_g) + 1
    cols = 4
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.9 * rows), squeeze=False)
    flat = axes.ravel()
    cmap = plt.get_cmap("viridis")
    for k, t in enumerate(t_g):
        ax = flat[k]
        sel = np.abs(tti - t) <= t * 0.005
        d_u = sorted({(float(d), bool(x)) for d, x in zip(dist[sel], dec[sel])})
        xpos = {v: i for i, v in enumerate(d_u)}
        xs = np.array([xpos[(float(d), bool(x))] for d, x in zip(dist[sel], dec[sel])])
        jitter = (inten[sel] - 0.5) * 0.5
        ax.scatter(xs + jitter, target[sel] / scale, c=inten[sel], cmap=cmap, vmin=0, vmax=1,
                   s=14, edgecolors="k", linewidths=0.3)
        q = np.percentile(target[sel] / scale, (5, 50, 95))
        for v in q:
            ax.axhline(v, ls="--", color="grey", lw=0.8)
        sec = ax.secondary_yaxis("right")
        sec.set_yticks(q)
        sec.set_yticklabels(["P5", "P50", "P95"], fontsize=7)
        ax.set_xticks(range(len(d_u)))
        ax.set_xticklabels([f"{d:.0f}{'×' if x else ''}" for d, x in d_u], fontsize=8)
        ax.set_title(f"({chr(97 + k)}) t_I = {t:.3f} s", fontsize=9)
        ax.set_xlabel("distance (mm; × decimated)", fontsize=8)
    ax = flat[len(t_g)]

    ax.bar(range(len(BACKGROUNDS)), [b.intensity for b in BACKGROUNDS],
           color=[cmap(b.intensity) for b in BACKGROUNDS], edgecolor="k")
    ax.set_xticks(range(len(BACKGROUNDS)))
    ax.set_xticklabels([b.name for b in BACKGROUNDS], rotation=70, fontsize=6)
    ax.set_title(f"({chr(97 + len(t_g))}) background intensities", fontsize=9)
    for extra in flat[len(t_g) + 1:]:
        extra.axis("off")
    flat[0].set_ylabel("normalised LPTC energy")
    fig.suptitle(f"{_name(algorithm)}: target response by distance", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig11(stages: Mapping[str, Any], path: Path) -> None:
    plt = _plt()
    style = {"black": ("o", "black"), "orange": ("D", "#f28e2b"), "white": ("s", "#999999")}
    fig, axes = plt.subplots(len(FIG11_STAGES), 1, figsize=(8, 1.7 * len(FIG11_STAGES)),
                             sharex=True)
    for ax, (key, label) in zip(axes, FIG11_STAGES):
        series = stages["stages"][key]
        scale = max((np.nanmax(np.abs(np.asarray(s, float))) for s in series
                     if np.any(np.isfinite(np.asarray(s, float)))), default=1.0) or 1.0
        if key == "emd_v":   # shown on the horizontal component's scale (paper Fig. 11e)
            h = stages["stages"]["emd_h"]
            scale = max(np.nanmax(np.abs(np.asarray(s, float))) for s in h) or 1.0
        for i, (frames, s, bg) in enumerate(zip(stages["frames"], series,
                                                stages["backgrounds"])):
            m, c = style.get(bg, ("^", f"C{i}"))
            ax.plot(frames, np.asarray(s, float) / scale, "-", marker=m, color=c,
                    markevery=max(1, len(frames) // 25), markersize=3, lw=0.9,
                    mfc="white" if bg == "white" else c, label=bg)
        for e in sorted(set(stages.get("entry", []))):
            ax.axvline(e, color="grey", ls=":", lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper left")
    axes[-1].set_xlabel("frame of the full recording (dotted: target enters the receptive "
                        "field)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(report: Mapping[str, Any], out: Path, *,
              stages: Mapping[str, Any] | None = None) -> list[str]:
    """Write the figures available from ``report`` into ``out``; returns their names."""
    files = []
    algos = report["algorithms"]
    jobs: Sequence[tuple[str, Any]] = [
        ("fig7_responses.png", lambda p: fig7(report, p)),
        ("fig8_spearman.png", lambda p: fig8(report, p)),
        ("fig9_fit.png", lambda p: fig9(report, p)),
    ]
    if "4" in algos:
        jobs = [*jobs, ("fig10_by_distance.png", lambda p: fig10(report, p))]
    if stages is not None:
        jobs = [*jobs, ("fig11_stages.png", lambda p: fig11(stages, p))]
    for name, fn in jobs:
        fn(out / name)
        files.append(name)
    return files

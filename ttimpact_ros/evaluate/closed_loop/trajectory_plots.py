"""Figures of the avoidance benchmark (``ttimpact avoid --plot``): each method's trajectory
over the world's map."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from ttimpact_ros.sim.courses import AvoidWorld

from .episode import Episode
from .methods import ALL_METHODS

__all__ = ["METHOD_COLOURS", "plot_trajectories"]

#: Line colours of the methods in the trajectory figures.
METHOD_COLOURS: dict[str, str] = {"tti": "tab:blue", "dis": "tab:orange", "oracle": "tab:green",
                                  "oracle_lateral": "tab:olive", "none": "tab:red"}


def _draw_world(ax: Any, world: AvoidWorld, episodes: Mapping[str, Episode]) -> None:
    import matplotlib.patches as mpatches  # lazy: start-up time (figures only)

    s = world.scene
    r = s.room
    ax.add_patch(mpatches.Rectangle((r.x0_mm / 1e3, r.y0_mm / 1e3), (r.x1_mm - r.x0_mm) / 1e3,
                                    (r.y1_mm - r.y0_mm) / 1e3, fill=False, lw=1.0, ec="k"))
    for c in s.cylinders:
        ax.add_patch(mpatches.Circle((c.x_mm / 1e3, c.y_mm / 1e3), c.radius_mm / 1e3,
                                     fc="0.55", ec="k", lw=0.5))
    for p in s.panels:
        ax.plot([p.x0_mm / 1e3, p.x1_mm / 1e3], [p.y0_mm / 1e3, p.y1_mm / 1e3], "k-", lw=2.5)
    gx, gy = world.goal_xy_mm
    ax.plot([world.start.x_mm / 1e3], [world.start.y_mm / 1e3], "k^", ms=6)
    ax.plot([gx / 1e3], [gy / 1e3], "k*", ms=10)
    # drawn from "none" (dashed, below) to "tti" (on top): coinciding paths stay visible
    order = [m for m in reversed(ALL_METHODS) if m in episodes] + \
        [m for m in episodes if m not in ALL_METHODS]
    for m in order:
        e = episodes[m]
        col = METHOD_COLOURS.get(m, "k")
        ax.plot(e.x_mm / 1e3, e.y_mm / 1e3, "--" if m == "none" else "-", color=col,
                lw=2.0 if m == "tti" else 1.2, label=f"{m} ({e.outcome})")
        if e.collided and e.x_mm.size:
            ax.plot([e.x_mm[-1] / 1e3], [e.y_mm[-1] / 1e3], "x", color=col, ms=9, mew=2)
    ax.set_aspect("equal")
    ax.set_xlim(r.x0_mm / 1e3 - 0.2, r.x1_mm / 1e3 + 0.2)
    ax.set_ylim(r.y0_mm / 1e3 - 0.2, r.y1_mm / 1e3 + 0.2)
    ax.set_title(f"{world.name} ({', '.join(sorted(set(world.textures)))}; "
                 f"{world.lighting.get('pattern', '')} light)", fontsize=7)
    ax.tick_params(labelsize=6)


def plot_trajectories(kept: Sequence[tuple[AvoidWorld, Mapping[str, Episode]]],
                      out_dir: str | Path, *, per_world: bool = True,
                      overview_max: int = 12) -> list[Path]:
    """Trajectories of each method over the world maps (PNG): ``trajectories.png`` (the
    first ``overview_max`` worlds on one page) and, with ``per_world``, one
    ``world_<index>.png`` each. Returns the paths written."""
    import matplotlib  # lazy: start-up time (matplotlib is only needed for figures)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: start-up time (figures only)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    show = list(kept)[:overview_max]
    if show:
        cols = min(3, len(show))
        rows = math.ceil(len(show) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), squeeze=False)
        for ax, (world, eps) in zip(axes.ravel(), show):
            _draw_world(ax, world, eps)
        for ax in axes.ravel()[len(show):]:
            ax.axis("off")
        handles, labels = [], []
        for m, col in METHOD_COLOURS.items():
            if any(m in eps for _, eps in show):
                handles.append(plt.Line2D([], [], color=col, lw=1.5))
                labels.append(m)
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
        fig.suptitle("ttimpact avoid: trajectories (x = collision, * = goal; metres)",
                     fontsize=9)
        fig.tight_layout(rect=(0, 0.04, 1, 0.97))
        path = out / "trajectories.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    if per_world:
        for world, eps in kept:
            fig, ax = plt.subplots(figsize=(7, 4))
            _draw_world(ax, world, eps)
            ax.legend(fontsize=7, loc="upper left")
            fig.tight_layout()
            path = out / f"world_{world.index:03d}.png"
            fig.savefig(path, dpi=100)
            plt.close(fig)
            written.append(path)
    return written



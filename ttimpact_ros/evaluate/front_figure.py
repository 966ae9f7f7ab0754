"""The front page's figure: one simulated drive through the posts world, the panorama the
processor sees with each receptive field outlined in the colour of its level, and each field's
seconds beside the truth (``ttimpact figure``).

The frame shown is the one, after the warm-up, in which the most fields both estimate and truly
have a time under 12 s, so the figure shows the ring at work rather than an empty corridor.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing.estimation import LEVEL_NAMES
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.simulation import SimCamera
from ttimpact_ros.sim.world_table import LIVE_WORLD, drive_world

from .closed_loop.runs import RunResult, RunSpec, run_closed_loop

__all__ = ["drive", "front_page_figure", "frame_image", "shown_frame"]

#: Longest time drawn (s); longer ones, +inf (nothing approaching) and NaN draw nothing.
SHOWN_S: float = 12.0

#: Level -> colour (UNKNOWN grey, CLEAR green, MONITOR yellow, WARNING orange, ALERT red).
LEVEL_COLOURS: dict[int, str] = {0: "#9e9e9e", 1: "#2e7d32", 2: "#f9a825", 3: "#ef6c00",
                                 4: "#c62828"}


def drive(*, seconds: float = 4.0, fps: float = 100.0, seed: int = 0,
          values: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], RunResult]:
    """The processor's values (its defaults unless ``values``) and the run of the live world
    (:data:`~ttimpact_ros.sim.world_table.LIVE_WORLD`): 0.5 s still, then ``seconds`` of
    driving, the exact heading given as the yaw (``ttimpact accuracy``'s run,
    :func:`~.closed_loop.runs.run_closed_loop`)."""
    if not (seconds > 0 and fps > 0):
        raise ValueError(f"seconds={seconds} and fps={fps} must be > 0")
    spec = RunSpec(LIVE_WORLD, seed, speed_mm_s=drive_world(LIVE_WORLD).speed_mm_s,
                   still_s=0.5, drive_s=seconds, end_still_s=0.0)
    vals = dict(values) if values is not None else processor_values({})
    return vals, run_closed_loop(spec, vals, methods=("tti",), fps=fps, derotate=True)


def shown_frame(run: RunResult, warmup_s: float) -> int:
    """The frame after the warm-up in which the most fields both estimate and truly have a
    time under :data:`SHOWN_S` (the latest among ties)."""
    later = np.flatnonzero(run.t_s >= warmup_s + 0.5)
    if not later.size:
        later = np.arange(run.t_s.size)
    both = ((run.estimates["tti"] < SHOWN_S) & (run.truth_s < SHOWN_S)).sum(axis=1)[later]
    return int(later[np.flatnonzero(both == both.max())[-1]])


def frame_image(run: RunResult, k: int) -> np.ndarray:
    """Frame ``k`` of the run as the camera captured it (the same pose and noise draw),
    scaled to [0, 1]."""
    scene, traj = run.spec.build()
    cam = SimCamera(scene, seed=run.spec.seed)
    t = float(run.t_s[k])
    raw = cam.capture(traj.pose(t), t, k)
    return raw.astype(np.float64) / float(2 ** cam.sensor.bit_depth - 1)


def front_page_figure(path: Path, *, seconds: float = 4.0, seed: int = 0) -> dict[str, Any]:
    """Write the figure to ``path`` (PNG); return what it shows (time, per-field level,
    estimate and truth) for the command's JSON."""
    # lazy: matplotlib only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: see above

    values, run = drive(seconds=seconds, seed=seed)
    k = shown_frame(run, float(values["warmup_s"]))
    image = frame_image(run, k)
    rows, cols = image.shape
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9.0, 4.6),
                                      gridspec_kw={"height_ratios": [1.0, 1.1]})
    top.imshow(image, cmap="gray", vmin=0.0, vmax=max(float(image.max()), 1e-6),
               aspect="auto", extent=(0, cols, rows, 0))
    names = run.receptive_fields
    est, truth = run.estimates["tti"][k], run.truth_s[k]
    levels = [int(v) for v in run.levels["tti"][k]]
    colours = [LEVEL_COLOURS.get(level, "#9e9e9e") for level in levels]
    for rf, colour in zip(parse_receptive_fields(values["receptive_fields"]), colours):
        idx = rf.flat_indices(rows, cols)
        if idx is not None:
            mask = np.zeros(rows * cols, bool)
            mask[idx] = True
            top.contour(np.arange(cols) + 0.5, np.arange(rows) + 0.5, mask.reshape(rows, cols),
                        levels=[0.5], colors=[colour], linewidths=1.6)
    top.set_title(f"what the processor sees, t = {run.t_s[k]:.2f} s: receptive fields "
                  "coloured by level", fontsize=9)
    top.set_xlabel("column (REAR 45, LEFT 90, FRONT 135, RIGHT 0/180)", fontsize=8)
    top.set_yticks([])
    x = np.arange(len(names))
    bottom.bar(x, [v if v < SHOWN_S else np.nan for v in est], color=colours)
    bottom.plot(x, [v if v < SHOWN_S else np.nan for v in truth], "k_", markersize=14, mew=2,
                label=f"truth (drawn under {SHOWN_S:g} s)")
    for level, colour in LEVEL_COLOURS.items():
        bottom.bar([0], [0], color=colour, label=f"estimate: {LEVEL_NAMES[level]}")
    bottom.set_xticks(x, names, rotation=60, fontsize=7)
    bottom.set_ylabel("time to impact [s]", fontsize=8)
    bottom.set_ylim(0, SHOWN_S)
    bottom.legend(fontsize=6, loc="upper left", ncol=3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {"t_s": float(run.t_s[k]), "world": LIVE_WORLD, "seed": seed,
            "fields": [{"receptive_field": n, "level": LEVEL_NAMES[level],
                        "time_to_impact_s": float(v), "truth_s": float(tr)}
                       for n, level, v, tr in zip(names, levels, est, truth)]}

"""The front page's figure: one simulated drive through the posts world, the panorama the
processor sees with each receptive field outlined in the colour of its level, and each field's
seconds beside the truth (``ttimpact figure``).

The frame shown is the one, after the warm-up, in which the most fields both estimate and truly
have a time under 12 s, so the figure shows the ring at work rather than an empty corridor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ttimpact_ros.processing.estimation import LEVEL_NAMES
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.simulation import SimCamera, perpendicular_tti
from ttimpact_ros.sim.world_table import LIVE_WORLD, drive_world

__all__ = ["FigureFrame", "drive_frames", "front_page_figure"]

#: Level -> colour (UNKNOWN grey, CLEAR green, MONITOR yellow, WARNING orange, ALERT red).
#: Longest time drawn (s); longer ones, +inf (nothing approaching) and NaN draw nothing.
SHOWN_S: float = 12.0

LEVEL_COLOURS: dict[int, str] = {0: "#9e9e9e", 1: "#2e7d32", 2: "#f9a825", 3: "#ef6c00",
                                 4: "#c62828"}


@dataclass(frozen=True)
class FigureFrame:
    """One processed frame: the time, the photoreceptor input (the raw frame scaled to
    [0, 1]), the estimates (the processor's dicts) and each field's true time."""

    t_s: float
    image: np.ndarray
    estimates: list[dict[str, Any]]
    truth_s: np.ndarray


def drive_frames(*, seconds: float = 4.0, fps: float = 100.0, seed: int = 0,
                 values: Mapping[str, Any] | None = None) -> tuple[FrameProcessor, list[FigureFrame]]:
    """Drive the live world (:data:`~ttimpact_ros.sim.world_table.LIVE_WORLD`) for ``seconds``
    with the processor's defaults (or ``values``), the exact heading given as the yaw."""
    if not (seconds > 0 and fps > 0):
        raise ValueError(f"seconds={seconds} and fps={fps} must be > 0")
    world = drive_world(LIVE_WORLD)
    scene = world.scene(seed)
    traj = world.drive(world.speed_mm_s, still_s=0.5, drive_s=seconds, end_still_s=0.0)
    proc = FrameProcessor(dict(values) if values is not None else processor_values({}))
    cam = SimCamera(scene, seed=seed)
    height = float(getattr(cam.camera, "height_mm", 350.0))
    full_scale = float(2 ** cam.sensor.bit_depth - 1)
    frames: list[FigureFrame] = []
    for k in range(int(round((0.5 + seconds) * fps))):
        t = k / fps
        pose = traj.pose(t)
        raw = cam.capture(pose, t, k)
        try:
            res = proc.process(t, raw, yaw_rad=float(pose.heading_rad))
        except FrameRejected:
            continue
        truth = np.array([perpendicular_tti(scene, traj, t, side_deg=rf.azimuth_deg,
                                            height_mm=height) for rf in proc.receptive_fields])
        frames.append(FigureFrame(t, raw.astype(np.float64) / full_scale, res.estimates, truth))
    return proc, frames


def _shown(frames: list[FigureFrame], warmup_s: float) -> FigureFrame:
    """The frame after the warm-up in which the most fields both estimate and truly have a
    time under :data:`SHOWN_S` (the latest among ties)."""
    later = [f for f in frames if f.t_s >= warmup_s + 0.5] or frames

    def both(f: FigureFrame) -> int:
        return sum(e["time_to_impact_s"] < SHOWN_S and tr < SHOWN_S
                   for e, tr in zip(f.estimates, f.truth_s))

    return max(later, key=lambda f: (both(f), f.t_s))


def front_page_figure(path: Path, *, seconds: float = 4.0, seed: int = 0) -> dict[str, Any]:
    """Write the figure to ``path`` (PNG); return what it shows (time, per-field level,
    estimate and truth) for the command's JSON."""
    # lazy: matplotlib only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: see above

    proc, frames = drive_frames(seconds=seconds, seed=seed)
    if not frames:
        raise ValueError("the drive produced no processed frame")
    frame = _shown(frames, float(proc.values["warmup_s"]))
    rows, cols = frame.image.shape
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9.0, 4.6),
                                      gridspec_kw={"height_ratios": [1.0, 1.1]})
    top.imshow(frame.image, cmap="gray", vmin=0.0, vmax=max(float(frame.image.max()), 1e-6),
               aspect="auto", extent=(0, cols, rows, 0))
    names, est, truth, colours = [], [], [], []
    for rf, e, tr in zip(proc.receptive_fields, frame.estimates, frame.truth_s):
        colour = LEVEL_COLOURS.get(int(e["level"]), "#9e9e9e")
        idx = rf.flat_indices(rows, cols)
        if idx is not None:
            mask = np.zeros(rows * cols, bool)
            mask[idx] = True
            top.contour(np.arange(cols) + 0.5, np.arange(rows) + 0.5, mask.reshape(rows, cols),
                        levels=[0.5], colors=[colour], linewidths=1.6)
        names.append(rf.name)
        est.append(e["time_to_impact_s"])
        truth.append(tr)
        colours.append(colour)
    top.set_title(f"what the processor sees, t = {frame.t_s:.2f} s: receptive fields "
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
    return {"t_s": frame.t_s, "world": LIVE_WORLD, "seed": seed,
            "fields": [{"receptive_field": n, "level": LEVEL_NAMES[int(e["level"])],
                        "time_to_impact_s": v, "truth_s": float(tr)}
                       for n, e, v, tr in zip(names, frame.estimates, est, truth)]}

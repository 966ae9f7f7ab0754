"""``ttimpact simulate``: render the paper's rail recordings into ``.ttrec`` files.

One recording::

    ttimpact simulate --out DIR --distance 200 --velocity 127.98 --background white

or a grid (``--grid paper``: the 360 recordings of Tables 2-3, ~1.23 M frames, ~16 GB;
``--grid quick``: 21 recordings -- each Table 3 time to impact once, its shortest run,
against black, middle grey and white -- ~33,000 frames, ~430 MB, a minute or two on one
core). ``DIR/manifest.json`` holds ``{"recordings": [...]}``, one object per written file:
``background``, ``intensity``, ``distance_mm``, ``velocity_mm_s`` (after decimation),
``decimated``, ``tti_s`` (Table 3), ``frames``, ``file`` (relative to DIR), and the ground
truth the evaluation needs: ``cross_frame`` (the target's centre at columns 89|90),
``entry_frame``/``exit_frame`` (target in the receptive field), ``clip`` (the paper's clipped
window: 6 s of adaptation before entry, 1 s after exit), ``still_frames``,
``background_frames`` (200-300), ``no_motion_frames`` (last 50) -- all half-open frame ranges
of the written file (``null`` where a clipped file lacks them). See
:mod:`ttimpact_ros.sim.experiment` for the definitions.
"""
from __future__ import annotations

import argparse
import json
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ttimpact_ros.io.recording import write_simulation
from ttimpact_ros.sim import experiment as ex
from ttimpact_ros.sim.camera import AnnularCamera
from ttimpact_ros.sim.sensor import SensorModel
from ttimpact_ros.tools.arguments import add_progress_argument, progress_bar

COMMAND = "simulate"
HELP = "render simulated rail recordings (one, or the paper's grid) to .ttrec files"

#: Recordings over this many frames are refused with --raw (about a second per frame).
RAW_MAX_FRAMES: int = 2000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory (created)")
    parser.add_argument("--grid", choices=("paper", "quick"),
                        help="a whole grid instead of one recording: 'paper' = Tables 2-3, "
                        "360 recordings (~1.23 M frames, ~16 GB; --clip: ~0.3 M, ~4 GB); "
                        "'quick' = 21 recordings, each time to impact's shortest run against "
                        "black, middle grey and white (~33,000 frames, ~400 MB, about half a "
                        "minute)")
    one = parser.add_argument_group("one recording (without --grid)")
    one.add_argument("--distance", type=float, metavar="MM",
                     help="rail-to-target distance L (mm), e.g. 200")
    one.add_argument("--velocity", type=float, metavar="MM_S",
                     help="rail speed (mm/s); Table 3's printed values map to the exact speeds")
    one.add_argument("--decimate", action="store_true",
                     help="keep every other frame (doubles the apparent velocity)")
    parser.add_argument("--background", action="append", metavar="NAME",
                        help="Table 2 background name or intensity (one recording: default "
                        "'middle grey'; with --grid: restrict to these, repeatable)")
    parser.add_argument("--clip", action="store_true",
                        help="write only each recording's clip window (the paper's clipped "
                        "recordings)")
    parser.add_argument("--frames", type=int, metavar="N",
                        help="write at most N frames per recording (from its start, or the "
                        "clip's)")
    parser.add_argument("--raw", action="store_true",
                        help="full-resolution 1936x1216 annular raw frames through the lens "
                        f"model (config/lens.yaml); slow, at most {RAW_MAX_FRAMES} frames")
    parser.add_argument("--seed", type=int, default=0, help="texture and noise seed")
    parser.add_argument("--adaptation-s", type=float, default=6.0, dest="adaptation_s",
                        help="clip: seconds before the target enters the receptive field")
    parser.add_argument("--target-x-mm", type=float, default=1500.0, dest="target_x_mm",
                        help="target position along the rail (mm)")
    parser.add_argument("--no-noise", action="store_true", help="noise-free frames")
    parser.add_argument("--flicker", type=float, default=0.0, metavar="DEPTH",
                        help="100 Hz light flicker depth from 50 Hz mains (0 = off)")
    parser.add_argument("--decimated-timestamps", choices=("playback", "capture"),
                        default="playback", dest="decimated_timestamps",
                        help="decimated recordings: stamp frames at the camera rate "
                        "(playback, default) or at their capture times")
    parser.add_argument("--jobs", type=int, default=1, help="parallel worker processes")
    add_progress_argument(parser)


def _recordings(args: argparse.Namespace) -> list[Any]:
    common = dict(seed=args.seed, adaptation_s=args.adaptation_s,
                  target_x_mm=args.target_x_mm,
                  decimated_timestamps=args.decimated_timestamps)
    if args.grid:
        if args.distance is not None or args.velocity is not None or args.decimate:
            raise ValueError("--distance/--velocity/--decimate describe one recording; "
                             "drop them with --grid")
        recs = ex.grid(args.grid, **common)
        if args.background:
            keep = {ex.background_by_name(b).name for b in args.background}
            recs = [r for r in recs if r.background.name in keep]
            if not recs:
                raise ValueError("no recording of the grid uses those backgrounds")
        return recs
    if args.distance is None or args.velocity is None:
        raise ValueError("give --grid, or --distance and --velocity for one recording")
    if args.background and len(args.background) > 1:
        raise ValueError("one recording takes one --background")
    bg = ex.background_by_name(args.background[0] if args.background else "middle grey")
    try:
        rail_v = ex.rail_velocity(args.velocity)
    except ValueError:
        rail_v = float(args.velocity)
    tti = next((e.tti_s for e in ex.TABLE3 if e.distance_mm == args.distance
                and abs(e.rail_velocity_mm_s - rail_v) < 1e-9 and e.decimated == args.decimate),
               None)
    return [ex.RailRecording(args.distance, rail_v, bg, args.decimate, tti, **common)]


def _shift(rng: tuple[int, int] | list[int], start: int, stop: int, *, whole: bool
           ) -> list[int] | None:
    """A half-open range of the full recording, in the coordinates of ``[start, stop)``."""
    a, b = max(rng[0], start), min(rng[1], stop)
    if whole and (a != rng[0] or b != rng[1]):
        return None
    if b <= a:
        return None
    return [a - start, b - start]


def _entry(rec: Any, start: int, stop: int, file: str, shape: tuple[int, int]) -> dict:
    m = rec.metadata()
    n = stop - start
    out = dict(m)
    out.update({
        "file": file, "frames": n, "full_frames": m["frames"], "frame_offset": start,
        "height": int(shape[0]), "width": int(shape[1]),
        "cross_frame": round(m["cross_frame"] - start, 3),
        "entry_frame": m["entry_frame"] - start, "exit_frame": m["exit_frame"] - start,
        "clip": _shift(m["clip"], start, stop, whole=False),
        "still_frames": [_shift(s, start, stop, whole=False) for s in m["still_frames"]],
        "background_frames": _shift(m["background_frames"], start, stop, whole=True),
        "no_motion_frames": _shift(m["no_motion_frames"], start, stop, whole=True),
    })
    return out


@dataclass(frozen=True)
class _Job:
    """One file to write (picklable, for --jobs)."""

    rec: Any
    start: int
    stop: int
    path: str
    raw: bool
    noise: bool
    flicker: float


def _render_one(job: _Job, progress: Callable[[int], Any] | None = None) -> tuple[int, int]:
    """Write one recording; returns the frame shape."""
    camera = AnnularCamera(height_mm=350.0) if job.raw else None
    sim = job.rec.simulation(camera=camera, sensor=SensorModel(flicker_depth=job.flicker),
                             noise=job.noise)
    write_simulation(sim, job.path, start=job.start, stop=job.stop, progress=progress)
    return sim.shape


def run(args: argparse.Namespace) -> int:
    if args.frames is not None and args.frames < 1:
        raise ValueError(f"--frames {args.frames} must be >= 1")
    if args.jobs < 1:
        raise ValueError(f"--jobs {args.jobs} must be >= 1")
    if not 0.0 <= args.flicker < 1.0:
        raise ValueError(f"--flicker {args.flicker} must be within [0, 1)")
    recs = _recordings(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plans: list[tuple[Any, int, int]] = []
    for rec in recs:
        start, stop = rec.clip if args.clip else (0, rec.n_frames)
        if args.frames is not None:
            stop = min(stop, start + args.frames)
        if args.raw and stop - start > RAW_MAX_FRAMES:
            raise ValueError(f"--raw renders about a second per frame; {rec.name} has "
                             f"{stop - start} frames (limit {RAW_MAX_FRAMES}); use --frames")
        plans.append((rec, start, stop))
    total = sum(b - a for _, a, b in plans)
    jobs = []
    for rec, start, stop in plans:
        name = rec.name + ("_clip" if args.clip else "") + ("_raw" if args.raw else "")
        jobs.append(_Job(rec, start, stop, str(out / f"{name}.ttrec"), bool(args.raw),
                         not args.no_noise, float(args.flicker)))
    with progress_bar(args, total=total, unit="frame", desc="simulate") as bar:
        if args.jobs == 1 or len(jobs) == 1:
            shapes = [_render_one(job, bar.update) for job in jobs]
        else:
            shapes = []
            with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                for job, shape in zip(jobs, pool.map(_render_one, jobs)):
                    bar.update(job.stop - job.start)
                    shapes.append(shape)
    entries = [_entry(job.rec, job.start, job.stop, os.path.basename(job.path), shape)
               for job, shape in zip(jobs, shapes)]
    manifest = {
        "recordings": entries,
        "grid": args.grid,
        "clipped": bool(args.clip),
        "raw": bool(args.raw),
        "seed": args.seed,
        "format": "ttrec (ttimpact_ros.io.recording), mono16 holding 12-bit values",
        "generator": "ttimpact simulate (ttimpact_ros.sim)",
    }
    tmp = out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    os.replace(tmp, out / "manifest.json")
    print(f"wrote {len(entries)} recording(s), {total} frames, to {out}")
    return 0

"""Small grids for tests and smoke runs, and writing a grid as ``.ttrec`` files + manifest.

:func:`tiny_grid` keeps the paper's geometry (L = 200 mm, camera 350 mm up, 100.027 fps, the
background window 200-300 before the target arrives) but a short run: 550 mm of rail with the
target at 350 mm, 1 s of adaptation in the clip, 0.3 s after it. Three Table 3 speeds (TTI
1.563, 1.875, 2.344 s) on black and white: six recordings of 630-845 frames.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Sequence

from ttimpact_ros.io.recording import write_simulation
from ttimpact_ros.sim.experiment import RailRecording, background_by_name, rail_velocity

__all__ = ["TINY_BACKGROUNDS", "TINY_SPEEDS", "tiny_grid", "write_manifest"]

TINY_BACKGROUNDS: tuple[str, ...] = ("black", "white")
#: (Table 3 printed velocity mm/s, Table 3 time to impact s) at L = 200 mm.
TINY_SPEEDS: tuple[tuple[float, float], ...] = ((127.98, 1.563), (106.65, 1.875),
                                                (85.32, 2.344))


def tiny_grid(*, seed: int = 0, backgrounds: Sequence[str] = TINY_BACKGROUNDS) -> list[Any]:
    """Six short rail recordings (module docstring)."""
    return [RailRecording(200.0, rail_velocity(v), background_by_name(b), False, tti,
                          travel_mm=550.0, target_x_mm=350.0, adaptation_s=1.0, post_s=0.3,
                          seed=seed)
            for b in backgrounds for v, tti in TINY_SPEEDS]


def _write_one(job: tuple[Any, str]) -> str:
    rec, path = job
    tmp = path + ".tmp"
    write_simulation(rec.simulation(), tmp)
    os.replace(tmp, path)
    return path


def write_manifest(recordings: Sequence[Any], out: str | os.PathLike[str], *,
                   jobs: int = 1) -> Path:
    """Render full recordings to ``out/NAME.ttrec`` and write ``out/manifest.json`` (the
    ``ttimpact simulate`` layout for full recordings); returns the manifest path."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    work = [(r, str(d / f"{r.name}.ttrec")) for r in recordings]
    if jobs > 1 and len(work) > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            list(pool.map(_write_one, work))
    else:
        for w in work:
            _write_one(w)
    entries = [dict(r.metadata(), file=f"{r.name}.ttrec") for r in recordings]
    man = d / "manifest.json"
    tmp = d / "manifest.json.tmp"
    tmp.write_text(json.dumps({"recordings": entries, "grid": None, "clipped": False,
                               "raw": False}, indent=1) + "\n")
    os.replace(tmp, man)
    return man

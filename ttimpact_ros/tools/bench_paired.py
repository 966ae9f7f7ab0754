"""``ttimpact bench --paired OTHER``: this checkout's speed against another one's, measured in
alternating blocks on one core, for a before/after figure on a machine whose speed drifts.

Why: the bench's suites take the best of three short runs and divide by OpenCV DIS measured
in the same run, which cancels a machine's speed but not its drift. On a shared virtual
machine the same code was seen to read 0.35-0.52 ms a frame from one run to the next (DIS
20 500-32 200 frames/s), which hides a 10 % change. Here two worker processes, one importing
this checkout's ``ttimpact_ros`` and one the other's, run the same workload in turns on the
same core -- a block of the bench's 32 frames each, the order swapped every pair -- so that
both see the same moment of the machine, and the figure is the median over the pairs of the
ratio of the two blocks' CPU times.

``OTHER`` is the root of another checkout of this repository (the folder holding its
``ttimpact_ros/``), e.g. ``git worktree add /tmp/before HEAD~1``; its compiled kernels are
built in that folder on first use. The worker code is this module's and uses only interfaces
older checkouts also have (``FrameProcessor``, ``processor_values``, ``Pipeline``,
``bench_frames``), so the other side may be older than this one.
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

#: The workloads: ``processor`` is ``FrameProcessor.process`` with the defaults on one mono16
#: stream (the processor suite's default path); ``pipelineN`` the paper's algorithm N's
#: single-stream step; ``pipeline4_batch32`` #4 on 32 streams at once (per frame).
WORKLOADS: tuple[str, ...] = ("processor", "pipeline1", "pipeline4", "pipeline5",
                              "pipeline4_batch32")

#: Blocks each worker runs before the timed pairs (caches, first-frame paths, the low-passes
#: past their first sample).
WARM_BLOCKS: int = 5

_WORKER = r'''
import os, sys, time
root, workload, core = sys.argv[1], sys.argv[2], int(sys.argv[3])
sys.path.insert(0, root)
if core >= 0 and hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {core})
import numpy as np
import ttimpact_ros
here = os.path.dirname(os.path.abspath(ttimpact_ros.__file__))
if os.path.dirname(here) != os.path.abspath(root):
    sys.exit(f"ttimpact_ros was imported from {here}, not from {root}")
import cv2
cv2.setNumThreads(1)
from ttimpact_ros.core.pipeline_bench import bench_frames
frames = bench_frames()
per = 1
if workload == "processor":
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.processing.processor_schema import processor_values
    frames = [np.clip(np.rint(f * 4095), 0, 4095).astype(np.uint16) for f in frames]
    proc = FrameProcessor(processor_values({}))
    proc.warm_up()
    clock = [0.0]
    def one(f):
        clock[0] += 0.01
        proc.process(clock[0], f)
else:
    from ttimpact_ros.core import Pipeline
    alg, _, batch = workload.removeprefix("pipeline").partition("_batch")
    if batch:
        per = int(batch)
        frames = [np.ascontiguousarray(np.broadcast_to(f, (per,) + f.shape)) for f in frames]
    pipe = Pipeline(int(alg))
    def one(f):
        pipe.step(f, 0.01)
def block():
    t0 = time.process_time()
    for f in frames:
        one(f)
    return (time.process_time() - t0) / (len(frames) * per) * 1e6
for _ in range(int(sys.argv[4])):
    block()
# an editable install's finder can serve a module the other checkout lacks from this one
strays = sorted(name for name, mod in list(sys.modules.items())
                if name.split(".")[0] == "ttimpact_ros" and getattr(mod, "__file__", None)
                and not os.path.abspath(mod.__file__).startswith(here + os.sep))
if strays:
    sys.exit(f"modules imported from outside {root}: {', '.join(strays[:5])}")
print("ready", flush=True)
for line in sys.stdin:
    print(repr(block()), flush=True)
'''


def checkout_root(path: str | Path) -> Path:
    """``path`` resolved, or ``ValueError`` when it holds no ``ttimpact_ros`` package."""
    root = Path(path).expanduser().resolve()
    if not (root / "ttimpact_ros" / "__init__.py").is_file():
        raise ValueError(f"--paired {path}: no ttimpact_ros/__init__.py there (give the root "
                         f"of another checkout, e.g. one made by 'git worktree add')")
    return root


def this_root() -> Path:
    """The root of the checkout this module belongs to."""
    return Path(__file__).resolve().parents[2]


def _git_head(root: Path) -> str | None:
    """The short commit checked out at ``root`` (``+`` when its tracked files differ from
    it), or ``None`` without git."""
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(root), "diff", "--quiet", "HEAD", "--",
                                "ttimpact_ros"], capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return head.stdout.strip() + ("+" if dirty.returncode == 1 else "")


def _start(root: Path, workload: str, core: int, python: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([python, "-c", _WORKER, str(root), workload, str(core),
                             str(WARM_BLOCKS)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=str(root))
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    if line != "ready":
        proc.kill()
        _, err = proc.communicate()
        last = ((err or line).strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"the bench worker for {root} ({workload}) did not start: {last}")
    return proc


def _block(proc: subprocess.Popen[str]) -> float:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()
    return float(proc.stdout.readline())


def paired_times(other: str | Path, workload: str = "processor", pairs: int = 200, *,
                 this: str | Path | None = None, python: str | None = None) -> dict[str, Any]:
    """Per-frame CPU time (us) of ``workload`` (:data:`WORKLOADS`) in this checkout (or
    ``this``) and in ``other``, in ``pairs`` alternating pairs of blocks on one core (the
    highest of this process's, as the suites use); ``ratio_median`` is the median of this
    side's block over the other's (below 1: this one is faster)."""
    if workload not in WORKLOADS:
        raise ValueError(f"unknown workload {workload!r} (choices: {', '.join(WORKLOADS)})")
    if int(pairs) < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs!r}")
    roots = {"this": checkout_root(this) if this is not None else this_root(),
             "other": checkout_root(other)}
    aff = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    core = max(aff) if aff else -1
    py = python or sys.executable
    workers = {side: _start(root, workload, core, py) for side, root in roots.items()}
    times: dict[str, list[float]] = {"this": [], "other": []}
    try:
        for i in range(int(pairs)):
            for side in (("this", "other") if i % 2 else ("other", "this")):
                times[side].append(_block(workers[side]))
    finally:
        for w in workers.values():
            if w.stdin is not None:
                w.stdin.close()
            w.wait(timeout=30)
    ratios = sorted(a / b for a, b in zip(times["this"], times["other"]))
    q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
    return {
        "workload": workload, "pairs": int(pairs), "core": core,
        "unit": "us of CPU time per frame, blocks of the bench's 32 frames",
        **{side: {"root": str(roots[side]), "commit": _git_head(roots[side]),
                  "min_us": round(min(t), 2),
                  "median_us": round(statistics.median(t), 2)} for side, t in times.items()},
        "ratio_median": round(statistics.median(ratios), 4),
        "ratio_quartiles": [round(q[0], 4), round(q[2], 4)],
    }


def summary_line(result: dict[str, Any]) -> str:
    """One line for the terminal."""
    return (f"{result['workload']}: this {result['this']['median_us']:.1f} us, other "
            f"{result['other']['median_us']:.1f} us a frame (medians); this / other "
            f"{result['ratio_median']:.3f} (quartiles {result['ratio_quartiles'][0]:.3f}-"
            f"{result['ratio_quartiles'][1]:.3f}) over {result['pairs']} pairs")

"""The front page's figure (``ttimpact figure``): a short drive through the posts world, the
PNG written and the JSON naming every receptive field with its level, estimate and truth."""
from __future__ import annotations

import json
import math
import subprocess
import sys

from ttimpact_ros.evaluate.front_figure import SHOWN_S, _shown, drive_frames
from ttimpact_ros.processing.estimation import LEVEL_NAMES


def test_drive_frames_carry_estimates_and_truth_for_every_field():
    proc, frames = drive_frames(seconds=2.5)
    n = len(proc.receptive_fields)
    assert len(frames) == 300                      # 0.5 s still + 2.5 s driving at 100 fps
    assert all(len(f.estimates) == n and f.truth_s.shape == (n,) for f in frames)
    # standing still nothing approaches; driving, some side field truly has a time
    assert all(not math.isfinite(t) for t in frames[10].truth_s)
    assert any(math.isfinite(t) and t < SHOWN_S for t in frames[-1].truth_s)
    shown = _shown(frames, float(proc.values["warmup_s"]))
    assert shown.t_s >= float(proc.values["warmup_s"]) + 0.5


def test_figure_command_writes_png_and_json(tmp_path):
    png, out = tmp_path / "f.png", tmp_path / "f.json"
    subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", "figure", "--out", str(png),
                    "--json", str(out), "--seconds", "1.5"], check=True, capture_output=True)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shown = json.loads(out.read_text())
    assert shown["world"] == "posts" and shown["command"].startswith("ttimpact figure")
    assert len(shown["fields"]) == 17
    assert {f["level"] for f in shown["fields"]} <= set(LEVEL_NAMES.values())

"""The front page's figure (``ttimpact figure``): a short drive through the posts world, the
PNG written and the JSON naming every receptive field with its level, estimate and truth."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from ttimpact_ros.evaluate.front_figure import SHOWN_S, drive, frame_image, shown_frame
from ttimpact_ros.processing.estimation import LEVEL_NAMES


def test_the_drive_carries_estimates_and_truth_for_every_field():
    values, run = drive(seconds=2.5)
    n = len(values["receptive_fields"])
    assert run.t_s.shape == (300,)                 # 0.5 s still + 2.5 s driving at 100 fps
    assert run.estimates["tti"].shape == run.truth_s.shape == run.levels["tti"].shape == (300, n)
    # standing still nothing approaches; driving, some side field truly has a time
    assert all(not math.isfinite(t) for t in run.truth_s[10])
    assert any(math.isfinite(t) and t < SHOWN_S for t in run.truth_s[-1])
    k = shown_frame(run, float(values["warmup_s"]))
    assert run.t_s[k] >= float(values["warmup_s"]) + 0.5
    image = frame_image(run, k)
    assert image.shape == (36, 180) and 0.0 <= image.min() < image.max() <= 1.0
    np.testing.assert_array_equal(image, frame_image(run, k))    # the same noise draw


def test_figure_command_writes_png_and_json(tmp_path):
    png, out = tmp_path / "f.png", tmp_path / "f.json"
    subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", "figure", "--out", str(png),
                    "--json", str(out), "--seconds", "1.5"], check=True, capture_output=True)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shown = json.loads(out.read_text())
    assert shown["world"] == "posts" and shown["command"].startswith("ttimpact figure")
    assert len(shown["fields"]) == 17
    assert {f["level"] for f in shown["fields"]} <= set(LEVEL_NAMES.values())

"""``ttimpact calibrate-looming``: the frontal looming field fitted on head-on drives and
merged into a copy of the base calibration (evaluate/looming_calibration.py)."""
from __future__ import annotations

from ttimpact_ros.core.calibration import load_calibration_file
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.tools.cli import main


def test_calibrate_looming_cli_on_one_world_each(tmp_path, capsys) -> None:
    out = tmp_path / "looming.yaml"
    assert main(["calibrate-looming", "--fit-worlds", "1", "--held-worlds", "1",
                 "--out", str(out), "--progress"]) == 0
    text, progress = capsys.readouterr()        # one line per drive: progress, on stderr
    assert "posts-s200-w0:" in progress and "posts-s300-w0:" in progress and f"wrote {out}" in text
    curves, meta = load_calibration_file(out)
    base, base_meta = load_calibration_file(find_config("calibration_algorithm5.yaml"))
    assert set(base) <= set(curves) and "ahead" in curves       # the base's curves kept
    assert meta["fit"] == {"seed": 200, "worlds": 1}
    held = meta["looming_held_out"]
    assert (held["seed"], held["worlds"]) == (300, 1)
    assert set(held["metrics"]["ahead"]) == {"frames_in_range", "finite", "within_25pct",
                                             "false_alarms_2s_truth_over_3s"}
    assert meta["receptive_fields"]["ahead"] == "looming/ahead:0:0:16:8"
    assert meta["held_out"] == base_meta["held_out"]           # the ring's judgement stays
    # DIS needs a DIS ring fit to take its flow settings from: a one-line error, nothing run
    assert main(["calibrate-looming", "--method", "dis", "--out", str(tmp_path / "d.yaml")]) == 2
    assert "needs --base" in capsys.readouterr().err

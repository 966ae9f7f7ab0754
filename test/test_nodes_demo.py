"""`ttimpact demo` (what `make demo` runs): camera simulator -> processor, live estimates."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_demo_prints_live_estimates():
    res = subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", "demo",
                          "--duration", "12", "--print-hz", "4"], capture_output=True,
                         text=True, timeout=90, env=os.environ.copy())
    assert res.returncode == 0, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.lstrip().startswith("t [s]"))
    assert all(f"{rf} [s]" in lines[header] for rf in ("left", "right", "front", "rear"))
    rows = [line.split() for line in lines[header + 1:]]
    assert len(rows) >= 3, res.stdout
    levels = {"UNKNOWN", "CLEAR", "MONITOR", "WARNING", "ALERT"}
    for r in rows:
        assert len(r) == 9 and set(r[2::2]) <= levels, r   # time, then (seconds, level) x 4
        for v in r[1::2]:
            assert v in ("inf", "n/a") or float(v) > 0


def test_demo_refuses_without_loopback_environment():
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    res = subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", "demo",
                          "--duration", "1"], capture_output=True, text=True, timeout=60,
                         env=env)
    assert res.returncode != 0 and "loopback" in res.stderr


def test_closed_loop_demo_drives_the_robot_by_cmd_vel():
    """`make demo`: camera (cmd_vel robot) -> processor -> avoidance_node -> cmd_vel."""
    res = subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", "demo", "--closed-loop",
                          "--duration", "16", "--print-hz", "4"], capture_output=True,
                         text=True, timeout=120, env=os.environ.copy())
    assert res.returncode == 0, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.lstrip().startswith("t [s]"))
    assert "clear [m]" in lines[header] and "est" in lines[header] and "true" in lines[header]
    assert "ahead [s]" in lines[header] and "near@deg" in lines[header], lines[header]
    rows = [line.split() for line in lines[header + 1:]
            if not line.startswith(("summary", "rotation compensation", "frontal field",
                                    "obstacle memory"))]
    assert len(rows) >= 4, res.stdout
    states = {"cruise", "slow", "turn", "stop", "failsafe"}
    for r in rows:
        # t, state, v, w, clearance, ahead's seconds and level, the memory's points, its
        # nearest point ahead and the planner's room, "est", 17 levels (the ring + ahead),
        # "true", 17 (or '-')
        assert len(r) == 14 and r[1] in states and r[10] == "est" and r[12] == "true", r
        assert len(r[11]) == 17 and set(r[11]) <= set(".mWA?"), r
        assert len(r[13]) == 17 and set(r[13]) <= set(".mWA?-"), r
        assert float(r[4]) > 0.0                         # true clearance, metres
        assert r[11][8] == "?"                            # the heading: no flow, UNKNOWN
        assert r[6] in ".mWA?" and (r[5] in ("inf", "n/a") or float(r[5]) > 0), r
        if r[7] != "-":                                   # the diagnostics came in
            assert r[8] == "none" or 0.0 < float(r[8].split("@")[0]) < 10.0, r
            # the planner's room (capped at its horizon); none before its first command
            assert 0.0 <= float(r[9]) <= 1.5 or (r[9] == "nan" and r[1] == "failsafe"), r
    assert any(r[1] == "cruise" and float(r[2]) > 0 for r in rows), res.stdout
    assert max(int(r[7]) for r in rows if r[7] != "-") > 10, res.stdout  # points remembered
    assert "(controller: planner)" in res.stdout
    assert any(line.startswith("frontal field 'ahead': ") and "%" in line for line in lines)
    assert any(line.startswith("obstacle memory: ") for line in lines), res.stdout
    summary = next(line for line in lines if line.startswith("summary:"))
    driven = float(summary.split()[1])
    assert driven > 0.3, summary                          # cmd_vel moved the robot
    words = summary.split()
    assert words[words.index("blocked") + 1].isdigit(), summary   # the stall watch's count
    # the robot's own rotation removed with its gyro, else its odometry (docs/ros.md)
    assert "rotation compensation: on (yaw rate of the gyro on /imu/data, else of /odom)" \
        in res.stdout
    comp = next(line for line in lines
                if line.startswith("rotation compensation: on (/imu/data, /odom),"))
    words = comp.replace(",", "").split()
    received = int(words[words.index("received") + 1])
    imu = int(words[words.index("IMU") + 2])
    late, of = int(words[words.index("uncompensated") + 1]), int(words[-1])
    assert received > 100 and imu > 100 and of > 100 and late <= 0.05 * of, comp


@pytest.mark.parametrize("algorithm", [4, 5])
def test_demo_calibration_line_is_what_the_processor_uses(algorithm):
    """The demo's calibration line describes the processor's own choice (its readout's
    geometry fields, the flow gap, the file's curves), never a hand-parsed field list."""
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.processing.processor_schema import processor_values
    from ttimpact_ros.tools.demo import processor_calibration

    values = processor_values({}, algorithm=algorithm)
    shown = processor_calibration(values)
    assert shown == FrameProcessor(values).calibration
    text = shown.describe()
    assert "MISMATCH" not in text
    assert "looming/" not in text  # the processor's field names, not the spec's prefix
    if algorithm == 5:
        assert shown.geometry and "from the geometry" in text
        assert "uncalibrated" not in text


def test_demo_calibration_line_names_the_fields_read_by_expansion():
    """With the frontal expansion readout the demo's line, the processor's and ``ttimpact
    avoid``'s are one (calibration_for): the looming field by expansion, no curve for it."""
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.processing.processor_schema import processor_values
    from ttimpact_ros.tools.demo import processor_calibration

    values = processor_values({"frontal_readout": "expansion"})
    shown = processor_calibration(values)
    assert shown == FrameProcessor(values).calibration
    assert shown.expansion == ("ahead",) and "ahead" not in shown.curves

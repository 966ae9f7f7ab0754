"""Trustworthy seconds: a still camera reads "nothing approaching", and the
processor's defaults are calibrated.

The processor runs exactly as the live node (``FrameProcessor`` with the node's defaults: our
algorithm #5, its ring read by the interpolation readout and its looming field through the
calibration shipped for it) on still scenes rendered by the simulator, at three lighting
levels and with the sensor model's noise and twice that noise; #5's energy readout
(``config/processor_energy.yaml``) and the wide ring's option at the extremes.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros import sim
from ttimpact_ros.core.calibration import load_calibrations
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing import FrameProcessor, OfflineProcessor
from ttimpact_ros.processing.estimation import (LEVEL_CLEAR, LEVEL_UNKNOWN, field_in_flow_gap,
                                                resolve_calibration)
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.processing.processor_schema import processor_values, read_parameter_file

REPO = Path(__file__).resolve().parents[1]
FIELDS = ["left:90:0:2:8", "right:-90:0:2:8"]
RATE_HZ = 100.0
#: Frames after the processor's warm-up (``warmup_s``, 2 s) that are counted.
COUNTED = 300


def _sensor(exposure: float, noise: float) -> sim.SensorModel:
    """The default sensor at ``exposure`` (lighting), its noise scaled by ``noise``: a quarter
    of the electrons at a quarter of the gain keeps the mean digital value and doubles both the
    shot and the read noise."""
    base = sim.SensorModel()
    k = noise ** 2
    return sim.SensorModel(exposure=exposure, electrons_per_unit=base.electrons_per_unit / k,
                           gain_e_per_dn=base.gain_e_per_dn / k,
                           read_noise_e=base.read_noise_e / noise)


def _scenes() -> dict[str, tuple[sim.Scene, sim.Pose2D]]:
    posts = sim.posts_world(seed=0)
    rail = sim.paper_scene(0.476)                       # Table 2's orange background
    return {"posts": (posts, sim.posts_trajectory().pose(3.0)),
            "rail": (rail, sim.Pose2D(1200.0, -300.0))}  # the target ahead on the left


def _still_run(algorithm: int | None, scene: sim.Scene, pose: sim.Pose2D, exposure: float,
               noise: float, seed: int = 0, fields: list[str] | None = None,
               overrides: dict | None = None) -> tuple[dict[str, np.ndarray], FrameProcessor]:
    """Levels and energies per receptive field of a still camera; ``fields`` default: the
    processor's own (the ring); ``overrides``: other processor parameters."""
    values = processor_values({**(overrides or {}),
                               **({"receptive_fields": fields} if fields else {})},
                              algorithm=algorithm)
    proc = FrameProcessor(values)
    radiance = sim.PanoramicCamera().render(scene, pose)
    sensor = _sensor(exposure, noise)
    n_warm = int(values["warmup_s"] * RATE_HZ)
    levels: dict[str, list[int]] = {rf.name: [] for rf in proc.receptive_fields}
    energy: dict[str, list[float]] = {k: [] for k in levels}
    for k in range(n_warm + COUNTED):
        raw = sensor.expose(radiance, sim.frame_rng(seed, k), t_s=k / RATE_HZ)
        res = proc.process(10.0 + k / RATE_HZ, raw)
        if k >= n_warm:
            for e in res.estimates:
                levels[e["receptive_field"]].append(e["level"])
                energy[e["receptive_field"]].append(e["motion_energy"])
    out = {k: np.array(v) for k, v in levels.items()}
    out.update({f"{k}.energy": np.array(v) for k, v in energy.items()})
    return out, proc


def _measured(proc: FrameProcessor) -> list[str]:
    gap = proc.values["min_flow_angle_deg"]
    return [rf.name for rf in proc.receptive_fields if not field_in_flow_gap(rf, gap)]


def _assert_energy_margin(run: dict[str, np.ndarray], proc: FrameProcessor, name: str,
                          label: str) -> None:
    """The margin the issue asks for: the no-motion energy's 99th percentile below the
    energy of the field's longest calibrated time to impact."""
    cal = proc.readout.estimators[name].calibration
    e_longest = float(cal.tti_to_energy(cal.tti_max))
    p99 = float(np.percentile(run[f"{name}.energy"], 99))
    print(f"\n{label} {name}: no-motion energy p99 {p99:.4f} vs E({cal.tti_max:g} s) = "
          f"{e_longest:.4f} (margin {e_longest / max(p99, 1e-12):.2f}x)")
    assert p99 < e_longest, name


@pytest.mark.slow
@pytest.mark.parametrize("noise", [1.0, 2.0])
@pytest.mark.parametrize("exposure", [1.0, 0.3, 0.1])
@pytest.mark.parametrize("scene_name", ["posts", "rail"])
def test_a_still_camera_reads_clear_on_every_receptive_field(scene_name: str, exposure: float,
                                                             noise: float) -> None:
    """The processor's defaults: the ring read by interpolation (seconds from the measured
    image speed), the frontal looming field by its energy through its shipped curve."""
    scene, pose = _scenes()[scene_name]
    run, proc = _still_run(None, scene, pose, exposure, noise)
    assert len(proc.receptive_fields) == 17            # the default ring + the looming field
    measured = _measured(proc)
    # 16 ring fields, of which those within min_flow_angle_deg (20) of the heading or the tail,
    # front and rear, never report seconds (the 22.5 and 157.5 deg fields do, and must read
    # CLEAR like the rest); the frontal looming field (exempt from that rule) must read CLEAR
    # too
    assert proc.values["min_flow_angle_deg"] == 20.0
    assert {"left", "right", "left22", "right157", "ahead"} <= set(measured)
    assert len(measured) == 15
    said = proc.calibration
    assert set(said.geometry) == set(measured) - {"ahead"} and set(said.curves) == {"ahead"}
    for rf in proc.receptive_fields:
        if rf.name not in measured:   # heading / tail: no estimate at all, never seconds
            assert np.all(run[rf.name] == LEVEL_UNKNOWN), rf.name
    label = f"{scene_name} exposure {exposure} noise x{noise}"
    slowest = 1.0 / float(proc.values["calibration.max_tti_s"])    # the slowest rate reported
    for name in measured:
        clear = float(np.mean(run[name] == LEVEL_CLEAR))
        print(f"\n{label} {name}: CLEAR {clear:.3f}")
        assert clear >= 0.99, f"{name}: only {clear:.1%} of the still frames read CLEAR"
        if name == "ahead":
            _assert_energy_margin(run, proc, name, label)
        else:
            # the measured rate (1/s): the t-statistic gate holds it at 0 (+inf s)
            rate = run[f"{name}.energy"]
            assert float(np.percentile(rate, 99)) < slowest, name


@pytest.mark.slow
@pytest.mark.parametrize("exposure,noise", [(0.1, 2.0), (1.0, 1.0)])
@pytest.mark.parametrize("scene_name", ["posts", "rail"])
def test_the_energy_readout_reads_a_still_camera_as_clear(scene_name: str, exposure: float,
                                                          noise: float) -> None:
    """config/processor_energy.yaml (#5's energy through the ring's closed-loop fit, the
    default before the interpolation readout): the darkest, noisiest condition and the
    brightest, cleanest one, with the margin below each field's longest calibrated time."""
    scene, pose = _scenes()[scene_name]
    values = read_parameter_file(find_config("processor_energy.yaml"))
    run, proc = _still_run(None, scene, pose, exposure, noise, overrides=values)
    said = proc.calibration
    assert said.geometry == () and not said.mismatch and not said.uncalibrated
    measured = _measured(proc)
    assert len(measured) == 11 and proc.receptive_fields[0].width_px == 2
    for name in measured:
        clear = float(np.mean(run[name] == LEVEL_CLEAR))
        assert clear >= 0.99, f"{name}: only {clear:.1%} of the still frames read CLEAR"
        _assert_energy_margin(run, proc, name, f"{scene_name} exposure {exposure} noise x{noise}")


@pytest.mark.slow
@pytest.mark.parametrize("scene_name", ["posts", "rail"])
def test_the_wide_ring_option_reads_a_still_camera_as_clear_too(scene_name: str) -> None:
    """config/processor_ring10x12.yaml (10 x 12 windows and their own fit), in the darkest,
    noisiest of the conditions above."""
    scene, pose = _scenes()[scene_name]
    wide = read_parameter_file(find_config("processor_ring10x12.yaml"))
    run, proc = _still_run(None, scene, pose, 0.1, 2.0, overrides=wide)
    assert not proc.calibration.mismatch, proc.calibration.describe()
    gap = proc.values["min_flow_angle_deg"]
    measured = [rf.name for rf in proc.receptive_fields if not field_in_flow_gap(rf, gap)]
    assert len(measured) == 11 and proc.receptive_fields[0].width_px == 10
    for name in measured:
        assert float(np.mean(run[name] == LEVEL_CLEAR)) >= 0.99, name


def test_the_papers_magnitude_readout_reads_a_still_camera_as_an_obstacle() -> None:
    """Why #5 exists: #4's noise floor sits inside its calibrated range (measured:
    3.0-3.9 s on 100 % of still frames), so the test above fails for the paper's algorithm."""
    scene, pose = _scenes()["posts"]
    run, proc = _still_run(4, scene, pose, 1.0, 1.0, fields=FIELDS)
    assert proc.algorithm == 4
    assert float(np.mean(run["left"] == LEVEL_CLEAR)) < 0.5


def test_the_processor_defaults_are_calibrated() -> None:
    values = processor_values()
    assert values["algorithm"] == DEFAULT_ALGORITHM and values["calibration_file"] == "auto"
    rfs = parse_receptive_fields(values["receptive_fields"])
    names = [rf.name for rf in rfs]
    assert len(names) == 17 and "left:90:0:6:12" in values["receptive_fields"]
    assert "looming/ahead:0:0:16:8" in values["receptive_fields"]
    assert values["readout"] == "interpolation"
    # config/processor_interpolation.yaml spells out exactly these defaults
    spelled = read_parameter_file(find_config("processor_interpolation.yaml"))
    assert {k: values[k] for k in spelled} == spelled
    # the default: the ring's measured fields read from the geometry, the looming field
    # through its shipped curve, fitted on its own window with this pipeline
    said = FrameProcessor(values).calibration
    gap = values["min_flow_angle_deg"]
    assert said.geometry == tuple(rf.name for rf in rfs if rf.needs_translational_flow
                                  and not field_in_flow_gap(rf, gap))
    assert len(said.geometry) == 14 and set(said.curves) == {"ahead"}
    assert said.uncalibrated == [] and not said.mismatch, said.describe()
    assert said.describe().startswith("14 ring fields from the geometry")
    assert f"calibration_algorithm{DEFAULT_ALGORITHM}.yaml" in said.describe()
    # the energy readout's preset: the ring of the paper's 2 x 8 windows, every field that
    # can report seconds with a curve fitted on its window
    values = processor_values(read_parameter_file(find_config("processor_energy.yaml")))
    gap = values["min_flow_angle_deg"]
    assert gap == 30.0            # the gap its curves were fitted with
    rfs = parse_receptive_fields(values["receptive_fields"])
    names = [rf.name for rf in rfs]
    assert len(names) == 17 and "left:90:0:2:8" in values["receptive_fields"]
    choice = resolve_calibration(values, names)
    # every field that reports seconds has a fitted curve (the looming field included); the
    # heading and the tail report UNKNOWN whatever the calibration (field_in_flow_gap)
    assert choice.source == "file"
    assert choice.uncalibrated == [rf.name for rf in rfs if field_in_flow_gap(rf, gap)]
    assert {"front", "rear"} <= set(choice.uncalibrated)
    # what the processor reports (diagnostics, start-up log): every field that can report
    # seconds is calibrated; the heading and the tail are said to have no flow
    said = FrameProcessor(values).calibration
    assert said.uncalibrated == [] and said.geometry == () and not said.mismatch
    assert said.no_flow == ("right157", "right22", "front", "left22", "left157", "rear")
    assert "heading/tail" in said.describe() and "uncalibrated" not in said.describe()
    assert Path(choice.path) == REPO / "config" / f"calibration_algorithm{DEFAULT_ALGORITHM}.yaml"
    shipped = load_calibrations(choice.path)
    assert {"left", "right"} <= set(shipped)
    assert all(c.decreasing for c in shipped.values())
    # the placeholder curve only when asked for, and said so
    placeholder = resolve_calibration({**values, "calibration_file": ""}, names)
    assert placeholder.source == "parameters" and "placeholder" in placeholder.describe()
    # a field the file does not name reports UNKNOWN, never another field's seconds
    extra = resolve_calibration(values, ["left", "front"])
    assert extra.uncalibrated == ["front"] and "front" in extra.describe()
    # an algorithm without a shipped fit has none (rather than a made-up curve)
    none = resolve_calibration(processor_values(algorithm=1), names)
    assert none.source == "none" and none.uncalibrated == names


def test_process_bag_defaults_give_fitted_seconds() -> None:
    """``ttimpact process-bag`` without options: the same defaults (the ring from the
    geometry, the looming field through its fit); with the energy readout, fitted seconds
    within the calibrated range for an energy inside it, UNKNOWN for an uncalibrated field."""
    default = OfflineProcessor({})
    assert default.readout.by_geometry and len(default.calibration.geometry) == 14
    assert default.calibration.curves["ahead"] is not None and not default.calibration.mismatch
    proc = OfflineProcessor({"receptive_fields": [*FIELDS, "front:0:0:4:8"], "readout": "energy"})
    cal = load_calibrations(REPO / "config" / f"calibration_algorithm{DEFAULT_ALGORITHM}.yaml")
    assert proc.algorithm == DEFAULT_ALGORITHM
    assert proc.readout.estimators["left"].calibration.to_mapping() == cal["left"].to_mapping()
    mid = float(cal["left"].tti_to_energy(3.0))
    assert proc.readout.estimators["left"](mid).time_to_impact_s == pytest.approx(3.0, rel=1e-6)
    assert math.isinf(proc.readout.estimators["left"](0.0).time_to_impact_s)     # no motion
    assert math.isnan(proc.readout.estimators["front"](mid).time_to_impact_s)    # uncalibrated

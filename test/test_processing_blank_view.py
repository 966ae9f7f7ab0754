"""A blank view ahead (``blank_contrast``, processing/frame_processor.py): a looming field
whose window holds no texture reads WARNING with NaN seconds; a textured or far scene does
not, the ring fields never do, and 0 turns it off. Rendered: a still camera in front of a
uniform wall and in front of bark."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.estimation import LEVEL_WARNING
from ttimpact_ros.processing.frame_processor import window_contrast
from ttimpact_ros.processing.processor_schema import BLANK_CONTRAST, processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import post_ahead_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng
from ttimpact_ros.sim.textures import uniform_albedo


def _ahead(values: dict):
    return next(rf for rf in parse_receptive_fields(values["receptive_fields"])
                if not rf.needs_translational_flow)


def test_window_contrast_is_the_standard_deviation_over_the_mean() -> None:
    values = processor_values()
    rf = _ahead(values)
    flat = np.full((36, 180), 0.4, np.float32)
    assert window_contrast(rf, flat) == pytest.approx(0.0, abs=1e-6)
    rng = np.random.default_rng(0)
    noisy = (0.4 + 0.04 * rng.standard_normal((36, 180))).astype(np.float32)
    assert window_contrast(rf, noisy) == pytest.approx(0.1, rel=0.15)
    assert window_contrast(rf, np.zeros((36, 180), np.float32)) == 0.0    # no light


def _frames(world, x_mm: float, n: int) -> list[np.ndarray]:
    cam, sensor = PanoramicCamera(), SensorModel()
    radiance = cam.render(world.scene, Pose2D(x_mm, 0.0, 0.0))
    return [sensor.expose(radiance, frame_rng(7, k), t_s=0.01 * k) for k in range(n)]


@pytest.fixture(scope="module")
def walls() -> dict[str, list[np.ndarray]]:
    """A still camera 0.6 m in front of a wide post (radius 1.2 m, its face nearly flat),
    uniform or bark, and 1.8 m from the bark one."""
    bark = post_ahead_world(post_x_mm=1800.0, radius_mm=1200.0, goal_mm=4000.0)
    post = bark.scene.cylinders[0]
    flat = dataclasses.replace(post, albedo=uniform_albedo(
        0.6, size_mm=(2.0 * math.pi * post.radius_mm, post.height_mm), texel_mm=20.0))
    uniform = dataclasses.replace(bark, scene=dataclasses.replace(bark.scene, cylinders=(flat,)))
    return {"uniform": _frames(uniform, 0.0, 30), "bark": _frames(bark, 0.0, 30),
            "far": _frames(bark, -1200.0, 30)}


def test_a_uniform_wall_ahead_reads_warning_with_nan_seconds(walls) -> None:
    values = processor_values()
    assert values["blank_contrast"] == BLANK_CONTRAST > 0
    fp = FrameProcessor(values)
    for k, f in enumerate(walls["uniform"]):
        res = fp.process(0.01 * k, f)
    by = {e["receptive_field"]: e for e in res.estimates}
    ahead = by[_ahead(values).name]
    assert ahead["level"] == LEVEL_WARNING and math.isnan(ahead["time_to_impact_s"])
    assert ahead["confidence"] == 1.0
    assert fp.blank_frames == len(walls["uniform"])
    # the ring fields keep their own readings: a still camera, nothing approaching
    assert all(e["level"] < LEVEL_WARNING for n, e in by.items() if n != ahead["receptive_field"])


@pytest.mark.parametrize("scene", ["bark", "far"])
def test_texture_near_or_far_is_not_blank(walls, scene: str) -> None:
    values = processor_values()
    fp = FrameProcessor(values)
    for k, f in enumerate(walls[scene]):
        res = fp.process(0.01 * k, f)
    assert fp.blank_frames == 0
    assert all(e["level"] < LEVEL_WARNING for e in res.estimates)


def test_blank_contrast_zero_turns_it_off(walls) -> None:
    fp = FrameProcessor(processor_values({"blank_contrast": 0.0}))
    for k, f in enumerate(walls["uniform"]):
        res = fp.process(0.01 * k, f)
    assert fp.blank_frames == 0
    assert all(e["level"] < LEVEL_WARNING for e in res.estimates)
    with pytest.raises(ValueError, match="blank_contrast"):
        processor_values({"blank_contrast": -0.1})


def test_the_survey_reads_near_uniform_walls_blank_and_bark_not() -> None:
    from ttimpact_ros.evaluate.blank_view import survey

    report = survey(seeds=[0, 1, 2], distances_mm=(450.0, 4000.0))
    rows = {(r["texture"], r["distance_mm"]): r for r in report["rows"]}
    thr = report["blank_contrast"]
    assert rows[("uniform", 450.0)]["max"] < thr < rows[("bark", 450.0)]["min"]
    assert all(r["min"] > thr for (t, d), r in rows.items() if d == 4000.0)

"""A blank view ahead (``blank_contrast``, processing/frame_processor.py): a looming field
whose window holds no texture reads WARNING with NaN seconds; a textured or far scene does
not, the ring fields only within ``blank_ring_deg`` (below ``blank_ring_contrast``), and 0
turns it off. Rendered: a still camera in front of a
uniform wall and in front of bark."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.estimation import LEVEL_MONITOR, LEVEL_WARNING
from ttimpact_ros.processing.frame_processor import window_contrast
from ttimpact_ros.processing.processor_schema import BLANK_CONTRAST, processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import post_ahead_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng
from ttimpact_ros.sim.textures import uniform_albedo


#: The rule's WARNING on a still camera's frames is tested without ``blank_needs_motion``
#: (which reads MONITOR once the readout has seen the still texture; tested at the end).
STILL = {"blank_needs_motion": False}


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
    values = processor_values(STILL)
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
    # 2.5 m from a uniform wall the floor shows below the window: the stretched window
    # (blank_to_floor) reads far more contrast than the window alone, on every wall
    alone = survey(seeds=[0, 1, 2], distances_mm=(2500.0,))
    floor = survey(seeds=[0, 1, 2], distances_mm=(2500.0,), to_floor=True)
    assert floor["to_floor"] and not alone["to_floor"]
    uniform = [next(r for r in rep["rows"] if r["texture"] == "uniform")
               for rep in (alone, floor)]
    assert uniform[1]["min"] > 2.0 * uniform[0]["max"]


def _field_contrasts(frame: np.ndarray, values: dict) -> dict[str, float]:
    fp = FrameProcessor(values)
    work = fp.working_image(frame)
    return {rf.name: window_contrast(rf, work)
            for rf in parse_receptive_fields(values["receptive_fields"])}


def test_the_ring_rule_is_on_by_default_and_reads_this_scene_clear(walls) -> None:
    # the defaults: the considered ring (+/-45 deg) below 0.028; the 22.5 deg windows here
    # (0.036-0.037) are not blank, so only the looming field warns
    values = processor_values(STILL)
    assert (values["blank_ring_deg"], values["blank_ring_contrast"]) == (45.0, 0.028)
    fp = FrameProcessor(values)
    for k, f in enumerate(walls["uniform"]):
        fp.process(0.01 * k, f)
    assert fp.blank_frames == len(walls["uniform"])


def test_blank_ring_deg_extends_the_rule_to_the_ring_fields_within_it(walls) -> None:
    # the post's face fills the looming window and the 22.5 deg windows (contrast 0.024 and
    # 0.036-0.037 in this scene), not the 45 deg ones (0.3-0.4); the ring's threshold is set
    # above the scene's noise so that the test does not hang on the third digit
    values = processor_values({**STILL, "blank_ring_deg": 30.0, "blank_ring_contrast": 0.05})
    c = _field_contrasts(walls["uniform"][-1], values)
    assert {n for n in ("left22", "right22", "front", "left45", "right45")
            if c[n] < 0.05} == {"left22", "right22", "front"}
    fp = FrameProcessor(values)
    for k, f in enumerate(walls["uniform"]):
        res = fp.process(0.01 * k, f)
    by = {e["receptive_field"]: e for e in res.estimates}
    for name in ("left22", "right22"):
        assert by[name]["level"] == LEVEL_WARNING and math.isnan(by[name]["time_to_impact_s"])
        assert by[name]["confidence"] == 1.0
    # the heading's own ring field lies in the flow gap (the looming field speaks for it),
    # and the fields beyond the angle keep their readings
    assert math.isnan(by["front"]["time_to_impact_s"]) and by["front"]["level"] < LEVEL_WARNING
    assert all(e["level"] < LEVEL_WARNING for n, e in by.items()
               if n not in ("left22", "right22", _ahead(values).name))
    assert fp.blank_frames == 3 * len(walls["uniform"])       # ahead and the two fields
    # without the angle, with a ring threshold under the scene's, or with the looming
    # field's rule off (the ring's threshold its own): only the fields the rule covers
    for over, frames in (({"blank_ring_deg": 0.0, "blank_ring_contrast": 0.05}, 1),
                         ({"blank_ring_deg": 30.0,
                          "blank_ring_contrast": 0.02}, 1),
                         ({"blank_ring_deg": 30.0, "blank_ring_contrast": 0.05,
                           "blank_contrast": 0.0}, 2)):
        fp = FrameProcessor(processor_values({**STILL, **over}))
        for k, f in enumerate(walls["uniform"]):
            fp.process(0.01 * k, f)
        assert fp.blank_frames == frames * len(walls["uniform"]), over
    assert min(_field_contrasts(walls["bark"][-1], values).values()) > 0.05
    fp = FrameProcessor(values)
    for k, f in enumerate(walls["bark"]):
        res = fp.process(0.01 * k, f)
    assert fp.blank_frames == 0
    assert all(e["level"] < LEVEL_WARNING for e in res.estimates)
    with pytest.raises(ValueError, match="blank_ring_deg"):
        processor_values({"blank_ring_deg": 200.0})
    with pytest.raises(ValueError, match="blank_ring_contrast"):
        processor_values({"blank_ring_contrast": -0.01})


def test_to_lowest_row_stretches_a_window_down_and_keeps_its_columns_and_kind() -> None:
    from ttimpact_ros.core.geometry import N_ROWS
    from ttimpact_ros.core.receptive_field import LoomingField
    from ttimpact_ros.processing.frame_processor import to_lowest_row

    ahead, ring, low = parse_receptive_fields(["looming/ahead:0:0:16:8", "left22:22.5:0:6:12",
                                               "low:0:-12:4:4"])
    for rf in (ahead, ring):
        rows, cols = rf.window()
        srows, scols = to_lowest_row(rf).window()
        assert (srows.start, srows.stop) == (rows.start, N_ROWS)
        assert np.array_equal(scols, cols)
    assert isinstance(to_lowest_row(ahead), LoomingField)
    assert to_lowest_row(low) is low                     # already down to the lowest row


def _wall_over_floor(floor_from_row: int) -> np.ndarray:
    """A still view (mono16) of a plain wall, lit a little unevenly from row to row, down to
    row ``floor_from_row``; below it a textured floor."""
    rng = np.random.default_rng(3)
    rows = np.arange(36, dtype=np.float64)[:, None]
    img = np.repeat(2000.0 * (1.0 - 0.002 * rows), 180, axis=1)
    img[floor_from_row:] = rng.uniform(800.0, 3200.0, (36 - floor_from_row, 180))
    return np.rint(img).astype(np.uint16)


def test_blank_to_floor_reads_a_plain_wall_blank_only_once_it_covers_the_floor() -> None:
    """A plain wall over the looming window with the floor's texture in the rows below it
    (a wall beyond the floor line of the lowest row): blank for the window alone, not with
    ``blank_to_floor``; the wall over every row (nearer than that line): blank either way."""
    from ttimpact_ros.processing.frame_processor import to_lowest_row

    ahead = _ahead(processor_values())
    far, near = _wall_over_floor(31), _wall_over_floor(36)
    work = FrameProcessor(processor_values()).working_image(far)
    assert window_contrast(ahead, work) < BLANK_CONTRAST < window_contrast(
        to_lowest_row(ahead), work)
    counts = {}
    for on in (False, True):
        for name, frame in (("far", far), ("near", near)):
            fp = FrameProcessor(processor_values({"blank_to_floor": on}))
            for k in range(5):
                res = fp.process(0.01 * k, frame)
            by = {e["receptive_field"]: e for e in res.estimates}
            counts[on, name] = fp.blank_frames
            if counts[on, name]:
                assert by["ahead"]["level"] == LEVEL_WARNING     # confirmed after 5 frames
                assert math.isnan(by["ahead"]["time_to_impact_s"])
    # the looming window and the four ring windows within 45 deg, every frame
    assert counts[False, "far"] >= 5 and counts[True, "far"] == 0
    assert counts[False, "near"] == counts[True, "near"] == 5 * 5


def _moving_frames(world, x0_mm: float, n: int, v_mm_s: float = 250.0) -> list[np.ndarray]:
    cam, sensor = PanoramicCamera(), SensorModel()
    return [sensor.expose(cam.render(world.scene, Pose2D(x0_mm + v_mm_s * 0.01 * k, 0.0, 0.0)),
                          frame_rng(7, k), t_s=0.01 * k) for k in range(n)]


def _uniform_wall_world():
    """:func:`walls`' uniform wall: a wide post (radius 1.2 m) 1.8 m ahead, plain grey."""
    bark = post_ahead_world(post_x_mm=1800.0, radius_mm=1200.0, goal_mm=4000.0)
    post = bark.scene.cylinders[0]
    flat = dataclasses.replace(post, albedo=uniform_albedo(
        0.6, size_mm=(2.0 * math.pi * post.radius_mm, post.height_mm), texel_mm=20.0))
    return dataclasses.replace(bark, scene=dataclasses.replace(bark.scene, cylinders=(flat,)))


def test_a_still_camera_reads_a_blank_view_as_monitor_with_blank_needs_motion() -> None:
    """``blank_needs_motion``: standing still 0.6 m in front of the uniform wall, once the
    readout's statistics have settled (the room's texture around, none of it moving; from a
    cold start its t runs above the gate for ~0.3 s, which counts as motion) the blank view
    reads MONITOR, not WARNING; without the option WARNING throughout."""
    frames = _frames(_uniform_wall_world(), 0.0, 80)
    values = processor_values({"blank_needs_motion": True})
    name = _ahead(values).name
    levels = {}
    for on in (False, True):
        fp = FrameProcessor(processor_values({"blank_needs_motion": on}))
        levels[on] = [next(e for e in fp.process(0.01 * k, f, yaw_rad=0.0).estimates
                           if e["receptive_field"] == name)["level"]
                      for k, f in enumerate(frames)]
        assert fp.blank_frames == len(frames)
    # (the first four frames of a warning read MONITOR until it is confirmed, 0.04 s)
    assert levels[False][4:] == [LEVEL_WARNING] * (len(frames) - 4)
    assert fp.readout.motion_seen() is False
    assert levels[True][-30:] == [LEVEL_MONITOR] * 30
    # the first frames, before the readout has a settled rate to judge by, still warn
    assert LEVEL_WARNING in levels[True][:40]
    assert 30 <= fp.still_blank_frames < len(frames)


def test_a_camera_driving_at_the_blank_wall_still_reads_warning(walls) -> None:
    """Driving at 250 mm/s from 0.7 m towards the uniform wall the readout sees the room's
    texture move, so the blank view warns with ``blank_needs_motion`` too, and a frame whose
    yaw turns faster than 1 deg/s is never still; the energy readout, which has no motion
    statistic, keeps the warning."""
    frames = _moving_frames(_uniform_wall_world(), -100.0, 40)
    values = processor_values({"blank_needs_motion": True})
    name = _ahead(values).name
    fp = FrameProcessor(values)
    levels = [next(e for e in fp.process(0.01 * k, f, yaw_rad=0.0).estimates
                   if e["receptive_field"] == name)["level"] for k, f in enumerate(frames)]
    assert fp.readout.motion_seen() is True
    assert levels[-20:] == [LEVEL_WARNING] * 20
    assert fp.still_blank_frames < 10            # at most the first frames, before motion
    # the yaw: still only while it turns by at most 1 deg/s over the last 0.5 s, whatever
    # a gyro's noise does frame to frame, across the +-pi seam too; not until a quarter
    # second of yaws is kept, and never without a yaw kept after a restart
    rng = np.random.default_rng(3)

    def still_after(rate_deg_s: float, noise_deg: float, start: float = 3.1) -> list[bool]:
        fp2 = FrameProcessor(values)
        out = []
        for k in range(100):
            yaw = start + math.radians(rate_deg_s * 0.01 * k + noise_deg *
                                       rng.standard_normal())
            fp2._note_yaw(yaw, 0.01 * k, k == 0)
            out.append(fp2._yaw_still(True))
        return out

    quiet = still_after(0.0, 0.02)           # 0.02 deg a frame: 2 deg/s frame to frame
    assert not any(quiet[:25]) and all(quiet[25:])
    assert all(still_after(0.5, 0.0)[25:])                      # 0.5 deg/s: still
    assert not any(still_after(3.0, 0.0))                       # 3 deg/s across the seam
    assert not any(still_after(-40.0, 0.0, start=-3.1))         # turning on the spot
    fp3 = FrameProcessor(values)
    assert fp3._yaw_still(False) is True and fp3._yaw_still(True) is False
    energy = FrameProcessor(processor_values({"blank_needs_motion": True,
                                              "readout": "energy"}))
    for k, f in enumerate(walls["uniform"]):
        res = energy.process(0.01 * k, f)
    assert energy.readout.motion_seen() is None and energy.still_blank_frames == 0
    assert next(e for e in res.estimates if e["receptive_field"] == name)["level"] == \
        LEVEL_WARNING

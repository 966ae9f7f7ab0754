"""A WARNING or ALERT only once it has lasted ``level_confirm_s`` (processing/estimation.py
``LevelConfirmation``; in the processor after every other level rule)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_MONITOR,
                                                LEVEL_UNKNOWN, LEVEL_WARNING, LevelConfirmation)
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import post_ahead_world
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.sensor import SensorModel, frame_rng
from ttimpact_ros.sim.textures import uniform_albedo

W, A, M, C, U = LEVEL_WARNING, LEVEL_ALERT, LEVEL_MONITOR, LEVEL_CLEAR, LEVEL_UNKNOWN
#: the frames below are a still camera's: without ``blank_needs_motion`` the blank view
#: warns on every one of them (with it, MONITOR once the readout has seen the still room)
STILL = {"blank_needs_motion": False}


def _run(conf: LevelConfirmation, levels: list[int], key: int = 0, dt: float = 0.01
         ) -> list[int]:
    return [conf(key, k * dt, lev) for k, lev in enumerate(levels)]


def test_a_warning_passes_once_it_has_lasted_the_confirmation_time() -> None:
    conf = LevelConfirmation(0.04)
    # 100 Hz: the raw warning at 0.00 .. 0.03 s reads MONITOR, from 0.04 s on it passes
    assert _run(conf, [W] * 7) == [M, M, M, M, W, W, W]
    assert conf.held == 4
    # an ALERT is confirmed on the same clock (a WARNING that became an ALERT counts)
    conf.reset()
    assert _run(conf, [W, W, A, A, A, A]) == [M, M, M, M, A, A]


def test_a_flicker_never_passes_and_a_drop_restarts_the_clock() -> None:
    conf = LevelConfirmation(0.04)
    flicker = [W, W, C, W, W, W, M, W, W, W, W, W]
    assert _run(conf, flicker) == [M, M, C, M, M, M, M, M, M, M, M, W]
    # levels below WARNING are never changed
    assert _run(conf, [U, C, M, U]) == [U, C, M, U]


def test_fields_are_confirmed_independently() -> None:
    conf = LevelConfirmation(0.02)
    out = []
    for k in range(4):
        t = 0.01 * k
        out.append((conf(0, t, W), conf(1, t, W if k >= 2 else C)))
    assert out == [(M, C), (M, C), (W, M), (W, M)]


def test_stamps_that_do_not_advance_restart_a_pending_confirmation() -> None:
    conf = LevelConfirmation(0.03)
    assert [conf(0, t, W) for t in (1.00, 1.01, 0.50, 0.51, 0.52, 0.53)] == [M, M, M, M, M, W]


@pytest.mark.parametrize("confirm_s", [0.0, 0.03])
def test_the_array_form_equals_a_call_per_field(confirm_s: float) -> None:
    # random raw levels of 6 fields over stamps that mostly advance, sometimes repeat or go
    # back: levels() must give every call's level, the same count held and the same state
    rng = np.random.default_rng(4)
    one, many = LevelConfirmation(confirm_s), LevelConfirmation(confirm_s)
    t = 0.0
    for k in range(400):
        t += float(rng.choice([0.01, 0.01, 0.01, 0.0, -0.05]))
        raw = rng.choice([U, C, M, W, A], size=6, p=[0.1, 0.2, 0.2, 0.3, 0.2])
        want = [one(j, t, int(raw[j])) for j in range(6)]
        got = many.levels(t, raw.astype(np.int64))
        assert got.tolist() == want, k
    assert many.held == one.held and (confirm_s == 0.0 or many.held > 0)


def test_zero_turns_it_off_and_bad_values_are_refused() -> None:
    conf = LevelConfirmation(0.0)
    assert _run(conf, [W, A, C, W]) == [W, A, C, W]
    assert conf.held == 0
    for bad in (-0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="level_confirm_s"):
            LevelConfirmation(bad)
    assert processor_values()["level_confirm_s"] >= 0.0
    for bad in (-0.1, 2.0):
        with pytest.raises(ValueError, match="level_confirm_s"):
            processor_values({"level_confirm_s": bad})


@pytest.fixture(scope="module")
def uniform_wall() -> list[np.ndarray]:
    """A still camera 0.6 m in front of a wide uniform post: the looming field reads a
    blank view (WARNING, NaN seconds) on every frame."""
    bark = post_ahead_world(post_x_mm=1800.0, radius_mm=1200.0, goal_mm=4000.0)
    post = bark.scene.cylinders[0]
    flat = dataclasses.replace(post, albedo=uniform_albedo(
        0.6, size_mm=(2.0 * math.pi * post.radius_mm, post.height_mm), texel_mm=20.0))
    world = dataclasses.replace(bark, scene=dataclasses.replace(bark.scene, cylinders=(flat,)))
    radiance = PanoramicCamera().render(world.scene, Pose2D(0.0, 0.0, 0.0))
    sensor = SensorModel()
    return [sensor.expose(radiance, frame_rng(7, k), t_s=0.01 * k) for k in range(12)]


def _ahead_levels(fp: FrameProcessor, frames: list[np.ndarray], t0: float = 0.0
                  ) -> list[tuple[int, float]]:
    out = []
    for k, f in enumerate(frames):
        res = fp.process(t0 + 0.01 * k, f)
        e = next(e for e in res.estimates if e["receptive_field"] == "ahead")
        out.append((e["level"], e["time_to_impact_s"]))
    return out


def test_the_processor_confirms_after_its_own_rules_and_restarts_with_the_stream(
        uniform_wall) -> None:
    fp = FrameProcessor(processor_values({"level_confirm_s": 0.05, **STILL}))
    got = _ahead_levels(fp, uniform_wall)
    assert [lev for lev, _ in got] == [M] * 5 + [W] * 7
    assert all(math.isnan(t) for _, t in got)          # the seconds are left as measured
    assert fp.blank_frames == len(uniform_wall)
    assert fp.confirmation.held == 5
    # a time jump restarts the stream: the warning must be confirmed again
    again = _ahead_levels(fp, uniform_wall[:7], t0=10.0)
    assert [lev for lev, _ in again] == [M] * 5 + [W] * 2
    # off (the default keeps every raw level): the blank view warns from the first frame
    off = FrameProcessor(processor_values({"level_confirm_s": 0.0, **STILL}))
    assert [lev for lev, _ in _ahead_levels(off, uniform_wall[:3])] == [W] * 3


def test_a_live_change_takes_effect_on_the_next_frame(uniform_wall) -> None:
    fp = FrameProcessor(processor_values({"level_confirm_s": 0.0, **STILL}))
    assert _ahead_levels(fp, uniform_wall[:2])[-1][0] == W
    fp.apply({"level_confirm_s": 0.5})
    # the confirmation starts with the next frame: held
    res = fp.process(0.02, uniform_wall[2])
    assert next(e for e in res.estimates if e["receptive_field"] == "ahead")["level"] == M


def test_switching_it_off_and_on_again_forgets_old_warnings(uniform_wall) -> None:
    fp = FrameProcessor(processor_values({"level_confirm_s": 0.02, **STILL}))
    assert [lev for lev, _ in _ahead_levels(fp, uniform_wall[:4])] == [M, M, W, W]
    fp.apply({"level_confirm_s": 0.0})
    assert fp.process(0.04, uniform_wall[4]).estimates[-1]["level"] == W
    fp.apply({"level_confirm_s": 0.02})
    # the warning that has lasted since 0.00 s is not taken as confirmed: a new start
    levels = [next(e for e in fp.process(0.01 * k, uniform_wall[k]).estimates
                   if e["receptive_field"] == "ahead")["level"] for k in (5, 6, 7)]
    assert levels == [M, M, W]

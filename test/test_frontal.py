"""The frontal expansion readout (processing/frontal.py): a synthetic approach with a known
time, a still camera (with and without a brightness step), a uniform wall, and its wiring into
the frame processor (frontal_readout: expansion)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from ttimpact_ros.core.geometry import azimuth_of_column, elevation_of_row
from ttimpact_ros.core.receptive_field import AHEAD_LOOMING_SPEC, parse_receptive_fields
from ttimpact_ros.processing.estimation import (LEVEL_CLEAR, LEVEL_MONITOR, LEVEL_UNKNOWN,
                                                LEVEL_WARNING)
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.frontal import FrontalScale, FrontalSettings
from ttimpact_ros.processing.processor_schema import processor_values

FPS = 100.0
LEVELS = (1.0, 2.0, 5.0)
_TEX = gaussian_filter(np.random.default_rng(1).random((400, 400)), 3, mode="wrap")
_TEX = 0.2 + 0.6 * (_TEX - _TEX.min()) / (_TEX.max() - _TEX.min())
_AZ = np.radians(azimuth_of_column(np.arange(180.0)))
_EL = np.radians(elevation_of_row(np.arange(36.0)))


def plane_image(z_mm: float, *, gain: float = 1.0, uniform: bool = False,
                yaw_rad: float = 0.0) -> np.ndarray:
    """The working image of a textured fronto-parallel wall ``z_mm`` ahead (40 mm texels),
    the rest of the panorama a grey 0.5, seen by a camera turned left by ``yaw_rad``."""
    az = _AZ + yaw_rad
    x = np.tan(az)[None, :] * z_mm
    y = np.tan(_EL)[:, None] * z_mm / np.cos(az)[None, :]
    u, v = 200 + x / 40.0, 200 - y / 40.0
    img = map_coordinates(_TEX, [v * np.ones_like(u), u * np.ones_like(v)], order=1,
                          mode="wrap")
    if uniform:
        img[:] = 0.4
    img[:, np.abs(az) > 1.2] = 0.5
    return np.clip(gain * img, 0.0, 1.0).astype(np.float32)


def noisy(img: np.ndarray, rng: np.random.Generator, sd: float = 0.004) -> np.ndarray:
    return np.clip(img + rng.normal(0.0, sd, img.shape), 0.0, 1.0).astype(np.float32)


def readout() -> FrontalScale:
    return FrontalScale(parse_receptive_fields([AHEAD_LOOMING_SPEC]))


def estimates(frames, fs: FrontalScale | None = None):
    fs = fs or readout()
    out = []
    for k, img in enumerate(frames):
        fs.step(img, k / FPS)
        out.append(fs.estimate(0, k / FPS, warmup_s=0.0, max_tti_s=10.0, thresholds=LEVELS))
    return out


def test_a_synthetic_approach_reads_its_time_to_contact() -> None:
    rng = np.random.default_rng(2)
    v_mm_s, z0 = 250.0, 2000.0
    n = 300
    est = estimates(noisy(plane_image(z0 - v_mm_s * k / FPS), rng) for k in range(n))
    for k in (100, 200, 299):
        truth = (z0 - v_mm_s * k / FPS) / v_mm_s
        assert est[k].time_to_impact_s == pytest.approx(truth, rel=0.2), k
    # 2000 - 747.5 mm at 250 mm/s: 5.0 s, at the monitor level's edge; a WARNING 2 s out
    assert est[299].level != LEVEL_WARNING

def test_a_still_camera_reads_clear_also_through_a_brightness_step() -> None:
    rng = np.random.default_rng(3)
    img = plane_image(2000.0)
    frames = [noisy(img if k < 150 else plane_image(2000.0, gain=1.4), rng) for k in range(300)]
    est = estimates(frames)
    levels = np.array([e.level for e in est[50:]])
    assert np.mean(levels == LEVEL_CLEAR) >= 0.99
    assert all(math.isinf(e.time_to_impact_s) for e in est[50:])


def test_a_turning_still_camera_with_its_yaw_reads_clear() -> None:
    rng = np.random.default_rng(6)
    fs = readout()
    levels = []
    for k in range(200):
        yaw = math.radians(20.0) * k / FPS          # 20 deg/s: 0.1 px a frame
        fs.step(noisy(plane_image(2000.0, yaw_rad=yaw), rng), k / FPS, yaw)
        levels.append(fs.estimate(0, k / FPS, warmup_s=0.0, max_tti_s=10.0,
                                  thresholds=LEVELS).level)
    assert np.mean(np.array(levels[60:]) == LEVEL_CLEAR) >= 0.99


def test_a_uniform_wall_reads_unknown_with_zero_confidence() -> None:
    rng = np.random.default_rng(4)
    est = estimates(noisy(plane_image(1500.0 - 2.5 * k, uniform=True), rng) for k in range(200))
    assert all(e.level == LEVEL_UNKNOWN and e.confidence == 0.0 and
               math.isnan(e.time_to_impact_s) for e in est)


def test_no_image_yet_reads_unknown_and_reset_forgets() -> None:
    fs = readout()
    assert math.isnan(fs.fits[0].rate)
    estimates([plane_image(2000.0)] * 50, fs)
    assert fs.fits[0].rate == pytest.approx(0.0, abs=0.02)
    fs.reset()
    est = fs.estimate(0, 1.0, warmup_s=0.0, max_tti_s=10.0, thresholds=LEVELS)
    assert est.level == LEVEL_UNKNOWN and est.confidence == 0.0


@pytest.mark.parametrize("bad", [dict(baselines_s=()), dict(baselines_s=(0.4, 0.1)),
                                 dict(min_t=-1.0), dict(tau_s=math.nan)])
def test_bad_settings_are_refused(bad) -> None:
    with pytest.raises(ValueError):
        FrontalSettings(**bad)


def test_the_processor_publishes_the_expansion_for_the_looming_field() -> None:
    rng = np.random.default_rng(5)
    proc = FrameProcessor(processor_values({"frontal_readout": "expansion"}))
    assert proc.frontal is not None
    v_mm_s, z0 = 250.0, 2000.0
    for k in range(260):
        z = z0 if k < 60 else z0 - v_mm_s * (k - 60) / FPS
        res = proc.process(k / FPS, noisy(plane_image(z), rng))
    ahead = next(e for e in res.estimates if e["receptive_field"] == "ahead")
    truth = (z0 - v_mm_s * 2.0) / v_mm_s
    assert ahead["time_to_impact_s"] == pytest.approx(truth, rel=0.2)
    assert ahead["motion_energy"] == pytest.approx(1.0 / ahead["time_to_impact_s"])
    # the default keeps the energy readout for looming fields
    assert FrameProcessor(processor_values({})).frontal is None


def test_brightness_constancy_holds_for_the_input_and_not_the_photoreceptor() -> None:
    from ttimpact_ros.evaluate.frontal_drives import brightness_constancy
    bc = brightness_constancy()
    assert bc["input_log"]["still_step_0.1s"] < 1e-3
    assert bc["input_log"]["translation_after_speed_change"] < 1e-3
    # the adapted output keeps a tiny texture and a brightness step moves it by far more
    assert bc["photoreceptor"]["spatial_std"] < 0.01 * bc["input_log"]["spatial_std"]
    assert bc["photoreceptor"]["still_step_0.1s"] > 10.0


def test_a_drive_is_scored_on_its_truth_range_its_far_and_its_still_frames() -> None:
    import types
    from ttimpact_ros.evaluate.frontal_drives import score
    t = np.arange(0.0, 10.0, 0.5)                     # still until 2 s
    truth = np.where(t < 2.0, np.inf, 10.0 - t)       # 8 s at 2 s down to 0.5 s
    est = np.where(t < 2.0, np.inf, truth)
    est[(truth > 6.0) & np.isfinite(truth)] = 1.5     # four far frames (8-6.5 s): false alarms
    level = np.where(est <= 2.0, LEVEL_WARNING, LEVEL_CLEAR)
    sc = score(types.SimpleNamespace(t_s=t, truth_s=truth, tti_s=est, level=level))
    inside = (truth >= 0.5) & (truth <= 4.0) & (t >= 2.0)
    assert sc["frames_scored"] == int(inside.sum()) and sc["within_25pct"] == 1.0
    assert sc["false_alarms"] == 4 and sc["frames_far"] == int((truth > 4.0).sum())
    assert sc["still_frames"] == 2 and sc["still_clear"] == 1.0     # from 1 s on
    assert sc["still_no_warning"] == 1.0
    assert sc["warned_before_1s"] and sc["first_warning_truth_s"] == 8.0
    # a still frame at MONITOR is not CLEAR but no warning; one at WARNING is neither
    level[t == 1.0], level[t == 1.5] = LEVEL_MONITOR, LEVEL_WARNING
    sc = score(types.SimpleNamespace(t_s=t, truth_s=truth, tti_s=est, level=level))
    assert sc["still_clear"] == 0.0 and sc["still_no_warning"] == 0.5


def test_a_drive_is_scored_on_the_fields_a_controller_considers_each_on_its_own_truth(
        ) -> None:
    """``considered_*``: a drive is warned in time only by a field whose own truth is near
    (a warning of the room far along another ray does not count), and a field's warnings
    while its own truth is far are false alarms, the still frames included."""
    import types
    from ttimpact_ros.evaluate.frontal_drives import score, summarise
    t = np.arange(0.0, 10.0, 0.5)                     # still until 2 s
    heading = np.where(t < 2.0, np.inf, 10.0 - t)      # the wall ahead: 8 s down to 0.5 s
    side = np.where(t < 2.0, np.inf, 12.0)             # the room along the other ray
    truth = np.stack([heading, side], axis=1)
    level = np.full(truth.shape, LEVEL_CLEAR)
    level[t >= 9.0, 0] = LEVEL_WARNING                 # ahead warns at 1 s and 0.5 s: late
    level[(t >= 3.0) & (t < 4.0), 1] = LEVEL_WARNING   # the side warns of the far room
    level[0, 1] = LEVEL_WARNING                        # ... and once while still
    run = types.SimpleNamespace(t_s=t, truth_s=heading, tti_s=heading, level=level[:, 0],
                                considered=["ahead", "left"], considered_level=level,
                                considered_truth_s=truth)
    sc = score(run)
    far = int((truth > 4.0).sum())
    assert sc["considered_frames_far"] == far
    assert sc["considered_false_alarms"] == 3 and sc["considered_false_alarm_rate"] == 3 / far
    assert sc["considered_warned_before_1s"] and sc["considered_first_warning_truth_s"] == 1.0
    level[t >= 9.0, 0] = LEVEL_CLEAR                   # only the far room's warnings: not warned
    level[t == 8.5, 0] = LEVEL_WARNING                 # truth 1.5 s: warned in time
    sc2 = score(run)
    assert sc2["considered_warned_before_1s"] and sc2["considered_first_warning_truth_s"] == 1.5
    level[t == 8.5, 0] = LEVEL_CLEAR
    assert not score(run)["considered_warned_before_1s"]
    pooled = summarise([sc, sc2, score(run)], lambda r: "all")["all"]
    assert pooled["considered_warned_before_1s"] == 2
    assert pooled["considered_false_alarm_rate"] == 9 / (3 * far)
    # a drive without the rays' truths keeps the heading-only scores
    assert "considered_warned_before_1s" not in score(types.SimpleNamespace(
        t_s=t, truth_s=heading, tti_s=heading, level=level[:, 0]))


def test_the_expansion_readout_is_switched_live_and_named_in_the_calibration() -> None:
    proc = FrameProcessor(processor_values({}))
    assert "ahead" in proc.calibration.curves and not proc.calibration.expansion
    proc.apply({"frontal_readout": "expansion"})
    assert proc.frontal is not None
    choice = proc.calibration
    assert choice.expansion == ("ahead",) and "ahead" not in choice.curves
    assert "by the image's expansion (frontal_readout 'expansion', no curve): ahead" \
        in choice.describe()
    proc.apply({"frontal_readout": "energy"})
    assert proc.frontal is None and "ahead" in proc.calibration.curves


def test_a_near_obstacle_on_one_side_is_read_by_its_half() -> None:
    """A near surface left of the heading, a far one right: the halves report the near
    surface's time, the whole window alone a longer one."""
    rng = np.random.default_rng(7)
    left = (_AZ > 0)[None, :]
    v_mm_s, near0, far0 = 250.0, 1000.0, 6000.0

    def frame(k: int) -> np.ndarray:
        d = v_mm_s * k / FPS
        return noisy(np.where(left, plane_image(near0 - d), plane_image(far0 - d)), rng)

    out = {}
    for halves in (True, False):
        fs = FrontalScale(parse_receptive_fields([AHEAD_LOOMING_SPEC]),
                          FrontalSettings(halves=halves))
        for k in range(120):                        # a camera that knows it does not turn
            fs.step(frame(k), k / FPS, 0.0)
        out[halves] = fs.estimate(0, 2.0, warmup_s=0.0, max_tti_s=10.0,
                                  thresholds=LEVELS).time_to_impact_s
    truth = (near0 - v_mm_s * 119 / FPS) / v_mm_s
    # the columns next to the heading, in both halves, still mix in the far surface
    assert out[True] == pytest.approx(truth, rel=0.5)
    assert out[True] < 0.7 * out[False]

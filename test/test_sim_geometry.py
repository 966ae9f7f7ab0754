"""Geometry of the simulated rail experiment: where, how wide and how bright the target is."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.core import geometry
from ttimpact_ros.sim import (BACKGROUNDS, TABLE3, PanoramicCamera, Pose2D, RailRecording,
                              background_by_name, paper_scene)
from ttimpact_ros.sim.worlds import PAPER_GEOMETRY

RF_ROWS = slice(21, 29)          # 8 rows around the horizon (row 25.09)
LEFT = geometry.CARDINAL_COLUMNS["LEFT"]


def _rec(distance: float, printed_v: float, bg: str = "middle grey", **kw) -> RailRecording:
    entry = next(e for e in TABLE3 if e.distance_mm == distance
                 and e.printed_velocity_mm_s == printed_v)
    return RailRecording.from_entry(entry, background_by_name(bg), **kw)


def _half_level_edges(profile: np.ndarray, cols: np.ndarray, level: float) -> tuple[float, float]:
    """Sub-pixel positions where a dip/bump profile crosses ``level`` (outermost crossings)."""
    s = np.sign(profile - level)
    idx = np.nonzero(np.diff(s) != 0)[0]
    assert idx.size >= 2, "profile does not cross the level twice"

    def cross(i: int) -> float:
        a, b = profile[i], profile[i + 1]
        return cols[i] + (level - a) / (b - a) * (cols[i + 1] - cols[i])
    return cross(idx[0]), cross(idx[-1])


@pytest.mark.parametrize("distance,printed_v", [(200, 127.98), (600, 127.98), (1000, 106.65)])
def test_target_crosses_left_perpendicular_when_the_rail_says(distance, printed_v):
    # A uniform pipe against black fabric: the centroid of its contrast is the axis's image
    # (lights, hence shadows, are symmetric about it). Fit it over +-10 frames.
    rec = _rec(distance, printed_v, "black")
    scene = paper_scene(0.0, target="uniform", background="uniform")
    cam = PanoramicCamera()
    k0 = rec.crossing_frame
    ks = np.arange(math.floor(k0) - 10, math.floor(k0) + 12)
    cols = np.arange(70, 110)
    centroid = []
    for k in ks:
        prof = cam.render(scene, rec.rail.pose(rec.capture_time(k)))[RF_ROWS].mean(axis=0)
        w = np.clip(prof[cols] - np.median(prof[cols]), 0.0, None)
        centroid.append(float((w * cols).sum() / w.sum()))
    slope, at_k0 = np.polyfit(ks - k0, centroid, 1)
    # Image speed at the perpendicular: v / (L fs) rad per frame, towards lower columns.
    speed_px = math.degrees(rec.velocity_mm_s / (distance * rec.fps)) / 2.0
    assert slope == pytest.approx(-speed_px, rel=0.05)
    # At the predicted frame the axis is at LEFT (columns 89|90) to 0.05 px (0.1 deg), i.e.
    # the crossing happens within 0.05 px / speed frames of the prediction.
    assert at_k0 == pytest.approx(LEFT, abs=0.05)
    assert abs((at_k0 - LEFT) / slope) < max(0.5, 0.05 / speed_px)


@pytest.mark.parametrize("distance", [200, 400, 1000])
def test_angular_width_is_the_pipes(distance):
    rec = RailRecording(distance, 100.0, BACKGROUNDS[0])
    scene = paper_scene(0.0, target="uniform", background="uniform", shadows=False)
    pose = Pose2D(rec.target_x_mm, -float(distance))      # target's axis at the perpendicular
    r = PAPER_GEOMETRY["target_radius_mm"]
    # Fine camera (0.1 deg columns, sharp): the silhouette is the tangent rays, 2 asin(r/L).
    fine = PanoramicCamera(36, 3600, acceptance_fwhm_deg=0.1, oversample=(1, 2))
    c = np.arange(1650, 1950)                             # LEFT (1799.5) +- 15 deg
    prof = fine.render(scene, pose)[25, c]
    lo, hi = _half_level_edges(prof, c, 0.5 * (prof[150] + prof[0]))
    width = (hi - lo) * 0.1
    assert width == pytest.approx(2 * math.degrees(math.asin(r / distance)), abs=0.1)
    # Working image (2 deg columns, 2 deg acceptance): the half-level width matches the
    # silhouette to 0.3 px, and the 2 atan(45 / L) (a flat 90 mm target; the pipe's
    # tangent rays are 0.6 deg wider at 200 mm) to 0.6 px. The edges are interpolated
    # between 2 deg samples, so the blurred width reads a few tenths of a degree wide.
    img = PanoramicCamera().render(scene, pose)
    prof = img[RF_ROWS].mean(axis=0)
    lo, hi = _half_level_edges(prof[70:110], np.arange(70, 110),
                               0.5 * (prof[89:91].mean() + prof[70]))
    if distance <= 400:       # at 1000 mm the pipe (2.6 deg) is barely wider than the blur
        w = (hi - lo) * 2.0
        assert w == pytest.approx(2 * math.degrees(math.asin(r / distance)), abs=0.6)
        assert w == pytest.approx(2 * math.degrees(math.atan(r / distance)), abs=1.2)
    assert 0.5 * (lo + hi) == pytest.approx(LEFT, abs=0.05)


def test_target_brighter_or_darker_than_the_background_as_table2_says():
    cam = PanoramicCamera()
    rf = []
    bg = []
    for b in BACKGROUNDS:
        rec = _rec(400, 127.98, b.name)
        scene = rec.scene()
        on = cam.render(scene, rec.rail.pose(rec.crossing_time_s))
        off = cam.render(scene, rec.rail.pose(rec.capture_time(250)))
        rf.append(on[RF_ROWS, 89:91].mean())
        bg.append(off[RF_ROWS, 89:91].mean())
    rf, bg = np.array(rf), np.array(bg)
    # Background brightness follows Table 2's order strictly.
    assert np.all(np.diff(bg) > 0)
    # Black: the target is brighter; white: darker.
    assert rf[0] > 2.0 * bg[0]
    assert rf[-1] < 0.6 * bg[-1]
    # A brighter background reflects a little more light onto the target (Fig. 11a).
    assert rf[-1] > rf[0]


def test_overhead_light_casts_soft_shadows_on_both_sides():
    scene = paper_scene(1.0)
    xt = PAPER_GEOMETRY["target_x_mm"]
    y = PAPER_GEOMETRY["background_gap_mm"] - 0.01
    dxs = np.array([-700.0, -80.0, 80.0, 700.0, -50.0, 50.0])
    pts = np.stack([xt + dxs, np.full(6, y), np.full(6, 350.0)], axis=1)
    e = scene.irradiance_at(pts, np.tile([0.0, -1.0, 0.0], (6, 1)))
    far = e[[0, 3]].mean()
    assert e[1] < 0.9 * far and e[2] < 0.9 * far            # shadow on both sides
    assert e[4] < e[1] and e[5] < e[2]                       # darker nearer the pipe (soft)
    assert abs(e[1] - e[2]) < 0.1 * far                      # symmetric fixtures
    # In the image: the fabric just beside the pipe is darker than far from it.
    cam = PanoramicCamera()
    img = cam.render(scene, Pose2D(xt, -200.0))
    row = img[RF_ROWS].mean(axis=0)
    half = math.degrees(math.asin(45.0 / 200.0))
    near_cols = [round(LEFT - (half + 4) / 2), round(LEFT + (half + 4) / 2)]
    far_cols = [round(LEFT - 35), round(LEFT + 35)]
    assert row[near_cols].mean() < 0.9 * row[far_cols].mean()


def test_camera_height_and_vertical_extent():
    # The pipe is 1200 mm tall and the camera 350 mm up: at 200 mm the top row (+38 deg)
    # still sees the pipe (z = 350 + 155 tan 38 = 471 mm), and the floor never shows below
    # it on the left (the fabric reaches the floor).
    scene = paper_scene(0.0, target="uniform", background="uniform")
    img = PanoramicCamera().render(scene, Pose2D(PAPER_GEOMETRY["target_x_mm"], -200.0))
    col = img[:, 89:91].mean(axis=1)
    assert np.ptp(col) < 0.25 * col.mean()      # uniform pipe from top to bottom
    # Looking FRONT the bottom rows see the floor, the top rows the far wall.
    assert np.isfinite(img).all() and img.min() > 0

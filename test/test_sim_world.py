"""Scenes, textures, motion, the closed-loop camera and the raw annular renderer."""
from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest

from ttimpact_ros.sim import (PanoramicCamera, Pose2D, RailProfile, SimCamera, StadiumLoop,
                              WaypointTrajectory, paper_scene, posts_trajectory, posts_world)
from ttimpact_ros.sim.worlds import POSTS_LOOP, _distance_to_loop
from ttimpact_ros.sim.textures import (BARK_PRINT_MM, PHOTOS, bark_skin, fabric_albedo, photo)


def test_rail_profile():
    r = RailProfile(100.0, travel_mm=2600.0, still_s=1.0, y_mm=-300.0)
    assert r.duration_s == pytest.approx(28.0)
    assert r.pose(0.5) == Pose2D(0.0, -300.0, 0.0)
    assert r.pose(1.0 + 13.0).x_mm == pytest.approx(1300.0)
    assert r.pose(100.0).x_mm == pytest.approx(2600.0)
    assert r.speed_mm_s(0.5) == 0.0 and r.speed_mm_s(5.0) == 100.0
    assert r.time_at_x(1300.0) == pytest.approx(14.0)
    with pytest.raises(ValueError):
        RailProfile(0.0)


def test_stadium_loop_is_continuous_at_constant_speed():
    loop = StadiumLoop(straight_mm=3000.0, radius_mm=1000.0, velocity_mm_s=250.0)
    t = np.arange(0.0, 2 * loop.period_s, 0.01)
    p = [loop.pose(x) for x in t]
    xy = np.array([[q.x_mm, q.y_mm] for q in p])
    step = np.hypot(*np.diff(xy, axis=0).T)
    assert step == pytest.approx(2.5, abs=0.01)                 # 250 mm/s * 10 ms
    head = np.unwrap([q.heading_rad for q in p])
    assert np.all(np.diff(head) >= -1e-9)                       # always turning left or straight
    # The heading is the direction of travel.
    d = np.diff(xy, axis=0)
    travel = np.arctan2(d[:, 1], d[:, 0])
    assert np.abs(np.exp(1j * travel) - np.exp(1j * head[:-1])).max() < 0.01
    assert loop.duration_s == math.inf


def test_waypoint_trajectory():
    tr = WaypointTrajectory([0.0, 1.0, 2.0], [0.0, 100.0, 100.0], [0.0, 0.0, 100.0],
                            [0.0, 0.0, math.pi / 2])
    assert tr.pose(0.5) == Pose2D(50.0, 0.0, 0.0)
    assert tr.pose(1.5).heading_rad == pytest.approx(math.pi / 4)
    assert tr.speed_mm_s(0.5) == pytest.approx(100.0)
    assert tr.pose(9.0) == tr.pose(2.0)
    per = WaypointTrajectory([0.0, 1.0, 2.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0],
                             [0.0, 0.0, 0.0], periodic=True)
    assert per.pose(2.5) == per.pose(0.5) and per.duration_s == math.inf
    with pytest.raises(ValueError):
        WaypointTrajectory([0.0, 0.0], [0, 1], [0, 1], [0, 0])


def test_textures_from_bundled_photographs():
    import skimage

    data_dir = Path(skimage.__file__).parent / "data"
    for name in PHOTOS:                                  # shipped in the wheel, no download
        assert (data_dir / f"{name}.png").is_file()
        img = photo(name)
        assert img.ndim == 2 and img.dtype == np.float32 and 0.0 <= img.min() < img.max() <= 1.0
    skin = bark_skin()
    circ = 90.0 * math.pi
    assert skin.size_mm[0] == pytest.approx(circ, abs=1e-9)
    assert skin.size_mm[1] == pytest.approx(1200.0, abs=skin.texel_mm)
    # Mirrored at the print's 400 mm height: the rows either side of the seam match.
    seam = round(BARK_PRINT_MM[1] / skin.texel_v_mm)
    np.testing.assert_array_equal(skin.data[seam - 5:seam], skin.data[seam:seam + 5][::-1])
    assert skin.data.std() > 0.05                        # real texture
    fab = fabric_albedo(0.5, np.random.default_rng(1))
    assert fab.mean() == pytest.approx(0.5, rel=0.01)
    assert 0.005 < fab.data.std() / fab.mean() < 0.04     # nearly uniform, faint ripples
    np.testing.assert_array_equal(fab.data, fabric_albedo(0.5, np.random.default_rng(1)).data)


def test_batch_render_equals_single_and_is_finite():
    scene = paper_scene(0.476)
    cam = PanoramicCamera()
    poses = [Pose2D(1000.0 + 37.0 * i, -300.0, 0.0) for i in range(5)]
    batch = cam.render_batch(scene, poses)
    for p, img in zip(poses, batch):
        np.testing.assert_allclose(cam.render(scene, p), img, rtol=1e-6, atol=1e-7)
    assert batch.shape == (5, 36, 180) and np.isfinite(batch).all() and batch.min() > 0


def test_rotation_rolls_the_panorama():
    # Turning the camera left by one column (2 deg) moves the image one column towards
    # FRONT (higher column numbers), REP-103.
    scene = paper_scene(0.476)
    cam = PanoramicCamera()
    a = cam.render(scene, Pose2D(1200.0, -400.0, 0.0))
    b = cam.render(scene, Pose2D(1200.0, -400.0, math.radians(2.0)))
    np.testing.assert_allclose(np.roll(a, 1, axis=1), b, rtol=1e-3, atol=1e-4)


def test_posts_world_and_closed_loop_camera():
    world = posts_world(0)
    loop = posts_trajectory()
    assert loop.velocity_mm_s == POSTS_LOOP.velocity_mm_s
    assert len(world.cylinders) == 14
    for post in world.cylinders:
        gap = _distance_to_loop(post.x_mm, post.y_mm, loop) - post.radius_mm
        assert 300.0 <= gap <= 2000.0
        assert 350.0 < post.height_mm
    cam = SimCamera(world, seed=3)
    frames = [cam.capture(loop.pose(k / 100.027), k / 100.027, k) for k in range(3)]
    for f in frames:
        assert f.dtype == np.uint16 and f.shape == (36, 180) and 0 < f.max() <= 4095
        assert f.std() > 20                          # textured, not blank
    np.testing.assert_array_equal(frames[1], cam.capture(loop.pose(1 / 100.027),
                                                         1 / 100.027, 1))
    # Ground truth range at the horizon: a post straight ahead of a ray, or a wall.
    p = loop.pose(0.0)
    post = min(world.cylinders, key=lambda c: math.hypot(c.x_mm - p.x_mm, c.y_mm - p.y_mm))
    az = math.degrees(math.atan2(post.y_mm - p.y_mm, post.x_mm - p.x_mm))
    expect = math.hypot(post.x_mm - p.x_mm, post.y_mm - p.y_mm) - post.radius_mm
    assert world.range_at(p.x_mm, p.y_mm, az, 350.0) == pytest.approx(expect, abs=1.0)
    # Ground truth TTI at the LEFT perpendicular (eq. 15).
    from ttimpact_ros.sim import perpendicular_tti

    t = 2.0
    q = loop.pose(t)
    rng_left = world.range_at(q.x_mm, q.y_mm, math.degrees(q.heading_rad) + 90.0, 350.0)
    assert perpendicular_tti(world, loop, t) == pytest.approx(rng_left / loop.velocity_mm_s)
    assert posts_world(0) is world                   # cached
    assert posts_world(1).cylinders[0].x_mm != world.cylinders[0].x_mm


def test_whole_panorama_has_texture():
    img = PanoramicCamera().render(paper_scene(0.262), Pose2D(300.0, -600.0))
    # Every quarter of the panorama has structure (walls, floor, fabric, target).
    for q in range(4):
        assert img[:, 45 * q:45 * (q + 1)].std() > 0.01


def test_annular_raw_render_unwraps_to_the_panorama():
    unwrap = importlib.import_module("ttimpact_ros.optics.unwrap")
    from ttimpact_ros.sim import AnnularCamera

    scene = paper_scene(0.476)
    pose = Pose2D(1500.0, -200.0)
    cam = AnnularCamera()
    raw = cam.render(scene, pose)
    assert raw.shape == (1216, 1936) and raw.dtype == np.float32
    az, _ = cam.lens.pixel_directions()
    assert np.all(raw[~np.isfinite(az)] == 0.0) and raw[np.isfinite(az)].min() > 0
    pano = PanoramicCamera(acceptance_fwhm_deg=cam.lens.acceptance_fwhm_deg).render(scene, pose)
    got = unwrap.FrontEnd(cam.lens)(raw)
    assert got.shape == pano.shape
    assert np.corrcoef(got.ravel(), pano.ravel())[0, 1] > 0.98
    assert np.abs(got - pano).mean() < 0.03 * pano.mean()
    # The target sits at the LEFT perpendicular in both.
    assert np.argmin(got[25, 80:100]) == pytest.approx(np.argmin(pano[25, 80:100]), abs=1)


def test_bench_smoke():
    from ttimpact_ros.sim.render_bench import render_fps

    out = render_fps(seconds=0.01, repeats=1, batch=2)
    assert out["render_fps"] > 0 and out["render_batch_fps"] > 0
    assert out["shape"] == [36, 180]

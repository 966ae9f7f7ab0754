"""Unwrapping, acceptance blur and reduction to the 36 x 180 working image."""
from __future__ import annotations

import numpy as np
import pytest

from ttimpact_ros.core import geometry
from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.optics.unwrap import (FrontEnd, PanoramaResampler, Unwrapper, UnwrapPlan,
                                        default_plan, gaussian_cell_weights)

LENSES = {
    "default": LensCalibration(),
    "mirrored": LensCalibration(mirror=True, heading_angle_deg=-30.0),
    "outer_bottom": LensCalibration(outer_is_top=False, centre_x=900.0, centre_y=600.0,
                                    outer_radius_px=560.0, inner_radius_px=150.0),
    "wide_poly": LensCalibration(elevation_max_deg=45.0, elevation_min_deg=-20.0,
                                 radial_mapping="polynomial", radial_coeffs=(0.7, 0.3)),
}


def scene(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    """A smooth test scene (intensity in [0.1, 0.9]) of azimuth and elevation (deg)."""
    a, e = np.radians(az), np.radians(el)
    return 0.5 + 0.2 * np.cos(3 * a + 0.4) * np.cos(2 * e) + 0.15 * np.sin(a) + 0.05 * e


_DIRECTIONS: dict[LensCalibration, tuple[np.ndarray, np.ndarray]] = {}


def render_annular(lens: LensCalibration, f, dtype=np.uint16, full_scale=4095.0):
    """Raw annular frame of scene ``f(az, el)`` sampled at each raw pixel's direction."""
    if lens not in _DIRECTIONS:
        _DIRECTIONS.clear()                 # one lens at a time: 2 x 19 MB
        _DIRECTIONS[lens] = lens.pixel_directions()
    az, el = _DIRECTIONS[lens]
    img = np.where(np.isfinite(el), f(np.nan_to_num(az), np.nan_to_num(el)), 0.0)
    if np.dtype(dtype).kind == "f":
        return img.astype(dtype)
    return np.round(img * full_scale).astype(dtype)


def working_grid() -> tuple[np.ndarray, np.ndarray]:
    el = geometry.elevation_of_row(np.arange(geometry.N_ROWS))[:, None]
    az = geometry.azimuth_of_column(np.arange(geometry.N_COLS))[None, :]
    return np.broadcast_arrays(az, el)


@pytest.fixture(scope="module", params=sorted(LENSES))
def lens_unwrapper(request):
    lens = LENSES[request.param]
    return lens, Unwrapper(lens)


def test_smooth_scene_unwraps_to_its_panorama(lens_unwrapper):
    lens, unwrapper = lens_unwrapper
    raw = render_annular(lens, scene)
    out = unwrapper(raw, scale=1 / 4095)
    assert out.shape == (36, 180) and out.dtype == np.float32
    az, el = working_grid()
    expected = scene(az, el)
    # The scene is smooth on the acceptance-angle scale, so the blurred samples equal the
    # scene at the pixel centres to within the blur's (small) curvature term and 12-bit
    # quantisation -- except in the edge rows, where the Gaussian is truncated at the field
    # of view and its centroid moves inwards (by ~0.7 deg when the lens sees no further).
    err = np.abs(out - expected)
    assert err[1:-1].max() < 2e-3, err[1:-1].max()
    assert err.max() < 1e-2, err.max()


def test_blurred_reference_from_a_fine_panorama(lens_unwrapper):
    """A textured scene: the unwrap equals the same Gaussian applied to a fine panorama."""
    lens, unwrapper = lens_unwrapper
    rng = np.random.default_rng(3)
    comps = [(rng.integers(1, 60), rng.uniform(0.02, 0.4), rng.uniform(0, 6.28))
             for _ in range(12)]

    def textured(az, el):
        v = 0.5 + 0.0 * az
        for k, fe, ph in comps:   # integer cycles per 360 deg, < 0.4 cycles/deg in elevation
            v = v + 0.03 * np.cos(np.radians(az) * k + 2 * np.pi * fe * el + ph)
        return v

    raw = render_annular(lens, textured, dtype=np.float32)
    h, w = 36 * 12 + 1, 180 * 12
    el = geometry.elevation_of_row(np.arange(h), h)[:, None]
    az = geometry.azimuth_of_column(np.arange(w), w)[None, :]
    reference = PanoramaResampler((h, w), fwhm_deg=lens.acceptance_fwhm_deg)(textured(az, el))
    out = unwrapper(raw)
    # Edge rows (within the Gaussian's 4-sigma reach) excluded: a lens that sees beyond
    # +38/-15 deg feeds them from there, the reference panorama cannot.
    err = np.abs(out - reference)[2:-2]
    assert np.sqrt(np.mean(err ** 2)) < 2e-3 and err.max() < 1e-2, (err.mean(), err.max())


@pytest.mark.parametrize("azimuth,columns", [
    (90.0, (89, 90)),      # LEFT falls between columns 89|90
    (0.0, (134, 135)),     # FRONT
    (180.0, (44, 45)),     # REAR
    (-90.0, (179, 0)),     # RIGHT, across the wrap seam
    (1.0, (134,)),         # the centre of column 134
    (45.0, (112,)),        # column 112 is centred on +45 deg (front-left)
])
def test_known_azimuth_lands_in_its_column(lens_unwrapper, azimuth, columns):
    lens, unwrapper = lens_unwrapper

    def stripe(az, el):
        """A 2 deg wide bright band centred on ``azimuth``."""
        return np.where(np.abs(np.mod(az - azimuth + 180, 360) - 180) <= 1.0, 1.0, 0.0)

    raw = render_annular(lens, stripe)
    out = unwrapper(raw, scale=1 / 4095)
    profile = out[10:30].mean(axis=0)
    top = np.sort(np.argsort(profile)[-len(columns):])
    assert sorted(columns) == list(top)
    if len(columns) == 2:      # symmetric about the boundary between the two columns
        assert profile[columns[0]] == pytest.approx(profile[columns[1]], rel=0.02)


@pytest.mark.parametrize("dtype,full", [(np.uint8, 255), (np.uint16, 4095), (np.float32, 1.0)])
def test_constant_image_gives_the_constant(dtype, full):
    lens = LENSES["default"]
    raw = np.full(lens.shape, 0.6 * full, dtype=dtype)
    out = Unwrapper(lens)(raw, scale=1 / full)
    np.testing.assert_allclose(out, 0.6 * (np.round(0.6 * full) / (0.6 * full))
                               if dtype != np.float32 else 0.6, rtol=1e-5)


def test_out_buffer_and_shape_errors():
    lens = LENSES["default"]
    u = Unwrapper(lens)
    buf = np.empty((36, 180), np.float32)
    res = u(np.zeros(lens.shape, np.uint16), out=buf)
    assert res is buf
    with pytest.raises(ValueError, match="shape"):
        u(np.zeros((100, 100), np.uint16))
    with pytest.raises(ValueError, match="out"):
        u(np.zeros(lens.shape, np.uint16), out=np.empty((36, 180), np.float64))
    with pytest.raises(ValueError, match="field of view"):
        Unwrapper(LensCalibration(elevation_max_deg=30.0))


def test_default_plan_does_not_oversample_and_prereduces_outer_band():
    plan = default_plan(LENSES["default"])
    # inner circle: 2*pi*200 px over 360 deg = 3.5 px/deg -> 6 cells per 2 deg column
    assert plan.cols_per_px == 6 and plan.rows_per_px == 8
    assert [p for p, _ in plan.bands] == [1, 2]
    # explicit plans work too
    lens = LENSES["default"]
    raw = render_annular(lens, scene)
    a = Unwrapper(lens, plan=UnwrapPlan(4, 4))(raw, scale=1 / 4095)
    b = Unwrapper(lens)(raw, scale=1 / 4095)
    assert np.abs(a - b).max() < 5e-3


def test_gaussian_weights_normalised_and_wrapped():
    w = gaussian_cell_weights(np.array([-179.0, 0.0]), np.arange(-180, 180, 1.0),
                              np.arange(-179, 181, 1.0), 0.85, wrap=360.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert w[0, -1] > 0.05 and w[0, 0] > 0.2      # wraps across +-180


def test_front_end_dispatch():
    fe = FrontEnd(LENSES["default"])
    work = np.random.default_rng(0).random((36, 180)).astype(np.float32)
    np.testing.assert_array_equal(fe(work), work)                   # unchanged
    np.testing.assert_allclose(fe(np.full((36, 180), 255, np.uint8), scale=1 / 255), 1.0)
    pano = np.full((100, 720), 1000, np.uint16)                     # any other size
    np.testing.assert_allclose(fe(pano, scale=1e-3), 1.0, rtol=1e-6)
    # a stripe at LEFT in a 720-column panorama lands between columns 89|90
    pano = np.zeros((100, 720), np.float32)
    c = geometry.column_of_azimuth(90.0, 720)
    pano[:, int(np.floor(c)) - 3:int(np.ceil(c)) + 4] = 1.0
    prof = fe(pano).mean(axis=0)
    assert set(np.argsort(prof)[-2:]) == {89, 90}
    assert fe(np.zeros(LENSES["default"].shape, np.uint16)).shape == (36, 180)
    with pytest.raises(ValueError, match="2-D"):
        fe(np.zeros((36, 180, 3)))
    with pytest.raises(ValueError, match="input_kind"):
        FrontEnd(input_kind="fisheye")


# ----------------------------------------------------------------------------- simulator
@pytest.fixture(scope="module")
def sim():
    from ttimpact_ros.sim import camera, motion
    from ttimpact_ros.sim import worlds as scenes

    lens = LensCalibration.default()
    return camera, scenes, motion, lens, camera.AnnularCamera(lens)


def test_simulator_annular_render_unwraps_to_its_panorama(sim):
    """The simulator's raw annular frame, unwrapped, is its own panoramic render."""
    camera, scenes, motion, lens, annular = sim
    scene = scenes.paper_scene(0.5)                       # textured bark and fabric
    pose = motion.Pose2D(1000.0, -400.0, 0.0)
    out = Unwrapper(lens)(annular.render(scene, pose))
    # oversample (4, 6): the panoramic camera's own quadrature error is then well below the
    # tolerance (at its default (2, 3) it is ~1 % of the range by itself).
    cam = camera.PanoramicCamera(oversample=(4, 6), acceptance_fwhm_deg=lens.acceptance_fwhm_deg)
    pano = cam.render(scene, pose)
    err = out - pano
    rng = float(pano.max() - pano.min())
    # On failure, say whether the two renders are offset in azimuth (the usual cause).
    prof_o, prof_p = out.mean(axis=0) - out.mean(), pano.mean(axis=0) - pano.mean()
    shifts = np.arange(-2.0, 2.01, 0.05)
    fo, fp = np.fft.rfft(prof_o), np.fft.rfft(prof_p)
    k = np.arange(fo.size)
    corr = [float(np.real(np.sum(fo * np.conj(fp) * np.exp(2j * np.pi * k * s / 180))))
            for s in shifts]
    why = (f"unwrap vs panoramic render: best alignment with the panorama shifted by "
           f"{-shifts[int(np.argmax(corr))]:+.2f} columns")
    # rms: the two agree to a few % of the scene's contrast. Single pixels differ more where
    # the two renderers pick texture mip levels differently (the floor near the -15 deg
    # edge): bound the 99th percentile tightly, the maximum loosely.
    assert np.sqrt(np.mean(err ** 2)) < 0.05 * float(pano.std()), why
    assert np.percentile(np.abs(err), 99) < 0.05 * rng, why
    assert np.abs(err).max() < 0.15 * rng, why


def test_simulator_target_at_left_lands_between_columns_89_and_90(sim):
    camera, scenes, motion, lens, annular = sim
    scene = scenes.paper_scene(0.0, target="uniform", background="uniform", shadows=False)
    x = scenes.PAPER_GEOMETRY["target_x_mm"]
    raw = annular.render(scene, motion.Pose2D(x, -400.0, 0.0))     # target due LEFT
    prof = Unwrapper(lens)(raw)[20:30].mean(axis=0)
    prof = prof - np.median(prof)
    cols = np.arange(180)
    near = np.abs(cols - 89.5) < 20
    centroid = float((cols[near] * prof[near]).sum() / prof[near].sum())
    assert centroid == pytest.approx(geometry.CARDINAL_COLUMNS["LEFT"], abs=0.1)

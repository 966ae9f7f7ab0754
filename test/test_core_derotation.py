"""Yaw stabilisation (:mod:`ttimpact_ros.core.derotation`, ``Pipeline.step(yaw_rad=...)``):
the camera's own rotation removed from the flow before the EMD sees it.

The rotating views here are sampled from an analytic panorama (a sum of azimuthal sinusoids
with random phases, band-limited below the 2 deg sampling's Nyquist), at the azimuths the
camera's columns look along for each yaw -- independent of the shift under test.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.core.derotation import (YawSteps, shift_columns, shift_columns_linear,
                                          yaw_columns)
from ttimpact_ros.core.geometry import N_COLS, N_ROWS, azimuth_of_column, column_of_azimuth
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import ring_receptive_fields


def _panorama_fn(seed: int = 0, n_waves: int = 24):
    """A band-limited world panorama: (world azimuth deg, row) -> intensity."""
    rng = np.random.default_rng(seed)
    k = rng.integers(1, 40, n_waves)                 # cycles per turn (Nyquist: 90)
    amp = rng.uniform(0.05, 0.15, n_waves)
    ph = rng.uniform(0, 2 * np.pi, n_waves)
    row_gain = 1.0 + 0.3 * np.sin(np.arange(N_ROWS) / 5.0)[:, None]

    def view(azimuth_deg: np.ndarray) -> np.ndarray:
        a = np.radians(azimuth_deg)[None, :, None]
        s = (amp * np.cos(k * a + ph)).sum(axis=-1) / amp.sum()      # in [-1, 1]
        return (0.5 + 0.3 * row_gain * s).astype(np.float32)
    return view


def _view(world, yaw_rad: float, offset_deg: float = 0.0) -> np.ndarray:
    """The camera's 36 x 180 image at yaw ``yaw_rad``: its column c looks along world azimuth
    ``azimuth_of_column(c) + yaw`` (REP-103)."""
    az = azimuth_of_column(np.arange(N_COLS)) + math.degrees(yaw_rad) + offset_deg
    return world(az)


def test_whole_column_shifts_are_rolls_and_fractional_ones_exact_for_band_limited_images():
    rng = np.random.default_rng(1)
    x = rng.random((N_ROWS, N_COLS)).astype(np.float32)
    np.testing.assert_array_equal(shift_columns(x, 3.0), np.roll(x, -3, axis=-1))
    np.testing.assert_array_equal(shift_columns(x, -181.0), np.roll(x, 181, axis=-1))
    world = _panorama_fn()
    base = _view(world, 0.0)
    for cols in (0.25, -0.5, 1.37, -7.9):
        # out[c] = x[c + cols]: the view of azimuth_of_column(c + cols)
        want = world(azimuth_of_column(np.arange(N_COLS) + cols))
        np.testing.assert_allclose(shift_columns(base, cols), want, atol=2e-5)
    # a round trip of a band-limited image returns it
    np.testing.assert_allclose(shift_columns(shift_columns(base, 0.3), -0.3), base, atol=2e-5)


def test_the_linear_shift_interpolates_two_columns_and_never_rings():
    rng = np.random.default_rng(3)
    x = rng.random((2, 4, 12)).astype(np.float32)
    # whole columns: the same roll as the Fourier shift
    np.testing.assert_array_equal(shift_columns_linear(x, 3.0), shift_columns(x, 3.0))
    np.testing.assert_array_equal(shift_columns_linear(x, -2.0), np.roll(x, 2, axis=-1))
    # out[c] = x[c + cols]: between the two nearest columns, circular
    got = shift_columns_linear(x, 1.25)
    want = 0.75 * np.roll(x, -1, axis=-1) + 0.25 * np.roll(x, -2, axis=-1)
    np.testing.assert_allclose(got, want, rtol=1e-6)
    np.testing.assert_allclose(shift_columns_linear(x, -0.5),
                               0.5 * (x + np.roll(x, 1, axis=-1)), rtol=1e-6)
    # a sparse non-negative map (spikes among zeros) stays non-negative; Fourier rings
    sparse = np.zeros((1, 36), np.float32)
    sparse[0, ::6] = 1.0
    sparse[0, 1] = 5.0
    assert shift_columns_linear(sparse, 0.5).min() >= 0.0
    assert shift_columns(sparse, 0.5).min() < -0.1
    assert shift_columns_linear(x, 0.3).dtype == np.float32


def test_the_sign_of_a_yaw_follows_rep103():
    # a left turn (counter-clockwise, yaw > 0) moves what the camera sees to smaller
    # azimuths, i.e. to larger columns; the stabilising shift says how far
    psi = math.radians(10.0)
    feature_world_az = 40.0
    before = column_of_azimuth(feature_world_az)
    after = column_of_azimuth(feature_world_az - math.degrees(psi))
    assert after - before == pytest.approx(yaw_columns(psi, N_COLS)) == pytest.approx(5.0)
    assert yaw_columns(-psi, N_COLS) == pytest.approx(-5.0)
    # wrapped to half a turn either way
    assert yaw_columns(math.radians(350.0), N_COLS) == pytest.approx(-5.0)
    assert yaw_columns(math.pi, N_COLS) == pytest.approx(-90.0)


def _ring_energies(views, yaws, *, compensate: bool) -> dict[str, np.ndarray]:
    pipe = Pipeline(5, receptive_fields=ring_receptive_fields())
    out = []
    for v, y in zip(views, yaws):
        res = pipe.step(v, 0.01, yaw_rad=y if compensate else None)
        out.append(res.receptive_fields)
    return {k: np.array([o[k] for o in out]) for k in out[0]}


def test_a_turn_on_the_spot_reads_as_motion_without_compensation_and_as_none_with_it():
    world = _panorama_fn(2)
    yaws = [0.0] * 200 + [(k * 0.01) * 1.0 for k in range(200)]    # 2 s still, 2 s at 1 rad/s
    views = [_view(world, y) for y in yaws]
    raw = _ring_energies(views, yaws, compensate=False)
    comp = _ring_energies(views, yaws, compensate=True)
    turning = slice(250, 400)
    raw_peak = max(float(np.abs(v[turning]).mean()) for v in raw.values())
    comp_peak = max(float(np.abs(v[turning]).mean()) for v in comp.values())
    assert raw_peak > 0.02                          # the turn is a strong signal uncompensated
    assert comp_peak < 0.02 * raw_peak, (raw_peak, comp_peak)
    # standing still the two agree (the shift is zero)
    for k in raw:
        np.testing.assert_array_equal(raw[k][:200], comp[k][:200])


#: the stages without geometry: optical scaling and the opponent sign belong to directions
#: relative to the heading, so only without them is the world-fixed map heading-free
GEOMETRY_FREE = {"optical_scaling_enabled": False, "mli_output": "magnitude"}


def _world_lptc(views, yaws, *, compensate: bool) -> np.ndarray:
    """The LPTC maps at world-fixed azimuths (uncompensated: the camera's map moved there),
    of the pipeline without its heading-relative geometry (:data:`GEOMETRY_FREE`)."""
    pipe = Pipeline(5, GEOMETRY_FREE)
    maps = []
    for v, y in zip(views, yaws):
        res = pipe.step(v, 0.01, yaw_rad=y if compensate else None, stages=True)
        m = res.stages["lptc"]                       # recorded at world-fixed azimuths
        maps.append(m if compensate else shift_columns(m, yaw_columns(y, N_COLS)))
    return np.array(maps)


def test_a_compensated_turning_camera_computes_what_a_steady_one_computes():
    """Image motion in the world (the panorama drifting at 30 deg/s) seen by a camera that
    turns back and forth at up to 1.7 rad/s: compensated, the LPTC map at world-fixed
    azimuths is the steady camera's."""
    world = _panorama_fn(3)
    n = 300
    yaws = [0.4 * math.sin(2 * math.pi * k / 150) for k in range(n)]
    drift = [0.3 * k for k in range(n)]
    steady = _world_lptc([_view(world, 0.0, d) for d in drift], [0.0] * n, compensate=True)
    turning = [_view(world, y, d) for y, d in zip(yaws, drift)]
    comp = _world_lptc(turning, yaws, compensate=True)
    raw = _world_lptc(turning, yaws, compensate=False)
    err_comp = float(np.abs(comp[100:] - steady[100:]).mean())
    err_raw = float(np.abs(raw[100:] - steady[100:]).mean())
    scale = float(np.abs(steady[100:]).mean())
    assert scale > 0                                 # the drift is seen
    assert err_comp < 0.02 * scale and err_comp < 0.02 * err_raw, (err_comp, err_raw, scale)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_geometry_follows_the_heading_a_constant_yaw_changes_nothing(backend):
    """A camera that turned by a whole number of columns before the stream (a constant yaw,
    no rotation during it) reads with compensation exactly what it reads without: the stages
    run on images rolled to world-fixed azimuths, and the MLI's optical scaling and opponent
    sign, which belong to directions relative to the heading, roll with them. (Before this
    was fixed, a robot that had turned 45-90 deg read an approach on its right as receding:
    negative energy, +inf, while its flow direction agreed with forward translation.)"""
    if backend == "numba":
        pytest.importorskip("numba")
    world = _panorama_fn(6)
    views = [_view(world, 0.0, 0.3 * k) for k in range(150)]     # image motion, 15 deg/s
    for cols in (45, -20, 7):                                    # 90, -40, 14 deg
        yaw = math.radians(cols * 2.0)
        a = Pipeline(5, receptive_fields=ring_receptive_fields(), backend=backend)
        b = Pipeline(5, receptive_fields=ring_receptive_fields(), backend=backend)
        for v in views:
            ra = a.step(v, 0.01)
            rb = b.step(v, 0.01, yaw_rad=yaw)
        for name in ra.receptive_fields:
            assert rb.receptive_fields[name] == pytest.approx(ra.receptive_fields[name],
                                                              rel=1e-4, abs=1e-7), (cols, name)
        np.testing.assert_allclose(rb.lptc, ra.lptc, rtol=1e-4, atol=1e-7)
        signs = {np.sign(ra.receptive_fields[n]) for n in ("left", "right")}
        assert signs == {-1.0, 1.0}          # the drift is opponent: the sign map matters


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, True, "0.1"])
def test_a_bad_yaw_is_rejected_and_changes_nothing(bad):
    world = _panorama_fn(4)
    pipe = Pipeline(5)
    pipe.step(_view(world, 0.0), 0.01, yaw_rad=0.0)
    before = pipe.frames
    with pytest.raises(ValueError, match="yaw_rad"):
        pipe.step(_view(world, 0.0), 0.01, yaw_rad=bad)
    assert pipe.frames == before


def test_no_yaw_is_bit_identical_to_a_pipeline_that_never_got_one():
    world = _panorama_fn(5)
    a, b = Pipeline(4), Pipeline(4)
    for k in range(30):
        v = _view(world, 0.0, 0.5 * k)
        ra = a.step(v, 0.01)
        rb = b.step(v, 0.01, yaw_rad=None)
        np.testing.assert_array_equal(ra.lptc, rb.lptc)
    # a yaw of exactly zero is a zero shift: the same numbers too
    c = Pipeline(4)
    for k in range(30):
        rc = c.step(_view(world, 0.0, 0.5 * k), 0.01, yaw_rad=0.0)
    np.testing.assert_array_equal(ra.lptc, rc.lptc)


def test_yaw_steps_give_the_columns_moved_since_the_previous_frame() -> None:
    steps = YawSteps()
    assert steps.step(1.0, 180) == 0.0                 # nothing before the first frame
    assert steps.step(1.0 + math.radians(4.0), 180) == pytest.approx(2.0)   # 2 deg/column
    # across the +-pi seam the change is still the short way round
    steps = YawSteps()
    steps.step(math.pi - 0.01, 180)
    assert steps.step(-math.pi + 0.01, 180) == pytest.approx(yaw_columns(0.02, 180))

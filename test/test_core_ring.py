"""The ring of receptive fields: its specs, the vectorised field means (the same
numbers as each field's own mean) and the field-mean flow the pipeline reports for the
direction of motion, in both backends."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.core import _kernels
from ttimpact_ros.core.backend import BACKENDS
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import (FieldMeans, ReceptiveField, angle_from_axis_deg,
                                              flow_direction_deg, flow_directions_deg,
                                              paper_receptive_field,
                                              parse_receptive_fields, ring_field_name,
                                              ring_receptive_fields, ring_specs,
                                              translation_flow_direction_deg)

AVAILABLE = [b for b in BACKENDS if BACKENDS[b].available]


def _texture(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (0.2 + 0.6 * rng.random((36, 180))).astype(np.float32)


# -- the ring's specs ------------------------------------------------------------------------
def test_default_ring_is_sixteen_paper_windows_every_22_5_deg() -> None:
    rfs = ring_receptive_fields()
    assert len(rfs) == 16
    az = [rf.azimuth_deg for rf in rfs]
    assert az == sorted(az) and az[0] == -157.5 and az[-1] == 180.0
    assert np.allclose(np.diff(az), 22.5)
    assert all((rf.width_px, rf.height_px, rf.elevation_deg) == (2, 8, 0.0) for rf in rfs)
    by_name = {rf.name: rf for rf in rfs}
    assert by_name["left"] == paper_receptive_field()          # the paper's field, same name
    assert by_name["left"].spec() == "left:90:0:2:8"
    assert by_name["right"].spec() == "right:-90:0:2:8"
    assert by_name["front"].azimuth_deg == 0.0 and by_name["rear"].azimuth_deg == 180.0
    assert by_name["left22"].azimuth_deg == 22.5 and by_name["right157"].azimuth_deg == -157.5
    # specs round-trip through the named-window syntax
    assert parse_receptive_fields(ring_specs()) == rfs
    assert all("-" not in rf.name for rf in rfs)             # valid in ROS names too


def test_ring_layout_and_sizes_are_parameters() -> None:
    rfs = ring_receptive_fields(8, width_px=4, height_px=6, elevation_deg=5.0)
    assert [rf.azimuth_deg for rf in rfs] == [-135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0,
                                              180.0]
    assert [rf.name for rf in rfs] == ["right135", "right", "right45", "front", "left45",
                                       "left", "left135", "rear"]
    assert all((rf.width_px, rf.height_px, rf.elevation_deg) == (4, 6, 5.0) for rf in rfs)
    assert ring_field_name(-270.0) == "left" and ring_field_name(360.0) == "front"
    with pytest.raises(ValueError, match="integer number of fields"):
        ring_receptive_fields(0)
    assert len({rf.name for rf in ring_receptive_fields(180)}) == 180     # 2 deg apart
    with pytest.raises(ValueError, match="width_px"):
        ring_receptive_fields(16, width_px=0)


def test_angle_from_the_line_of_travel() -> None:
    assert [angle_from_axis_deg(a) for a in (0, 22.5, 90, 157.5, 180, -22.5, -180, 270)] == \
        [0, 22.5, 90, 22.5, 0, 22.5, 0, 90]


# -- expected and measured direction conventions ---------------------------------------------
def test_translation_direction_streams_towards_the_tail() -> None:
    for az in (22.5, 45.0, 90.0, 135.0, 157.5):
        assert translation_flow_direction_deg(az) == pytest.approx(0.0, abs=1e-9)
        assert abs(translation_flow_direction_deg(-az)) == pytest.approx(180.0)
    assert math.isnan(translation_flow_direction_deg(0.0))
    assert math.isnan(translation_flow_direction_deg(180.0))
    # above the horizon, ahead of the perpendicular, points also rise (away from the focus
    # of expansion); behind it they sink
    assert 0.0 < translation_flow_direction_deg(45.0, 20.0) < 90.0
    assert -90.0 < translation_flow_direction_deg(135.0, 20.0) < 0.0
    assert translation_flow_direction_deg(0.0, 20.0) == pytest.approx(90.0)


def test_flow_direction_convention() -> None:
    # E_h > 0 is motion towards increasing column = decreasing azimuth
    assert flow_direction_deg(-1.0, 0.0) == 0.0
    assert flow_direction_deg(1.0, 0.0) == 180.0
    assert flow_direction_deg(0.0, 2.0) == 90.0
    assert flow_direction_deg(0.0, -2.0) == -90.0
    assert math.isnan(flow_direction_deg(0.0, 0.0))
    assert math.isnan(flow_direction_deg(math.nan, 1.0))
    pairs = [(1.0, 0.0), (0.0, 0.0), (math.nan, 1.0), (math.inf, 0.0), (-0.3, 2e-9),
             (np.float64(-2.5), np.float64(-1.5))]
    got, want = flow_directions_deg(pairs), [flow_direction_deg(h, v) for h, v in pairs]
    assert got[0] == 180.0 and np.array_equal(got, want, equal_nan=True)


# -- field means -----------------------------------------------------------------------------
def test_field_means_equal_each_fields_mean_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    rfs = [*ring_receptive_fields(), ReceptiveField("wide", 33.0, 10.0, 7, 5),
           ReceptiveField("seam", 179.0, -3.0, 5, 3)]          # mixed sizes, seam wrap
    means = FieldMeans(rfs)
    one = rng.random((36, 180), dtype=np.float32)
    batch = rng.random((5, 36, 180), dtype=np.float32)
    got = means(one)
    assert got.shape == (len(rfs),) and got.dtype == np.float64
    assert all(got[i] == rf.mean(one) for i, rf in enumerate(rfs))
    got_b = means(batch)
    assert got_b.shape == (len(rfs), 5)
    assert all(np.array_equal(got_b[i], rf.mean(batch)) for i, rf in enumerate(rfs))
    # other image sizes scale the windows as the fields do
    big = rng.random((72, 360), dtype=np.float32)
    assert all(means(big)[i] == rf.mean(big) for i, rf in enumerate(rfs))


def test_field_means_kernel_sums_in_numpys_order() -> None:
    # windows below 8, up to 128 and beyond 128 pixels (numpy's pairwise sum splits there),
    # single maps, batches and stacked batches of float32 maps (the pipeline's)
    rng = np.random.default_rng(5)
    rfs = [ReceptiveField("a", 90.0, 0.0, 1, 7), ReceptiveField("b", -45.0, 0.0, 16, 8),
           ReceptiveField("c", 10.0, 5.0, 20, 12), ReceptiveField("d", 178.0, 0.0, 60, 36),
           ReceptiveField("e", 0.0, 0.0, 3, 3)]
    means = FieldMeans(rfs)
    for shape in ((36, 180), (4, 36, 180), (2, 3, 36, 180)):
        x = (rng.standard_normal(shape) * 100.0).astype(np.float32)
        got = means(x)
        assert got.shape == (len(rfs),) + shape[:-2] and got.dtype == np.float64
        for i, rf in enumerate(rfs):
            assert np.array_equal(got[i], rf.mean(x)), (shape, rf.name)
    a, b = (rng.random((3, 36, 180), dtype=np.float32) for _ in range(2))
    assert np.array_equal(means.pair(a, b), np.stack([means(a), means(b)]))
    # float64 maps (the blank-view rules' squares) too: numpy's pairwise mean of each
    # window's pixels, gathered contiguously (a strided gather sums in another order)
    for shape in ((36, 180), (2, 36, 180)):
        x = rng.standard_normal(shape) * 1e3
        got = means(x)
        flat = x.reshape(shape[:-2] + (-1,))
        for i, rf in enumerate(rfs):
            pixels = np.ascontiguousarray(flat[..., rf.flat_indices(36, 180)])
            assert np.array_equal(got[i], pixels.mean(axis=-1)), (shape, rf.name)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba not installed")
def test_the_many_maps_kernel_sums_like_the_one_map_kernel() -> None:
    # window sizes below 8, at and past multiples of 8, at and past 128 (the block size);
    # 1, 2 and 6 maps; -0.0 pixels (the first block is taken as it is, not added to 0)
    rng = np.random.default_rng(8)
    sizes = [1, 3, 7, 8, 9, 15, 16, 17, 72, 127, 128, 129, 300, 36]
    idx = np.concatenate([rng.integers(0, 6480, s) for s in sizes]).astype(np.intp)
    offsets = np.cumsum([0] + sizes).astype(np.intp)
    for maps in (1, 2, 6):
        for dtype in (np.float32, np.float64):
            x = (rng.standard_normal((maps, 6480)) * 50.0).astype(dtype)
            x[:, ::5] = -0.0
            one, many = (np.empty((len(sizes), maps)) for _ in range(2))
            _kernels.field_means(x, idx, offsets, one)
            _kernels.field_means_maps(x, idx, offsets, many)
            assert np.array_equal(one.view(np.int64), many.view(np.int64)), (maps, dtype)


def test_field_means_fall_back_to_a_kinds_own_mean() -> None:
    class Centre(ReceptiveField):
        def flat_indices(self, n_rows: int, n_cols: int) -> None:
            return None

        def mean(self, lptc: np.ndarray) -> float | np.ndarray:
            return 2.0 * super().mean(lptc)

    odd = Centre("odd", 10.0)
    x = _texture()
    got = FieldMeans([paper_receptive_field(), odd])(x)
    assert got[0] == paper_receptive_field().mean(x) and got[1] == odd.mean(x)


# -- the pipeline: existing outputs unchanged, flow per field --------------------------------
@pytest.mark.parametrize("backend", AVAILABLE)
def test_more_fields_leave_the_left_energy_and_map_bit_identical(backend: str) -> None:
    tex = _texture()
    one = Pipeline(5, receptive_fields=["left:90:0:2:8"], backend=backend)
    ring = Pipeline(5, receptive_fields=ring_specs(), backend=backend)
    for k in range(30):
        frame = np.roll(tex, -k, axis=1)
        a, b = one.step(frame, 0.01), ring.step(frame, 0.01)
        assert np.array_equal(a.lptc, b.lptc)
        assert a.receptive_fields["left"] == b.receptive_fields["left"]
        assert a.receptive_fields["left"] == paper_receptive_field().mean(a.lptc)
        assert a.flow["left"] == b.flow["left"]


def _drift(pipe: Pipeline, drow: int, dcol: int, frames: int = 160) -> dict:
    """Field flow of a texture drifting ``(drow, dcol)`` px per frame, averaged over the
    second half of the run (one field of 2 x 8 px sees few texture elements per frame, so
    its direction scatters by tens of degrees frame to frame; the mean shows the
    convention)."""
    tex = _texture(5)
    sums: dict = {}
    for k in range(frames):
        out = pipe.step(np.roll(tex, (drow * k, dcol * k), axis=(0, 1)), 0.01)
        if k >= frames // 2:
            for n, (h, v) in out.flow.items():
                a, b = sums.get(n, (0.0, 0.0))
                sums[n] = (a + h, b + v)
    return sums


@pytest.mark.parametrize("backend", AVAILABLE)
def test_field_flow_follows_the_drift_direction(backend: str) -> None:
    rfs = ring_specs(16, 6, 12)       # more texture per field than 2 x 8: a steadier mean
    names = [s.split(":")[0] for s in rfs if s.split(":")[0] not in ("front", "rear")]
    # a texture drifting towards decreasing column (increasing azimuth): direction ~0 in
    # every field
    flow = _drift(Pipeline(5, receptive_fields=rfs, backend=backend), 0, -1)
    for n in names:
        assert abs(flow_direction_deg(*flow[n])) < 40.0, (n, flow[n])
    flow = _drift(Pipeline(5, receptive_fields=rfs, backend=backend), 0, 1)
    for n in names:
        assert abs(abs(flow_direction_deg(*flow[n])) - 180.0) < 40.0, (n, flow[n])
    # upwards (rows roll by -1) and downwards: vertical motion scatters more per field, the
    # ring's sum shows the convention
    for drow, expected in ((-1, 90.0), (1, -90.0)):
        flow = _drift(Pipeline(5, receptive_fields=rfs, backend=backend), drow, 0)
        total = np.sum([flow[n] for n in names], axis=0)
        assert abs(flow_direction_deg(*total) - expected) < 20.0, total


def test_backends_agree_on_the_field_flow() -> None:
    if len(AVAILABLE) < 2:
        pytest.skip("only one backend installed")
    flows = [_drift(Pipeline(5, receptive_fields=ring_specs(), backend=b), 0, -1, 40)
             for b in ("numpy", "numba")]
    for n in flows[0]:
        assert np.allclose(flows[0][n], flows[1][n], rtol=1e-3, atol=1e-7), n


def test_field_flow_batches_and_resets() -> None:
    tex = _texture()
    frames = [np.stack([np.roll(tex, -k, axis=1), np.roll(tex, k, axis=1)]) for k in range(30)]
    pipe = Pipeline(5, receptive_fields=ring_specs())
    singles = [Pipeline(5, receptive_fields=ring_specs(), backend=pipe.backend)
               for _ in range(2)]
    for f in frames:
        out = pipe.step(f, 0.01)
        outs = [s.step(f[i], 0.01) for i, s in enumerate(singles)]
    for i in range(2):
        for n, (h, v) in out.flow.items():
            assert h.shape == (2,)
            assert h[i] == pytest.approx(outs[i].flow[n][0], rel=1e-5, abs=1e-9)
            assert v[i] == pytest.approx(outs[i].flow[n][1], rel=1e-5, abs=1e-9)
    pipe.reset()
    assert pipe.lptc.flow.state is None
    # a uniform frame has no motion: zero flow, no direction
    flat = Pipeline(5, receptive_fields=ring_specs()).step(np.full((36, 180), 0.5, np.float32),
                                                           0.01)
    assert all(h == 0.0 and v == 0.0 for h, v in flat.flow.values())


def test_changing_the_fields_restarts_only_the_field_flow() -> None:
    tex = _texture()
    pipe = Pipeline(5, receptive_fields=["left:90:0:2:8"])
    for k in range(10):
        pipe.step(np.roll(tex, -k, axis=1), 0.01)
    state = pipe.lptc.temporal.state.copy()
    pipe.receptive_fields = ring_specs()
    assert pipe.lptc.flow.state is None and np.array_equal(pipe.lptc.temporal.state, state)
    out = pipe.step(np.roll(tex, -10, axis=1), 0.01)
    assert len(out.flow) == 16 and len(out.receptive_fields) == 16

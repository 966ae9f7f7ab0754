"""Each biological stage alone, against analytic or physical expectations, plus the stage
contract (shape in = shape out, reset restores, batch = loop) checked over every entry of the
backend table (every backend's class of every stage)."""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pytest

from ttimpact_ros.core.backend import BACKENDS, STAGE_CLASSES, STAGE_ORDER
from ttimpact_ros.core.emd import EMD, correlate, ideal_highpass
from ttimpact_ros.core.lamina import Lamina
from ttimpact_ros.core.mli import local_contrast_factor, neighbour_counts, optical_scaling
from ttimpact_ros.core.photoreceptor import Photoreceptor
from ttimpact_ros.core.schema import preset
from ttimpact_ros.core.stage import Stage
from ttimpact_ros.core.stimuli import drift, natural_texture

P4 = preset(4)
DT = 0.01


def _pr_lmc_like(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.random(shape).astype(np.float32)


# -- the stage contract, parametrised over every (backend, stage) of the table --------------
def _run_photoreceptor(stage: Stage, x: np.ndarray) -> np.ndarray:
    return stage.step(x, dt=DT, params=P4)


def _run_lamina(stage: Stage, x: np.ndarray) -> np.ndarray:
    return stage.step(x, dt=DT, params=P4)


def _run_emd(stage: Stage, x: np.ndarray) -> np.ndarray:
    e_h, e_v = stage.step(x, dt=DT, params=P4)
    return np.stack([e_h, e_v])


def _run_mli(stage: Stage, x: np.ndarray) -> np.ndarray:
    return stage.step(x - 0.5, 0.5 - np.swapaxes(x, -1, -2), dt=DT, params=P4,
                      contrast_source=x, luminance=None)


def _run_lptc(stage: Stage, x: np.ndarray) -> np.ndarray:
    return stage.step(x, dt=DT, params=P4)


#: stage name -> how to drive one step of it (the stages' inputs differ)
RUNNERS: dict[str, Callable[[Any, np.ndarray], np.ndarray]] = {
    "photoreceptor": _run_photoreceptor, "lamina": _run_lamina, "emd": _run_emd,
    "mli": _run_mli, "lptc": _run_lptc,
}
ENTRIES = [pytest.param(backend, name, id=f"{backend}-{name}",
                        marks=pytest.mark.skipif(not entry.available, reason=entry.missing))
           for backend, entry in BACKENDS.items() for name in entry.stages]


def _sequence(shape: tuple[int, ...], n: int = 6) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [_pr_lmc_like(rng, shape) for _ in range(n)]


def test_backend_table_covers_every_stage_in_order() -> None:
    assert STAGE_ORDER == ("photoreceptor", "lamina", "emd", "mli", "lptc")
    assert set(RUNNERS) == set(STAGE_ORDER)
    for entry in BACKENDS.values():
        assert tuple(entry.stages) == STAGE_ORDER
        for (name, cls), ref in zip(entry.stages.items(), STAGE_CLASSES):
            assert issubclass(cls, ref) and cls.name == name and cls.outputs == ref.outputs


@pytest.mark.parametrize("backend,name", ENTRIES)
def test_stage_contract(backend: str, name: str) -> None:
    make = BACKENDS[backend].stages[name]
    run = RUNNERS[name]
    vector = name == "emd"   # (E_h, E_v) stacked on a leading axis
    shape = (36, 36) if name == "mli" else (36, 180)  # the MLI test input transposes
    frames = _sequence(shape)
    stage = make()
    assert isinstance(stage, Stage)
    outs = [np.array(run(stage, f), copy=True) for f in frames]
    # shape in = shape out, single and batch
    assert all(o.shape == ((2,) if vector else ()) + shape for o in outs)
    assert all(np.all(np.isfinite(o)) for o in outs)
    # reset restores the initial state: the same sequence gives the same outputs
    stage.reset()
    again = [np.array(run(stage, f), copy=True) for f in frames]
    for a, b in zip(outs, again):
        np.testing.assert_array_equal(a, b)
    # batch == loop over singles
    batch_stage = make()
    batched = [np.array(run(batch_stage, np.stack([f, f[::-1], f * 0.5])), copy=True)
               for f in frames]
    assert all(o.shape == ((2,) if vector else ()) + (3,) + shape for o in batched)
    for i, f in enumerate(frames):
        for b, g in enumerate((f, f[::-1], f * 0.5)):
            single = make()
            res = [np.array(run(single, h), copy=True) for h in
                   [(fr, fr[::-1], fr * 0.5)[b] for fr in frames[:i + 1]]][-1]
            got = batched[i][:, b] if vector else batched[i][b]
            np.testing.assert_allclose(got, res, rtol=1e-5, atol=1e-7)


# -- photoreceptor -----------------------------------------------------------------------
def test_photoreceptor_normalises_mean_luminance_and_has_high_gain_in_the_dark() -> None:
    steady = {}
    for lum in (0.02, 0.2, 0.8):
        pr = Photoreceptor()
        for _ in range(400):  # 4 s >> adaptation time constant
            out = pr.step(np.full((4, 8), lum, np.float32), dt=DT, params=P4)
        steady[lum] = float(out.mean())
    # "nearly normalised the intensity": steady output within 10 % across a 40x range
    assert max(steady.values()) / min(steady.values()) < 1.1
    k, n = P4["pr_semisat_scale"], P4["pr_exponent"]
    assert steady[0.8] == pytest.approx(1 / (1 + k ** n), rel=0.02)
    # the same 10 % Weber step gives at least as large a response in the dark
    responses = {}
    for lum in (0.02, 0.8):
        pr = Photoreceptor()
        for _ in range(400):
            base = pr.step(np.full((4, 8), lum, np.float32), dt=DT, params=P4).mean()
        for _ in range(5):
            stepped = pr.step(np.full((4, 8), lum * 1.1, np.float32), dt=DT, params=P4).mean()
        responses[lum] = stepped - base
    assert responses[0.02] > 0 and responses[0.02] >= 0.9 * responses[0.8]
    assert 0.0 <= min(steady.values()) and max(steady.values()) < 1.0


@pytest.mark.parametrize("backend", [b for b, e in BACKENDS.items() if e.available])
def test_photoreceptor_pooling_averages_pixel_noise_and_keeps_coarse_texture(
        backend: str) -> None:
    make = BACKENDS[backend].stages["photoreceptor"]
    pooled = {**P4, "pr_pool_fwhm_px": 4.71}   # sigma 2 px
    rng = np.random.default_rng(3)
    cols = np.arange(180)
    coarse = 0.3 * (1.0 + 0.2 * np.sin(2 * np.pi * cols / 30.0))   # 60 deg period
    outs: dict[str, list[float]] = {"off": [], "on": []}
    for key, params in (("off", P4), ("on", pooled)):
        noise_pr, grating_pr = make(), make()
        for k in range(300):
            flat = np.full((36, 180), 0.3, np.float32)
            flat += rng.normal(0.0, 0.01, flat.shape).astype(np.float32)
            noise_out = noise_pr.step(flat, dt=DT, params=params)
            # drifting at 1 px per frame (3.3 Hz): a static pattern adapts away per pixel
            grating_out = grating_pr.step(np.tile(np.roll(coarse, k), (36, 1)).astype(
                np.float32), dt=DT, params=params)
        outs[key] = [float(noise_out[4:-4].std()), float(np.ptp(grating_out[18]))]
    # independent noise: variance / (4 pi sigma^2) = 1/50 in theory, std / 7
    assert outs["on"][0] < outs["off"][0] / 5.0
    # a 30 px (60 deg) period keeps the Gaussian's MTF exp(-2 pi^2 sigma^2 / lambda^2) = 0.916
    assert outs["on"][1] / outs["off"][1] == pytest.approx(
        math.exp(-2 * math.pi ** 2 * 2.0 ** 2 / 30.0 ** 2), abs=0.02)
    assert outs["off"][1] > 0.02
    # a uniform image: the pooling's DC gain is 1
    a, b = make(), make()
    flat = np.full((36, 180), 0.4, np.float32)
    np.testing.assert_allclose(a.step(flat, dt=DT, params=pooled),
                               b.step(flat, dt=DT, params=P4), rtol=1e-5)


def test_photoreceptor_lags_its_input() -> None:
    pr = Photoreceptor()
    pr.step(np.full((4, 8), 0.2, np.float32), dt=DT, params=P4)
    first = pr.step(np.full((4, 8), 0.6, np.float32), dt=DT, params=P4).mean()
    later = [pr.step(np.full((4, 8), 0.6, np.float32), dt=DT, params=P4).mean() for _ in range(3)]
    assert first < later[-1]


# -- lamina ------------------------------------------------------------------------------
def test_lamina_is_a_relaxed_high_pass_in_range_with_negative_off_responses() -> None:
    lmc = Lamina()
    uniform = np.full((36, 180), 0.5, np.float32)
    for _ in range(200):
        out = lmc.step(uniform, dt=DT, params=P4)
    r, w = P4["lmc_temporal_residual"], P4["lmc_surround_weight"]
    # residual DC: not centred on 0 ("imperfect high-pass filtering")
    expected_dc = np.clip(P4["lmc_gain"] * 0.5 * (1 - (1 - r)) * (1 - w), -1, 1)
    np.testing.assert_allclose(out, expected_dc, rtol=1e-3)
    assert float(out.mean()) > 0
    dark = uniform.copy()
    dark[:, 80:100] = 0.1  # light-to-dark transition
    out = lmc.step(dark, dt=DT, params=P4)
    assert out[:, 80:100].mean() < 0 < out[:, :60].mean() + 1e-6
    assert out.min() >= -1 and out.max() <= 1


# -- EMD -----------------------------------------------------------------------------------
def test_ideal_highpass_has_zero_dc_response() -> None:
    for wrap in (True, False):
        hp = ideal_highpass(np.full((36, 180), 0.8, np.float32), 3.0, wrap=wrap)
        assert np.abs(hp).max() < 1e-6


def _emd_response(frames: list[np.ndarray], params: dict[str, Any] | None = None) -> tuple[float, float]:
    emd = EMD()
    p = dict(P4, **(params or {}))
    e_h = e_v = None
    acc_h = acc_v = 0.0
    for i, f in enumerate(frames):
        e_h, e_v = emd.step(f, dt=DT, params=p)
        if i >= len(frames) // 2:
            acc_h += float(e_h[4:-4].mean())
            acc_v += float(e_v[4:-4].mean())
    return acc_h, acc_v


@pytest.mark.parametrize("highpass", [True, False])
def test_emd_sign_follows_drift_direction(highpass: bool) -> None:
    tex = natural_texture("gravel")
    params = {"emd_highpass_enabled": highpass}
    right, _ = _emd_response(list(drift(tex, 0.2, 60, contrast=0.4)), params)
    left, _ = _emd_response(list(drift(tex, -0.2, 60, contrast=0.4)), params)
    assert right > 0 > left
    assert abs(right + left) < 0.2 * abs(right)  # mirror-symmetric detector


def test_emd_vertical_energy_sign_follows_vertical_drift() -> None:
    tex = natural_texture("grass")
    up = [np.ascontiguousarray(f.T) for f in drift(tex.T.copy(), -0.2, 60, contrast=0.4)]
    down = [np.ascontiguousarray(f.T) for f in drift(tex.T.copy(), 0.2, 60, contrast=0.4)]
    h_up, v_up = _emd_response([f[:, :36] for f in up])
    h_dn, v_dn = _emd_response([f[:, :36] for f in down])
    # decreasing row index is +y (up)
    assert v_up > 0 > v_dn
    assert abs(h_up) < 0.2 * abs(v_up)


def test_emd_is_zero_for_static_and_for_flicker_in_place() -> None:
    rng = np.random.default_rng(4)
    pattern = rng.random((36, 180)).astype(np.float32)
    moving_h, _ = _emd_response(list(drift(natural_texture("gravel"), 0.2, 40, contrast=0.4)))
    static_h, static_v = _emd_response([pattern] * 40)
    assert static_h == 0.0 and static_v == 0.0
    flicker = [(pattern * (0.5 + 0.4 * math.sin(2 * math.pi * 5 * i * DT))).astype(np.float32)
               for i in range(40)]
    emd = EMD()
    for f in flicker:
        e_h, e_v = emd.step(f, dt=DT, params=dict(P4, emd_highpass_enabled=False))
        assert np.abs(e_h).max() < 1e-5 and np.abs(e_v).max() < 1e-5
    assert abs(moving_h) > 1e-4


def test_emd_uses_cardinal_and_ordinal_weights() -> None:
    # A single bright pixel appearing right of a pixel that was bright: only the E, NE and SE
    # correlators of the left pixel see it; E has weight 1, the ordinals 1/sqrt(2) projected
    # on 45 degrees.
    d = np.zeros((5, 5), np.float32)
    u = np.zeros((5, 5), np.float32)
    d[2, 2] = 1.0   # delayed arm remembers the pixel at (2, 2)
    u[2, 3] = 1.0   # the undelayed arm now sees the neighbour to the right
    e_h, e_v = correlate(d, u, wrap=False)
    assert e_h[2, 2] == pytest.approx(1.0)          # cardinal E: D_p u_q
    u2 = np.zeros((5, 5), np.float32)
    u2[1, 3] = 1.0  # up-right neighbour (row - 1 is up)
    e_h, e_v = correlate(d, u2, wrap=False)
    assert e_h[2, 2] == pytest.approx(0.5) and e_v[2, 2] == pytest.approx(0.5)


# -- MLI: local contrast factor (eq. 10-12) -------------------------------------------------
def test_neighbour_counts_fill_edge_corner() -> None:
    b = 1 / math.sqrt(2)
    counts = neighbour_counts(4, 5, False)
    assert counts[1, 1] == pytest.approx(4 + 4 * b)   # fill
    assert counts[0, 2] == pytest.approx(3 + 2 * b)   # edge
    assert counts[0, 0] == pytest.approx(2 + 1 * b)   # corner
    wrapped = neighbour_counts(4, 5, True)
    assert wrapped[1, 0] == pytest.approx(4 + 4 * b)  # columns wrap: no left/right edge
    assert wrapped[0, 0] == pytest.approx(3 + 2 * b)  # rows never wrap


def test_local_contrast_factor_hand_computed() -> None:
    b = 1 / math.sqrt(2)
    img = np.zeros((3, 3), np.float32)
    img[1, 1] = 1.0
    lcf = local_contrast_factor(img, wrap=False)
    mean_abs = 1 / 9
    # centre (fill): all 8 neighbours differ by 1
    assert lcf[1, 1] == pytest.approx((4 + 4 * b) / (4 + 4 * b) / mean_abs, rel=1e-5)
    # edge (0, 1): 3 cardinals (centre differs by 1), 2 ordinals (none differ)
    assert lcf[0, 1] == pytest.approx(1 / (3 + 2 * b) / mean_abs, rel=1e-5)
    # corner (0, 0): 2 cardinals (none differ), 1 ordinal (the centre, differs by 1)
    assert lcf[0, 0] == pytest.approx(b / (2 + b) / mean_abs, rel=1e-5)
    # an explicit normaliser replaces mean |I|; a uniform image has zero contrast
    assert local_contrast_factor(img, wrap=False, normaliser=1.0)[1, 1] == pytest.approx(1.0)
    assert np.all(local_contrast_factor(np.full((3, 3), 0.5, np.float32)) == 0)


# -- MLI: optical scaling (eq. 6-9) ----------------------------------------------------------
def test_optical_scaling_ranges_and_sign_layout() -> None:
    c = 0.15
    alpha, beta = optical_scaling(36, 180, c)
    for m in (alpha, beta):
        assert np.all((np.abs(m) >= c - 1e-6) & (np.abs(m) <= 1 + 1e-6))
    # alpha: +1 at LEFT (89|90), -1 at RIGHT (179|0), +-C either side of REAR and FRONT
    assert alpha[0, 89] == pytest.approx(1) and alpha[0, 90] == pytest.approx(1)
    assert alpha[0, 179] == pytest.approx(-1) and alpha[0, 0] == pytest.approx(-1)
    assert alpha[0, 44] == pytest.approx(-c) and alpha[0, 45] == pytest.approx(c)
    assert alpha[0, 134] == pytest.approx(c) and alpha[0, 135] == pytest.approx(-c)
    assert np.all(alpha[:, 45:135] > 0) and np.all(alpha[:, 135:] < 0) and np.all(alpha[:, :45] < 0)
    # the two columns either side of each cardinal direction are symmetric
    for lo, hi in ((44, 45), (89, 90), (134, 135), (179, 0)):
        assert abs(alpha[0, lo]) == pytest.approx(abs(alpha[0, hi]))
    # beta: the horizon (rows 25|26) and the LEFT/RIGHT perpendiculars are discontinuities
    assert np.all(np.sign(beta[:26]) == np.sign(beta[0])[None, :])
    assert np.all(np.sign(beta[26:]) == -np.sign(beta[0])[None, :])
    assert np.all(beta[:26, 90:] > 0) and np.all(beta[:26, :90] < 0)
    np.testing.assert_allclose(np.abs(beta[:, [89, 90, 179, 0]]), c, atol=1e-6)
    # zero vertical flow on the horizon: |beta| is smallest there
    assert np.argmin(np.abs(beta[:, 135])) in (25, 26)
    # the vertical field of view does not reach |beta| = 1
    assert np.abs(beta).max() < 0.7

"""Sensor model: 12-bit range, noise statistics, determinism, flicker, linear conversion."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.sim import SensorModel, frame_rng, to_linear


def _uniform(value: float, shape=(36, 180)) -> np.ndarray:
    return np.full(shape, value, np.float32)


def test_twelve_bits_in_sixteen_bit_containers():
    s = SensorModel()
    rng = np.random.default_rng(0)
    rad = rng.uniform(0.0, 5.0, (36, 180)).astype(np.float32)     # some pixels saturate
    raw = s.expose(rad, frame_rng(1, 0))
    assert raw.dtype == np.uint16 and raw.shape == rad.shape
    assert raw.min() >= 0 and raw.max() == 4095 and s.max_dn == 4095
    assert int(raw.max()) >> 12 == 0                  # top four bits zero ("left padded")
    assert s.expose(_uniform(0.0), frame_rng(1, 1)).min() == 0
    with pytest.raises(ValueError):
        SensorModel(bit_depth=17)
    with pytest.raises(ValueError):
        SensorModel(flicker_depth=1.5)


@pytest.mark.parametrize("exact", [False, True])
def test_shot_and_read_noise_statistics(exact):
    s = SensorModel(exact_poisson=exact)
    level = 0.2                                       # ~3,200 e-, ~400 DN
    rad = _uniform(level, (64, 64))
    frames = np.stack([s.expose(rad, frame_rng(7, k)).astype(np.float64) for k in range(120)])
    e = level * s.electrons_per_unit
    mean_dn = e / s.gain_e_per_dn
    var_dn = (e + s.read_noise_e ** 2) / s.gain_e_per_dn ** 2 + 1.0 / 12.0   # + quantisation
    assert frames.mean() == pytest.approx(mean_dn, abs=0.1)
    assert frames.var(axis=0).mean() == pytest.approx(var_dn, rel=0.05)
    # Pixels and frames are independent.
    d = frames - frames.mean(axis=0)
    corr_t = (d[1:] * d[:-1]).mean() / d.var()
    corr_x = (d[:, :, 1:] * d[:, :, :-1]).mean() / d.var()
    assert abs(corr_t) < 0.02 and abs(corr_x) < 0.02


def test_read_noise_alone_and_noise_free():
    s = SensorModel(shot_noise=False, black_level_dn=64)
    frames = np.stack([s.expose(_uniform(0.0, (64, 64)), frame_rng(3, k)) for k in range(100)])
    assert frames.astype(float).mean() == pytest.approx(64.0, abs=0.05)
    assert frames.astype(float).std() == pytest.approx(
        math.sqrt((s.read_noise_e / s.gain_e_per_dn) ** 2 + 1 / 12), rel=0.05)
    clean = SensorModel().expose(_uniform(0.5), None)
    assert np.all(clean == round(0.5 * 16000 / 8))


def test_deterministic_by_seed():
    s = SensorModel()
    rad = np.random.default_rng(5).uniform(0, 1, (36, 180)).astype(np.float32)
    a = s.expose(rad, frame_rng(42, 10))
    b = s.expose(rad, frame_rng(42, 10))
    c = s.expose(rad, frame_rng(43, 10))
    d = s.expose(rad, frame_rng(42, 11))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c) and np.any(a != d)


def test_mains_flicker():
    s = SensorModel(flicker_depth=0.1, exposure_time_s=0.005)
    assert SensorModel().flicker(0.123) == 1.0
    t = np.arange(0, 0.02, 0.0005)
    f = np.array([s.flicker(x) for x in t])
    # 100 Hz (twice the 50 Hz mains), amplitude reduced by averaging over the exposure.
    box = math.sin(math.pi / 2) / (math.pi / 2)
    assert f.max() - 1 == pytest.approx(0.1 * box, rel=0.02)
    assert s.flicker(0.0031) == pytest.approx(s.flicker(0.0131))
    # At 100.027 fps the flicker aliases to a slow 0.027 Hz drift of the frame brightness.
    k = np.arange(0, 4000)
    g = np.array([s.flicker(x / 100.027) for x in k])
    assert np.max(np.abs(np.diff(g))) < 0.001 and np.ptp(g) > 0.1
    a = s.expose(_uniform(0.3), None, t_s=-0.0025)        # window centred on a peak
    b = s.expose(_uniform(0.3), None, t_s=0.0025)         # ... on a trough
    assert a.mean() / b.mean() == pytest.approx((1 + 0.1 * box) / (1 - 0.1 * box), rel=0.01)


def test_to_linear():
    raw = np.array([[0, 1, 2048, 4095]], np.uint16)
    x = to_linear(raw)
    assert x.dtype == np.float32
    np.testing.assert_allclose(x, [[0.0, 1 / 4095, 2048 / 4095, 1.0]], rtol=1e-6)
    s = SensorModel(black_level_dn=100)
    np.testing.assert_allclose(s.to_linear(np.array([50, 100, 4095], np.uint16)),
                               [0.0, 0.0, 1.0])
    with pytest.raises(ValueError):
        to_linear(np.zeros(3, np.float32))


@pytest.mark.parametrize("black", [0, 100])
def test_to_linear_is_the_one_scaling_rule_bit_for_bit(black):
    """``to_linear`` is core.intensity.to_float01 with the clip on, and gives exactly what its
    own arithmetic gave before (float32 subtract, float32 factor, clip)."""
    from ttimpact_ros.core.intensity import to_float01

    raw = np.arange(4096, dtype=np.uint16)
    ref = np.empty(raw.shape, np.float32)
    np.subtract(raw, black, out=ref, dtype=np.float32, casting="unsafe")
    ref *= np.float32(1.0 / float(4095 - black))
    np.clip(ref, 0.0, 1.0, out=ref)
    got = to_linear(raw, black_level_dn=black)
    assert got.dtype == np.float32 and got.tobytes() == ref.tobytes()
    assert to_float01(raw, 12, black_level=black, clip=True).tobytes() == ref.tobytes()
    assert SensorModel(black_level_dn=black).to_linear(raw).tobytes() == ref.tobytes()
    out = np.empty(raw.shape, np.float32)
    assert to_linear(raw, black_level_dn=black, out=out) is out
    assert out.tobytes() == ref.tobytes()
    # Round trip of the mean response.
    sm = SensorModel()
    raw = sm.expose(_uniform(0.25), None)
    assert sm.radiance_of(raw).mean() == pytest.approx(0.25, abs=1e-3)

"""The fused numba backend (core/fused.py, core/_kernels.py) against the numpy/OpenCV
reference, and how a pipeline chooses its backend (core/backend.py)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from ttimpact_ros.core import Pipeline, _kernels
from ttimpact_ros.core import fused as fused_mod
from ttimpact_ros.core import pipeline as pipeline_mod
from ttimpact_ros.core.backend import BACKENDS, ENV_NUMBA, resolve_backend
from ttimpact_ros.core.filters import spatial_gaussian
from ttimpact_ros.core.fused import gaussian_fused
from ttimpact_ros.core.pipeline_bench import STAGE_PARTS, pipeline_fps
from ttimpact_ros.core.stimuli import drift, natural_texture

DT = 0.01
needs_numba = pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba not installed")


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return list(drift(natural_texture("gravel"), 0.25, 12, contrast=0.3))


def _run(backend: str, algorithm: int, params: dict, frames: list[np.ndarray],
         batch: bool) -> list:
    p = Pipeline(algorithm, params, record_stages=True, backend=backend)
    assert p.backend == backend
    outs = []
    for f in frames:
        x = np.stack([f, f[::-1], f * 0.5]) if batch else f
        outs.append(p.step(x, DT))
    return outs


#: Each algorithm's tuned preset (what ``Pipeline(n)`` runs), and variants that take the
#: other branches of the fused kernels (no wrap, other intensity sources and normalisers,
#: special-cased and general Naka-Rushton exponents, no high-pass or optical scaling).
VARIANTS = [
    (1, {}), (2, {}), (3, {}), (4, {}), (5, {}),
    (4, {"wrap_columns": False}),
    (4, {"emd_hp_undelayed": False, "ca_source": 2, "ca_normaliser": "source"}),
    (4, {"ca_source": 1, "ca_normaliser": "luminance", "ma_exponent": 1.3, "nl_exponent": 2.0}),
    (4, {"emd_highpass_enabled": False, "optical_scaling_enabled": False, "ca_exponent": 1.0}),
    (5, {"pr_pool_fwhm_px": 4.71}),
    (5, {"pr_pool_fwhm_px": 12.0, "wrap_columns": False}),
]


@needs_numba
@pytest.mark.parametrize("batch", [False, True], ids=["single", "batch"])
@pytest.mark.parametrize("algorithm,params", VARIANTS)
def test_fused_path_matches_numpy_reference(algorithm: int, params: dict, batch: bool,
                                            frames: list[np.ndarray]) -> None:
    fast = _run("numba", algorithm, params, frames, batch)
    ref = _run("numpy", algorithm, params, frames, batch)
    for a, b in zip(fast, ref):
        assert a.stages.keys() == b.stages.keys()
        for key in b.stages:
            scale = float(np.max(np.abs(b.stages[key]))) or 1.0
            np.testing.assert_allclose(a.stages[key], b.stages[key], rtol=1e-5,
                                       atol=1e-6 * scale, err_msg=key)
        for key in b.receptive_fields:
            np.testing.assert_allclose(a.receptive_fields[key], b.receptive_fields[key],
                                       rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(a.lptc, b.lptc, rtol=1e-5, atol=1e-9)


@needs_numba
@pytest.mark.parametrize("fwhm", [1.0, 2.0, 3.0, 5.0, 9.0, 60.0])
@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("n", [1, 4])
def test_gaussian_fused_is_bit_identical_to_spatial_gaussian(fwhm: float, wrap: bool,
                                                             n: int) -> None:
    # both the stacked single-call path (small radius) and the per-image path; fwhm 60 has a
    # radius beyond the 16 columns (wrap index taken modulo the width)
    rng = np.random.default_rng(3)
    x = rng.random((n, 9, 16)).astype(np.float32)
    got = gaussian_fused(x, fwhm, wrap)
    assert got.flags.c_contiguous and got.shape == x.shape
    np.testing.assert_array_equal(got, spatial_gaussian(x, fwhm, wrap=wrap))


@needs_numba
@pytest.mark.parametrize("shape", [(1, 36, 180), (3, 36, 180), (2, 9, 30), (1, 36, 183)])
@pytest.mark.parametrize("wrap", [True, False])
def test_kernel_blur_where_it_is_used_is_opencvs_to_the_bit(shape: tuple, wrap: bool) -> None:
    # the numba blur is used for a geometry only after a probe matched OpenCV; on other
    # images of that geometry (other values, other signs, a batch) it matches as well
    rng = np.random.default_rng(11)
    for fwhm in (1.0, 1.7, 2.76, 3.5, 4.24, 6.22, 12.0):
        x = (rng.standard_normal(shape) * 3.0).astype(np.float32)
        ref = spatial_gaussian(x, fwhm, wrap=wrap)
        if fused_mod._kernel_blur_matches(fwhm, shape[1], shape[2], wrap):
            out = np.empty_like(x)
            _kernels.separable_blur(x, fused_mod._kernel_1d(fwhm), wrap, out)
            np.testing.assert_array_equal(out, ref)
        np.testing.assert_array_equal(gaussian_fused(x, fwhm, wrap), ref)


@pytest.mark.parametrize("shape", [(36, 180), (9, 30), (40, 7)])
def test_panorama_blur_is_scipys_to_the_bit(shape: tuple) -> None:
    # the interpolation readout's prefilter: scipy along the columns (wrap), then the rows
    rng = np.random.default_rng(2)
    for sigma in (0.5, 1.0, 1.6, 3.0):
        x = (rng.standard_normal(shape) * 2.0).astype(np.float32)
        ref = gaussian_filter1d(gaussian_filter1d(x, sigma, axis=1, mode="wrap"), sigma,
                                axis=0, mode="nearest")
        got = fused_mod.panorama_blur(x, sigma)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, ref)


@needs_numba
def test_fused_batch_equals_loop_of_singles(frames: list[np.ndarray]) -> None:
    batched = _run("numba", 4, {}, frames, True)
    singles = [_run("numba", 4, {}, [g(f) for f in frames], False)
               for g in (lambda f: f, lambda f: f[::-1], lambda f: f * 0.5)]
    for t, out in enumerate(batched):
        for b in range(3):
            np.testing.assert_allclose(out.lptc[b], singles[b][t].lptc, rtol=1e-5, atol=1e-9)


# -- choosing the backend ------------------------------------------------------------------
def test_backend_is_chosen_when_the_pipeline_is_built(monkeypatch: pytest.MonkeyPatch) -> None:
    # "auto" / None: numba when installed, unless the environment (read now) says no
    monkeypatch.delenv(ENV_NUMBA, raising=False)
    auto = "numba" if _kernels.AVAILABLE else "numpy"
    assert Pipeline().backend == Pipeline(backend="auto").backend == auto
    for off in ("0", "false", "no"):
        monkeypatch.setenv(ENV_NUMBA, off)
        assert Pipeline().backend == "numpy" and resolve_backend() == "numpy"
    built_while_off = Pipeline(4)
    monkeypatch.setenv(ENV_NUMBA, "1")
    assert Pipeline().backend == auto
    assert built_while_off.backend == "numpy"   # the environment is not read again
    assert Pipeline(backend="numpy").backend == "numpy"
    with pytest.raises(ValueError, match="backend must be one of"):
        Pipeline(backend="cuda")


@needs_numba
def test_backend_survives_reset_and_reaches_chunked_children(
        monkeypatch: pytest.MonkeyPatch, frames: list[np.ndarray]) -> None:
    monkeypatch.setattr(pipeline_mod, "BATCH_CHUNK", 2)
    for backend in BACKENDS:
        p = Pipeline(4, backend=backend)
        p.step(np.stack([frames[0]] * 5), DT)
        assert len(p._chunks) == 3
        assert all(c.backend == backend for c in p._chunks)
        assert all(type(s) is BACKENDS[backend].stages[s.name]
                   for c in p._chunks for s in c.stages)
        p.reset()
        assert p.backend == backend
        assert [type(s) for s in p.stages] == list(BACKENDS[backend].stages.values())


def test_bench_reports_its_backend() -> None:
    report = pipeline_fps(algorithms=(1,), batches=(1,), seconds=0.03, backend="numpy")
    assert report["backend"] == "numpy" and report["algorithms"]["1"]["single"] > 0


def test_bench_reports_frames_per_second_per_stage() -> None:
    report = pipeline_fps(algorithms=(1, 4), batches=(1,), seconds=0.06)
    stages = report["stages_single"]
    assert list(stages) == ["1", "4"]
    assert tuple(stages["4"]) == STAGE_PARTS == (
        "photoreceptor", "lamina", "emd", "mli", "lptc", "receptive_fields", "other",
        "readout")
    assert all(isinstance(v, float) and v > 0 for v in stages["4"].values()), stages["4"]
    # #1 switches the photoreceptor and the lamina off: no figure for them
    assert stages["1"]["photoreceptor"] is None and stages["1"]["lamina"] is None
    assert all(stages["1"][k] > 0 for k in STAGE_PARTS if k not in ("photoreceptor", "lamina"))


def test_numpy_fallback_without_numba() -> None:
    # numba absent (import blocked): "auto" runs numpy, "numba" says why it cannot
    code = ("import sys; sys.modules['numba'] = None\n"
            "import numpy as np\n"
            "from ttimpact_ros.core import Pipeline, _kernels\n"
            "assert not _kernels.AVAILABLE\n"
            "p = Pipeline(4)\n"
            "assert p.backend == 'numpy', p.backend\n"
            "x = np.random.default_rng(0).random((2, 36, 180)).astype(np.float32)\n"
            "for _ in range(3): out = p.step(x, 0.01)\n"
            "assert np.all(np.isfinite(out.lptc))\n"
            "try:\n"
            "    Pipeline(4, backend='numba')\n"
            "except ValueError as exc:\n"
            "    assert 'numba is not installed' in str(exc), exc\n"
            "else:\n"
            "    raise AssertionError('backend numba without numba')\n"
            "print('ok')\n")
    env = dict(os.environ)
    env.pop(ENV_NUMBA, None)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr
    # numba disabled by the environment of a fresh process
    env[ENV_NUMBA] = "0"
    code2 = "from ttimpact_ros.core import Pipeline; print(Pipeline().backend)"
    res = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True,
                         env=env, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "numpy", res.stderr

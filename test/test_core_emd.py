"""The EMD correlation of every backend against the eight-correlator oracle
(:func:`ttimpact_ros.core.emd.correlate_reference`: each ``R(p, q) = D_p u_q - u_p D_q``
written out and projected one by one).

The backends compute the eight correlators as 3 x 3 projected-difference filters
(:func:`~ttimpact_ros.core.emd.correlate` with OpenCV, the numba kernel
:func:`ttimpact_ros.core._kernels.correlate` fused); a swapped sign, arm or neighbour there
changes the energies by their own size, far beyond the float32 rounding allowed here.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pytest

from ttimpact_ros.core import _kernels
from ttimpact_ros.core.backend import BACKENDS, stage_class
from ttimpact_ros.core.emd import (EMD, KERNEL_X, KERNEL_Y, correlate, correlate_reference,
                                   ideal_highpass)
from ttimpact_ros.core.schema import preset

P4 = preset(4)
DT = 0.01

Energies = tuple[np.ndarray, np.ndarray]


def _numba_correlate(delayed: np.ndarray, undelayed: np.ndarray, *, wrap: bool) -> Energies:
    """The fused backend's correlation (as :class:`~ttimpact_ros.core.fused.FusedEMD` calls
    it), shaped like its input."""
    d, u = _kernels.as3d(delayed), _kernels.as3d(undelayed)
    e_h, e_v = np.empty_like(d), np.empty_like(d)
    _kernels.correlate(d, u, KERNEL_X, KERNEL_Y, wrap, e_h, e_v)
    return e_h.reshape(np.shape(delayed)), e_v.reshape(np.shape(delayed))


#: backend -> the function that computes its EMD correlation
CORRELATORS: dict[str, Callable[..., Energies]] = {
    "numpy": correlate, "numba": _numba_correlate,
}
BACKEND_PARAMS = [pytest.param(name, id=name,
                               marks=pytest.mark.skipif(not entry.available, reason=entry.missing))
                  for name, entry in BACKENDS.items()]


def _assert_matches_oracle(got: Energies, delayed: np.ndarray, undelayed: np.ndarray,
                           wrap: bool, *, trivial: bool = False) -> None:
    """``got`` is the oracle's energies to float32 rounding (and, unless ``trivial``, they
    are not zero)."""
    ref = correlate_reference(delayed, undelayed, wrap=wrap)
    for g, r, axis in zip(got, ref, ("E_h", "E_v")):
        assert g.shape == r.shape and g.dtype == np.float32, axis
        scale = float(np.abs(r).max())
        assert trivial or scale > 0, axis
        # float32 rounding of sums of O(scale) terms; an error in the correlators is O(scale)
        np.testing.assert_allclose(g, r, rtol=1e-5, atol=1e-5 * scale, err_msg=axis)


def test_every_backend_has_a_correlator() -> None:
    assert set(CORRELATORS) == set(BACKENDS)


@pytest.mark.parametrize("backend", BACKEND_PARAMS)
@pytest.mark.parametrize("wrap", [True, False], ids=["wrap", "border"])
@pytest.mark.parametrize("shape", [(36, 180), (3, 9, 14), (4, 3)], ids=str)
def test_correlate_matches_the_eight_correlator_oracle(backend: str, wrap: bool,
                                                       shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(sum(shape) + wrap)
    # independent arms: with D == u every correlator is 0 and an arm swap would not show
    delayed = rng.standard_normal(shape).astype(np.float32)
    undelayed = rng.standard_normal(shape).astype(np.float32)
    got = CORRELATORS[backend](delayed, undelayed, wrap=wrap)
    _assert_matches_oracle(got, delayed, undelayed, wrap)
    # the arms enter antisymmetrically: swapping them negates both energies
    swapped = CORRELATORS[backend](undelayed, delayed, wrap=wrap)
    for g, s in zip(got, swapped):
        np.testing.assert_allclose(s, -g, rtol=1e-5, atol=1e-5 * float(np.abs(g).max()))


def _undelayed_arm(x: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """What the stage feeds the undelayed arm (:meth:`EMD.step`)."""
    if params["emd_highpass_enabled"] and params["emd_hp_undelayed"]:
        return ideal_highpass(x, params["emd_hp_fwhm_px"], wrap=params["wrap_columns"])
    return np.asarray(x, dtype=np.float32)


@pytest.mark.parametrize("backend", BACKEND_PARAMS)
@pytest.mark.parametrize("changes", [
    {}, {"emd_hp_undelayed": False}, {"emd_highpass_enabled": False},
    {"wrap_columns": False},
], ids=["default", "lmc-undelayed", "no-highpass", "border"])
@pytest.mark.parametrize("batch", [False, True], ids=["single", "batch"])
def test_emd_stage_correlates_its_arms_like_the_oracle(backend: str, changes: dict[str, Any],
                                                       batch: bool) -> None:
    """Each step of the stage (with a delay state built up over earlier frames) is the
    oracle of the delay-arm state it keeps and the undelayed arm of its input."""
    params = dict(P4, **changes)
    rng = np.random.default_rng(7)
    stage = stage_class(backend, EMD)()
    shape = (2, 36, 180) if batch else (36, 180)
    for k in range(6):
        x = rng.random(shape).astype(np.float32)
        got = stage.step(x, dt=DT, params=params)
        undelayed = _undelayed_arm(x, params)
        # the first frame initialises the delay arm to its input (no motion energy yet when
        # both arms see the same signal); later ones must differ from it
        if k:
            assert not np.allclose(stage.delay_arm, undelayed, atol=1e-3)
        _assert_matches_oracle(got, stage.delay_arm, undelayed, params["wrap_columns"],
                               trivial=k == 0)

"""Temporal integration of each receptive field's energy before the calibration
(``field_tau_s``, processing/estimation.py: FieldIntegrator): a first-order low-pass on the
actual frame interval, restarted with the pipeline, that lowers the no-motion noise a
calibration's range is bounded by."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.nodes.harness import MovingTexture
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.estimation import FieldIntegrator
from ttimpact_ros.processing.processor_schema import processor_values

SPECS = ["left:90:0:2:8", "right:-90:0:2:8"]


def test_integrator_is_a_first_order_low_pass_on_the_frame_interval() -> None:
    f = FieldIntegrator(0.2)
    assert f("a", 0.5, 0.01) == 0.5                       # starts at the first value
    # a step from 0.5 to 1.5: after t the state is 1.5 - exp(-t / tau), whatever the steps
    uneven = [0.004, 0.013, 0.01, 0.027, 0.006, 0.04]
    for dt in uneven:
        y = f("a", 1.5, dt)
    assert y == pytest.approx(1.5 - math.exp(-sum(uneven) / 0.2), rel=1e-12)
    assert f("b", 7.0, 0.01) == 7.0                       # fields are independent
    assert math.isnan(f("a", math.nan, 0.01))             # NaN passes, state kept
    assert f("a", 1.5, 0.0) == pytest.approx(y)           # no time, no step
    f.reset()
    assert f("a", -3.0, 0.01) == -3.0
    assert FieldIntegrator(0.0)("a", 0.25, 0.01) == 0.25  # off: unchanged
    assert FieldIntegrator(0.0)("a", 0.75, 0.01) == 0.75
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError, match="time constant"):
            FieldIntegrator(bad)


def _run(tau: float, n: int = 200) -> list[np.ndarray]:
    """Energies of the two fields over a stream, reading the processor's `motion_energy`."""
    fp = FrameProcessor(processor_values({"receptive_fields": SPECS, "field_tau_s": tau,
                                          "readout": "energy"}))
    tex = MovingTexture(121, 0.3, 0.3)
    out = []
    for k in range(n):
        res = fp.process(k * 0.01, tex.mono16(k))
        out.append(np.array([e["motion_energy"] for e in res.estimates]))
    return out


def test_processor_reports_the_integrated_energy_and_restarts_it_with_the_pipeline() -> None:
    raw, smooth = np.array(_run(0.0)), np.array(_run(0.2))
    assert processor_values({})["field_tau_s"] == 0.0                  # off by default
    # the same stream: the integrated series is the low-pass of the raw one, frame by frame
    a = 1.0 - math.exp(-0.01 / 0.2)
    ref = raw.copy()
    for k in range(1, len(raw)):
        ref[k] = ref[k - 1] + a * (raw[k] - ref[k - 1])
    np.testing.assert_allclose(smooth, ref, rtol=1e-9, atol=1e-12)
    late = slice(100, None)   # adaptation settled: smoother, same mean
    assert np.std(np.diff(smooth[late, 0])) < 0.5 * np.std(np.diff(raw[late, 0]))
    assert np.mean(smooth[late, 0]) == pytest.approx(np.mean(raw[late, 0]), rel=0.15)

    # a stamp jump restarts the pipeline, and the integration with it (no memory of before)
    fp = FrameProcessor(processor_values({"receptive_fields": SPECS, "field_tau_s": 0.2}))
    fresh = FrameProcessor(processor_values({"receptive_fields": SPECS, "field_tau_s": 0.2}))
    tex = MovingTexture(121, 0.3, 0.3)
    for k in range(50):
        fp.process(k * 0.01, tex.mono16(k))
    after = fp.process(10.0, tex.mono16(50))
    assert after.restarted
    first = fresh.process(10.0, tex.mono16(50))
    assert [e["motion_energy"] for e in after.estimates] == \
        [e["motion_energy"] for e in first.estimates]


def test_field_tau_s_changes_live_without_a_step_and_is_range_checked() -> None:
    fp = FrameProcessor(processor_values({"receptive_fields": SPECS, "field_tau_s": 0.2}))
    tex = MovingTexture(121, 0.3, 0.3)
    for k in range(80):
        before = fp.process(k * 0.01, tex.mono16(k)).estimates[0]["motion_energy"]
    fp.apply({"field_tau_s": 1e-6})             # nearly off: the next energy is the raw one
    nxt = fp.process(0.80, tex.mono16(80)).estimates[0]["motion_energy"]
    ref = FrameProcessor(processor_values({"receptive_fields": SPECS, "field_tau_s": 0.0}))
    for k in range(81):
        raw = ref.process(k * 0.01, tex.mono16(k)).estimates[0]["motion_energy"]
    assert nxt == pytest.approx(raw, rel=1e-6) and nxt != pytest.approx(before, rel=1e-6)
    for bad in (-0.5, 6.0):
        with pytest.raises(ValueError, match="field_tau_s"):
            processor_values({"field_tau_s": bad})


def test_a_calibration_fitted_with_another_integration_is_named_a_mismatch() -> None:
    tau02 = str(find_config("calibration_algorithm5_tau02.yaml"))
    cases = [({}, False),                                          # defaults: 0 and 0
             ({"field_tau_s": 0.2}, True),                         # default file fitted at 0
             ({"field_tau_s": 0.2, "calibration_file": tau02}, False),
             ({"calibration_file": tau02}, True)]
    for overrides, mismatch in cases:
        choice = FrameProcessor(processor_values(overrides)).calibration
        assert choice.source == "file"
        assert choice.integration_mismatch is mismatch, overrides
        assert ("MISMATCH: fitted with field_tau_s" in choice.describe()) is mismatch
    choice = FrameProcessor(processor_values({"field_tau_s": 0.2})).calibration
    assert "fitted with field_tau_s 0 s, running with 0.2 s" in choice.describe()

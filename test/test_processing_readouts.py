"""The readout table (processing/readouts.py): every entry keeps the readout contract
(reset, step on a pipeline output, value, estimate, live changes in two halves), the schema
and the calibration choice follow the table, and the processor is fed through it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros.core.derotation import shift_columns
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.core.schema import SCHEMA_BY_NAME
from ttimpact_ros.processing.estimation import (LEVEL_NAMES, LEVEL_WARNING, Estimate,
                                                direction_agreement,
                                                direction_agreements, level_of, levels_of)
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import PROCESSOR_SCHEMA, processor_values
from ttimpact_ros.processing.readouts import (READOUTS, EnergyReadout, InterpolationReadout,
                                              Readout, calibration_for, readout_class)

DT = 0.01
N_FRAMES = 40


def _texture(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.random((36, 180))
    k = np.ones(5) / 5.0
    x = np.apply_along_axis(lambda r: np.convolve(np.r_[r[-2:], r, r[:2]], k, "valid"), 1, x)
    return (0.3 + 0.4 * x).astype(np.float32)


def _drive(values: dict, n: int = N_FRAMES) -> tuple[Readout, list]:
    """A pipeline and the readout of ``values`` stepped over a texture drifting 0.3 px a
    frame; returns the readout and each frame's values."""
    rfs = parse_receptive_fields(values["receptive_fields"])
    pipe = Pipeline(int(values["algorithm"]), {k: values[k] for k in SCHEMA_BY_NAME}, rfs)
    readout = readout_class(values["readout"])(values, rfs)
    tex, seen = _texture(), []
    for k in range(n):
        readout.step(pipe.step(shift_columns(tex, -0.3 * k), DT), DT)
        seen.append([readout.value(j) for j in range(len(rfs))])
    return readout, seen


@pytest.mark.parametrize("name", sorted(READOUTS))
def test_every_readout_keeps_the_contract(name: str) -> None:
    values = processor_values({"readout": name, "field_tau_s": 0.1})
    readout, seen = _drive(values)
    assert type(readout).name == name and isinstance(readout, Readout)
    # every field is read once the buffers are full, but where the geometry has no
    # translational flow (the ring's fields at the heading and the tail)
    sideways = [not readout.reads_geometry(rf) or abs(math.sin(math.radians(rf.azimuth_deg)))
                > 0.1 for rf in readout.receptive_fields]
    assert np.isfinite(np.asarray(seen[-1])[sideways]).all() and sum(sideways) >= 15
    for j in range(len(readout.receptive_fields)):
        est = readout.estimate(j, 10.0, 1.0)
        assert isinstance(est, Estimate) and est.level in LEVEL_NAMES
        assert 0.0 <= est.confidence <= 1.0
    # reset forgets: on the same step it reads what a fresh readout reads
    readout.reset()
    rfs = readout.receptive_fields
    out = Pipeline(int(values["algorithm"]), {k: values[k] for k in SCHEMA_BY_NAME},
                   rfs).step(_texture(), DT)
    fresh = readout_class(name)(values, rfs)
    readout.step(out, DT)
    fresh.step(out, DT)
    n = len(rfs)
    np.testing.assert_array_equal([readout.value(j) for j in range(n)],
                                  [fresh.value(j) for j in range(n)])
    assert [readout.value(j) for j in range(n)] != seen[-1]


@pytest.mark.parametrize("name", sorted(READOUTS))
@pytest.mark.parametrize("overrides", [{}, {"interp_min_t": 6.0, "warmup_s": 0.0}])
def test_estimates_of_every_field_at_once_equal_each_field_estimate(name: str,
                                                                     overrides: dict) -> None:
    """``Readout.estimates`` (what the processor calls per frame) gives exactly what
    ``estimate`` gives field by field: the same seconds, confidences and levels to the bit,
    through the warm-up's NaN, a receding texture's +inf, the t gate and the warm-up ramp."""
    values = processor_values({"readout": name, **overrides})
    rfs = parse_receptive_fields(values["receptive_fields"])
    pipe = Pipeline(int(values["algorithm"]), {k: values[k] for k in SCHEMA_BY_NAME}, rfs)
    readout = readout_class(name)(values, rfs)
    rng = np.random.default_rng(5)
    tex, n, kinds = _texture(), len(rfs), set()
    for k in range(30):
        shift = -0.3 * k if k < 20 else -6.0 + 0.4 * (k - 20)   # approach, then recede
        readout.step(pipe.step(shift_columns(tex, shift), DT), DT)
        agree = rng.uniform(-1.0, 1.0, n)
        agree[rng.random(n) < 0.2] = np.nan
        running = 0.05 * k
        tti, conf, level = readout.estimates(running, agree)
        assert tti.shape == conf.shape == level.shape == (n,)
        one = [readout.estimate(j, running, float(agree[j])) for j in range(n)]
        np.testing.assert_array_equal(tti, [e.time_to_impact_s for e in one])
        np.testing.assert_array_equal(conf, [e.confidence for e in one])
        np.testing.assert_array_equal(level, [e.level for e in one])
        kinds |= {("nan" if math.isnan(t) else "inf" if math.isinf(t) else "finite")
                  for t in tti}
    assert kinds == {"nan", "inf", "finite"}      # every branch was compared


def test_levels_of_and_direction_agreements_equal_their_scalar_rules() -> None:
    t = np.array([np.nan, 0.0, 0.5, 1.0, 1.0000001, 2.0, 3.0, 5.0, 5.5, np.inf])
    assert levels_of(t, 1.0, 2.0, 5.0).tolist() == [level_of(x, 1.0, 2.0, 5.0) for x in t]
    assert levels_of(t, 2.0, 2.0, 2.0).tolist() == [level_of(x, 2.0, 2.0, 2.0) for x in t]
    # thresholds out of order (a user's file) keep the scalar rule's precedence
    assert levels_of(t, 3.0, 2.0, 1.0).tolist() == [level_of(x, 3.0, 2.0, 1.0) for x in t]
    assert levels_of(np.float64(1.5), 1.0, 2.0, 5.0) == LEVEL_WARNING
    rng = np.random.default_rng(2)
    m, e = rng.uniform(-400.0, 400.0, 500), rng.uniform(-180.0, 180.0, 500)
    m[::7], e[::11] = np.nan, np.nan
    got = direction_agreements(m, e)
    np.testing.assert_array_equal(got, [direction_agreement(a, b) for a, b in zip(m, e)])
    assert np.nanmin(got) >= -1.0 and np.nanmax(got) <= 1.0


def test_the_schema_and_the_calibration_choice_follow_the_table() -> None:
    schema = {p.name: p for p in PROCESSOR_SCHEMA}
    assert tuple(schema["readout"].choices) == tuple(READOUTS)
    for cls in READOUTS.values():
        assert set(cls.keys) <= set(schema), cls.name
    with pytest.raises(ValueError, match=r"unknown readout 'dis' \(choices: energy, "
                                         r"interpolation\)"):
        readout_class("dis")
    values = processor_values()
    rfs = parse_receptive_fields(values["receptive_fields"])
    choice = calibration_for(values, rfs)
    cls = readout_class(values["readout"])
    expect = [rf.name for rf in rfs if cls.reads_geometry(rf) and rf.name not in choice.no_flow]
    assert list(choice.geometry) == expect and len(expect) == 14      # the ring off the gap
    energy = calibration_for({**values, "readout": EnergyReadout.name}, rfs)
    assert energy.geometry == ()


def test_a_batch_step_has_no_photoreceptor_image_for_the_interpolation_readout() -> None:
    values = processor_values({"readout": InterpolationReadout.name})
    rfs = parse_receptive_fields(values["receptive_fields"])
    out = Pipeline(5, {k: values[k] for k in SCHEMA_BY_NAME}, rfs).step(
        np.stack([_texture(), _texture(4)]), DT)
    assert out.photoreceptor is None
    with pytest.raises(ValueError, match="a batch step has none"):
        InterpolationReadout(values, rfs).step(out, DT)


def test_a_live_change_keeps_the_state_it_keeps_and_applies_at_adopt() -> None:
    values = processor_values({"readout": InterpolationReadout.name, "field_tau_s": 0.1})
    readout, _ = _drive(values)
    assert isinstance(readout, InterpolationReadout)
    rfs = readout.receptive_fields
    # a level changes only the curves' levels: the image buffer and the integrator carry over
    change = {"level_monitor_s": 6.0}
    kept = readout.prepared(change, {**values, **change}, rfs)
    assert isinstance(kept, InterpolationReadout)
    assert kept.flow is readout.flow and kept.integrator is readout.integrator
    assert kept.estimators != readout.estimators          # new curves objects
    # an interp_* change builds a new (empty) image buffer; the time constant waits for adopt
    change = {"interp_min_t": 3.0, "field_tau_s": 0.3}
    new = readout.prepared(change, {**values, **change}, rfs)
    assert new.flow is not readout.flow and new.estimators == readout.estimators
    assert readout.integrator.tau_s == pytest.approx(0.1)
    new.adopt(change)
    assert new.integrator.tau_s == pytest.approx(0.3)
    # another readout is another class, sharing the integrator only
    change = {"readout": EnergyReadout.name}
    energy = readout.prepared(change, {**values, **change}, rfs)
    assert type(energy) is EnergyReadout and energy.integrator is readout.integrator


def test_the_processor_reads_through_its_readout() -> None:
    proc = FrameProcessor(processor_values())
    assert isinstance(proc.readout, InterpolationReadout)
    tex = _texture()
    for k in range(N_FRAMES):
        res = proc.process(k * DT, np.round(shift_columns(tex, -0.3 * k) * 4095)
                           .astype(np.uint16))
    for j, e in enumerate(res.estimates):
        v = proc.readout.value(j)
        assert (math.isnan(e["motion_energy"]) and math.isnan(v)) or e["motion_energy"] == v
    proc.apply({"readout": EnergyReadout.name})
    assert type(proc.readout) is EnergyReadout
    assert proc.calibration.geometry == ()

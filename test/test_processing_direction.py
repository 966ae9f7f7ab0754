"""Direction and the heading/tail rule of the processor: every estimate carries the
measured flow direction and its agreement with forward translation; the confidence uses the
agreement; fields near the heading and the tail never report seconds."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ttimpact_ros import sim
from ttimpact_ros.core.calibration import LogisticCalibration, load_calibrations
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.nodes.harness import MovingTexture
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.core.receptive_field import parse_receptive_field
from ttimpact_ros.processing.estimation import (LEVEL_UNKNOWN, Estimator, direction_agreement,
                                                field_in_flow_gap, in_flow_gap)
from ttimpact_ros.processing.processor_schema import processor_values

CURVE = {"calibration_file": "", "calibration.A": 0.0, "calibration.K": 1.0,
         "calibration.B": -1.5, "calibration.C": 1.0, "calibration.Q": 0.4,
         "calibration.V": 1.0, "calibration.max_tti_s": 20.0, "warmup_s": 0.0}


def test_direction_agreement_is_the_cosine() -> None:
    assert direction_agreement(0.0, 0.0) == 1.0
    assert direction_agreement(180.0, 0.0) == -1.0
    assert direction_agreement(-170.0, 170.0) == pytest.approx(math.cos(math.radians(20)))
    assert direction_agreement(60.0, 0.0) == pytest.approx(0.5)
    assert math.isnan(direction_agreement(math.nan, 0.0))
    assert math.isnan(direction_agreement(10.0, math.nan))


def test_flow_gap_around_heading_and_tail() -> None:
    # the measured defaults: #5's interpolation readout blanks only the ring's front and
    # rear, the energy readout's curves (the paper's algorithms) lose their range at 22.5 deg
    assert processor_values({})["min_flow_angle_deg"] == 20.0
    assert processor_values({}, algorithm=4)["min_flow_angle_deg"] == 30.0
    assert in_flow_gap(0.0, 20.0) and in_flow_gap(180.0, 20.0) and in_flow_gap(-170.0, 20.0)
    assert in_flow_gap(19.9, 20.0) and not in_flow_gap(22.5, 20.0)
    assert not in_flow_gap(157.5, 20.0) and in_flow_gap(157.5, 25.0)
    assert not in_flow_gap(90.0, 90.0 - 1e-9) and not in_flow_gap(0.0, 0.0)


def test_confidence_uses_the_agreement_for_seconds_only() -> None:
    cal = LogisticCalibration(A=0.0, K=1.0, B=-1.5, C=1.0, Q=0.4, V=1.0, tti_min=1.0,
                              tti_max=20.0)
    est = Estimator(cal, warmup_s=0.0)
    e = float(cal.tti_to_energy(3.0))
    full = est(e).confidence
    assert full > 0.5
    assert est(e, agreement=0.5).confidence == pytest.approx(0.5 * full)
    assert est(e, agreement=-0.3).confidence == 0.0
    assert est(e, agreement=math.nan).confidence == 0.0
    assert est(e, agreement=-1.0).time_to_impact_s == pytest.approx(3.0)   # seconds unchanged
    # "nothing approaching" claims no motion: its confidence is the warm-up factor alone
    assert math.isinf(est(0.0, agreement=-1.0).time_to_impact_s)
    assert est(0.0, agreement=-1.0).confidence == 1.0


@pytest.mark.parametrize("which", ["shipped", "steep", "rising"])
def test_scalar_inverse_equals_the_curve_inverse(which: str) -> None:
    if which == "shipped":
        path = find_config("calibration_algorithm5.yaml")
        assert path is not None
        cal = load_calibrations(path)["left"]
    elif which == "steep":        # a near-step fit: exp overflows where numpy gives inf
        cal = LogisticCalibration(A=0.0114, K=0.029, B=-30.0, C=1.0, Q=1e-16, V=0.02,
                                  tti_min=2.0, tti_max=9.0)
    else:
        cal = LogisticCalibration(A=0.0, K=1.0, B=1.5, C=1.0, Q=0.4, V=1.0, tti_min=1.0,
                                  tti_max=9.0)
    est = Estimator(cal, max_tti_s=1e9)
    rng = np.random.default_rng(0)
    lo, hi = sorted(cal.energy_asymptotes)
    energies = np.concatenate([rng.uniform(lo - 0.1, hi + 0.1, 5000),
                               np.linspace(lo, hi, 2001),
                               [lo, hi, lo + 1e-12, hi - 1e-12, math.nan, -math.inf]])
    for e in energies:
        want = float(cal.energy_to_tti(e))
        want = math.inf if want > est.max_tti_s else want
        got = est.tti(e)
        if math.isnan(want) or math.isinf(want):
            assert got == want or (math.isnan(got) and math.isnan(want)), (e, want, got)
        else:
            assert got == pytest.approx(want, rel=1e-12), e


def test_heading_and_tail_never_report_seconds() -> None:
    """Even an energy that the curve maps to seconds gives NaN / UNKNOWN / 0 there."""
    specs = ["front:0:0:2:8", "ahead:25:0:2:8", "left:90:0:2:8", "tail:-175:0:2:8"]
    tex = MovingTexture(120, 0.3, 0.3)
    # (#4's magnitude output: energy wherever there is motion, whatever its direction)
    fp = FrameProcessor(processor_values({**CURVE, "receptive_fields": specs}, algorithm=4))
    assert fp.values["min_flow_angle_deg"] == pytest.approx(30.0)
    for k in range(120):
        res = fp.process(k * 0.01, tex.mono16(k))
    by = {e["receptive_field"]: e for e in res.estimates}
    for name in ("front", "ahead", "tail"):
        e = by[name]
        assert e["motion_energy"] > 0.05                       # there is motion ...
        assert math.isnan(e["time_to_impact_s"]) and e["level"] == LEVEL_UNKNOWN
        assert e["confidence"] == 0.0 and math.isnan(e["direction_agreement"])
        assert math.isfinite(e["flow_direction_deg"])          # ... and it is measured
    assert math.isfinite(by["left"]["time_to_impact_s"]) and by["left"]["confidence"] > 0
    # the angle is a parameter: 0 switches the rule off (front still has no expected
    # direction there, so its agreement is NaN and its confidence 0)
    fp = FrameProcessor(processor_values({**CURVE, "receptive_fields": specs,
                                          "min_flow_angle_deg": 0.0}, algorithm=4))
    for k in range(120):
        res = fp.process(k * 0.01, tex.mono16(k))
    by = {e["receptive_field"]: e for e in res.estimates}
    assert math.isfinite(by["ahead"]["time_to_impact_s"])
    assert math.isfinite(by["ahead"]["direction_agreement"])
    assert by["front"]["confidence"] == 0.0


def test_a_live_flow_gap_change_reaches_the_next_frame() -> None:
    """The processor takes each field's flow-gap flag once per field set and gap: a live
    ``min_flow_angle_deg`` (or field) change is in force from the next frame."""
    specs = ["ahead:25:0:2:8", "left:90:0:2:8"]
    tex = MovingTexture(120, 0.3, 0.3)
    fp = FrameProcessor(processor_values({**CURVE, "receptive_fields": specs}, algorithm=4))

    def ahead(k: int) -> dict:
        return {e["receptive_field"]: e for e in fp.process(k * 0.01, tex.mono16(k))
                .estimates}["ahead"]

    for k in range(100):
        e = ahead(k)
    assert math.isnan(e["time_to_impact_s"]) and e["level"] == LEVEL_UNKNOWN
    fp.apply({"min_flow_angle_deg": 20.0})
    e = ahead(100)
    assert math.isfinite(e["time_to_impact_s"]) and math.isfinite(e["direction_agreement"])
    fp.apply({"min_flow_angle_deg": 30.0})
    assert math.isnan(ahead(101)["time_to_impact_s"])


def test_a_looming_field_is_exempt_from_the_heading_rule() -> None:
    """Kind ``looming``: the same window, never blanked at the heading, and its confidence
    not weighted by the (cancelling) mean flow direction."""
    rf = parse_receptive_field("looming/loom:0:0:16:8")
    window = parse_receptive_field("wide:0:0:16:8")
    assert rf.spec() == "looming/loom:0:0:16:8" and parse_receptive_field(rf.spec()) == rf
    assert rf.window()[0] == window.window()[0]
    assert list(rf.window()[1]) == list(window.window()[1])
    assert field_in_flow_gap(window, 30.0) and not field_in_flow_gap(rf, 30.0)
    tex = MovingTexture(120, 0.3, 0.3)
    fp = FrameProcessor(processor_values({**CURVE, "receptive_fields": [rf.spec(),
                                                                        window.spec()]},
                                         algorithm=4))
    assert fp.calibration.no_flow == ("wide",)
    for k in range(120):
        res = fp.process(k * 0.01, tex.mono16(k))
    by = {e["receptive_field"]: e for e in res.estimates}
    assert by["wide"]["level"] == LEVEL_UNKNOWN and by["wide"]["confidence"] == 0.0
    assert math.isnan(by["wide"]["time_to_impact_s"])
    assert math.isfinite(by["loom"]["time_to_impact_s"]) and by["loom"]["confidence"] > 0


@pytest.mark.slow
def test_forward_translation_agrees_and_a_turn_on_the_spot_does_not() -> None:
    """Driving down the corridor, the fields facing the near (right, gravel) wall see the
    wall stream towards the tail (agreement ~ +1); turning clockwise on the spot, the same
    fields see it stream the other way (~ -1), and their seconds lose their confidence."""
    scene = sim.corridor_world()
    values = processor_values({**CURVE})
    sides = [s.split(":")[0] for s in values["receptive_fields"]
             if -135.0 <= float(s.split(":")[1]) <= -45.0]
    assert sides == ["right135", "right112", "right", "right67", "right45"]
    start = sim.Pose2D(2000.0, -300.0, 0.0)       # 450 mm from the right wall

    def drive(pose_at) -> tuple[dict[str, float], float]:
        cam = sim.SimCamera(scene, seed=0)
        fp = FrameProcessor(values)
        agree: dict[str, list[float]] = {n: [] for n in sides}
        conf: list[float] = []
        for k in range(150):
            t = k / 100.0
            res = fp.process(t, cam.capture(pose_at(t), t, k))
            if k >= 50:
                for e in res.estimates:
                    if e["receptive_field"] in sides:
                        agree[e["receptive_field"]].append(e["direction_agreement"])
                        if math.isfinite(e["time_to_impact_s"]):
                            conf.append(e["confidence"])
        return {n: float(np.nanmedian(v)) for n, v in agree.items()}, float(
            np.mean(conf) if conf else 0.0)

    forward, conf_forward = drive(lambda t: sim.Pose2D(start.x_mm + 250.0 * t, start.y_mm))
    assert all(a > 0.8 for a in forward.values()), forward
    spin, conf_spin = drive(lambda t: sim.Pose2D(start.x_mm, start.y_mm, -1.0 * t))
    assert all(a < -0.8 for a in spin.values()), spin
    assert conf_forward > 0.1 and conf_spin < 0.01, (conf_forward, conf_spin)

"""The whole pipeline: the reason the paper exists (contrast invariance with speed
discrimination), presets, batch = single stream, reset, bad input, receptive fields."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pytest

from ttimpact_ros.core import Pipeline, ReceptiveField, paper_receptive_field
from ttimpact_ros.core import pipeline as pipeline_mod
from ttimpact_ros.core.backend import STAGE_CLASSES
from ttimpact_ros.core.geometry import column_of_azimuth
from ttimpact_ros.core.mli import CONTRAST_SOURCES
from ttimpact_ros.core.pipeline import STAGE_NAMES
from ttimpact_ros.core.receptive_field import (RECEPTIVE_FIELD_KINDS, BaseReceptiveField,
                                               parse_receptive_field, parse_receptive_fields)
from ttimpact_ros.core.schema import ALGORITHMS, ParamSet, preset
from ttimpact_ros.core.stimuli import drift, natural_texture
from ttimpact_ros.evaluate.invariance import steady_responses

DT = 0.01
CONTRASTS = (0.05, 0.15, 0.45)
SPEEDS = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5)


def _steady_response(algorithm: int, texture_name: str, *, contrasts: tuple[float, ...],
                     speeds: tuple[float, ...]) -> np.ndarray:
    """Mean receptive-field response over the last 200 of 400 frames, one value per
    (contrast, speed) stream (the tuner's drifting-texture check runs the same streams)."""
    streams = [(texture_name, c, v) for c in contrasts for v in speeds]
    return steady_responses(algorithm, None, streams, n_frames=400, tail=200, dt=DT).reshape(
        len(contrasts), len(speeds))


@pytest.mark.parametrize("algorithm", [4, 5])
@pytest.mark.parametrize("texture_name", ["gravel", "grass", "brick"])
def test_contrast_invariance_of_algorithm_4_versus_the_plain_emd(texture_name: str,
                                                                 algorithm: int) -> None:
    """#4 (the paper's full algorithm) and our #5 (its opponent output) both keep it."""
    r1 = _steady_response(1, texture_name, contrasts=CONTRASTS, speeds=(0.25,))[:, 0]
    r4 = _steady_response(algorithm, texture_name, contrasts=CONTRASTS, speeds=(0.25,))[:, 0]
    ratio1 = r1.max() / r1.min()
    ratio4 = r4.max() / r4.min()
    print(f"\n{texture_name}: contrast {CONTRASTS} -> #1 {np.round(r1, 5)} (max/min {ratio1:.2f}),"
          f" #4 {np.round(r4, 4)} (max/min {ratio4:.2f})")
    # the raw correlator grows with contrast (a linear term from the mean luminance and a
    # quadratic one): 9x the contrast gives about 9x the response
    assert np.all(np.diff(r1) > 0) and ratio1 > 5.0
    # the full algorithm varies far less over the same 9x range
    assert ratio4 < 1.6
    assert ratio4 < ratio1 / 4


@pytest.mark.parametrize("algorithm", [4, 5])
@pytest.mark.parametrize("texture_name", ["gravel", "grass", "brick"])
def test_algorithm_4_still_tells_speeds_apart(texture_name: str, algorithm: int) -> None:
    r4 = _steady_response(algorithm, texture_name, contrasts=(0.15,), speeds=SPEEDS)[0]
    print(f"\n{texture_name}: speed {SPEEDS} px/frame -> #4 {np.round(r4, 4)}")
    # monotonic in speed up to 0.5 px/frame; a constant-output pipeline fails here
    assert np.all(np.diff(r4) > 0)
    assert r4[-1] / r4[0] > 3.0


def test_presets_switch_stages_off_in_one_pipeline() -> None:
    frame = np.full((36, 180), 0.5, np.float32)
    present = {}
    for alg in ALGORITHMS:
        out = Pipeline(alg, record_stages=True).step(frame, DT)
        present[alg] = set(out.stages)
        assert set(out.stages) <= set(STAGE_NAMES)
    assert "photoreceptor" not in present[1] and "lamina" not in present[1]
    assert {"photoreceptor", "lamina"} <= present[2] and "motion_gain" not in present[2]
    assert "motion_gain" in present[3] and "contrast_gain" not in present[3]
    assert {"motion_gain", "contrast_gain"} <= present[4] and present[5] == present[4]
    assert preset(1)["emd_highpass_enabled"] is False and preset(2)["emd_highpass_enabled"]
    with pytest.raises(ValueError, match="algorithm must be one of"):
        Pipeline(max(ALGORITHMS) + 1)


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    return list(drift(natural_texture("gravel"), 0.2 + 0.05 * seed, n, contrast=0.3))


def test_batch_and_single_streams_give_the_same_numbers() -> None:
    streams = [_frames(30, s) for s in range(3)]
    singles = [Pipeline(4).run(s, DT)["left"] for s in streams]
    batch = Pipeline(4)
    got = []
    for i in range(30):
        out = batch.step(np.stack([s[i] for s in streams]), DT)
        assert out.receptive_fields["left"].shape == (3,)
        got.append(out.receptive_fields["left"])
    np.testing.assert_allclose(np.array(got).T, np.array(singles), rtol=1e-5, atol=1e-9)


def test_reset_restores_the_initial_state() -> None:
    frames = _frames(25)
    p = Pipeline(4)
    first = p.run(frames, DT)["left"]
    p.run(_frames(10, 2), DT)
    p.reset()
    np.testing.assert_array_equal(p.run(frames, DT)["left"], first)
    assert p.frames == 25


def test_jittered_dt_is_used() -> None:
    frames = _frames(40)
    a = Pipeline(4).run(frames, DT)["left"]
    b = Pipeline(4).run(frames, [DT * 2] * 40)["left"]  # decimation doubles dt
    assert not np.allclose(a, b)


BAD_INPUTS = [
    (np.full((36, 180), np.nan, np.float32), DT, "NaN or inf"),
    (np.full((36, 180), np.inf, np.float32), DT, "NaN or inf"),
    (np.zeros((36, 180), np.uint16), DT, "dtype must be floating"),
    (np.zeros((36,), np.float32), DT, "must be \\(rows, cols\\)"),
    (np.zeros((2, 36, 180, 1), np.float32), DT, "must be \\(rows, cols\\)"),
    (np.zeros((2, 2), np.float32), DT, "too small"),
    (np.full((36, 180), 4095.0, np.float32), DT, "in \\[0, 1\\]"),
    (np.zeros((36, 180), np.float32), 0.0, "dt = 0.0 s is outside"),
    (np.zeros((36, 180), np.float32), -0.01, "is outside"),
    (np.zeros((36, 180), np.float32), float("nan"), "is outside"),
    (np.zeros((36, 180), np.float32), 1e6, "is outside"),
    (np.zeros((36, 180), np.float32), "soon", "dt must be a number"),
    (np.zeros((18, 90), np.float32), DT, "differs from the stream"),
    ([[0.5] * 180] * 36, DT, "numpy array"),
]


@pytest.mark.parametrize("frame,dt,message", BAD_INPUTS)
def test_bad_input_raises_and_leaves_state_unchanged(frame: object, dt: object, message: str) -> None:
    good = _frames(12)
    ref = Pipeline(4)
    expected = ref.run(good, DT)["left"]
    p = Pipeline(4)
    p.run(good[:6], DT)
    with pytest.raises(ValueError, match=message):
        p.step(frame, dt)  # type: ignore[arg-type]
    got = p.run(good[6:], DT)["left"]
    np.testing.assert_array_equal(got, expected[6:])


def test_set_params_is_validated_all_or_nothing_and_takes_effect() -> None:
    frames = _frames(30)
    p = Pipeline(4)
    with pytest.raises(ValueError, match="'lmc_gain' = -1.0 is out of range"):
        p.set_params(emd_tau_s=0.02, lmc_gain=-1.0)
    assert p.params["emd_tau_s"] == preset(4)["emd_tau_s"]  # nothing half-applied
    base = p.run(frames, DT)["left"]
    p.reset()
    p.set_params(emd_tau_s=0.01)
    changed = p.run(frames, DT)["left"]
    assert not np.allclose(base, changed)
    with pytest.raises(ValueError, match="unknown parameter 'emd_tau'"):
        Pipeline(4, {"emd_tau": 1.0})
    assert Pipeline(4, ParamSet.for_algorithm(2)).params["contrast_adaptation_enabled"] is False


def test_outputs_and_stages_have_the_documented_shapes() -> None:
    p = Pipeline(4, record_stages=True)
    out = p.step(np.full((36, 180), 0.5, np.float32), DT)
    assert out.lptc.shape == (36, 180) and out.lptc.dtype == np.float32
    assert isinstance(out.receptive_fields["left"], float)
    for name in ("photoreceptor", "lamina", "emd_h", "emd_v", "mli_magnitude"):
        assert out.stages[name].shape == (36, 180)
    assert Pipeline(4).step(np.full((36, 180), 0.5, np.float32), DT).stages == {}


def test_paper_receptive_field_window() -> None:
    rows, cols = paper_receptive_field().window()
    assert (rows.start, rows.stop) == (22, 30)  # 8 rows centred on the horizon (25.09)
    assert list(cols) == [89, 90]                # the left perpendicular
    rows, cols = ReceptiveField("right", -90, 0, 2, 8).window()
    assert list(cols) == [179, 0]                # wraps the seam
    lptc = np.zeros((36, 180), np.float32)
    lptc[22:30, 89:91] = 2.0
    assert paper_receptive_field().mean(lptc) == pytest.approx(2.0)
    rf = ReceptiveField.parse("front:0:10:4:6")
    assert (rf.azimuth_deg, rf.elevation_deg, rf.width_px, rf.height_px) == (0, 10, 4, 6)
    assert ReceptiveField.parse(rf.spec()) == rf
    with pytest.raises(ValueError, match="non-numeric"):
        ReceptiveField.parse("x:left")
    with pytest.raises(ValueError, match="height_px must be an integer"):
        ReceptiveField("x", 0, 0, 2, 99)
    with pytest.raises(ValueError, match="unique"):
        Pipeline(4, receptive_fields=[rf, rf])


def test_large_batches_run_in_chunks_with_the_same_numbers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pipeline_mod, "BATCH_CHUNK", 2)
    streams = [_frames(12, s) for s in range(5)]
    singles = [Pipeline(4).run(s, DT)["left"] for s in streams]
    batch = Pipeline(4, record_stages=True)
    got = []
    for i in range(12):
        out = batch.step(np.stack([s[i] for s in streams]), DT)
        assert out.lptc.shape == (5, 36, 180) and out.stages["lamina"].shape == (5, 36, 180)
        got.append(out.receptive_fields["left"])
        if i == 5:  # a live parameter change reaches every chunk
            batch.set_params(lptc_cutoff_hz=3.0)
    expected_changed = []
    for s in streams:
        p = Pipeline(4)
        trace = list(p.run(s[:6], DT)["left"])
        p.set_params(lptc_cutoff_hz=3.0)
        trace += list(p.run(s[6:], DT)["left"])
        expected_changed.append(trace)
    np.testing.assert_allclose(np.array(got).T, np.array(expected_changed), rtol=1e-5, atol=1e-9)
    assert not np.allclose(np.array(expected_changed), np.array(singles))
    batch.reset()
    assert batch.frames == 0


def test_recorded_stage_names_come_from_the_stage_classes() -> None:
    assert STAGE_NAMES == (
        "photoreceptor", "pr_adaptation", "lamina", "emd_h", "emd_v", "emd_delay",
        "contrast_gain", "motion_gain", "mli_magnitude", "lptc",
    )
    assert STAGE_NAMES == tuple(n for cls in STAGE_CLASSES for n in cls.outputs)


@pytest.mark.parametrize("choice", sorted(CONTRAST_SOURCES))
def test_each_contrast_source_reads_the_signal_its_table_entry_names(choice: int) -> None:
    # the intensity source of eq. 10-12 is the recorded output the table names: feeding
    # that recorded image to a fresh MLI reproduces the pipeline's contrast gain
    frames = _frames(3)
    p = Pipeline(4, {"ca_source": choice}, record_stages=True, backend="numpy")
    probe = Pipeline(4, {"ca_source": choice}, backend="numpy").mli
    for f in frames:
        out = p.step(f, DT)
        probe.step(out.stages["emd_h"], out.stages["emd_v"], dt=DT, params=p.params,
                   contrast_source=out.stages[CONTRAST_SOURCES[choice].signal])
        np.testing.assert_array_equal(probe.last["contrast_gain"], out.stages["contrast_gain"])
    assert CONTRAST_SOURCES[choice].signal in STAGE_NAMES


def test_receptive_field_kinds_and_spec_forms() -> None:
    assert RECEPTIVE_FIELD_KINDS["window"] is ReceptiveField
    rf = ReceptiveField("left", 90.0, 0.0, 2, 8)
    # today's form is the default kind; the explicit "kind/" prefix gives the same field
    assert parse_receptive_field("left:90:0:2:8") == rf
    assert parse_receptive_field(" window / left : 90:0:2:8") == rf
    assert parse_receptive_field("left:90") == rf
    assert rf.spec() == "left:90:0:2:8" and ReceptiveField.parse(rf.spec()) == rf
    assert isinstance(rf, BaseReceptiveField)
    with pytest.raises(ValueError, match="unknown kind 'disc'"):
        parse_receptive_field("disc/left:90")
    with pytest.raises(ValueError, match="must be 'name:azimuth_deg"):
        parse_receptive_field("left")
    # the list: at least one, unique names, ready-made fields pass through
    assert parse_receptive_fields(["front:0", rf])[1] is rf
    with pytest.raises(ValueError, match="at least one"):
        parse_receptive_fields([])
    with pytest.raises(ValueError, match="unique"):
        parse_receptive_fields(["a:0", "window/a:10"])
    with pytest.raises(ValueError, match="list of specs"):
        parse_receptive_fields("left:90")
    with pytest.raises(ValueError, match="at least one"):
        Pipeline(4, receptive_fields=[])
    assert Pipeline(4, receptive_fields=["front:0:10:4:6"]).receptive_fields[0].width_px == 4


def test_a_new_receptive_field_kind_is_a_class_and_a_table_entry(
        monkeypatch: pytest.MonkeyPatch) -> None:
    class Column(BaseReceptiveField):
        """Every row of one column (a test kind)."""

        kind = "column"

        def __init__(self, name: str, azimuth_deg: float) -> None:
            self.name, self.azimuth_deg, self.elevation_deg = name, azimuth_deg, 0.0

        @classmethod
        def from_spec(cls, parts: Sequence[str], spec: str) -> "Column":
            return cls(parts[0], float(parts[1]))

        def spec_fields(self) -> tuple[str, ...]:
            return (f"{self.azimuth_deg:g}",)

        def mean(self, lptc: np.ndarray) -> float | np.ndarray:
            col = round(column_of_azimuth(self.azimuth_deg, lptc.shape[-1])) % lptc.shape[-1]
            value = lptc[..., col].mean(axis=-1, dtype=np.float64)
            return float(value) if lptc.ndim == 2 else value

    monkeypatch.setitem(RECEPTIVE_FIELD_KINDS, "column", Column)
    col = parse_receptive_field("column/c0:-90")
    assert isinstance(col, Column) and col.spec() == "column/c0:-90"
    out = Pipeline(4, receptive_fields=[col, "left:90"]).step(np.full((36, 180), 0.5,
                                                                      np.float32), DT)
    assert set(out.receptive_fields) == {"c0", "left"}

"""Scene families: definitions, textures, sensor, cache keys, and the
per-family evaluation on a small rendered family (#5 reads a still camera as CLEAR, #4 does
not)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ttimpact_ros.evaluate import families as F
from ttimpact_ros.evaluate.frames import recording_key
from ttimpact_ros.sim.experiment import background_by_name, rail_velocity
from ttimpact_ros.sim.sensor import frame_rng
from ttimpact_ros.tools.families import table


def test_every_family_is_small_and_named_uniquely() -> None:
    names = []
    for fam in F.FAMILIES.values():
        recs = fam.recordings()
        assert 12 <= len(recs) <= 30, fam.name
        quick = fam.recordings(quick=True)
        assert 6 <= len(quick) < len(recs)
        assert {r.name for r in quick} <= {r.name for r in recs}      # same cache entries
        assert len({r.tti_s for r in quick}) >= 3                     # Gadj needs groups
        names += [r.name for r in recs]
    assert len(names) == len(set(names))
    assert set(F.TUNED_ON) | set(F.HELD_OUT) == set(F.FAMILIES)
    assert not set(F.TUNED_ON) & set(F.HELD_OUT)


def test_families_cover_what_the_issue_names() -> None:
    fams = F.FAMILIES
    assert fams["dim10"].exposure == pytest.approx(0.1)       # lighting over 10x
    assert fams["noise2x"].noise == 2.0                         # sensor noise 1-2x
    dists = {r.distance_mm for f in fams.values() for r in f.recordings()}
    assert min(dists) == 200 and 800 in dists                   # distances 200-800 mm
    assert fams["short3s"].recordings()[0].adaptation_frames == round(3.0 * 100.027)
    textures = {f.target_texture for f in fams.values()}
    assert {"pink", "ridges:40", "coarse:25", "photo:grass", "photo:brick"} <= textures


def test_cache_key_covers_the_family_parameters() -> None:
    base = F.FAMILIES["brick"].recordings()[0]
    keys = {recording_key(base)}
    for change in (dict(target_texture="pink"), dict(exposure=0.5), dict(noise=1.5),
                   dict(family="other")):
        keys.add(recording_key(dataclasses.replace(base, **change)))
    assert len(keys) == 5
    assert "texture_version=" in repr(base)
    with pytest.raises(ValueError, match="unknown target texture"):
        F.FamilyRecording(400, 100.0, background_by_name("white"), target_texture="plaid")


def _grey(skin) -> np.ndarray:
    """A skin's reflectances as float64 (the ink model is monotonic: spectra compare)."""
    return np.asarray(skin.data, np.float64)


def test_synthetic_textures_share_the_bark_contrast_but_not_its_spectrum() -> None:
    bark = _grey(F.target_skin("bark"))
    skins = {t: _grey(F.target_skin(t)) for t in ("ridges:40", "coarse:25", "pink")}
    for t, s in skins.items():
        # same ink model and grey statistics: mean reflectance within 5 %, RMS within 20 %
        assert abs(s.mean() / bark.mean() - 1) < 0.05, t
        assert abs(s.std() / bark.std() - 1) < 0.2, t
    ridge_row = skins["ridges:40"][600] - skins["ridges:40"][600].mean()
    spec = np.abs(np.fft.rfft(ridge_row))
    assert int(np.argmax(spec)) == 7                 # 7 periods around the 282.7 mm pipe

    def high_share(img: np.ndarray) -> float:         # energy above 1/20 cycles/mm
        p = np.abs(np.fft.rfft(img - img.mean(), axis=1)) ** 2
        f = np.fft.rfftfreq(img.shape[1])
        return float(p[:, f > 0.05].sum() / p.sum())
    assert high_share(skins["coarse:25"]) < 1e-3 < high_share(skins["pink"])


def test_family_sensor_scales_the_noise_not_the_signal() -> None:
    radiance = np.full((200, 200), 0.3, np.float32)
    stds, means = [], []
    for k in (1.0, 2.0):
        raw = F.family_sensor(1.0, k).expose(radiance, frame_rng(0, 0)).astype(float)
        means.append(raw.mean())
        stds.append(raw.std())
    assert means[1] == pytest.approx(means[0], rel=0.01)
    assert stds[1] / stds[0] == pytest.approx(2.0, rel=0.05)
    dim = F.family_sensor(0.1).expose(radiance, None).astype(float).mean()
    assert dim == pytest.approx(0.1 * means[0], rel=0.02)
    with pytest.raises(ValueError, match="must be > 0"):
        F.family_sensor(0.0)


def test_a_family_changes_only_the_target_in_the_rendered_frame() -> None:
    bark = F.FamilyRecording(400, 100.0, background_by_name("middle grey"), family="a")
    ridges = F.FamilyRecording(400, 100.0, background_by_name("middle grey"), family="b",
                               target_texture="ridges:40")
    k = int(round(bark.crossing_frame))
    fb = bark.simulation(noise=False).frame(k).astype(float)
    fr = ridges.simulation(noise=False).frame(k).astype(float)
    diff = np.abs(fb - fr).max(axis=0)                  # per column
    assert diff[88:92].max() > 20                       # the target at the left perpendicular
    assert diff[:60].max() == 0 and diff[120:].max() == 0


def _tiny_family() -> F.Family:
    configs = tuple((200.0, rail_velocity(v), False, tti)
                    for v, tti in ((127.98, 1.563), (85.32, 2.344)))
    return F.Family("tiny", "test family", "test", configs, adaptation_s=1.0,
                    backgrounds=("black", "white"), travel_mm=550.0, target_x_mm=350.0,
                    post_s=0.3)


@pytest.fixture(scope="module")
def tiny_eval(tmp_path_factory):
    return F.family_evaluation(_tiny_family(), cache_dir=tmp_path_factory.mktemp("cache"))


def test_family_report_of_a_still_camera_and_the_target(tiny_eval) -> None:
    r5 = F.evaluate_family(tiny_eval, 5)
    r4 = F.evaluate_family(tiny_eval, 4)
    for r in (r5, r4):
        assert r["n_recordings"] == 4 and r["calibrated"]
        assert r["tti_groups"] == [1.563, 2.344]
        assert r["stationary_frames"] == 4 * 50
        assert r["cover_frames"] > 0
        assert 0.0 <= r["within_25pct"] <= 1.0 and 0.0 <= r["peak_within_25pct"] <= 1.0
    # the reason #5 exists: a still camera reads CLEAR with its shipped calibration, #4's
    # noise floor reads inside its calibrated range
    assert r5["stationary_clear_rate"] == 1.0 and r5["stationary_inf_rate"] == 1.0
    assert r4["stationary_clear_rate"] < 0.5
    assert r5["no_motion_median"] < 0.1 * r4["no_motion_median"]
    # the closer (shorter-TTI) target responds more: monotonic medians
    assert r5["monotonic"] and r5["target_medians"][0] > r5["target_medians"][1]
    # one consecutive pair: the geometric mean of D is that D (> 1: separated), while its
    # confidence interval, hence Gadj, needs more pairs
    assert r5["g_raw"] > 1 and math.isnan(r5["gadj"])


def test_uncalibrated_report_has_no_seconds(tiny_eval) -> None:
    r = F.evaluate_family(tiny_eval, 3)          # no calibration is shipped for #3
    assert not r["calibrated"]
    assert math.isnan(r["stationary_clear_rate"]) and math.isnan(r["within_25pct"])
    assert isinstance(r["monotonic"], bool)


def test_fitted_calibration_recovers_a_known_curve() -> None:
    shipped = F.calibration_for(5)
    assert shipped is not None
    tti = np.repeat([1.563, 2.344, 3.125, 4.688, 6.251, 9.376], 3)
    rng = np.random.default_rng(0)
    energy = shipped.tti_to_energy(tti) * (1 + 0.01 * rng.standard_normal(tti.size))
    curve = F.fit_calibration(tti, energy)
    for t in (1.563, 3.125, 9.376):
        assert float(curve.energy_to_tti(shipped.tti_to_energy(t))) == pytest.approx(t, rel=0.05)
    with pytest.raises(ValueError, match="2 TTI groups cannot determine"):
        F.fit_calibration([1.563, 1.563, 2.344, 2.344], [0.07, 0.071, 0.05, 0.051])


def test_table_marks_tuned_on_and_held_out(tiny_eval) -> None:
    r = F.evaluate_family(tiny_eval, 5)
    r.update(split="held-out", axis="test")
    text = table({"families": {"tiny": r, "tiny2": dict(r, split="tuned-on")}})
    rows = [ln for ln in text.splitlines() if ln.startswith("| tiny")]
    assert len(rows) == 2 and "held-out" in rows[0] and "tuned-on" in rows[1]
    assert "1.563 s:" in text


def test_unknown_family_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="unknown family 'nope'"):
        F.evaluate_families(5, families=["nope"])


def test_the_interpolation_readout_reads_the_rail_seconds_from_the_geometry(tiny_eval) -> None:
    ro = F.FieldReadout.default()
    assert ro.receptive_field.spec() == "left:90:0:6:12"   # the processor's default window
    assert ro.tti(0.5) == pytest.approx(2.0) and ro.tti(0.0) == math.inf
    ev = F.family_evaluation(_tiny_family(), cache_dir=tiny_eval.store.root.parent,
                             receptive_fields=(ro.receptive_field,))
    r = F.evaluate_family(ev, 5, readout=ro)
    assert r["calibrated"] and r["stationary_frames"] == 4 * 50
    # the response is the rate 1 / seconds: the nearer target's is higher, and each TTI
    # group's median peak rate is its inverse time within 25 % -- no curve was fitted
    assert r["monotonic"] and r["target_medians"][0] > r["target_medians"][1]
    for t, m in zip(r["tti_groups"], r["target_medians"]):
        assert 1.0 / m == pytest.approx(t, rel=0.25)
    assert r["peak_within_25pct"] >= 0.75
    assert r["within_25pct"] > 0.5
    with pytest.raises(ValueError, match="no 'nope'"):
        F.FieldReadout.default(field="nope")
    with pytest.raises(ValueError, match="ring fields, not looming ones"):
        F.FieldReadout.default(spec="looming/ahead:0:0:16:8")
    assert F.FieldReadout.default(spec="left:90:0:2:8").width_px == 2
    with pytest.raises(ValueError, match="passes azimuth 90"):
        F.evaluate_families(5, families=["grass"], readout="interpolation",
                            field_spec="right:-90:0:2:8")
    with pytest.raises(ValueError, match=r"unknown readout .dis. \(choices: energy, interpolation\)"):
        F.evaluate_families(5, families=["grass"], readout="dis")

"""A calibration maps the energies of one pipeline: files record the algorithm and pipeline
parameters they were fitted with (``metadata.pipeline``), and a processor running other values
says MISMATCH (processing/estimation.py, "Provenance")."""
from __future__ import annotations

from pathlib import Path

import pytest

from ttimpact_ros.core.calibration import (LogisticCalibration, load_calibration_file,
                                           save_calibrations)
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.core.receptive_field import AHEAD_LOOMING_SPEC, ring_specs
from ttimpact_ros.core.schema import SCHEMA_BY_NAME
from ttimpact_ros.processing import FrameProcessor
from ttimpact_ros.processing.estimation import (differing_parameters, pipeline_provenance,
                                                resolve_calibration, same_parameter_value)
from ttimpact_ros.processing.processor_schema import processor_values, read_parameter_file
from ttimpact_ros.tools import calibrate

SPECS = ["left:90:0:2:8", "right:-90:0:2:8"]
#: the energy readout, whose curves these files hold (the default ring reads the geometry)
ENERGY = {"readout": "energy"}
CURVE = LogisticCalibration(A=0.0, K=0.3, B=-0.6, C=1.0, Q=4.0, V=1.0, tti_min=1.0,
                            tti_max=8.0)


def _file(tmp_path: Path, name: str, pipeline: dict | None) -> str:
    meta = {} if pipeline is None else {"pipeline": pipeline}
    out = tmp_path / name
    save_calibrations(out, {"left": CURVE, "right": CURVE}, metadata=meta)
    return str(out)


def test_provenance_is_the_algorithm_and_every_pipeline_parameter() -> None:
    v = processor_values({"emd_tau_s": 0.1})
    p = pipeline_provenance(v)
    assert set(p) == {"algorithm", *SCHEMA_BY_NAME}
    assert p["algorithm"] == 5 and p["emd_tau_s"] == 0.1
    assert "field_tau_s" not in p and "receptive_fields" not in p    # node parameters
    assert same_parameter_value(0.1, 0.1 * (1 + 1e-12))               # a YAML round trip
    assert not same_parameter_value(0.1, 0.1001)
    assert not same_parameter_value(True, 1) and same_parameter_value("opponent", "opponent")


def test_a_file_fitted_with_other_pipeline_values_is_named_a_mismatch(tmp_path: Path) -> None:
    path = _file(tmp_path, "cal.yaml", pipeline_provenance(processor_values()))
    same = FrameProcessor(processor_values({**ENERGY, "receptive_fields": SPECS,
                                            "calibration_file": path})).calibration
    assert same.pipeline_mismatch == () and not same.mismatch
    assert "MISMATCH" not in same.describe()
    other = FrameProcessor(processor_values({**ENERGY, "receptive_fields": SPECS, "calibration_file": path,
                                             "emd_tau_s": 0.1, "lmc_gain": 3.0})).calibration
    names = [k for k, _, _ in other.pipeline_mismatch]
    assert names == [k for k in SCHEMA_BY_NAME if k in ("emd_tau_s", "lmc_gain")]
    fitted = dict((k, f) for k, f, _ in other.pipeline_mismatch)["emd_tau_s"]
    assert fitted == pytest.approx(processor_values()["emd_tau_s"])
    assert other.mismatch and not other.integration_mismatch
    text = other.describe()
    assert "MISMATCH: fitted with another pipeline: " in text and "(seconds off)" in text
    assert f"emd_tau_s {fitted:.4g} (running 0.1)" in text
    # another algorithm is another pipeline (its preset switches, its tuned values)
    algo4 = resolve_calibration(processor_values({"algorithm": 4, "receptive_fields": SPECS,
                                                  "calibration_file": path}), ["left"])
    assert "algorithm" in [k for k, _, _ in algo4.pipeline_mismatch]
    # read from the geometry, no field maps energy through a curve: nothing can be off
    geo = FrameProcessor(processor_values({"receptive_fields": SPECS, "calibration_file": path,
                                           "emd_tau_s": 0.1})).calibration
    assert geo.geometry == ("left", "right") and not geo.in_use
    assert geo.pipeline_mismatch == () and not geo.mismatch


def test_a_live_change_makes_the_mismatch_and_undoing_it_clears_it(tmp_path: Path) -> None:
    path = _file(tmp_path, "cal.yaml", pipeline_provenance(processor_values()))
    fp = FrameProcessor(processor_values({**ENERGY, "receptive_fields": SPECS, "calibration_file": path}))
    assert not fp.calibration.mismatch
    fp.apply({"emd_tau_s": 0.2})
    assert [k for k, _, _ in fp.calibration.pipeline_mismatch] == ["emd_tau_s"]
    fp.apply({"emd_tau_s": processor_values()["emd_tau_s"]})
    assert not fp.calibration.mismatch


def test_a_file_without_provenance_is_not_checked(tmp_path: Path) -> None:
    path = _file(tmp_path, "old.yaml", None)
    choice = FrameProcessor(processor_values({"receptive_fields": SPECS, "calibration_file": path,
                                              "emd_tau_s": 0.1})).calibration
    assert choice.fitted_pipeline is None and not choice.mismatch


def test_the_shipped_calibrations_record_the_pipeline_they_map() -> None:
    """The default processor runs its own file without a mismatch; #5's alternative files (for
    field_tau_s 0.2; for a ring of 10 x 12 windows) were fitted with the same pipeline."""
    default = FrameProcessor(processor_values()).calibration
    assert default.fitted_pipeline is not None and not default.mismatch, default.describe()
    for name in ("calibration_algorithm5.yaml", "calibration_algorithm5_tau02.yaml",
                 "calibration_algorithm5_ring10x12.yaml"):
        _, meta = load_calibration_file(find_config(name))
        assert differing_parameters(meta["pipeline"],
                                    pipeline_provenance(processor_values())) == [], name
        # fitted without input pooling (the older files predate the parameter): they hold
        # for it off, and only off
        assert meta["pipeline"].get("pr_pool_fwhm_px", 0.0) == 0.0
        assert differing_parameters(meta["pipeline"], pipeline_provenance(processor_values(
            {"pr_pool_fwhm_px": 4.71}))) == ["pr_pool_fwhm_px"], name
    pooled = FrameProcessor(processor_values({"pr_pool_fwhm_px": 4.71})).calibration
    assert pooled.mismatch and "pr_pool_fwhm_px" in pooled.describe()
    tau02 = FrameProcessor(processor_values({
        "field_tau_s": 0.2,
        "calibration_file": str(find_config("calibration_algorithm5_tau02.yaml"))})).calibration
    assert not tau02.mismatch, tau02.describe()
    # the wide ring's file holds with its parameter file -- and names every measured field a
    # mismatch on the default 2 x 8 ring
    wide = read_parameter_file(find_config("processor_ring10x12.yaml"))
    assert wide["receptive_fields"] == ring_specs(16, 10, 12) + [AHEAD_LOOMING_SPEC]
    fitted = FrameProcessor(processor_values(wide)).calibration
    assert fitted.source == "file" and fitted.path.endswith("calibration_algorithm5_ring10x12.yaml")
    assert not fitted.mismatch and fitted.uncalibrated == [], fitted.describe()
    energy = read_parameter_file(find_config("processor_energy.yaml"))
    assert energy["readout"] == "energy" and energy["receptive_fields"] == \
        ring_specs() + [AHEAD_LOOMING_SPEC]
    assert not FrameProcessor(processor_values(energy)).calibration.mismatch
    narrow = FrameProcessor(processor_values({**energy,
                                              "calibration_file": wide["calibration_file"]}))
    assert len([m for m in narrow.calibration.mismatched if m.startswith("receptive_fields:")]) \
        == 10                                              # the ring's measured fields
    # the default ring is read from the geometry: the 10 x 12 file's curves do not apply to
    # it, only to the looming field, whose window is the file's
    geo = FrameProcessor(processor_values({"calibration_file": wide["calibration_file"]}))
    assert len(geo.calibration.geometry) == 14 and not geo.calibration.mismatch   # measured


def test_merging_into_a_file_of_another_pipeline_is_refused(tmp_path: Path) -> None:
    mine = pipeline_provenance(processor_values())
    path = Path(_file(tmp_path, "cal.yaml", {**mine, "emd_tau_s": 0.1}))
    with pytest.raises(ValueError, match=r"other pipeline parameters \(emd_tau_s\)"):
        calibrate._merged(path, {"left": CURVE}, {"pipeline": mine})
    ok = Path(_file(tmp_path, "same.yaml", mine))
    assert set(calibrate._merged(ok, {"extra": CURVE}, {"pipeline": mine})) == \
        {"left", "right", "extra"}


def test_a_curve_fitted_on_another_window_is_named_a_mismatch() -> None:
    """The shipped ring was fitted on 2 x 8 windows: a wider ``left`` averages other energies
    (more texture, less noise), so its seconds are off too -- said per field."""
    cal = str(find_config("calibration_algorithm5.yaml"))
    same = FrameProcessor(processor_values({**ENERGY, "receptive_fields": SPECS,
                                            "calibration_file": cal})).calibration
    assert same.fitted_windows is not None and same.window_mismatch == () and not same.mismatch
    wide = FrameProcessor(processor_values({**ENERGY, "calibration_file": cal, "receptive_fields": [
        "left:90:0:6:8", "right:-90:0:2:8", "other:60:0:2:8"]})).calibration
    assert wide.window_mismatch == (("left", "left:90:0:2:8", "left:90:0:6:8"),)
    assert wide.mismatch and wide.mismatched == ["receptive_fields:left"]
    assert "MISMATCH: fitted on other windows: left (fitted left:90:0:2:8, running " \
        "left:90:0:6:8) (seconds off)" in wide.describe()
    assert wide.uncalibrated == ["other"]                  # no curve: UNKNOWN, not a mismatch
    wider = FrameProcessor(processor_values({**ENERGY, "receptive_fields": [
        "looming/ahead:0:0:20:8"], "calibration_file": cal})).calibration
    assert wider.window_mismatch == (("ahead", "looming/ahead:0:0:16:8",
                                      "looming/ahead:0:0:20:8"),)


def test_a_shipped_alternative_is_found_by_its_documented_path_from_anywhere(tmp_path: Path,
                                                                              monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)                       # not the repository root
    choice = resolve_calibration(processor_values({
        "calibration_file": "config/calibration_algorithm5_tau02.yaml"}), ["left"])
    assert choice.source == "file" and Path(choice.path) == find_config(
        "calibration_algorithm5_tau02.yaml") and choice.curves["left"] is not None
    with pytest.raises(ValueError, match="no_such.yaml"):
        resolve_calibration(processor_values({}) | {"calibration_file": "config/no_such.yaml"},
                            ["left"])

"""The DIS reference's settings (evaluate/dis.py: ``DisSettings``, gap, signed flow projection,
wrap) and their provenance in a calibration file (``metadata.dis_flow``)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from ttimpact_ros.core import geometry
from ttimpact_ros.core.calibration import LogisticCalibration, save_calibrations
from ttimpact_ros.core.config_files import find_config
from ttimpact_ros.core.derotation import yaw_columns
from ttimpact_ros.evaluate.closed_loop.dis_reference import (default_dis_calibration_path,
                                                             load_dis_calibration)
from ttimpact_ros.evaluate.dis import (DisFlow, DisSettings, dis_settings_of,
                                       translation_sign)

SCALE = 1.0 / 4095


def _texture(seed: int, width: int = 180) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.integers(0, 4096, (36, width)).astype(np.float32), (0, 0), 2.0)


def _column(az_deg: float) -> int:
    return int(round(float(geometry.column_of_azimuth(az_deg)))) % geometry.N_COLS


def test_translation_sign_follows_forward_motion() -> None:
    """Driving forward, points move from the heading to the tail: azimuth grows on the left,
    falls on the right; columns run against azimuth, so left columns flow to smaller
    columns (-1) and right columns to larger (+1)."""
    s = translation_sign(geometry.N_COLS)
    assert s.shape == (geometry.N_COLS,) and s.dtype == np.float32
    assert s[_column(90.0)] == -1.0 and s[_column(45.0)] == -1.0
    assert s[_column(-90.0)] == 1.0 and s[_column(-135.0)] == 1.0
    # every column: the sign of d(column)/dt = -(d azimuth/dt) / 2 deg, with
    # d azimuth/dt proportional to sin(azimuth) for forward translation
    az = np.radians(np.asarray(geometry.azimuth_of_column(np.arange(geometry.N_COLS)), float))
    np.testing.assert_array_equal(s, -np.sign(np.sin(az)))
    assert (s < 0).sum() == (s > 0).sum() == geometry.N_COLS // 2


def test_gap_gives_px_per_frame_with_less_noise() -> None:
    """A texture drifting 0.25 column per frame: every gap reads ~0.25 px/frame (the flow over
    the gap divided by it); with sensor-like noise the still frames' spread shrinks with the
    gap (a 10-frame gap integrates 2.5 columns of motion instead of a quarter)."""
    wide = _texture(5, 400)
    shift = 0.25
    frames = [cv2.warpAffine(wide, np.float32([[1, 0, -shift * k], [0, 1, 0]]), (400, 36))
              [:, 40:220] for k in range(30)]
    inner = (slice(8, 28), slice(30, 150))
    for gap in (1, 4, 10):
        f = DisFlow(DisSettings(gap_frames=gap))
        for fr in frames:
            m = f.step(fr.astype(np.uint16), scale=SCALE)
        assert float(np.median(m[inner])) == pytest.approx(shift, abs=0.06), gap
    rng = np.random.default_rng(0)
    still = _texture(6)
    p99 = {}
    for gap in (1, 10):
        f = DisFlow(DisSettings(gap_frames=gap))
        vals = []
        for _k in range(40):
            noisy = np.clip(still + rng.normal(0, 25, still.shape), 0, 4095).astype(np.uint16)
            vals.append(float(np.mean(f.step(noisy, scale=SCALE)[inner])))
        p99[gap] = float(np.percentile(vals[12:], 99))
    assert p99[10] < 0.4 * p99[1], p99


def test_first_frames_use_the_frames_there_are() -> None:
    """Before ``gap_frames`` frames have arrived the oldest one is used (divided by the frames
    actually between): the response is already px/frame, not a tenth of it."""
    base = _texture(7)
    f = DisFlow(DisSettings(gap_frames=10))
    inner = (slice(8, 28), slice(30, 150))
    m0 = f.step(np.roll(base, 0, axis=-1).astype(np.uint16), scale=SCALE)
    assert not m0.any()
    m1 = f.step(np.roll(base, 1, axis=-1).astype(np.uint16), scale=SCALE)
    m2 = f.step(np.roll(base, 2, axis=-1).astype(np.uint16), scale=SCALE)
    assert float(np.median(m1[inner])) == pytest.approx(1.0, abs=0.15)
    assert float(np.median(m2[inner])) == pytest.approx(1.0, abs=0.15)
    f.reset()
    assert not f.step(base.astype(np.uint16), scale=SCALE).any()


def test_signed_flow_projection_tells_translation_from_rotation() -> None:
    """A rotation moves every column the same way: the signed projection is + on one side and
    - on the other, the magnitude the same on both. Flow towards the tail on both sides
    (forward translation) reads + everywhere."""
    base = _texture(8)
    frames = [np.roll(base, k, axis=-1).astype(np.uint16) for k in range(4)]
    signed = DisFlow(DisSettings(flow_projection="signed", wrap=True))
    mag = DisFlow(DisSettings(wrap=True))
    for fr in frames:
        s = signed.step(fr, scale=SCALE)
        m = mag.step(fr, scale=SCALE)
    left, right = _column(90.0), _column(-120.0)
    rows = slice(8, 28)
    assert float(np.median(m[rows, left - 3:left + 3])) == pytest.approx(1.0, abs=0.15)
    assert float(np.median(s[rows, left - 3:left + 3])) == pytest.approx(-1.0, abs=0.15)
    assert float(np.median(s[rows, right - 3:right + 3])) == pytest.approx(1.0, abs=0.15)
    # translation-like: the left half moves to smaller columns, the right half to larger
    sign = translation_sign(180)
    t_frames = []
    for k in range(4):
        img = np.where(sign[None, :] < 0, np.roll(base, -k, axis=-1), np.roll(base, k, axis=-1))
        t_frames.append(img.astype(np.uint16))
    signed.reset()
    for fr in t_frames:
        s = signed.step(fr, scale=SCALE)
    for a in (90.0, 60.0, -60.0, -100.0):
        c = _column(a)
        assert float(np.median(s[rows, c - 2:c + 3])) == pytest.approx(1.0, abs=0.2), a


def test_wrap_removes_the_seam() -> None:
    """The panorama's seam is at azimuth -90 deg (the ``right`` field): DIS treats it as an
    image border unless the image is padded circularly. A uniform drift must read the same
    at the seam as elsewhere with ``wrap``."""
    base = _texture(9)
    frames = [np.roll(base, k, axis=-1).astype(np.uint16) for k in range(4)]
    got = {}
    for wrap in (False, True):
        f = DisFlow(DisSettings(wrap=wrap))
        for fr in frames:
            m = f.step(fr, scale=SCALE)
        seam = np.concatenate([m[8:28, :3], m[8:28, -3:]], axis=1)
        got[wrap] = float(np.median(np.abs(seam - 1.0)))
    assert got[True] < 0.1
    assert got[False] > 2 * got[True]


def test_gap_subtracts_the_rotation_over_the_gap() -> None:
    """A turn on the spot, one column per frame, seen over a 5-frame gap: told each frame's
    shift, the compensated flow is about zero (the shift summed over the gap)."""
    base = _texture(10)
    step = yaw_columns(math.radians(2.0), 180)
    frames = [np.roll(base, k, axis=-1).astype(np.uint16) for k in range(12)]
    comp = DisFlow(DisSettings(gap_frames=5, wrap=True))
    raw = DisFlow(DisSettings(gap_frames=5, wrap=True))
    for fr in frames:
        mc = comp.step(fr, scale=SCALE, shift_cols=step)
        mr = raw.step(fr, scale=SCALE)
    assert float(np.median(mr[8:28])) == pytest.approx(1.0, abs=0.15)
    assert float(np.median(mc[8:28])) < 0.1


def test_settings_validate_and_round_trip() -> None:
    for bad, match in (({"preset": "slow"}, "preset"), ({"gap_frames": 0}, "gap_frames"),
                       ({"gap_frames": 2.5}, "gap_frames"),
                       ({"flow_projection": "abs"}, "flow_projection"), ({"wrap": "yes"}, "wrap")):
        with pytest.raises(ValueError, match=match):
            DisSettings(**bad)
    st = DisSettings("fast", 10, "signed", True)
    assert dis_settings_of({"dis_flow": st.to_dict()}) == st
    assert "10 frames" in st.describe() and "signed" in st.describe()
    # a file without dis_flow (the paper-grid fit): the original per-frame magnitude
    assert dis_settings_of({"preset": "fast"}) == DisSettings("fast")
    assert dis_settings_of(None) == DisSettings()
    with pytest.raises(ValueError, match="unknown key"):
        dis_settings_of({"dis_flow": {"gap_frames": 3, "smoothing": 2}})
    with pytest.raises(ValueError, match="mapping"):
        dis_settings_of({"dis_flow": [1, 2]})


def test_load_dis_calibration_reads_its_flow(tmp_path) -> None:
    cal = LogisticCalibration(A=0.0, K=0.2, B=-1.5, C=1.0, Q=0.1, V=1.0, tti_min=1.0,
                              tti_max=8.0, name="left")
    st = DisSettings(gap_frames=10, flow_projection="signed", wrap=True)
    path = tmp_path / "dis.yaml"
    save_calibrations(path, {"left": cal}, metadata={"algorithm": "dis", "preset": "medium",
                                                     "dis_flow": st.to_dict()})
    cals, flow = load_dis_calibration(path, "medium")
    assert set(cals) == {"left"} and flow == st
    with pytest.raises(ValueError, match="preset 'medium', not 'fast'"):
        load_dis_calibration(path, "fast")
    # the shipped paper-grid file maps the per-frame magnitude
    _, legacy = load_dis_calibration(find_config("calibration_dis.yaml"), "medium")
    assert legacy == DisSettings()


def test_shipped_closed_loop_dis_calibration() -> None:
    """The default DIS reference: every ring field a flow method measures and the looming
    field have a curve of their own or a mirror's, fitted for the flow the metadata names;
    more flow means a sooner impact; the held-out comparison is recorded."""
    from ttimpact_ros.core.receptive_field import parse_receptive_fields
    from ttimpact_ros.processing.estimation import field_in_flow_gap
    from ttimpact_ros.processing.processor_schema import processor_values

    path = default_dis_calibration_path()
    assert path.name == "calibration_dis_ring.yaml" and path.is_file()
    cals, flow = load_dis_calibration(path)
    assert flow == DisSettings("medium", 10, "signed", True)
    import yaml

    meta = yaml.safe_load(path.read_text())["metadata"]
    # fitted with the energy readout's heading/tail gap (30 deg): the fields outside it have
    # curves; inside #5's narrower default gap the 22.5 deg fields read the left curve
    # through the sine geometry, as any field the file does not name
    values = processor_values({})
    gap = float(meta["min_flow_angle_deg"])
    assert gap == 30.0 and float(values["min_flow_angle_deg"]) == 20.0
    measured = {rf.name for rf in parse_receptive_fields(values["receptive_fields"])
                if not field_in_flow_gap(rf, gap)}
    assert measured <= set(cals) and "ahead" in cals
    for name, c in cals.items():
        assert c.decreasing, name
        assert 1.0 <= c.tti_min < c.tti_max <= 10.0, name
    assert meta["pipeline"] == {"algorithm": "dis"} and meta["responses"] == "dis"
    held = meta["held_out"]["metrics"]["closed_loop"]["left_right"]
    assert 0.0 < held["within_25pct"] <= 1.0 and held["false_alarm_rate"] < 0.05


@pytest.mark.slow
def test_grid_traces_take_the_settings(tiny_manifest) -> None:
    """``dis_traces`` options are the settings: the defaults are ``dis_stream``'s per-frame
    magnitude, others the streaming ``DisFlow`` restarted at each segment's first frame."""
    from ttimpact_ros.evaluate import GridEvaluation
    from ttimpact_ros.evaluate.dis import dis_stream, dis_traces
    from ttimpact_ros.evaluate.frames import SCALE_12BIT, SEGMENTS

    ev = GridEvaluation(tiny_manifest)
    plain = dis_traces(ev)
    fr = ev.frames(0, SEGMENTS[0])
    wins = [rf.window(fr.shape[1], fr.shape[2]) for rf in ev.receptive_fields]
    np.testing.assert_array_equal(plain[(0, SEGMENTS[0])],
                                  dis_stream(fr, wins, scale=float(SCALE_12BIT)))
    opts = {"gap_frames": 5, "flow_projection": "signed", "wrap": True}
    tr = dis_traces(ev, opts)
    flow = DisFlow(DisSettings(**opts))
    want = [float(np.mean(flow.step(f, scale=float(SCALE_12BIT))[wins[0]])) for f in fr]
    np.testing.assert_allclose(tr[(0, SEGMENTS[0])][:, 0], want, rtol=1e-6, atol=1e-9)
    assert tr[(0, SEGMENTS[0])][0, 0] == 0.0
    assert set(tr) == set(plain)
    with pytest.raises(ValueError, match="unknown DIS option"):
        dis_traces(ev, {"smoothing": 1})


def test_reproduce_takes_dis_settings_from_a_file(tmp_path) -> None:
    """``ttimpact reproduce --params dis=YAML``: a mapping of settings, or a DIS calibration
    (its ``metadata.dis_flow``); anything else is a clear error."""
    from ttimpact_ros.tools.reproduce import parse_params

    plain = tmp_path / "dis.yaml"
    plain.write_text("gap_frames: 4\nflow_projection: signed\n")
    assert parse_params([f"dis={plain}"])["dis"] == DisSettings(gap_frames=4,
                                                               flow_projection="signed").to_dict()
    ring = parse_params([f"dis={default_dis_calibration_path()}"])["dis"]
    assert ring == DisSettings("medium", 10, "signed", True).to_dict()
    bad = tmp_path / "bad.yaml"
    bad.write_text("gap: 4\n")
    with pytest.raises(ValueError, match="dis="):
        parse_params([f"dis={bad}"])
    bad.write_text("flow_projection: sideways\n")
    with pytest.raises(ValueError, match="flow_projection"):
        parse_params([f"dis={bad}"])
    with pytest.raises(ValueError, match="or dis"):
        parse_params([f"7={plain}"])


def test_a_processor_given_the_dis_file_says_mismatch() -> None:
    """The DIS file maps flow, not motion energy: a processor configured with it by mistake
    keeps running but reports the mismatch (its provenance names algorithm ``dis``)."""
    from ttimpact_ros.processing.frame_processor import FrameProcessor
    from ttimpact_ros.processing.processor_schema import processor_values

    fp = FrameProcessor(processor_values(
        {"calibration_file": str(default_dis_calibration_path())}))
    choice = fp.calibration
    assert choice.mismatch and "algorithm" in choice.mismatched
    assert "algorithm dis (running 5)" in choice.describe()

"""GridEvaluation: the batched, segmented evaluation equals processing each recording alone,
frames come identically from the render cache and from ``.ttrec`` manifests, statistics are
the core's, and the object pickles small.

A tiny grid (2 backgrounds x 3 TTIs, short runs: ``ttimpact_ros.evaluate.grids``) is
rendered once per test session into the shared pytest base directory.
"""
from __future__ import annotations

import json
import math
import pickle

import numpy as np
import pytest

from ttimpact_ros.core import responses as rs
from ttimpact_ros.core import statistics as st
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.evaluate import GridEvaluation
from ttimpact_ros.evaluate.frames import SCALE_12BIT, plans_from_manifest
from ttimpact_ros.evaluate.grids import tiny_grid



@pytest.fixture(scope="module")
def ev_exact(tiny_manifest, tmp_path_factory):
    """No-motion segment = the whole recording (warmup_s = inf): every response exact."""
    return GridEvaluation(tiny_manifest, warmup_s=math.inf,
                          cache_dir=tmp_path_factory.getbasetemp() / "cache")


@pytest.fixture(scope="module")
def ev_short(tiny_manifest):
    """The default segmentation with a 2 s no-motion warm-up (fewer frames)."""
    return GridEvaluation(tiny_manifest, warmup_s=2.0)


@pytest.fixture(scope="module")
def exact4(ev_exact):
    return ev_exact.responses(4)["left"]


def _full_trace(path: str, algorithm: int) -> np.ndarray:
    from ttimpact_ros.io.recording import RecordingReader

    r = RecordingReader(path)
    pipe = Pipeline(algorithm)
    dt = 1.0 / r.header.fps
    return np.array([pipe.step(r.frame(i) * SCALE_12BIT, dt).receptive_fields["left"]
                     for i in range(len(r))]), r


def test_batched_segments_equal_single_full_runs(ev_exact, exact4) -> None:
    """Background (frames 200-300 of the full run), no motion (last 50) and target (peak in
    the window of the clip processed from its own start) as the paper samples them."""
    algorithm = 4
    got = exact4
    for i, p in enumerate(ev_exact.plans):
        full, reader = _full_trace(p.file, algorithm)
        c0, c1 = p.segments["target"]
        pipe = Pipeline(algorithm)
        clip = np.array([pipe.step(reader.frame(k) * SCALE_12BIT, p.dt).receptive_fields["left"]
                         for k in range(c0, c1)])
        want = rs.sample_responses(full, clip, target_window=p.windows["target"])
        np.testing.assert_allclose(got.background[i], want.background, rtol=1e-6)
        np.testing.assert_allclose(got.no_motion[i], want.no_motion, rtol=1e-6)
        np.testing.assert_allclose(got.target[i], want.target, rtol=1e-6)


def test_plans_follow_the_metadata(tiny_manifest) -> None:
    plans = plans_from_manifest(tiny_manifest, warmup_s=1.0)
    meta = json.loads((tiny_manifest / "manifest.json").read_text())["recordings"]
    for p, m in zip(plans, meta):
        assert p.segments["background"] == (0, 300) and p.windows["background"] == (200, 300)
        assert p.segments["target"] == tuple(m["clip"])
        t0, t1 = p.windows["target"]
        assert t0 == m["entry_frame"] - m["clip"][0]          # from the target's entry
        assert t1 + m["clip"][0] > m["exit_frame"]             # past its exit (lag)
        a, b = p.segments["no_motion"]
        assert b == m["frames"] and b - a == 50 + round(1.0 * m["fps"])
        assert p.windows["no_motion"] == (b - a - 50, b - a)


def test_warmup_approximates_the_full_recording(exact4, ev_short) -> None:
    a = exact4
    b = ev_short.responses(4)["left"]
    np.testing.assert_array_equal(a.background, b.background)
    np.testing.assert_array_equal(a.target, b.target)
    np.testing.assert_allclose(b.no_motion, a.no_motion, rtol=0.02)


def test_render_cache_serves_the_simulators_frames(tiny_manifest, tmp_path) -> None:
    """A grid recording rendered into the cache holds exactly the frames ``simulate`` wrote
    (same seed), and a second evaluation renders nothing."""
    from ttimpact_ros.io.recording import RecordingReader

    rec = tiny_grid()[0]
    ev = GridEvaluation([rec], cache_dir=tmp_path, warmup_s=1.0, jobs=1)
    assert ev.rendered_frames == ev.plans[0].frames_needed > 0
    reader = RecordingReader(tiny_manifest / f"{rec.name}.ttrec")
    for seg, (a, b) in ev.plans[0].segments.items():
        want = np.stack([reader.frame(k) for k in range(a, b)])
        np.testing.assert_array_equal(ev.frames(0, seg), want)
    again = GridEvaluation([rec], cache_dir=tmp_path, warmup_s=1.0, jobs=1)
    assert again.rendered_frames == 0
    # the key changes with the recording (seed) -> no stale frames
    other = GridEvaluation(tiny_grid(seed=3)[:1], cache_dir=tmp_path, warmup_s=1.0, jobs=1)
    assert other.plans[0].key != ev.plans[0].key
    assert not np.array_equal(other.frames(0, "background"), ev.frames(0, "background"))


def test_evaluate_reports_the_core_statistics(ev_short) -> None:
    ev_exact = ev_short
    r = ev_exact.evaluate(3, details=True, fit=True)
    resp = r["responses"]["left"]
    tti = [p.tti_s for p in ev_exact.plans]
    t_g, groups = st.group_by_tti(tti, resp["target"])
    gs = st.geometric_score(groups, t_g)
    assert r["gadj"] == pytest.approx(gs.gadj) and r["g_raw"] == pytest.approx(gs.g_raw)
    assert r["fitness"] == r["gadj"]
    assert r["overlap_free"] == st.overlap_free(groups, t_g)
    sp = st.spearman_summary([p.configuration for p in ev_exact.plans],
                             [p.rank for p in ev_exact.plans], resp["target"])
    assert r["spearman_mean"] == pytest.approx(sp.mean)
    assert r["spearman_ci95"] == pytest.approx(sp.ci95, nan_ok=True)
    assert r["abs_spearman"] == pytest.approx(abs(sp.mean))
    assert len(sp.rho) == 3        # one configuration per TTI, two backgrounds each
    assert math.isfinite(r["separation"]) and 0 <= r["target_above_background"] <= 1
    assert len(r["table4"]) == 3 and r["frames"] == ev_exact.n_frames
    # picklable and small: the frames stay behind and reload from disk
    blob = pickle.dumps(ev_exact)
    assert len(blob) < 200_000
    copy = pickle.loads(blob)
    assert copy.evaluate(1)["g_raw"] == pytest.approx(ev_exact.evaluate(1)["g_raw"])


def test_algorithm_1_and_2_contrast_dependence_signs(ev_short) -> None:
    """The paper's qualitative contrast dependence (Fig. 8): the raw EMD ranks the targets
    by background brightness (rho +1 on black vs white), PR + LMC invert it (rho -1).

    A property of the stage design, so it is checked on the schema defaults: the tuned #2
    (tuned on Gadj alone) keeps a negative rho on the paper grid (-0.42) but not on this
    two-background grid."""
    from ttimpact_ros.core.schema import preset

    assert ev_short.evaluate(1)["spearman_mean"] == pytest.approx(1.0)
    assert ev_short.evaluate(1, preset(1, tuned=False))["spearman_mean"] == pytest.approx(1.0)
    assert ev_short.evaluate(2, preset(2, tuned=False))["spearman_mean"] == pytest.approx(-1.0)


def test_dis_reference_and_bad_input(ev_short, tiny_manifest, tmp_path) -> None:
    ev_exact = ev_short
    r = ev_exact.evaluate("dis", details=True)
    resp = r["responses"]["left"]
    assert all(math.isfinite(x) and x >= 0 for k in resp for x in resp[k])
    with pytest.raises(ValueError, match="DIS option"):
        ev_exact.evaluate("dis", {"bogus": 1})
    with pytest.raises(ValueError, match="parameter"):
        ev_exact.evaluate(4, {"lmc_gain": -3.0})
    man = json.loads((tiny_manifest / "manifest.json").read_text())
    man["clipped"] = True
    (tmp_path / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(ValueError, match="clipped"):
        GridEvaluation(tmp_path)
    with pytest.raises(FileNotFoundError):
        GridEvaluation(tmp_path / "nowhere")


def test_non_finite_responses_give_nan_fitness(ev_short) -> None:
    ev_exact = ev_short
    from ttimpact_ros.evaluate.fitness import Responses, statistics

    n = len(ev_exact.plans)
    bad = Responses(np.zeros(n), np.zeros(n), np.full(n, np.nan))
    out = statistics(ev_exact.plans, bad)
    assert math.isnan(out["fitness"]) and out["error"] and out["overlap_free"] is False

"""Every ``ttimpact`` subcommand run through its entry point with its default arguments, on the
smallest input it takes (a size flag -- ``--quick``, ``--frames``, ``--worlds`` -- where a
default run takes minutes), its output checked for a real value; the defaults that follow the
processor's (algorithm, readout); progress on stderr only.

A new subcommand fails :func:`test_every_subcommand_has_a_case` until it gets a case here.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import yaml

from ttimpact_ros.core.calibration import load_calibration_file, load_calibrations
from ttimpact_ros.processing.processor_schema import processor_defaults
from ttimpact_ros.tools.cli import build_parser, main, subcommand_names

REPO = Path(__file__).resolve().parents[1]
FRAMES = 60
#: The processor's default algorithm and readout: the CLI's defaults.
DEFAULTS = processor_defaults()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60-frame 180 x 36 mono16 recording of a drifting grating."""
    from ttimpact_ros.io.recording import RecordingWriter

    path = tmp_path_factory.mktemp("cli_defaults") / "drift.ttrec"
    x = np.arange(180)[None, :] + np.zeros((36, 1))
    with RecordingWriter(path, 180, 36, pixel_format="mono16", fps=100.0) as w:
        for i in range(FRAMES):
            frame = 2000 + 1500 * np.sin(2 * np.pi * (x - 0.5 * i) / 20.0)
            w.write(frame.astype(np.uint16), 10.0 + i / 100.0)
    return path


def _run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[str, str]:
    """``ttimpact ARGV`` in this process; (stdout, stderr), exit status 0 asserted."""
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return out, err


def _run_process(*argv: object, timeout: float = 300) -> tuple[str, str]:
    """``ttimpact ARGV`` as its own process (a fresh interpreter: what forks worker processes
    or starts ROS runs as a user runs it); (stdout, stderr), exit status 0 asserted."""
    res = subprocess.run([sys.executable, "-m", "ttimpact_ros.tools.cli", *map(str, argv)],
                         capture_output=True, text=True, timeout=timeout, env=os.environ.copy())
    assert res.returncode == 0, res.stdout + res.stderr
    return res.stdout, res.stderr


def case_accuracy(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "accuracy", "--quick", "--json", tmp_path / "a.json")
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["settings"]["algorithm"] == DEFAULTS["algorithm"]
    assert doc["settings"]["readout"] == DEFAULTS["readout"]
    assert set(doc["methods"]) == {"tti", "dis"}
    assert 0.0 < doc["methods"]["tti"]["within_25pct"] <= 1.0
    assert "posts" in out


def case_avoid(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "avoid", "--quick", "--worlds", "1", "--json", tmp_path / "v.json")
    doc = json.loads((tmp_path / "v.json").read_text())
    assert doc["complete"] is True and doc["worlds"] == 1
    assert doc["settings"]["algorithm"] == DEFAULTS["algorithm"]
    assert doc["methods"]["oracle"]["episodes"] == 1
    assert doc["methods"]["none"]["collision_rate"] == 1.0   # every straight line collides
    assert "tti" in out and "oracle" in out


def case_bench(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "bench", "--quick", "--suite", "core")
    figures = json.loads(out)
    assert figures and any(isinstance(v, dict) for v in figures.values())


def case_calibrate(tmp_path, capsys, **_) -> None:
    from ttimpact_ros.core.calibration import generalised_logistic

    tti = np.repeat([1.5, 2.0, 3.0, 4.5, 6.0, 9.0], 4)
    energy = generalised_logistic(tti, A=0.0, K=1.0, B=-1.5, C=1.0, Q=0.4, V=1.0)
    csv = tmp_path / "r.csv"
    csv.write_text("tti_s,left\n" + "".join(f"{t},{e}\n" for t, e in zip(tti, energy)))
    out, _err = _run(capsys, "calibrate", "--responses", csv, "--out", tmp_path / "c.yaml")
    cal = load_calibrations(tmp_path / "c.yaml")["left"]
    assert cal.energy_to_tti(float(energy[8])) == pytest.approx(3.0, rel=0.02)
    _, meta = load_calibration_file(tmp_path / "c.yaml")
    assert meta["algorithm"] == DEFAULTS["algorithm"]
    assert "receptive field left" in out


def case_calibrate_looming(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "calibrate-looming", "--fit-worlds", "1", "--held-worlds", "1",
                     "--out", tmp_path / "l.yaml")
    curves, meta = load_calibration_file(tmp_path / "l.yaml")
    assert "ahead" in curves and curves["ahead"].decreasing
    assert meta["fit"] == {"seed": 200, "worlds": 1}
    assert "ahead: A=" in out


def case_convert(tmp_path, capsys, recording, **_) -> None:
    dst = tmp_path / "copy.raw"
    _out, err = _run(capsys, "convert", recording, dst)
    assert dst.stat().st_size == FRAMES * 180 * 36 * 2
    assert f"wrote {FRAMES} frames (180 x 36 mono16)" in err


def case_demo(tmp_path, capsys, **_) -> None:
    out, _err = _run_process("demo", "--duration", "8", timeout=90)
    lines = out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.lstrip().startswith("t [s]"))
    rows = [line.split() for line in lines[head + 1:]]
    assert rows and all(float(r[0]) > 0 for r in rows)
    assert f"processor (algorithm #{DEFAULTS['algorithm']}, composed)" in out


def case_families(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "families", "--quick", "--families", "grass", "--cache",
                     tmp_path / "cache", "--json", tmp_path / "f.json")
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["readout"] == DEFAULTS["readout"] and doc["algorithm"] == DEFAULTS["algorithm"]
    grass = doc["families"]["grass"]
    assert grass["split"] == "tuned-on" and math.isfinite(grass["gadj"])
    assert f"readout: {DEFAULTS['readout']}" in out and "| grass | tuned-on |" in out


def case_grid_readout(tmp_path, capsys, tiny_manifest, **_) -> None:
    out, _err = _run(capsys, "grid-readout", "--grid", tiny_manifest)
    summary = json.loads(out)
    assert math.isfinite(summary["gadj"]) and len(summary["tti_groups"]) == 3


def case_info(tmp_path, capsys, recording, **_) -> None:
    out, _err = _run(capsys, "info", recording)
    assert f"frames: {FRAMES}" in out and "width: 180" in out


def case_load_params(tmp_path, capsys, **_) -> None:
    from ttimpact_ros.nodes.harness import NodeProcess, Probe

    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"processor_node": {"ros__parameters": {
        "emd_tau_s": 0.0123}}}))
    probe = Probe("test_cli_defaults_probe")
    proc = NodeProcess("processor").start()
    try:
        probe.get_parameters("processor_node", ["emd_tau_s"], timeout=30)
        out, _err = _run_process("load-params", params, timeout=60)
        assert "processor_node: 1 parameters set" in out
        got = probe.get_parameters("processor_node", ["emd_tau_s"])
        assert got["emd_tau_s"] == pytest.approx(0.0123)
    finally:
        proc.close()
        probe.close()


def case_params(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "params")
    row = next(line for line in out.splitlines() if line.startswith("| `algorithm` |"))
    assert row.startswith(f"| `algorithm` | `{DEFAULTS['algorithm']}` |")


def case_process_bag(tmp_path, capsys, recording, **_) -> None:
    _out, err = _run(capsys, "process-bag", recording, tmp_path / "out.mcap", "--csv",
                     tmp_path / "e.csv")
    assert f"processed {FRAMES} of {FRAMES} frames (algorithm {DEFAULTS['algorithm']})" in err
    rows = (tmp_path / "e.csv").read_text().splitlines()
    assert len(rows) > FRAMES        # a header, then one row per field of every frame


def case_reproduce(tmp_path, capsys, tiny_manifest, **_) -> None:
    from ttimpact_ros.evaluate.report import METHODS

    out, _err = _run_process("reproduce", "--manifest", tiny_manifest, "--out", tmp_path / "r",
                             "--no-figures")
    doc = json.loads((tmp_path / "r" / "report.json").read_text())
    assert set(doc["algorithms"]) == set(METHODS)
    assert all(math.isfinite(r["gadj"]) for r in doc["algorithms"].values())
    assert f"| #{DEFAULTS['algorithm']} |" in out


def case_simulate(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "simulate", "--out", tmp_path / "s", "--distance", "200",
                     "--velocity", "85.32", "--frames", "20")
    manifest = json.loads((tmp_path / "s" / "manifest.json").read_text())
    (entry,) = manifest["recordings"]
    assert "wrote 1 recording(s), 20 frames" in out
    assert (tmp_path / "s" / entry["file"]).stat().st_size > 20 * 180 * 36


def case_tune(tmp_path, capsys, tiny_manifest, **_) -> None:
    """Also: the JSON summary on stdout parses with progress forced on (it goes to stderr)."""
    out, err = _run(capsys, "tune", "--grid", tiny_manifest, "--generations", "1",
                    "--popsize", "2", "--params", "emd_tau_s", "--out", tmp_path / "t",
                    "--progress")
    summary = json.loads(out)
    algorithm = DEFAULTS["algorithm"]
    assert Path(summary["yaml"]).name == f"algorithm{algorithm}_tuned.yaml"
    assert summary["evaluations"] == 3 and math.isfinite(summary["best_fitness"])
    assert "tune" in err and "generation" in err
    log = json.loads((tmp_path / "t" / "log.json").read_text())
    assert log["config"]["algorithm"] == algorithm


def case_bias(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "bias", "--frames", "150", "--json", tmp_path / "b.json")
    assert "| central difference (vs matched) |" in out
    report = json.loads((tmp_path / "b.json").read_text())
    assert report["command"].startswith("ttimpact bias") and report["families"] == {}


def case_blank_view(tmp_path, capsys, **_) -> None:
    out, _err = _run(capsys, "blank-view", "--json", tmp_path / "b.json")
    assert "uniform" in out and "bark" in out
    report = json.loads((tmp_path / "b.json").read_text())
    assert report["command"].startswith("ttimpact blank-view --seeds 0 1 2")
    assert report["seeds"] == [0, 1, 2] and report["rows"]


def case_figure(tmp_path, capsys, **_) -> None:
    png, shown = tmp_path / "f.png", tmp_path / "f.json"
    _out, err = _run(capsys, "figure", "--out", png, "--json", shown, "--seconds", "1")
    assert png.read_bytes()[:4] == b"\x89PNG" and "wrote" in err
    assert len(json.loads(shown.read_text())["fields"]) == len(DEFAULTS["receptive_fields"])


#: One case per subcommand (its name), each taking pytest fixtures by keyword.
CASES: dict[str, Callable[..., None]] = {
    "accuracy": case_accuracy, "avoid": case_avoid, "bench": case_bench, "bias": case_bias,
    "blank-view": case_blank_view,
    "calibrate": case_calibrate, "calibrate-looming": case_calibrate_looming,
    "convert": case_convert, "demo": case_demo, "families": case_families,
    "figure": case_figure,
    "grid-readout": case_grid_readout, "info": case_info, "load-params": case_load_params,
    "params": case_params, "process-bag": case_process_bag, "reproduce": case_reproduce,
    "simulate": case_simulate, "tune": case_tune,
}
#: Cases that take longer than a few seconds (``make test-fast`` leaves them out).
SLOW = {"accuracy", "avoid", "bench", "calibrate-looming", "demo", "families", "load-params",
        "reproduce", "tune"}
#: Cases that start ROS processes.
ROS = {"demo", "load-params"}


def _marks(name: str) -> list[pytest.MarkDecorator]:
    return ([pytest.mark.slow] if name in SLOW else []) + \
        ([pytest.mark.ros] if name in ROS else [])


def test_every_subcommand_has_a_case() -> None:
    assert sorted(CASES) == sorted(subcommand_names())
    assert SLOW <= set(CASES) and ROS <= set(CASES)


@pytest.mark.parametrize("name", [pytest.param(n, marks=_marks(n))
                                  for n in sorted(CASES, key=lambda n: (n in ROS, n))])
def test_subcommand_runs_with_its_defaults(name: str, request: pytest.FixtureRequest,
                                           tmp_path: Path) -> None:
    case = CASES[name]
    fixtures = {k: request.getfixturevalue(k) for k in ("recording", "tiny_manifest")
                if k in case.__code__.co_varnames[:case.__code__.co_argcount]}
    case(tmp_path=tmp_path, capsys=request.getfixturevalue("capsys"), **fixtures)


def test_tools_default_to_the_processors_algorithm_and_readout() -> None:
    parser = build_parser()
    assert parser.parse_args(["tune", "--out", "x"]).algorithm == DEFAULTS["algorithm"]
    assert parser.parse_args(["families"]).algorithm == DEFAULTS["algorithm"]
    assert parser.parse_args(["families"]).readout == DEFAULTS["readout"] == "interpolation"
    # the former defaults stay reachable
    assert parser.parse_args(["tune", "--out", "x", "--algorithm", "4"]).algorithm == 4
    assert parser.parse_args(["families", "--readout", "energy"]).readout == "energy"


@pytest.mark.parametrize("command", ["tune", "families", "calibrate"])
def test_help_states_the_default(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"default {DEFAULTS['algorithm']}" in text or \
        f"processor's, {DEFAULTS['algorithm']}" in text
    if command == "families":
        assert f"default {DEFAULTS['readout']}, the processor's" in text


#: Commands that finish in seconds (info, params, one figure, the blank-view survey), or print
#: live results (demo):
#: no progress option.
NO_PROGRESS = {"info", "params", "load-params", "demo", "bench", "figure", "blank-view"}


def test_every_long_command_takes_progress_and_no_progress() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        flags = {s for a in p._actions for s in a.option_strings}
        assert ({"--progress", "--no-progress"} <= flags) == (name not in NO_PROGRESS), name


def test_progress_goes_to_stderr_only_when_asked_or_on_a_terminal(
        recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bar = f"/{FRAMES} ["            # tqdm's "n/total [elapsed<remaining, rate]"
    out, err = _run(capsys, "convert", recording, tmp_path / "a.raw", "--progress")
    assert f"convert:   0%|          | 0{bar}" in err and out == ""
    _out, err = _run(capsys, "convert", recording, tmp_path / "b.raw")  # stderr not a TTY
    assert bar not in err and f"wrote {FRAMES} frames" in err
    _out, err = _run(capsys, "convert", recording, tmp_path / "c.raw", "--no-progress")
    assert bar not in err and f"wrote {FRAMES} frames" in err

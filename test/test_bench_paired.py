"""``ttimpact bench --paired``: two checkouts timed in alternating blocks on one core. The
figures are the machine's; the tests check the pairing, the report and the errors (a worker
that cannot start, a folder that is no checkout, options that do not go together)."""
from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

import pytest

from ttimpact_ros.tools import bench, bench_paired


def test_this_checkout_against_itself_reads_about_one() -> None:
    root = bench_paired.this_root()
    got = bench_paired.paired_times(root, "pipeline1", pairs=4)
    assert got["workload"] == "pipeline1" and got["pairs"] == 4
    assert got["this"]["root"] == got["other"]["root"] == str(root)
    for side in ("this", "other"):
        assert 0.0 < got[side]["min_us"] <= got[side]["median_us"] < 1e5
    lo, hi = got["ratio_quartiles"]
    assert lo <= got["ratio_median"] <= hi
    # the same code on both sides: a ratio far from 1 is a pairing that times unlike work
    assert 1 / 3 < got["ratio_median"] < 3
    assert "us a frame" in bench_paired.summary_line(got)
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True)
    if head.returncode == 0:          # a git checkout: the report names its commit
        assert got["this"]["commit"].rstrip("+") == head.stdout.strip()


def test_a_folder_that_is_no_checkout_and_a_worker_that_cannot_start(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no ttimpact_ros/__init__.py"):
        bench_paired.paired_times(tmp_path, "processor", pairs=1)
    with pytest.raises(ValueError, match="unknown workload"):
        bench_paired.paired_times(bench_paired.this_root(), "pipeline9", pairs=1)
    with pytest.raises(ValueError, match="pairs must be >= 1"):
        bench_paired.paired_times(bench_paired.this_root(), "processor", pairs=0)
    # a package of that name without the bench's modules: the worker's import fails and the
    # error names the folder instead of hanging on a worker that never answers
    (tmp_path / "ttimpact_ros").mkdir()
    (tmp_path / "ttimpact_ros" / "__init__.py").write_text("")
    with pytest.raises(RuntimeError, match=f"did not start.*{tmp_path.name}|{tmp_path.name}"):
        bench_paired.paired_times(tmp_path, "pipeline1", pairs=1)


def _status(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    status = bench.run(parser.parse_args(argv))
    return status, capsys.readouterr().err


def test_options_that_do_not_go_with_paired_are_refused(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    root = str(bench_paired.this_root())
    status, err = _status(["--workload", "processor"], capsys)
    assert status == 2 and "apply to --paired only" in err
    status, err = _status(["--paired", root, "--suite", "core"], capsys)
    assert status == 2 and "runs on its own" in err
    status, err = _status(["--paired", root, "--pairs", "0"], capsys)
    assert status == 2 and "--pairs must be >= 1" in err
    status, err = _status(["--paired", str(tmp_path)], capsys)
    assert status == 2 and "no ttimpact_ros/__init__.py" in err

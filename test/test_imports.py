"""Every module of the package imports, and the test session fails -- never skips -- when the
interface package ttimpact_msgs cannot be imported (test/conftest.py)."""
from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import ttimpact_ros

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(m.name for m in pkgutil.walk_packages(
    ttimpact_ros.__path__, "ttimpact_ros.")))
def test_module_imports(name: str) -> None:
    importlib.import_module(name)


def test_a_missing_message_package_fails_the_session(tmp_path: Path) -> None:
    broken = tmp_path / "ttimpact_msgs"
    broken.mkdir()
    (broken / "__init__.py").write_text("raise ImportError('simulated broken build')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)])}
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(REPO / "test" / "test_core_params.py")], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == pytest.ExitCode.TESTS_FAILED, res.stdout + res.stderr
    assert "ttimpact_msgs cannot be imported (simulated broken build)" in res.stdout + res.stderr
    assert "passed" not in res.stdout and "skipped" not in res.stdout

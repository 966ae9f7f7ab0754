"""A plain clone of the repository in a colcon workspace's src/ builds both ROS packages.

The repository's committed HEAD is cloned into ``<tmp>/ws/src/ttimpact_ros`` and built with
``colcon build`` on the toolchain of the venv this test runs in (the ROS wheels' ament_cmake
and rosidl generators through AMENT_PREFIX_PATH, the venv's interpreter through
VIRTUAL_ENV), as docs/workspace.md describes. The install space is then checked without
``ros2``: both packages installed and registered in the ament index, every console script
under lib/ttimpact_ros (the ROS layout ``ros2 run`` uses), the launch and configuration
files under share/ttimpact_ros, and -- with install/setup.sh sourced -- ``ttimpact`` on PATH
and running, and ``ttimpact_msgs.msg`` and ``ttimpact_ros`` imported from the install space.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
PACKAGES = ("ttimpact_msgs", "ttimpact_ros")

pytestmark = pytest.mark.slow


def _console_scripts() -> list[str]:
    return sorted(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"])


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH")}
    env.update(PATH=f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}", VIRTUAL_ENV=sys.prefix,
               AMENT_PREFIX_PATH=sys.prefix, PYTHONDONTWRITEBYTECODE="1")
    return env


def _run(cmd: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def _colcon(ws: Path, *args: str) -> None:
    colcon = VENV_BIN / "colcon"
    assert colcon.is_file(), f"colcon is not installed in {sys.prefix} (requirements.txt)"
    r = _run([str(colcon), "build", *args], ws)
    assert r.returncode == 0, f"colcon build {' '.join(args)} failed:\n" \
                              f"{(r.stdout + r.stderr)[-4000:]}"


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A workspace with the repository cloned into src/ and built by a plain ``colcon build``."""
    ws = tmp_path_factory.mktemp("ws")
    clone = _run(["git", "clone", "--quiet", str(REPO), str(ws / "src" / "ttimpact_ros")], ws)
    assert clone.returncode == 0, clone.stderr
    _colcon(ws)
    return ws


def _sourced(ws: Path, install: str, script: str) -> subprocess.CompletedProcess:
    """``script`` run by sh with ``<install>/setup.sh`` of ``ws`` sourced."""
    return _run(["sh", "-c", f". ./{install}/setup.sh && {script}"], ws, timeout=120)


def test_both_packages_are_built_and_in_the_ament_index(workspace):
    for pkg in PACKAGES:
        prefix = workspace / "install" / pkg
        assert (prefix / "share" / pkg / "package.xml").is_file(), f"{pkg} not installed"
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()


def test_every_console_script_is_in_lib_ttimpact_ros_for_ros2_run(workspace):
    lib = workspace / "install" / "ttimpact_ros" / "lib" / "ttimpact_ros"
    assert sorted(p.name for p in lib.iterdir()) == _console_scripts()
    for p in lib.iterdir():
        assert os.access(p, os.X_OK), p
        assert p.read_text().startswith(f"#!{VENV_BIN}{os.sep}python"), p.read_text()[:80]


def test_launch_and_config_files_are_installed(workspace):
    share = workspace / "install" / "ttimpact_ros" / "share" / "ttimpact_ros"
    assert sorted(p.name for p in (share / "launch").iterdir()) == \
        sorted(p.name for p in (REPO / "launch").glob("*.launch.py"))
    assert sorted(p.name for p in (share / "config").iterdir()) == \
        sorted(p.name for p in (REPO / "config").iterdir() if p.is_file())


def test_sourced_ttimpact_is_on_path_and_runs(workspace):
    r = _sourced(workspace, "install", "command -v ttimpact && ttimpact --help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == str(workspace / "install" / "ttimpact_ros" / "bin" /
                                           "ttimpact")
    assert "usage: ttimpact" in r.stdout and "process-bag" in r.stdout


def test_sourced_messages_and_package_import_from_the_install_space(workspace):
    probe = ("import ttimpact_msgs, ttimpact_msgs.msg as m, ttimpact_ros; "
             "from ttimpact_ros.core.config_files import find_config; "
             "a = m.TimeToImpactArray(estimates=[m.TimeToImpact(time_to_impact_s=2.5)]); "
             "print(ttimpact_msgs.__file__); print(ttimpact_ros.__file__); "
             "print(find_config('lens.yaml')); print(a.estimates[0].time_to_impact_s, "
             "m.TimeToImpact.LEVEL_ALERT > m.TimeToImpact.LEVEL_CLEAR)")
    r = _sourced(workspace, "install", f"python3 -c \"{probe}\"")
    assert r.returncode == 0, r.stderr
    msgs_file, pkg_file, lens, values = r.stdout.splitlines()[-4:]
    install = workspace / "install"
    assert Path(msgs_file).is_relative_to(install / "ttimpact_msgs"), msgs_file
    assert Path(pkg_file).is_relative_to(install / "ttimpact_ros"), pkg_file
    assert Path(lens) == install / "ttimpact_ros" / "share" / "ttimpact_ros" / "config" / \
        "lens.yaml"
    assert values == "2.5 True"


def test_a_symlink_install_runs_from_the_clone(workspace):
    """``--symlink-install`` (a development install) of the ROS package alone."""
    _colcon(workspace, "--symlink-install", "--paths", "src/ttimpact_ros/ros",
            "--build-base", "build_symlink", "--install-base", "install_symlink")
    launch = workspace / "install_symlink" / "ttimpact_ros" / "share" / "ttimpact_ros" / \
        "launch" / "camera.launch.py"
    assert launch.resolve() == (workspace / "src" / "ttimpact_ros" / "launch" /
                                "camera.launch.py").resolve()
    r = _sourced(workspace, "install_symlink",
                 "command -v ttimpact && ttimpact --help >/dev/null && "
                 "python3 -c 'import ttimpact_ros; print(ttimpact_ros.__file__)'")
    assert r.returncode == 0, r.stderr
    exe, module = r.stdout.splitlines()[-2:]
    assert exe == str(workspace / "install_symlink" / "ttimpact_ros" / "bin" / "ttimpact")
    assert Path(module).resolve().is_relative_to((workspace / "src" / "ttimpact_ros").resolve())


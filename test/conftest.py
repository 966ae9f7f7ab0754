"""Shared test set-up: DDS on loopback for every test (config/loopback.env is the one place).

``make test`` already exports these; setting them here too keeps a bare ``pytest`` run (and
every child process a test starts) on loopback. Each test session takes its own
``ROS_DOMAIN_ID`` so parallel runs on one machine do not cross-talk.
"""
from __future__ import annotations

import os
import random
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_loopback_env() -> None:
    for line in (REPO / "config" / "loopback.env").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#") and "=" in line:
            key, value = line.split("=", 1)
            os.environ[key.strip()] = value.strip()
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(REPO / "config" / "fastdds_loopback.xml")
    venv = REPO / ".venv"
    os.environ.setdefault("AMENT_PREFIX_PATH", str(venv))
    if "ROS_DOMAIN_ID" not in os.environ:
        os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))


_load_loopback_env()


def pytest_sessionstart(session: pytest.Session) -> None:
    """Fail the whole session, never skip, when the interface package cannot be imported: half
    the suite (the nodes, the messages, the bags) needs it, and a broken message build must
    not pass as skipped tests."""
    try:
        import ttimpact_msgs.msg  # noqa: F401
    except ImportError as exc:
        pytest.exit(f"ttimpact_msgs cannot be imported ({exc}); build it with `make venv` "
                    "(scripts/build_msgs.sh)", returncode=pytest.ExitCode.TESTS_FAILED)


@pytest.fixture(scope="session")
def tiny_manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny simulated grid (2 backgrounds x 3 TTIs, short runs), rendered once per test
    session (``ttimpact_ros.evaluate.grids``)."""
    from ttimpact_ros.evaluate.grids import tiny_grid, write_manifest

    d = tmp_path_factory.getbasetemp() / "tiny_grid"
    if not (d / "manifest.json").is_file():
        write_manifest(tiny_grid(), d, jobs=2)
    return d


@pytest.fixture
def rng() -> "object":
    import numpy as np
    return np.random.default_rng(12345)

"""Where the shipped configuration files live (``config/``: the lens calibration, the
parameter files per algorithm, the fitted energy -> time calibrations).

One rule for every layer: the source tree's ``config/`` first (an editable install, the tests),
then each ``$AMENT_PREFIX_PATH/share/ttimpact_ros/config`` (a colcon install, by
``ros/setup.py``, or a pip install, by ``pyproject.toml``).
"""
from __future__ import annotations

import os
from pathlib import Path

#: The source tree's config directory.
REPO_CONFIG_DIR: Path = Path(__file__).resolve().parents[2] / "config"
PACKAGE = "ttimpact_ros"


def config_dirs() -> list[Path]:
    """Directories searched for shipped configuration files, in order."""
    dirs = [REPO_CONFIG_DIR]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / PACKAGE / "config")
    return dirs


def find_config(name: str) -> Path | None:
    """The first shipped file called ``name`` (e.g. ``lens.yaml``), or ``None``."""
    for d in config_dirs():
        if (d / name).is_file():
            return d / name
    return None


def calibration_file_name(algorithm: int) -> str:
    """File name of the shipped energy -> time calibration of ``algorithm``."""
    return f"calibration_algorithm{int(algorithm)}.yaml"

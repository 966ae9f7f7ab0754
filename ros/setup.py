"""colcon (ament_python) build of the ROS package ttimpact_ros.

The Python distribution is declared once, in the repository's pyproject.toml (name, version,
dependencies, console scripts); this file adds what a ROS install needs on top: the ament
index marker, package.xml, config/ and launch/ under share/ttimpact_ros, the executables under
lib/ttimpact_ros (setup.cfg) for `ros2 run` and launch files, and bin/ttimpact, which puts the
CLI on PATH once the workspace is sourced. ttimpact_ros, config and launch here are links to
the repository's own folders.
"""
import tomllib
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ttimpact_ros"
PROJECT = tomllib.loads(
    (Path(__file__).resolve().parent.parent / "pyproject.toml").read_text())["project"]

setup(
    name=PROJECT["name"],
    version=PROJECT["version"],
    description=PROJECT["description"],
    license=PROJECT["license"],
    maintainer=PROJECT["authors"][0]["name"],
    maintainer_email=PROJECT["authors"][0]["email"],
    python_requires=PROJECT["requires-python"],
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        ("bin", ["bin/ttimpact"]),
    ],
    install_requires=PROJECT["dependencies"],
    extras_require=PROJECT["optional-dependencies"],
    zip_safe=True,
    entry_points={"console_scripts": [f"{name} = {target}"
                                      for name, target in PROJECT["scripts"].items()]},
)

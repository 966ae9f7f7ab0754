"""ros/package.xml against what the package really needs: a rosdep key for every Python
dependency of pyproject.toml and every third-party module the package imports, each key
either one rosdistro defines or one ros/rosdep.yaml defines; the same version as
pyproject.toml; the ROS packages the nodes import as exec_depends.
"""
from __future__ import annotations

import ast
import re
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
MANIFEST = ET.parse(REPO / "ros" / "package.xml").getroot()
PROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
LOCAL_KEYS = yaml.safe_load((REPO / "ros" / "rosdep.yaml").read_text())

#: Imported module -> rosdep key, as rosdistro's rosdep/python.yaml names them (python3-<name>
#: for a distribution package, python3-<PyPI name>-pip where only pip has it).
MODULE_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "cv2": "python3-opencv",
    "yaml": "python3-yaml", "skimage": "python3-skimage", "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib", "numba": "python3-numba",
    # llvmlite is numba's compiler back end, installed with it (the fused kernels' intrinsics)
    "llvmlite": "python3-numba",
    "rosbags": "python3-rosbags-pip", "cma": "python3-cma-pip", "lz4": "python3-lz4",
    # zstd: the standard library's from Python 3.14, the backport before
    "compression": "python3-backports-zstd-pip", "backports": "python3-backports-zstd-pip",
}
#: PyPI distribution -> imported module.
DISTRIBUTION_MODULES = {"opencv-python-headless": "cv2", "PyYAML": "yaml",
                        "scikit-image": "skimage"}
#: The keys above that rosdistro defines (its rosdep/python.yaml); the others must be in
#: ros/rosdep.yaml.
ROSDISTRO_KEYS = {"python3-numpy", "python3-scipy", "python3-opencv", "python3-yaml",
                  "python3-skimage", "python3-tqdm", "python3-matplotlib", "python3-numba",
                  "python3-rosbags-pip"}
#: Imported only by the optional cluster engine (pyproject's `cluster` extra; no rosdep key).
OPTIONAL_MODULES = {"ray"}
ROS_MODULES = re.compile(r"^(rclpy|rcl_interfaces|builtin_interfaces|rosidl_runtime_py|"
                         r"launch|launch_ros|\w+_msgs)$")


def _exec_depends() -> set[str]:
    return {e.text for e in MANIFEST.iter("exec_depend")}


def _imported_modules() -> set[str]:
    """Top-level names of every module the package imports, lazy imports included."""
    names: set[str] = set()
    for path in (REPO / "ttimpact_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_every_third_party_import_has_a_rosdep_key_in_package_xml():
    third_party = {m for m in _imported_modules() if m not in sys.stdlib_module_names
                   and m != "ttimpact_ros" and not ROS_MODULES.match(m)}
    assert third_party - OPTIONAL_MODULES <= set(MODULE_KEYS), \
        f"no rosdep key known for {sorted(third_party - OPTIONAL_MODULES - set(MODULE_KEYS))}"
    missing = {MODULE_KEYS[m] for m in third_party - OPTIONAL_MODULES} - _exec_depends()
    assert not missing, f"ros/package.xml lacks {sorted(missing)}"


def test_every_pyproject_dependency_has_its_key():
    for requirement in PROJECT["dependencies"]:
        name = re.match(r"[\w.-]+", requirement).group(0)
        key = MODULE_KEYS[DISTRIBUTION_MODULES.get(name, name)]
        assert key in _exec_depends(), (requirement, key)


def test_keys_rosdistro_lacks_are_defined_in_ros_rosdep_yaml_for_ubuntu():
    for key in sorted(k for k in _exec_depends() if k.startswith("python3-")):
        if key in ROSDISTRO_KEYS:
            continue
        rule = LOCAL_KEYS.get(key)
        assert rule, f"{key}: neither rosdistro's nor in ros/rosdep.yaml"
        ubuntu = rule.get("ubuntu", rule.get("*"))
        assert ubuntu, f"{key}: no rule for ubuntu"
        if key.endswith("-pip"):
            assert ubuntu["pip"]["packages"], key
    assert set(LOCAL_KEYS) <= _exec_depends(), "ros/rosdep.yaml defines keys nobody uses"


def test_ros_packages_imported_by_the_nodes_are_exec_depends():
    ros = {m for m in _imported_modules() if ROS_MODULES.match(m)}
    # launch and launch_ros are imported by launch/, not the package
    assert ros <= _exec_depends(), sorted(ros - _exec_depends())
    assert {"launch", "launch_ros", "ros2launch"} <= _exec_depends()


def test_version_and_build_type_agree_with_pyproject():
    assert MANIFEST.findtext("name") == PROJECT["name"]
    assert MANIFEST.findtext("version") == PROJECT["version"]
    assert MANIFEST.findtext("export/build_type") == "ament_python"

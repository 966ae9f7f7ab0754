"""The launch files in launch/, checked without ``launch`` (it is not on PyPI): each parses
and defines ``generate_launch_description``; every executable it starts is a console script
of the package; every configuration file and launch file it names exists; every argument has
a description, is read, and is documented with its default in docs/launch.md; each takes a
namespace and a params file (its own or those of the launch file it includes). Also the parameter-file rewriting the launch files use
(``ttimpact_ros.nodes.launch_params``), down to a real rclpy node in a namespace.
"""
from __future__ import annotations

import ast
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from ttimpact_ros.nodes import launch_params
from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace, params_for_any_namespace

REPO = Path(__file__).resolve().parents[1]
LAUNCH_DIR = REPO / "launch"
CONFIG_DIR = REPO / "config"
DOC = REPO / "docs" / "launch.md"
LAUNCH_FILES = ("avoidance.launch.py", "camera.launch.py", "composed.launch.py",
                "processor.launch.py", "replay.launch.py")
#: What a launch file may import: launch itself and the package's pure helper.
ALLOWED_IMPORTS = {"launch", "launch.actions", "launch.launch_description_sources",
                   "launch.substitutions", "launch_ros.actions",
                   "launch_ros.parameter_descriptions", "launch_ros.substitutions",
                   "ttimpact_ros.nodes.launch_params"}


def _console_scripts() -> set[str]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return set(project["scripts"])


def _call_name(node: ast.Call) -> str:
    f = node.func
    return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""


def _const(node: ast.AST | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


@dataclass(frozen=True)
class Argument:
    name: str
    description: str | None
    default: str | None       # a string default, or the config file a default points at
    required: bool


@dataclass
class LaunchFile:
    path: Path
    tree: ast.Module

    def calls(self, name: str) -> list[ast.Call]:
        return [n for n in ast.walk(self.tree) if isinstance(n, ast.Call)
                and _call_name(n) == name]

    def arguments(self) -> list[Argument]:
        out = []
        for call in self.calls("DeclareLaunchArgument"):
            kw = {k.arg: k.value for k in call.keywords}
            default = kw.get("default_value")
            config_names = [c for c in (_const(n) for n in ast.walk(default))
                            if c and c.endswith(".yaml")] if default is not None else []
            out.append(Argument(
                name=_const(call.args[0]) if call.args else _const(kw.get("name")),
                description=_const(kw.get("description")),
                default=config_names[0] if config_names else _const(default),
                required=default is None))
        return out

    def includes(self) -> list[str]:
        """The launch files it includes (``[ThisLaunchFileDir(), "<name>"]``)."""
        return [c for call in self.calls("IncludeLaunchDescription")
                for c in (_const(n) for n in ast.walk(call)) if c and c.endswith(".launch.py")]

    def all_arguments(self) -> list[Argument]:
        """Its own arguments and those of the files it includes."""
        return [*self.arguments(), *(a for inc in self.includes()
                                     for a in _load(inc).all_arguments())]

    def read_configurations(self) -> list[str | None]:
        return [_const(c.args[0]) if c.args else None for c in self.calls("LaunchConfiguration")]


def _load(name: str) -> LaunchFile:
    path = LAUNCH_DIR / name
    return LaunchFile(path, ast.parse(path.read_text(), filename=str(path)))


def test_the_launch_files_are_there():
    assert tuple(sorted(p.name for p in LAUNCH_DIR.glob("*.launch.py"))) == LAUNCH_FILES


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_parses_and_defines_generate_launch_description(name):
    lf = _load(name)
    functions = {n.name for n in lf.tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    imported = {n.module for n in ast.walk(lf.tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(lf.tree) if isinstance(n, ast.Import) for a in n.names}
    assert imported <= ALLOWED_IMPORTS, imported - ALLOWED_IMPORTS
    # what it takes from the package exists there
    for node in ast.walk(lf.tree):
        if isinstance(node, ast.ImportFrom) and node.module == "ttimpact_ros.nodes.launch_params":
            for alias in node.names:
                assert hasattr(launch_params, alias.name), alias.name


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_every_executable_is_a_console_script_of_the_package(name):
    nodes = _load(name).calls("Node")
    assert nodes, f"{name} starts no node"
    scripts = _console_scripts()
    for call in nodes:
        kw = {k.arg: k.value for k in call.keywords}
        assert _const(kw.get("package")) == "ttimpact_ros", ast.unparse(call)
        executable = _const(kw.get("executable"))
        assert executable in scripts, f"{name}: {executable!r} is not one of {sorted(scripts)}"
        # a name would rename every node of a composed process to the same one
        assert "name" not in kw, f"{name}: {executable} is renamed"


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_every_config_file_named_exists(name):
    lf = _load(name)
    named = {c for c in (_const(n) for n in ast.walk(lf.tree))
             if c and re.fullmatch(r"[\w.-]+\.(yaml|xml|env)", c)}
    assert named or lf.includes(), f"{name} names no configuration file"
    missing = {c for c in named if not (CONFIG_DIR / c).is_file()}
    assert not missing, f"{name} names {sorted(missing)}, not in config/"
    for included in lf.includes():
        assert (LAUNCH_DIR / included).is_file(), f"{name} includes {included}, not in launch/"
    assert len(lf.calls("IncludeLaunchDescription")) == len(lf.includes()), \
        f"{name} includes a launch file by a computed name"
    # the defaults are looked up in the installed package's share/ttimpact_ros/config, an
    # included file beside this one
    for call in lf.calls("PathJoinSubstitution"):
        root, *parts = call.args[0].elts
        if _call_name(root) == "ThisLaunchFileDir":
            assert len(parts) == 1 and _const(parts[0]).endswith(".launch.py")
        else:
            assert _call_name(root) == "FindPackageShare" and _const(root.args[0]) == "ttimpact_ros"
            assert _const(parts[0]) == "config"


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_arguments_are_described_declared_once_and_read(name):
    lf = _load(name)
    args = lf.all_arguments()
    names = [a.name for a in args]
    assert None not in names and len(names) == len(set(names)), names
    assert {"namespace", "params_file"} <= set(names)
    for a in args:
        assert a.description and len(a.description) > 20, f"{name}: {a.name} undescribed"
    read = lf.read_configurations()
    assert None not in read, f"{name} reads a launch configuration by a computed name"
    own = {a.name for a in lf.arguments()}
    assert own <= set(read) <= set(names), \
        f"{name}: declares {sorted(own)} (with its includes {sorted(names)}), reads {set(read)}"
    params_default = next(a for a in args if a.name == "params_file").default
    assert params_default and (CONFIG_DIR / params_default).is_file()


def _doc_sections() -> dict[str, str]:
    sections: dict[str, str] = {}
    for block in re.split(r"^## ", DOC.read_text(), flags=re.M)[1:]:
        title, _, body = block.partition("\n")
        m = re.match(r"`([\w.]+\.launch\.py)`", title)
        if m:
            sections[m.group(1)] = body
    return sections


@pytest.mark.parametrize("name", LAUNCH_FILES)
def test_every_argument_is_documented_with_its_default(name):
    section = _doc_sections().get(name)
    assert section is not None, f"docs/launch.md has no section for {name}"
    rows = {m.group(1): m.group(2) for m in
            re.finditer(r"^\| `(\w+)` \| ([^|]+) \|", section, flags=re.M)}
    args = _load(name).all_arguments()
    assert set(rows) == {a.name for a in args}, f"{name}: documented {sorted(rows)}"
    for a in args:
        cell = rows[a.name]
        if a.required:
            assert "required" in cell, (a.name, cell)
        elif a.default:
            assert a.default in cell, (a.name, a.default, cell)
        else:
            assert "''" in cell, (a.name, cell)


def test_the_ros_page_links_the_launch_and_workspace_pages():
    text = (REPO / "docs" / "ros.md").read_text()
    assert "(launch.md)" in text and "(workspace.md)" in text


# --- the parameter-file rewriting --------------------------------------------------------

def test_relative_node_keys_match_any_namespace_and_absolute_keys_stay():
    doc = {"processor_node": {"ros__parameters": {"warmup_s": 1.5}},
           "/**": {"ros__parameters": {"use_sim_time": True}},
           "/mavros/**/obstacle": {"ros__parameters": {"x": 1}}}
    out = params_for_any_namespace(doc)
    assert list(out) == ["/**/processor_node", "/**", "/mavros/**/obstacle"]
    assert out["/**/processor_node"] == {"ros__parameters": {"warmup_s": 1.5}}


@pytest.mark.parametrize("bad", [None, [1, 2], "text", {1: {}}])
def test_a_file_that_is_not_a_parameter_mapping_is_refused(bad):
    with pytest.raises(ValueError, match="maps node names"):
        params_for_any_namespace(bad, source="my.yaml")


def test_the_rewritten_copy_keeps_every_value_and_its_type(tmp_path):
    src = CONFIG_DIR / "scan_node.yaml"
    out = Path(params_file_for_any_namespace(str(src)))
    try:
        assert out != src and out.name.startswith("scan_node_")
        original = yaml.safe_load(src.read_text())["scan_node"]["ros__parameters"]
        rewritten = yaml.safe_load(out.read_text())
        assert list(rewritten) == ["/**/scan_node"]
        values = rewritten["/**/scan_node"]["ros__parameters"]
        assert values == original
        assert [type(v) for v in values.values()] == [type(v) for v in original.values()]
    finally:
        out.unlink()
    absolute = tmp_path / "abs.yaml"
    absolute.write_text("/**:\n  ros__parameters:\n    a: 1\n")
    assert params_file_for_any_namespace(str(absolute)) == str(absolute)
    with pytest.raises(FileNotFoundError, match="parameter file not found"):
        params_file_for_any_namespace(str(tmp_path / "none.yaml"))


@pytest.mark.ros
def test_a_rewritten_file_reaches_a_node_in_a_namespace_the_original_does_not():
    import rclpy
    from rclpy.node import Node

    src = str(CONFIG_DIR / "scan_node.yaml")
    expected = yaml.safe_load(Path(src).read_text())["scan_node"]["ros__parameters"]
    rewritten = params_file_for_any_namespace(src)

    def max_tti_s(params_file: str, namespace: str) -> float | None:
        context = rclpy.Context()
        rclpy.init(args=["x", "--ros-args", "--params-file", params_file], context=context)
        try:
            node = Node("scan_node", namespace=namespace, context=context,
                        automatically_declare_parameters_from_overrides=True)
            value = node.get_parameter_or("max_tti_s", None).value
            node.destroy_node()
            return value
        finally:
            rclpy.shutdown(context=context)

    try:
        assert max_tti_s(rewritten, "robot1") == expected["max_tti_s"]
        assert max_tti_s(rewritten, "") == expected["max_tti_s"]
        assert max_tti_s(src, "") == expected["max_tti_s"]
        assert max_tti_s(src, "robot1") is None
    finally:
        Path(rewritten).unlink()

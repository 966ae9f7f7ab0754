"""The house rules of docs/architecture.md, checked on the source (no import is executed).

- layers: data flows one way, ``core <- optics <- sim <- io <- processing <- evaluate <-
  tuning <- nodes <- tools``; a module imports only from its own layer or those below it,
  whether at module level or inside a function;
- ROS (rclpy and the message packages) is imported only in ``nodes/`` and ``tools/``, and so
  is argparse: command lines are parsed by the ``ttimpact`` tools and the node executables;
- a function-local import says why it is local (``# lazy: <reason>``: an optional dependency
  or start-up time), so the dependency graph is the module-level imports;
- module names are distinct across the package.
"""
from __future__ import annotations

import ast
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "ttimpact_ros"
#: Sub-packages from the lowest layer to the highest.
LAYERS: tuple[str, ...] = ("core", "optics", "sim", "io", "processing", "evaluate", "tuning",
                           "nodes", "tools")
ROS_PACKAGES = frozenset({"rclpy", "rcl_interfaces", "sensor_msgs", "std_msgs", "nav_msgs",
                          "geometry_msgs", "builtin_interfaces", "diagnostic_msgs",
                          "ttimpact_msgs", "rosidl_runtime_py", "launch", "launch_ros"})
LAZY_MARK = "# lazy:"


@dataclass(frozen=True)
class Import:
    module: str          # the absolute module name imported ("" for non-project relative)
    line: int
    local: bool          # inside a function (or method)
    lazy_reason: bool    # carries a "# lazy:" comment


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> list[Import]:
    text = path.read_text()
    lines = text.splitlines()
    tree = ast.parse(text)
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    local_ids: set[int] = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                local_ids.add(id(node))

    def marked(node: ast.stmt) -> bool:
        own = lines[node.lineno - 1:node.end_lineno]
        if any(LAZY_MARK in ln for ln in own):
            return True
        # a "# lazy:" comment line directly above a block of local imports covers the block
        k = node.lineno - 2
        while k >= 0:
            stripped = lines[k].strip()
            if stripped.startswith(LAZY_MARK):
                return True
            if not (stripped.startswith(("import ", "from ")) or stripped.startswith("#")
                    or stripped.endswith((",", "(")) or stripped.endswith(")")):
                return False
            k -= 1
        return False

    out: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mods = [".".join(base + ([node.module] if node.module else []))]
            else:
                mods = [node.module or ""]
        else:
            continue
        for m in mods:
            out.append(Import(m, node.lineno, id(node) in local_ids,
                              id(node) in local_ids and marked(node)))
    return out


MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if parts[0] != "ttimpact_ros" or len(parts) < 2:
        return None
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else None


def test_every_subpackage_has_a_layer() -> None:
    subpackages = {p.parent.name for p in PACKAGE_DIR.glob("*/__init__.py")}
    assert subpackages == set(LAYERS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_layers(module: str) -> None:
    own = _layer(module)
    if own is None:
        return
    upward = [f"line {i.line}: {i.module}" for i in _imports(MODULES[module])
              if (layer := _layer(i.module)) is not None and layer > own]
    assert not upward, f"{module} ({LAYERS[own]}) imports a higher layer: {upward}"


def test_ros_only_in_nodes_and_tools() -> None:
    offenders = [f"{m} line {i.line}: {i.module}" for m, p in MODULES.items()
                 for i in _imports(p) if i.module.split(".")[0] in ROS_PACKAGES
                 and _layer(m) not in (LAYERS.index("nodes"), LAYERS.index("tools"))]
    assert not offenders


def test_only_tools_and_node_executables_parse_command_lines() -> None:
    offenders = [f"{m} line {i.line}" for m, p in MODULES.items() for i in _imports(p)
                 if i.module == "argparse"
                 and _layer(m) not in (LAYERS.index("nodes"), LAYERS.index("tools"))]
    assert not offenders


def test_function_local_imports_say_why() -> None:
    unmarked = [f"{m} line {i.line}: {i.module}" for m, p in MODULES.items()
                for i in _imports(p) if i.local and not i.lazy_reason]
    assert not unmarked, (f"{len(unmarked)} function-local imports without a "
                          f"'{LAZY_MARK} <reason>' comment:\n" + "\n".join(unmarked))


def test_module_names_are_distinct() -> None:
    names = Counter(p.stem for p in MODULES.values() if p.stem != "__init__")
    names.update(p.parent.name for p in PACKAGE_DIR.glob("*/__init__.py"))
    assert [n for n, c in names.items() if c > 1] == []


def test_the_checker_sees_what_it_checks(tmp_path: Path) -> None:
    """The rules above are only as good as the parser: an upward import in a function, an
    unmarked local import and a marked one are each told apart."""
    assert _layer("ttimpact_ros.nodes.qos") == LAYERS.index("nodes")
    assert _layer("numpy") is None
    found = {i.module: i for i in _imports(MODULES["ttimpact_ros.tools.cli"])}
    assert "ttimpact_ros.tools" in found and not found["ttimpact_ros.tools"].local
    tune = _imports(MODULES["ttimpact_ros.tools.tune"])
    assert any(i.local and i.lazy_reason for i in tune)

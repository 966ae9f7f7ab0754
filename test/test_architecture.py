"""The house rules of docs/architecture.md, checked on the source (no import is executed).

- layers: data flows one way, ``core <- optics <- sim <- io <- processing <- evaluate <-
  tuning <- nodes <- tools``; a module imports only from its own layer or those below it,
  whether at module level or inside a function;
- ROS (rclpy and the message packages) is imported only in ``nodes/`` and ``tools/``, and so
  is argparse: command lines are parsed by the ``ttimpact`` tools and the node executables;
- a function-local import says why it is local (``# lazy: <reason>``: an optional dependency
  or start-up time), so the dependency graph is the module-level imports;
- module names are distinct across the package, except that a ``tools/`` subcommand module
  named after its command (``COMMAND`` with '-' -> '_') may share its name with one module
  of another layer (``tools/avoid.py``, ``ttimpact avoid``, beside ``evaluate/avoid.py``);
- a ``tools/`` subcommand module (one that defines ``COMMAND``) imports no other
  subcommand module: what commands share lives in modules of its own.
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


def _command_of(text: str) -> str | None:
    """The module-level ``COMMAND = "..."`` of a source (a ``ttimpact`` subcommand's name)."""
    for node in ast.parse(text).body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name) and node.targets[0].id == "COMMAND"
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)):
            return node.value.value
    return None


def _name_clashes(package_dir: Path) -> list[str]:
    """Module and sub-package names under ``package_dir`` used more than once, but for a
    ``tools/`` module named after its command beside one module of another layer."""
    by_name: dict[str, list[Path]] = {}
    for p in sorted(package_dir.rglob("*.py")):
        if p.stem != "__init__":
            by_name.setdefault(p.stem, []).append(p)
    names = Counter(p.parent.name for p in package_dir.glob("*/__init__.py"))
    for name, paths in by_name.items():
        named_after_command = [p for p in paths if p.parent == package_dir / "tools" and
                               (_command_of(p.read_text()) or "").replace("-", "_") == name]
        others = [p for p in paths if p not in named_after_command]
        pardoned = len(named_after_command) == 1 and len(others) == 1 and name not in names
        names[name] += 1 if pardoned else len(paths)
    return sorted(n for n, c in names.items() if c > 1)


def test_module_names_are_distinct() -> None:
    assert _name_clashes(PACKAGE_DIR) == []


def test_only_a_command_named_tool_shares_a_name(tmp_path: Path) -> None:
    """The one exception of the distinct-names rule is that narrow: a clash is still found
    for a tools module that is not named after its command, is no command, shares with two
    modules or with a sub-package, and for two modules outside tools."""
    def package(files: dict[str, str]) -> Path:
        root = tmp_path / f"pkg{len(list(tmp_path.iterdir()))}"
        for sub in ("evaluate", "sim", "nodes", "tools"):
            (root / sub).mkdir(parents=True)
            (root / sub / "__init__.py").write_text("")
        for rel, text in files.items():
            (root / rel).write_text(text)
        return root

    command = 'COMMAND = "avoid"\n'
    assert _name_clashes(package({"tools/avoid.py": command, "evaluate/avoid.py": ""})) == []
    assert _name_clashes(package({"tools/avoid.py": 'COMMAND = "avoid-bench"\n',
                                  "evaluate/avoid.py": ""})) == ["avoid"]
    assert _name_clashes(package({"tools/avoid.py": "", "evaluate/avoid.py": ""})) == ["avoid"]
    assert _name_clashes(package({"tools/avoid.py": command, "evaluate/avoid.py": "",
                                  "sim/avoid.py": ""})) == ["avoid"]
    assert _name_clashes(package({"nodes/avoid.py": "", "evaluate/avoid.py": ""})) == ["avoid"]
    assert _name_clashes(package({"tools/sim.py": 'COMMAND = "sim"\n'})) == ["sim"]


def _imported_modules(module: str, text: str) -> set[str]:
    """Every module a source may import, wherever the import is (``from P import N`` gives
    both ``P`` and ``P.N``: ``N`` may be a module)."""
    package = module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - max(node.level - 1, 0)]
            parts = (base if node.level else []) + ([node.module] if node.module else [])
            out.add(".".join(parts))
            out.update(".".join([*parts, a.name]) for a in node.names)
    return out


def _subcommand_imports(sources: dict[str, str]) -> list[str]:
    """``A -> B`` for every subcommand module A (a tools module defining ``COMMAND``) that
    imports another subcommand module B; ``sources``: module name -> source text."""
    commands = {m for m, text in sources.items()
                if m.startswith("ttimpact_ros.tools.") and _command_of(text) is not None}
    return sorted(f"{m} -> {other}" for m in commands
                  for other in _imported_modules(m, sources[m]) & (commands - {m}))


def test_subcommands_do_not_import_each_other() -> None:
    sources = {m: p.read_text() for m, p in MODULES.items()}
    assert _subcommand_imports(sources) == []


def test_the_subcommand_import_check_sees_every_form() -> None:
    """Absolute, relative, ``from package import module`` and function-local imports of
    another subcommand are each found; the shared helpers' module and cli are not commands."""
    forms = ["from ttimpact_ros.tools.b import x", "import ttimpact_ros.tools.b",
             "from ttimpact_ros.tools import b", "from . import b", "from .b import x",
             "def f():\n    from ttimpact_ros.tools.b import x  # lazy: test"]
    for form in forms:
        sources = {"ttimpact_ros.tools.a": f'COMMAND = "a"\n{form}\n',
                   "ttimpact_ros.tools.b": 'COMMAND = "b"\n'}
        assert _subcommand_imports(sources) == ["ttimpact_ros.tools.a -> ttimpact_ros.tools.b"]
    shared = {"ttimpact_ros.tools.a": 'COMMAND = "a"\nfrom ttimpact_ros.tools.arguments '
                                      'import x\nfrom ttimpact_ros.tools.cli import CliError\n',
              "ttimpact_ros.tools.arguments": "from ttimpact_ros.tools.cli import CliError\n",
              "ttimpact_ros.tools.cli": "import ttimpact_ros.tools\n"}
    assert _subcommand_imports(shared) == []


def test_the_checker_sees_what_it_checks(tmp_path: Path) -> None:
    """The rules above are only as good as the parser: an upward import in a function, an
    unmarked local import and a marked one are each told apart."""
    assert _layer("ttimpact_ros.nodes.qos") == LAYERS.index("nodes")
    assert _layer("numpy") is None
    found = {i.module: i for i in _imports(MODULES["ttimpact_ros.tools.cli"])}
    assert "ttimpact_ros.tools" in found and not found["ttimpact_ros.tools"].local
    tune = _imports(MODULES["ttimpact_ros.tools.tune"])
    assert any(i.local and i.lazy_reason for i in tune)


# -- function length ---------------------------------------------------------------------
MAX_FUNCTION_LINES = 80
LONG_MARK = "# long:"


def _long_functions(text: str) -> list[tuple[str, int, int]]:
    """``(name, line, length)`` of each function over :data:`MAX_FUNCTION_LINES` lines (from
    its ``def`` to its last line) without a ``# long: <reason>`` comment on the line directly
    above it (above its decorators, when it has some)."""
    lines = text.splitlines()
    out = []
    for fn in ast.walk(ast.parse(text)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        length = fn.end_lineno - fn.lineno + 1
        top = min([fn.lineno] + [d.lineno for d in fn.decorator_list])
        above = lines[top - 2].strip() if top >= 2 else ""
        if length > MAX_FUNCTION_LINES and not above.startswith(LONG_MARK):
            out.append((fn.name, fn.lineno, length))
    return out


def test_no_function_is_longer_than_the_limit_unless_it_says_why() -> None:
    offenders = [f"{m}.{name} (line {line}): {n} lines" for m, p in MODULES.items()
                 for name, line, n in _long_functions(p.read_text())]
    assert not offenders, (f"functions over {MAX_FUNCTION_LINES} lines without a "
                           f"'{LONG_MARK} <reason>' comment above them:\n" + "\n".join(offenders))


# -- nodes take nothing from the experiments ------------------------------------------------
def test_nodes_do_not_import_the_experiments() -> None:
    """The nodes run on a robot: scene geometry, worlds and readouts live below them, the
    experiments (``evaluate/``) and the tuning above the processing are the tools' business."""
    offenders = [f"{m} line {i.line}: {i.module}" for m, p in MODULES.items()
                 if _layer(m) == LAYERS.index("nodes") for i in _imports(p)
                 if _layer(i.module) in (LAYERS.index("evaluate"), LAYERS.index("tuning"))]
    assert not offenders


# -- the readout is chosen from its table ---------------------------------------------------
READOUT_TABLE_MODULE = "ttimpact_ros.processing.readouts"


def _readout_names() -> frozenset[str]:
    """The keys of READOUTS, read from the table's source (classes' ``name`` attributes)."""
    tree = ast.parse(MODULES[READOUT_TABLE_MODULE].read_text())
    return frozenset(
        node.value.value for cls in ast.walk(tree) if isinstance(cls, ast.ClassDef)
        for node in cls.body if isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == "name" for t in node.targets)
        and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str))


def _readout_branches(text: str, names: frozenset[str]) -> list[str]:
    """Places that decide by a readout's name instead of its class: a comparison of a
    readout name with something called ``*readout*``, a ``.get("readout", default)``
    fallback, a literal list of the readout names."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            named = any(isinstance(s, ast.Constant) and s.value in names for s in sides)
            if named and any("readout" in ast.unparse(s) for s in sides):
                out.append(f"line {node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                and node.func.attr == "get" and len(node.args) == 2 \
                and isinstance(node.args[0], ast.Constant) and node.args[0].value == "readout":
            out.append(f"line {node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, (ast.Tuple, ast.List, ast.Set)) and len(node.elts) > 1 and all(
                isinstance(e, ast.Constant) and e.value in names for e in node.elts):
            out.append(f"line {node.lineno}: {ast.unparse(node)}")
    return out


def test_the_readout_is_chosen_from_its_table_everywhere() -> None:
    names = _readout_names()
    assert {"energy", "interpolation"} <= names
    offenders = [f"{m} {where}" for m, p in MODULES.items() if m != READOUT_TABLE_MODULE
                 for where in _readout_branches(p.read_text(), names)]
    assert not offenders, "decide through processing.readouts.READOUTS:\n" + "\n".join(offenders)


def test_the_new_checkers_see_what_they_check() -> None:
    long_body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    assert [n for n, _, _ in _long_functions(f"def f():\n{long_body}\n")] == ["f"]
    assert _long_functions(f"# long: a numba kernel\n@dec\ndef f():\n{long_body}\n") == []
    assert _long_functions("def f():\n    return 1\n") == []
    names = frozenset({"energy", "interpolation"})
    bad = ('if values["readout"] == "interpolation": pass\n'
           'r = values.get("readout", "energy")\n'
           'CHOICES = ("energy", "interpolation")\n')
    assert len(_readout_branches(bad, names)) == 3
    assert _readout_branches('if mode == "energy": pass\nx = READOUTS[v["readout"]]\n',
                             names) == []

"""One default frame id across the package (io/topics.py: DEFAULT_FRAME_ID, a body-like frame
x forward, z up, REP-103): every ``frame_id`` default of a function, CLI flag or node
parameter is it (or '' = take the input's), no other frame name is spelled out as a default,
and the docs and examples name it."""
from __future__ import annotations

import ast
import re
from pathlib import Path

from ttimpact_ros.io.topics import DEFAULT_FRAME_ID
from ttimpact_ros.nodes.node_params import (AVOIDANCE_PARAMS, CAMERA_PARAMS, REPLAY_PARAMS,
                                            SCAN_PARAMS)

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "ttimpact_ros"


def _sources() -> list[tuple[Path, ast.Module]]:
    return [(p, ast.parse(p.read_text(), str(p))) for p in sorted(PACKAGE.rglob("*.py"))]


def _is_default_name(node: ast.expr | None) -> bool:
    """``DEFAULT_FRAME_ID`` (the constant itself) or ``''`` (the input's frame)."""
    return (isinstance(node, ast.Name) and node.id == "DEFAULT_FRAME_ID") or (
        isinstance(node, ast.Constant) and node.value == "")


def test_every_frame_id_default_in_the_code_is_the_one_constant() -> None:
    bad: list[str] = []
    seen = 0
    for path, tree in _sources():
        where = path.relative_to(REPO)
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                args = node.args
                pos = args.posonlyargs + args.args
                pairs = list(zip(pos[len(pos) - len(args.defaults):], args.defaults))
                pairs += [(a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults) if d]
                for arg, default in pairs:
                    if arg.arg == "frame_id":
                        seen += 1
                        if not _is_default_name(default):
                            bad.append(f"{where}:{node.lineno} {node.name}(frame_id=...)")
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "add_argument" and node.args
                    and isinstance(node.args[0], ast.Constant)
                    and node.args[0].value == "--frame-id"):
                seen += 1
                default = next((k.value for k in node.keywords if k.arg == "default"), None)
                if not _is_default_name(default):
                    bad.append(f"{where}:{node.lineno} --frame-id default")
    assert seen >= 6, seen          # bag writer (2), sink, offline, harness (2), CLIs (2)
    assert not bad, bad


def test_node_parameters_default_to_the_constant_or_the_input_frame() -> None:
    by_table = {t: {p.name: p.default for p in params} for t, params in (
        ("camera", CAMERA_PARAMS), ("replay", REPLAY_PARAMS), ("scan", SCAN_PARAMS))}
    assert by_table["camera"]["frame_id"] == DEFAULT_FRAME_ID
    assert by_table["replay"]["frame_id"] == "" and by_table["scan"]["frame_id"] == ""
    # the base frame of the stamped commands is REP-105's, not the camera's
    assert {p.name: p.default for p in AVOIDANCE_PARAMS}["cmd_vel_frame_id"] == "base_link"


def test_no_other_frame_name_is_spelled_out() -> None:
    """The name appears once in the code (its definition); no optical-frame name anywhere in
    the code, the configuration or the docs."""
    literal = re.compile(r"""["']""" + re.escape(DEFAULT_FRAME_ID) + r"""["']""")
    defined = [p.relative_to(REPO).as_posix() for p in PACKAGE.rglob("*.py")
               if literal.search(p.read_text())]
    assert defined == ["ttimpact_ros/io/topics.py"]
    optical = re.compile(r"\w*optical_frame\w*|camera_optical\w*")
    texts = [*PACKAGE.rglob("*.py"), *(REPO / "config").glob("*.yaml"),
             *(REPO / "docs").glob("*.md"), REPO / "README.md"]
    hits = [f"{p.relative_to(REPO)}: {m.group(0)}" for p in texts
            for m in optical.finditer(p.read_text())]
    assert not hits, hits


def test_the_docs_and_the_nav2_examples_name_the_default_frame() -> None:
    ros = (REPO / "docs" / "ros.md").read_text()
    frames = ros[ros.index("## Frames"):]
    frames = frames[:frames.index("\n## ", 1)] if "\n## " in frames[1:] else frames
    assert f"`{DEFAULT_FRAME_ID}`" in frames and "REP-103" in frames and "REP-105" in frames
    assert f"--child-frame-id {DEFAULT_FRAME_ID}" in frames
    for name in ("nav2_collision_monitor.yaml", "nav2_local_costmap.yaml"):
        text = (REPO / "config" / name).read_text()
        assert f"--child-frame-id {DEFAULT_FRAME_ID}" in text, name

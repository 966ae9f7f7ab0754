"""``ttimpact params``: the processor's parameters from the one schema.

``ttimpact params --yaml --algorithm N`` writes the ROS parameter file of algorithm N
(``processor_node: ros__parameters: ...``, every pipeline and node parameter with its
description and range as a comment); ``config/algorithm{1..4}.yaml`` are exactly this output
(a test keeps them in sync: regenerate with ``ttimpact params --write-config``). Without
``--yaml`` it prints the parameters as a Markdown table.

``ttimpact params --adopt RUN_DIR [RUN_DIR ...]`` makes the best candidates of ``ttimpact
tune`` runs the algorithms' tuned presets: it rewrites :mod:`ttimpact_ros.core.tuned` (values
and provenance), then ``config/algorithm{1..4}.yaml`` and ``docs/parameters.md`` from it.
"""
from __future__ import annotations

import argparse
import json
import pprint
from pathlib import Path
from typing import Any, Mapping

from ttimpact_ros.core import tuned as tuned_mod
from ttimpact_ros.core.config_files import REPO_CONFIG_DIR
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import (ALGORITHMS, SCHEMA, SCHEMA_BY_NAME, check_tuned,
                                      markdown_table, tuned_values)
from ttimpact_ros.nodes.node_params import (AVOIDANCE_PARAMS, CAMERA_PARAMS, REPLAY_PARAMS,
                                            SCAN_PARAMS, UNWRAP_PARAMS)
from ttimpact_ros.processing.processor_schema import PROCESSOR_PARAMS, yaml_value
from ttimpact_ros.tools.parameter_files import processor_yaml, range_text, tuned_note

COMMAND = "params"
HELP = "print the processor's parameters (Markdown table, or ROS YAML per algorithm)"

CONFIG_DIR = REPO_CONFIG_DIR
DOCS_PARAMETERS = Path(__file__).resolve().parents[2] / "docs" / "parameters.md"
TUNED_MODULE = Path(__file__).resolve().parents[1] / "core" / "tuned.py"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--yaml", action="store_true",
                        help="print a ROS 2 parameter file (node: ros__parameters:)")
    parser.add_argument("--algorithm", type=int, default=DEFAULT_ALGORITHM, choices=ALGORITHMS,
                        help="the algorithm whose preset gives the values (default "
                             f"{DEFAULT_ALGORITHM}, the processor's)")
    parser.add_argument("--node", default="processor_node",
                        help="node name key of the YAML file (default processor_node)")
    parser.add_argument("-o", "--output", type=Path, help="write to this file")
    parser.add_argument("--write-config", action="store_true",
                        help=f"regenerate config/algorithm{{1..4}}.yaml ({CONFIG_DIR})")
    parser.add_argument("--adopt", nargs="+", type=Path, metavar="RUN_DIR",
                        help="make the best candidates of these `ttimpact tune` runs (their "
                             "--out directories or log.json files) the tuned presets, then "
                             "regenerate config/ and docs/parameters.md")
    parser.add_argument("--grid", default=None,
                        help="with --adopt: the grid of a run whose log does not record it")


def _node_tables() -> dict[str, tuple[str, Any]]:
    """Other nodes with a generated parameter file: title -> (node name, parameters)."""
    return {"Scan node (`scan_node`)": ("scan_node", SCAN_PARAMS),
            "Avoidance node (`avoidance_node`)": ("avoidance_node", AVOIDANCE_PARAMS)}


def _source_node_tables() -> dict[str, Any]:
    """The nodes whose parameters are documented but not written to a file of their own
    (their launch files take the processor's file, with a section each): title -> params."""
    return {"Camera node (`camera_node`)": CAMERA_PARAMS,
            "Replay node (`replay_node`)": REPLAY_PARAMS,
            "Unwrap node (`unwrap_node`)": UNWRAP_PARAMS}


def node_yaml(node: str, params: Any) -> str:
    """The parameter file of a node (every parameter at its default, described)."""
    lines = [f"# Parameters of {node} at their defaults. GENERATED from "
             "ttimpact_ros/nodes/node_params.py",
             "# by `ttimpact params --write-config`; do not edit by hand.",
             f"# Use: {node} --ros-args --params-file config/{node}.yaml",
             f"{node}:", "  ros__parameters:"]
    for p in params:
        flags = " (read-only)" if p.read_only else ""
        lines.append(f"    # {p.description}; {range_text(p)}{flags}")
        lines.append(f"    {p.name}: {yaml_value(p.default)}")
    return "\n".join(lines) + "\n"


def node_markdown_table(params: Any = PROCESSOR_PARAMS) -> str:
    """A node's own parameters (default: the processor's) as a Markdown table."""
    rows = ["| name | default | range | description |", "|---|---|---|---|"]
    for p in params:
        ro = " (read-only)" if p.read_only else ""
        rows.append(f"| `{p.name}` | `{yaml_value(p.default)}` | {range_text(p)}{ro} | "
                    f"{p.description} |")
    return "\n".join(rows)


def parameters_markdown() -> str:
    """``docs/parameters.md``: the processor's own and the pipeline's parameters."""
    return ("# Parameters\n\n"
            "Generated from the schema (`ttimpact_ros/core/schema.py`, "
            "`ttimpact_ros/processing/processor_schema.py`) and the tuned presets "
            "(`ttimpact_ros/core/tuned.py`) by `ttimpact params -o docs/parameters.md`; a "
            "test keeps it in sync. Schema defaults marked \"to be tuned\" are engineering "
            "starting points; each algorithm's preset lays its tuned values (below) over them. "
            "The paper does not publish its tuned values.\n\n## Processor node\n\n"
            + node_markdown_table()
            + "".join(f"\n\n## {title}\n\n" + node_markdown_table(params)
                      for title, (_, params) in _node_tables().items())
            + "".join(f"\n\n## {title}\n\n" + node_markdown_table(params)
                      for title, params in _source_node_tables().items())
            + "\n\n## Tuned presets\n\n" + tuned_markdown()
            + "\n\n## Pipeline (every stage)\n\n" + markdown_table() + "\n")


def tuned_markdown() -> str:
    """Per-algorithm tuned values beside the schema defaults, and how each was tuned."""
    tuned = {n: tuned_values(n) for n in ALGORITHMS}
    lines = []
    for n in ALGORITHMS:
        lines.append(f"- #{n}: " + tuned_note(n))
    names = [p for p in SCHEMA if any(p.name in t for t in tuned.values())]
    if not names:
        return "\n".join(lines)
    lines += ["", "| name | schema default | " + " | ".join(f"#{n}" for n in ALGORITHMS) + " |",
              "|---|---|" + "---|" * len(ALGORITHMS)]
    for p in names:
        cells = [f"{tuned[n][p.name]:.4g}" if p.name in tuned[n] else "" for n in ALGORITHMS]
        lines.append(f"| `{p.name}` | {p.default:g} | " + " | ".join(cells) + " |")
    lines += ["", "Empty cells: the parameter does not act in that algorithm, or was not "
              "searched; the schema default applies."]
    return "\n".join(lines)


def adoption_entry(log_path: Path, grid: str | None = None) -> tuple[int, dict[str, Any]]:
    """``(algorithm, {"values", "provenance"})`` of a tuner log's best candidate, its values
    checked as tuned values of that algorithm."""
    path = log_path / "log.json" if log_path.is_dir() else log_path
    try:
        log = json.loads(path.read_text())
        algorithm = int(log["config"]["algorithm"])
        best = log["best"]
        values, metrics = dict(best["values"]), dict(best["metrics"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a finished tuner log ({exc})") from None
    if metrics.get("infeasible"):
        raise ValueError(f"{path}: the best candidate breaks the run's constraint; nothing to "
                         "adopt")
    run_meta = log.get("run") or {}
    grid = run_meta.get("grid", grid)
    if grid is None:
        raise ValueError(f"{path}: the log does not record its grid; give --grid")
    values = check_tuned(algorithm, {k: v for k, v in values.items() if k in SCHEMA_BY_NAME})
    gens = log.get("generations", [])
    provenance = {
        "command": run_meta.get("command", f"ttimpact tune --algorithm {algorithm} "
                                           f"--grid {grid} (config {log['config']})"),
        "grid": grid, "optimizer": log["config"]["optimizer"],
        "popsize": log["config"]["popsize"], "generations": len(gens),
        "evaluations": int(log.get("evaluations", 0)),
        "elapsed_s": round(float(log.get("elapsed_s", 0.0)), 1),
        "workers": run_meta.get("workers"),
        "gadj_start": log.get("start_fitness"), "gadj": float(best["fitness"]),
        "spearman_mean": metrics.get("spearman_mean"),
        "separation": metrics.get("separation"),
        "overlap_free": metrics.get("overlap_free"),
        "contrast_limit": run_meta.get("contrast_limit"),
        "contrast_ratio": metrics.get("contrast_ratio"),
        "speed_ratio": metrics.get("speed_ratio"),
    }
    return algorithm, {"values": values, "provenance": provenance}


def tuned_module_text(tuned: Mapping[int, Mapping[str, Any]]) -> str:
    """The source of :mod:`ttimpact_ros.core.tuned` (deterministic)."""
    body = pprint.pformat({int(k): {"values": dict(sorted(v["values"].items())),
                                    "provenance": dict(v["provenance"])}
                           for k, v in sorted(tuned.items())}, width=96, sort_dicts=False)
    return ('"""Tuned values of the paper\'s four algorithms (section 3.9). GENERATED by\n'
            '``ttimpact params --adopt RUN_DIR`` from ``ttimpact tune`` runs -- do not edit by '
            'hand.\n\n``TUNED[algorithm] = {"values": {...}, "provenance": {...}}``; read '
            'through\n:func:`ttimpact_ros.core.schema.preset` / '
            ':func:`~ttimpact_ros.core.schema.tuned_values`.\n"""\n'
            "from __future__ import annotations\n\nfrom typing import Any\n\n"
            f"TUNED: dict[int, dict[str, Any]] = {body}\n")


def adopt(run_dirs: list[Path], grid: str | None = None, *, module: Path = TUNED_MODULE,
          config_dir: Path = CONFIG_DIR, docs: Path = DOCS_PARAMETERS) -> list[Path]:
    """Adopt tuner runs as the tuned presets: rewrite ``module`` (the source of
    :mod:`ttimpact_ros.core.tuned`), update the loaded presets, and regenerate the config
    files and the parameter docs from them; returns the files written."""
    tuned = {k: dict(v) for k, v in tuned_mod.TUNED.items()}
    for d in run_dirs:
        algorithm, entry = adoption_entry(d, grid)   # checked before anything is written
        tuned[algorithm] = entry
    text = tuned_module_text(tuned)
    namespace: dict[str, Any] = {}
    exec(compile(text, str(module), "exec"), namespace)  # never write a module that won't load
    if namespace["TUNED"] != tuned:
        raise AssertionError("tuned module text does not round-trip")  # pragma: no cover
    module.write_text(text)
    tuned_mod.TUNED.clear()   # the presets of this process follow the file just written
    tuned_mod.TUNED.update(tuned)
    return [module, *write_generated(config_dir=config_dir, docs=docs)]


def write_generated(node: str = "processor_node", *, config_dir: Path = CONFIG_DIR,
                    docs: Path = DOCS_PARAMETERS) -> list[Path]:
    """Regenerate ``config/algorithm{1..4}.yaml``, ``config/{scan,avoidance}_node.yaml`` and
    ``docs/parameters.md``."""
    written = []
    for n in ALGORITHMS:
        path = config_dir / f"algorithm{n}.yaml"
        path.write_text(processor_yaml(n, node))
        written.append(path)
    for other, params in _node_tables().values():
        path = config_dir / f"{other}.yaml"
        path.write_text(node_yaml(other, params))
        written.append(path)
    docs.write_text(parameters_markdown())
    return [*written, docs]


def run(args: argparse.Namespace) -> int:
    if args.adopt:
        for path in adopt(args.adopt, args.grid):
            print(f"wrote {path}")
        return 0
    if args.write_config:
        for path in write_generated(args.node):
            print(f"wrote {path}")
        return 0
    if args.yaml:
        text = processor_yaml(args.algorithm, args.node)
    else:
        text = parameters_markdown()
    if args.output:
        args.output.write_text(text)
    else:
        print(text, end="")
    return 0

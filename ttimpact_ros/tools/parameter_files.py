"""The processor's parameter file text: ``ttimpact params`` writes it
(``config/algorithm<N>.yaml``, docs/parameters.md), and so does ``ttimpact tune`` (its
``algorithm<N>_tuned.yaml``).

Not a subcommand (no ``COMMAND``): the commands that write parameter files import it.
"""
from __future__ import annotations

from typing import Any, Mapping

from ttimpact_ros.core.presets import DEFAULT_ALGORITHM, PRESETS_BY_NUMBER
from ttimpact_ros.core.schema import SCHEMA, STAGES, tuned_provenance, validate
from ttimpact_ros.processing.processor_schema import (PROCESSOR_PARAMS, processor_defaults,
                                                      yaml_value)


def range_text(p: Any) -> str:
    """A parameter's range as the generated files and tables show it."""
    if p.kind == "choice":
        return "one of " + ", ".join(map(str, p.choices))
    if p.kind in ("float", "int"):
        return f"[{p.low:g}, {p.high:g}]" + (f" {p.unit}" if p.unit else "") + \
            (" (log)" if p.log else "")
    return p.kind.replace("_", " ")


def processor_yaml(algorithm: int = DEFAULT_ALGORITHM, node: str = "processor_node", *,
                   overrides: Mapping[str, Any] | None = None, note: str | None = None) -> str:
    """The parameter file of ``algorithm`` for the processor node (deterministic text).

    ``overrides`` replace defaults (validated against the schema), e.g. a tuner's best values;
    ``note`` is a comment line saying where they come from (default: the provenance of the
    algorithm's tuned preset).
    """
    if note is None:
        note = tuned_note(algorithm)

    values = processor_defaults(algorithm)
    if overrides:
        values.update(validate(overrides))
    entry = PRESETS_BY_NUMBER[int(algorithm)]
    title = ([f"# Processor parameters of the paper's algorithm #{algorithm} (Skelton, Finn &",
              "# Brinkworth 2022; docs/algorithm.md 3). GENERATED from the parameter schema"]
             if entry.paper else
             [f"# Processor parameters of algorithm #{algorithm} -- {entry.description}",
              "# (core/presets.py; not the paper's). GENERATED from the parameter schema"])
    lines = [
        *title,
        "# (ttimpact_ros/core/schema.py, ttimpact_ros/processing/processor_schema.py) by",
        f"#   ttimpact params --yaml --algorithm {algorithm}",
        "# Do not edit by hand: change the schema and run `ttimpact params --write-config`.",
        f"# Use: processor_node --ros-args --params-file config/algorithm{algorithm}.yaml",
        *([f"# {note}"] if note else []),
        f"{node}:",
        "  ros__parameters:",
    ]

    def block(title: str, params: Any) -> None:
        lines.append(f"    # --- {title} ---")
        for p in params:
            flags = " (read-only)" if p.read_only else ""
            lines.append(f"    # {p.description}; {range_text(p)}{flags}")
            lines.append(f"    {p.name}: {yaml_value(values[p.name])}")

    block("node", PROCESSOR_PARAMS)
    for stage in STAGES:
        block(f"pipeline: {stage}", [p for p in SCHEMA if p.stage == stage])
    return "\n".join(lines) + "\n"


def tuned_note(algorithm: int) -> str:
    """The config file's comment line saying where its values come from."""
    prov = tuned_provenance(algorithm)
    if prov is None:
        return "Values: schema defaults (not tuned yet)."
    inherited = ""
    if "tuned_for_algorithm" in prov:
        moved = ", ".join(f"{k} {v:g}" for k, v in prov.get("overrides", {}).items())
        inherited = (f"#{prov['tuned_for_algorithm']}'s tuned values"
                     + (f" with {moved} (core/presets.py)" if moved else "") + ", ")
    return (f"Values: {inherited}tuned on the {prov['grid']} grid by `{prov['command']}` "
            f"({prov['generations']} generations, {prov['evaluations']} evaluations, "
            f"{prov['elapsed_s'] / 60:.0f} min): Gadj {prov['gadj_start']:.4g} -> "
            f"{prov['gadj']:.4g}.")

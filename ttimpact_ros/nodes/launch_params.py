"""Parameter files for nodes started in a namespace, as the launch files in ``launch/`` do.

A ROS 2 parameter file names each node by its fully qualified name, and a key without a
leading slash counts from the root: ``processor_node:`` (as in every ``config/*.yaml``)
means ``/processor_node``, so it does not reach ``/robot1/processor_node``, and the node
starts on its defaults without a word. :func:`params_file_for_any_namespace` rewrites such
relative keys to ``/**/processor_node``, which matches the node in whatever namespace the
launch file (or a ``PushRosNamespace`` around it) puts it, and keeps absolute and wildcard
keys (``/**``, ``/mavros/**/obstacle``) as they are. Pure YAML; no ROS import.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import yaml


def params_for_any_namespace(doc: Any, *, source: str = "parameter file") -> dict:
    """``doc`` (a parsed parameter file) with each relative node key ``k`` as ``/**/k``.

    Raises ``ValueError`` when ``doc`` is not a mapping of node names.
    """
    if not isinstance(doc, dict) or not all(isinstance(k, str) for k in doc):
        raise ValueError(f"{source}: a parameter file maps node names to "
                         f"'ros__parameters' (got {type(doc).__name__})")
    return {key if key.startswith("/") else f"/**/{key}": value for key, value in doc.items()}


def params_file_for_any_namespace(path: str) -> str:
    """``path`` itself when every node key is absolute already, else a rewritten copy
    (:func:`params_for_any_namespace`) in the temporary directory.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for one that is not a
    parameter file.
    """
    source = Path(path)
    if not source.is_file():
        raise FileNotFoundError(f"parameter file not found: {path}")
    doc = yaml.safe_load(source.read_text())
    rewritten = params_for_any_namespace(doc, source=path)
    if rewritten == doc:
        return path
    with tempfile.NamedTemporaryFile("w", prefix=f"{source.stem}_", suffix=".yaml",
                                     delete=False) as out:
        yaml.safe_dump(rewritten, out, sort_keys=False)
    return out.name

"""``ttimpact`` command-line entry point.

Every module in :mod:`ttimpact_ros.tools` that defines ``COMMAND`` (the subcommand name),
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int`` is a subcommand, so a
new tool is one new file. Modules are imported lazily only to register their arguments; heavy
imports belong inside ``run``. A subcommand module imports no other one: options and helpers
that several commands share are in :mod:`ttimpact_ros.tools.arguments` (and
:mod:`ttimpact_ros.tools.parameter_files`), which define no ``COMMAND``.

Errors the user can fix (bad files, bad parameters) are raised as :class:`CliError`,
``ValueError``, ``OSError`` or ``KeyError`` and printed as one line on stderr with exit code 2;
no traceback (set ``TTIMPACT_DEBUG=1`` to see one).
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from types import ModuleType
from typing import Sequence

import ttimpact_ros.tools as _tools_pkg


class CliError(Exception):
    """An error with a one-line message meant for the user."""


def _subcommand_modules() -> list[ModuleType]:
    mods = []
    for info in sorted(pkgutil.iter_modules(_tools_pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_") or info.name == "cli":
            continue
        mod = importlib.import_module(f"{_tools_pkg.__name__}.{info.name}")
        if hasattr(mod, "COMMAND") and hasattr(mod, "run"):
            mods.append(mod)
    return mods


def subcommand_names() -> list[str]:
    """Every ``ttimpact`` subcommand, in the order ``--help`` lists them."""
    return [mod.COMMAND for mod in _subcommand_modules()]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ttimpact", description="Insect-inspired time-to-impact tools (ttimpact_ros)."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _subcommand_modules():
        p = sub.add_parser(mod.COMMAND, help=getattr(mod, "HELP", ""),
                           description=getattr(mod, "HELP", None))
        if hasattr(mod, "add_arguments"):
            mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args._run(args)
    except KeyboardInterrupt:
        return 130
    except (CliError, ValueError, OSError, KeyError) as exc:
        if os.environ.get("TTIMPACT_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"ttimpact {args.command}: error: {msg}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    # `python -m` runs this file as __main__, a second copy of the module: dispatch through
    # the package's copy so the tools' CliError is the class caught above.
    from ttimpact_ros.tools.cli import main as _main

    sys.exit(_main())

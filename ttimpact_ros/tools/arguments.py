"""Argument groups and option parsing shared by several ``ttimpact`` subcommands.

Not a subcommand itself (no ``COMMAND``): the subcommand modules import their shared options
from here and never from each other, so each command stays one file that reads on its own.

- frame sources (``info``, ``convert``, ``process-bag``): :func:`add_source_arguments`,
  :func:`open_source_cli`;
- the processor's configuration (``process-bag``, ``accuracy``, ``avoid``):
  :func:`add_processor_arguments`, :func:`overrides_from_args`,
  :func:`warn_untrusted_calibration`, and with the DIS reference
  :func:`add_processor_and_dis_arguments`;
- the batched grid evaluation (``reproduce``, ``calibrate``):
  :func:`add_grid_evaluation_arguments`, :func:`build_grid_evaluation`;
- a parameter set laid over an algorithm's preset (``tune --start``, ``families --params``):
  :func:`start_values`;
- comma-separated option values: :func:`csv_list`, :func:`int_list`;
- progress on stderr (every long command): :func:`add_progress_argument`,
  :func:`progress_enabled`, :func:`progress_bar`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import yaml

from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import ALGORITHMS, SCHEMA_BY_NAME, preset, validate
from ttimpact_ros.io.bag import one_line
from ttimpact_ros.io.sources import KINDS, FrameSource, open_source
from ttimpact_ros.processing.processor_schema import read_parameter_file
from ttimpact_ros.tools.cli import CliError

# -- frame sources ----------------------------------------------------------------------------


def add_source_arguments(parser: argparse.ArgumentParser, *, topic_help: str | None = None
                         ) -> None:
    g = parser.add_argument_group("input options")
    g.add_argument("--kind", choices=KINDS,
                   help="input kind (default: from the file's magic or extension)")
    g.add_argument("--topic", help=topic_help or "image topic of a bag (needed when the bag "
                   "has several)")
    g.add_argument("--width", type=int, help="raw dumps: frame width (px)")
    g.add_argument("--height", type=int, help="raw dumps: frame height (px)")
    g.add_argument("--dtype", help="raw dumps: uint16 (little-endian, default), uint16be, "
                   "uint8, float32, float32be")
    g.add_argument("--fps", type=float, help="raw dumps and video: frame rate (Hz)")
    g.add_argument("--bit-depth", type=int, dest="bit_depth",
                   help="significant bits of 16-bit data without a header (default 12)")
    g.add_argument("--offset", type=int, help="raw dumps: bytes to skip at the start")


def source_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options for :func:`ttimpact_ros.io.open_source` (None = not given)."""
    return {k: getattr(args, k, None) for k in
            ("topic", "width", "height", "dtype", "fps", "bit_depth", "offset")}


def open_source_cli(args: argparse.Namespace, path: str | None = None) -> FrameSource:
    """``open_source`` for a tool's source arguments, every failure as a one-line
    :class:`~ttimpact_ros.tools.cli.CliError` (a reader bug or exotic corruption too: still one
    line, no traceback)."""
    path = args.src if path is None else path
    try:
        return open_source(path, kind=args.kind, **source_options(args))
    except (ValueError, OSError, KeyError) as exc:
        raise CliError(one_line(exc)) from exc
    except Exception as exc:
        raise CliError(f"{path}: cannot read ({type(exc).__name__}: {one_line(exc)})") from exc

# -- the processor's configuration ------------------------------------------------------------


def add_processor_arguments(parser: argparse.ArgumentParser) -> None:
    """The processor's configuration on a command line (read back by
    :func:`overrides_from_args`); shared by every tool that runs the processor offline."""
    parser.add_argument("--params-file", dest="params_file", metavar="YAML",
                        help="processor parameters (ROS parameter file or flat YAML)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="override one processor parameter (YAML value), repeatable")
    parser.add_argument("--algorithm", type=int, choices=ALGORITHMS,
                        help="the algorithm (default: the parameter file's, else the "
                             f"processor's default, {DEFAULT_ALGORITHM})")
    parser.add_argument("--calibration", metavar="YAML",
                        help="calibration file (the processor's calibration_file)")
    parser.add_argument("--node-name", default="processor_node",
                        help="section of --params-file to read (default processor_node)")


def add_processor_and_dis_arguments(parser: argparse.ArgumentParser) -> None:
    """The processor's configuration (:func:`add_processor_arguments`) and the DIS optical
    flow reference's; shared by ``ttimpact accuracy`` and ``ttimpact avoid``."""
    add_processor_arguments(parser)
    parser.add_argument("--dis-calibration", metavar="YAML",
                        help="DIS calibration (default config/calibration_dis_ring.yaml); "
                             "its metadata.dis_flow says how the flow is computed")
    parser.add_argument("--dis-preset", default="medium",
                        help="OpenCV DIS preset: ultrafast, fast or medium (default medium)")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``NAME:=VALUE`` (ROS style; ``NAME=VALUE`` also accepted), VALUE parsed as YAML."""
    out: dict[str, Any] = {}
    for item in items:
        sep = ":=" if ":=" in item else "="
        name, eq, text = item.partition(sep)
        if not eq or not name.strip():
            raise ValueError(f"-p {item!r}: expected NAME:=VALUE")
        try:
            out[name.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"-p {item!r}: VALUE is not a YAML scalar") from None
    return out


def overrides_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], int | None]:
    """Processor overrides and the algorithm from :func:`add_processor_arguments`' options:
    the parameter file, then ``-p`` items, then ``--calibration``; ``--algorithm`` wins."""
    values: dict[str, Any] = {}
    if args.params_file:
        values.update(read_parameter_file(args.params_file, node=args.node_name))
    values.update(parse_overrides(args.param))
    if args.calibration:
        values["calibration_file"] = args.calibration
    algorithm = args.algorithm
    if algorithm is not None and "algorithm" in values and int(values["algorithm"]) != algorithm:
        values.pop("algorithm")       # --algorithm wins over the file
    return values, algorithm


def warn_untrusted_calibration(command: str, calibration: Any) -> None:
    """Say on stderr, before any estimate is written, when a run's seconds should not be
    trusted: a calibration fitted for other energies (``MISMATCH``), the placeholder curve, no
    shipped fit, or fields without a curve (a
    :class:`~ttimpact_ros.processing.estimation.CalibrationChoice`)."""
    if calibration.mismatch or calibration.source != "file" or calibration.uncalibrated:
        print(f"ttimpact {command}: warning: calibration: {calibration.describe()}",
              file=sys.stderr)

# -- the grid evaluation ----------------------------------------------------------------------


def add_grid_evaluation_arguments(parser: argparse.ArgumentParser) -> None:
    """How the simulated grid is rendered and evaluated (read by
    :func:`build_grid_evaluation`); shared by ``ttimpact reproduce`` and ``ttimpact
    calibrate``."""
    parser.add_argument("--cache", metavar="DIR",
                        help="frame cache (default $TTIMPACT_CACHE or ~/.cache/ttimpact)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                        help="worker processes for rendering and evaluation (default: CPUs)")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed of the grid")
    parser.add_argument("--warmup-s", type=float, dest="warmup_s", default=None,
                        help="seconds processed before the no-motion frames (default 5)")
    parser.add_argument("--lag-s", type=float, dest="lag_s", default=None,
                        help="target peak searched until this long after the target leaves "
                        "the receptive field (default 0.3)")
    parser.add_argument("--preload", action="store_true",
                        help="hold all frames in memory instead of memory-mapping the cache")
    add_progress_argument(parser)


def build_grid_evaluation(args: argparse.Namespace, receptive_fields: Any = None) -> Any:
    """The :class:`~ttimpact_ros.evaluate.GridEvaluation` of ``--grid`` (default quick) or
    ``--manifest``, set up by :func:`add_grid_evaluation_arguments`' options."""
    # lazy: start-up time -- the CLI imports every subcommand to build its parser, and the
    # evaluation stack pulls in the simulator
    from ttimpact_ros.evaluate import GridEvaluation
    from ttimpact_ros.evaluate.frames import NO_MOTION_WARMUP_S, TARGET_LAG_S

    if args.jobs < 1:
        raise ValueError(f"--jobs {args.jobs} must be >= 1")
    source = args.manifest if getattr(args, "manifest", None) else (args.grid or "quick")
    return GridEvaluation(
        source, cache_dir=args.cache, jobs=args.jobs, preload=args.preload,
        warmup_s=NO_MOTION_WARMUP_S if args.warmup_s is None else args.warmup_s,
        lag_s=TARGET_LAG_S if args.lag_s is None else args.lag_s,
        receptive_fields=receptive_fields,
        grid_kw={"seed": args.seed} if source in ("quick", "paper") else None,
        progress=progress_enabled(args))

# -- parameter sets ---------------------------------------------------------------------------


def start_values(algorithm: int, path: Path | None) -> dict[str, Any]:
    """The tuner's start point: the algorithm's preset, with the values of ``path`` (a
    parameter YAML, or a tuner ``log.json`` whose best values are taken) laid over it.

    Stage switches in ``path`` must match the algorithm: a start point from another
    algorithm would silently search a different pipeline."""
    values = preset(algorithm)
    if path is None:
        return values
    if path.suffix == ".json":
        try:
            log = json.loads(path.read_text())
            loaded = dict(log["best"]["values"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a tuner log with a best candidate ({exc})") from None
        if log.get("config", {}).get("algorithm", algorithm) != algorithm:
            raise ValueError(f"{path}: a log of algorithm {log['config']['algorithm']}, "
                             f"not {algorithm}")
    else:
        loaded = read_parameter_file(path)
    pipeline = {k: v for k, v in loaded.items() if k in SCHEMA_BY_NAME}
    pipeline = validate(pipeline)
    for name, v in pipeline.items():
        if name.endswith("_enabled") and v != values[name]:
            raise ValueError(f"{path}: {name}={v} does not match algorithm {algorithm}")
    values.update(pipeline)
    return values

# -- comma-separated values -------------------------------------------------------------------


def csv_list(text: str | None, what: str) -> list[str] | None:
    """Comma-separated names of option ``--what`` (``None`` when not given; validated where
    they are used: the evaluation's tables)."""
    if text is None:
        return None
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise ValueError(f"--{what} is empty")
    return items


def number_settings(items: list[str], option: str, names: Sequence[str]) -> dict[str, float]:
    """``NAME=VALUE`` items of option ``--option`` as ``{NAME: float(VALUE)}``; a NAME not in
    ``names`` or a VALUE that is not a number is a ValueError naming the item."""
    out: dict[str, float] = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or name not in names:
            raise ValueError(f"--{option} {item!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(names)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--{option} {item!r}: {value!r} is not a number") from None
    return out


def int_list(text: str | None, what: str, example: str) -> list[int] | None:
    """Comma-separated integers of option ``--what`` (``None`` when not given)."""
    try:
        items = csv_list(text, what)
        return None if items is None else [int(x) for x in items]
    except ValueError:
        raise ValueError(f"--{what} {text!r}: expected integers like {example}") from None

# -- progress ---------------------------------------------------------------------------------


def add_progress_argument(parser: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``: progress bars and progress lines on stderr (read by
    :func:`progress_enabled`); results never go there."""
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress on stderr (default: shown when stderr is a terminal)")


def progress_enabled(args: argparse.Namespace) -> bool:
    """Whether to show progress: ``--progress`` / ``--no-progress``, else whether stderr is a
    terminal (a log file or a pipe gets no bars)."""
    flag = getattr(args, "progress", None)
    return sys.stderr.isatty() if flag is None else bool(flag)


def progress_bar(args: argparse.Namespace, **kwargs: Any) -> Any:
    """A tqdm bar on stderr, disabled unless :func:`progress_enabled`; ``kwargs`` go to tqdm
    (``total``, ``unit``, ``desc``, ...)."""
    from tqdm import tqdm  # lazy: start-up time (the CLI imports every subcommand)

    kwargs.setdefault("leave", False)
    return tqdm(file=sys.stderr, disable=not progress_enabled(args), **kwargs)

"""``ttimpact calibrate --out calibration.yaml``: fit eq. 18 per receptive field.

The generalised logistic ``E = A + (K - A) / (C + Q t^-B)^(1/V)`` (docs/algorithm.md section 4)
is fitted to each receptive field's target responses (the peak while the target is in the
receptive field) against ground-truth time to impact: sigma-weighted non-linear least squares
on the mean response per TTI (:func:`ttimpact_ros.core.calibration.fit_logistic`; bounds and
initial values documented there; ``C = 1`` unless ``--fix`` says otherwise). The responses
come from

- a simulated grid (``--grid quick|paper``) or ``ttimpact simulate`` recordings
  (``--manifest DIR``), processed with ``--algorithm`` and ``--params`` (the processor's
  parameter file: its pipeline parameters and receptive fields are used); or
- ``--responses FILE``: a ``report.json`` of ``ttimpact reproduce`` (with ``--algorithm``),
  or a CSV with a ``tti_s`` column and one response column per receptive field (or
  ``receptive_field`` + ``response`` columns);
- ``--closed-loop``: the processor itself (its defaults, the ring, or ``--params``) driven
  through the simulator's worlds with per-frame ground truth (``ttimpact accuracy``'s
  machinery): the posts world with four layouts and the corridor are fitted, one curve per
  receptive field from the per-frame (energy, truth ``L / v``) pairs -- median energy in
  log-spaced truth bins over 1-10 s, weighted by the bins' robust spread
  (:func:`ttimpact_ros.evaluate.closed_loop.calibration_fit.fit_closed_loop_calibration`); two more posts
  layouts and the hall are held out and the per-frame accuracy there is reported for the new
  curves and for ``--baseline`` (default: the calibration the processor uses now).
  ``--quick``: shorter and fewer drives. ``--json`` writes the comparison.
  ``--method dis`` fits the conventional baseline the same way: OpenCV DIS optical flow in
  the same receptive fields of the same frames (``--dis-gap``, ``--dis-flow-projection``,
  ``--dis-preset``, ``--dis-wrap``: :class:`ttimpact_ros.evaluate.dis.DisSettings`, recorded
  in the file's ``metadata.dis_flow`` so that ``ttimpact accuracy`` and ``ttimpact avoid``
  compute the flow the curves map).

Writes the calibration file the processor loads (``calibration_file``) and prints, per
receptive field, the residuals and the Table 4 style estimates at the mean response and at
mean +/- sigma for every TTI (NaN / inf where eq. 19 has no answer -- never a made-up value).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any, Mapping

from ttimpact_ros.core.calibration import (PARAM_NAMES, fit_logistic, load_calibration_file,
                                          load_calibrations, save_calibrations)
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.receptive_field import (energy_receptive_field_specs, paper_receptive_field,
                                               parse_receptive_fields)
from ttimpact_ros.core.schema import ALGORITHMS
from ttimpact_ros.processing.estimation import (differing_parameters, field_in_flow_gap,
                                                pipeline_provenance, resolve_calibration)
from ttimpact_ros.processing.processor_schema import (ENERGY_MIN_FLOW_ANGLE_DEG,
                                                      pipeline_parameters, processor_values,
                                                      read_parameter_file)
from ttimpact_ros.processing.readouts import EnergyReadout
from ttimpact_ros.tools.arguments import (add_grid_evaluation_arguments, build_grid_evaluation,
                                          int_list, number_settings, progress_enabled)

COMMAND = "calibrate"
HELP = "fit the eq. 18 logistic per receptive field to responses vs ground-truth TTI"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--grid", choices=("quick", "paper"), help="simulated grid")
    src.add_argument("--manifest", metavar="DIR", help="recordings of `ttimpact simulate`")
    src.add_argument("--responses", metavar="FILE",
                     help="precomputed responses: report.json of `ttimpact reproduce`, or CSV")
    src.add_argument("--closed-loop", action="store_true", dest="closed_loop",
                     help="fit every receptive field (default: the ring) from closed-loop "
                          "drives with per-frame ground truth, judged on held-out worlds")
    parser.add_argument("--quick", action="store_true",
                        help="--closed-loop: fewer and shorter drives (a smoke test)")
    parser.add_argument("--fit-seeds", metavar="N,N,...", default=None,
                        help="--closed-loop: the posts layouts driven for the fit (default "
                             "0,1,2,3; never the held-out 4, 5), with the corridor")
    parser.add_argument("--derotate", action="store_true",
                        help="--closed-loop: the drives give the processor (or DIS) the "
                             "camera's heading with every frame, as yaw_compensation with "
                             "odometry does (recorded as metadata.derotate)")
    parser.add_argument("--baseline", metavar="YAML",
                        help="--closed-loop: calibration compared on the held-out worlds "
                             "(default: the one the processor resolves now)")
    parser.add_argument("--json", metavar="FILE",
                        help="--closed-loop: write the held-out comparison as JSON")
    parser.add_argument("--out", "-o", required=True, metavar="YAML",
                        help="calibration file to write")
    parser.add_argument("--algorithm", type=int, choices=ALGORITHMS, default=None,
                        help="the algorithm whose motion energy is fitted (default: the "
                             f"--params file's, else the processor's, {DEFAULT_ALGORITHM}; "
                             "the energy readout is the one a curve maps: the "
                             "interpolation readout needs none)")
    parser.add_argument("--params", metavar="YAML",
                        help="processor parameter file (pipeline parameters, receptive_fields)")
    parser.add_argument("--receptive-field", action="append", dest="receptive_fields",
                        metavar="SPEC", help="receptive field 'name:az:el:w:h' (repeatable; "
                        "default: the --params file's, else the paper's left:90:0:2:8)")
    parser.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                        help="hold an eq. 18 parameter fixed (default C=1), repeatable")
    parser.add_argument("--mirror", action="append", default=[], metavar="SRC=DST",
                        help="also write receptive field DST with SRC's fit (e.g. left=right: "
                             "the rail grids pass the target on the left only, and the pipeline "
                             "is left-right symmetric), repeatable")
    parser.add_argument("--merge", action="store_true",
                        help="keep the other receptive fields of an existing --out file")
    dis = parser.add_argument_group("--closed-loop --method dis (the conventional baseline)")
    dis.add_argument("--method", choices=("tti", "dis"), default="tti",
                     help="--closed-loop: whose responses to fit: the processor's motion "
                          "energy (tti, default) or DIS optical flow (dis)")
    dis.add_argument("--dis-preset", default="medium", help="DIS preset (default medium)")
    dis.add_argument("--dis-gap", type=int, default=10, metavar="FRAMES",
                     help="flow from the frame this many back (default 10: 0.1 s at 100 Hz)")
    # --dis-readout: its name before "readout" came to mean the processor's readout only
    dis.add_argument("--dis-flow-projection", "--dis-readout", dest="dis_flow_projection",
                     choices=("signed", "magnitude"), default="signed",
                     help="signed: the flow along forward translation's direction (default); "
                          "magnitude: the flow vector's length (DisSettings.flow_projection)")
    dis.add_argument("--dis-wrap", action=argparse.BooleanOptionalAction, default=True,
                     help="pad the panorama circularly before DIS (default on)")
    add_grid_evaluation_arguments(parser)


def _fixed(items: list[str]) -> dict[str, float]:
    return number_settings(items, "fix", PARAM_NAMES) or {"C": 1.0}


def responses_from_file(path: str, algorithm: int | None) -> dict[str, tuple[list[float],
                                                                          list[float]]]:
    """Receptive field -> (tti, response) from a report.json or a CSV (module docstring)."""
    p = Path(path)
    text = p.read_text()
    if p.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        doc = json.loads(text)
        algos = doc.get("algorithms") if isinstance(doc, dict) else None
        if not algos:
            raise ValueError(f"{p}: not a `ttimpact reproduce` report (no 'algorithms')")
        key = str(algorithm or DEFAULT_ALGORITHM)
        if key not in algos:
            raise ValueError(f"{p}: no results for algorithm {key} (has {', '.join(algos)})")
        tti = [r["tti_s"] for r in doc["recordings"]]
        return {rf: (tti, v["target"]) for rf, v in algos[key]["responses"].items()}
    rows = list(csv.DictReader(text.splitlines()))
    if not rows or "tti_s" not in rows[0]:
        raise ValueError(f"{p}: a CSV needs a header with a 'tti_s' column")
    out: dict[str, tuple[list[float], list[float]]] = {}
    try:
        if "receptive_field" in rows[0] and "response" in rows[0]:
            for r in rows:
                t, v = out.setdefault(r["receptive_field"], ([], []))
                t.append(float(r["tti_s"]))
                v.append(float(r["response"]))
        else:
            cols = [c for c in rows[0] if c != "tti_s"]
            if not cols:
                raise ValueError(f"{p}: no response column beside 'tti_s'")
            for c in cols:
                name = "left" if c == "response" else c
                out[name] = ([float(r["tti_s"]) for r in rows], [float(r[c]) for r in rows])
    except (TypeError, ValueError) as exc:
        if "no response column" in str(exc):
            raise
        raise ValueError(f"{p}: non-numeric value ({exc})") from None
    return out


def _mirrors(items: list[str], fitted: dict[str, Any]) -> dict[str, str]:
    """``--mirror SRC=DST`` items -> {DST: SRC}; SRC must be a fitted receptive field."""
    out: dict[str, str] = {}
    for item in items:
        src, eq, dst = (x.strip() for x in item.partition("="))
        if not eq or not src or not dst or src == dst:
            raise ValueError(f"--mirror {item!r}: expected SRC=DST with two receptive fields")
        if src not in fitted:
            raise ValueError(f"--mirror {item!r}: {src!r} was not fitted (fitted: "
                             f"{', '.join(fitted)})")
        out[dst] = src
    return out


def _fmt(x: float) -> str:
    return "NaN" if math.isnan(x) else ("inf" if math.isinf(x) else f"{x:.3f}")


def _print_comparison(table: dict[str, Any]) -> None:
    keys = ("within_25pct", "false_alarm_rate", "stationary_clear_rate",
            "median_relative_error")
    print("held-out per-frame accuracy (" + ", ".join(keys) + ")")
    for label, subsets in table.items():
        for sub, block in subsets.items():
            vals = "  ".join(_fmt(float("nan") if block[k] is None else float(block[k]))
                             for k in keys)
            print(f"  {label:>10} {sub:>10}: {vals}")


def _closed_loop_values(args: argparse.Namespace, values: dict[str, Any]
                        ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The processor values the fit is for, and those the drives record with."""
    overrides = dict(values)
    if args.receptive_fields:
        overrides["receptive_fields"] = list(args.receptive_fields)
    if args.algorithm is not None:
        overrides["algorithm"] = args.algorithm
    # a calibration maps motion energy, whatever readout the processor later uses for the
    # ring; its default fields are the energy readout's ring (the 2 x 8 windows)
    overrides["readout"] = EnergyReadout.name
    overrides.setdefault("receptive_fields", energy_receptive_field_specs())
    # and its heading/tail gap (#5's schema default is the interpolation readout's)
    overrides.setdefault("min_flow_angle_deg", ENERGY_MIN_FLOW_ANGLE_DEG)
    proc_values = processor_values(overrides)
    # energies do not depend on the calibration nor on the heading/tail rule: record every
    # field's, then apply the rule when estimating
    record = processor_values({**overrides, "min_flow_angle_deg": 0.0})
    return proc_values, record


def _dis_flow_and_baseline(args: argparse.Namespace) -> tuple[Any, dict[str, Any] | None]:
    """``--method dis``: the DIS flow fitted and the ``--baseline`` curves (checked to map the
    same flow); ``(None, None)`` for the processor's energy."""
    # lazy: start-up time -- the closed loop pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop import dis_reference
    from ttimpact_ros.evaluate.dis import DisSettings

    if args.method != "dis":
        return None, None
    dis_flow = DisSettings(args.dis_preset, args.dis_gap, args.dis_flow_projection,
                           bool(args.dis_wrap))
    base_cals: dict[str, Any] | None = None
    # a baseline maps the same responses only if it was fitted for the same DIS flow:
    # checked before the drives, not after them
    if args.baseline:
        base_cals, base_flow = dis_reference.load_dis_calibration(args.baseline, dis_flow.preset)
        if base_flow != dis_flow:
            raise ValueError(f"--baseline {args.baseline} maps another DIS flow "
                             f"({base_flow.describe()}), not {dis_flow.describe()}")
    return dis_flow, base_cals


def _drive(args: argparse.Namespace, runs: list[Any], record: dict[str, Any], dis_flow: Any
           ) -> list[Any]:
    """The closed-loop drives of ``runs``, one line each on stderr with progress."""
    # lazy: start-up time -- the closed loop pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop import runs as closed_loop_runs

    out = []
    for spec in runs:
        r = closed_loop_runs.run_closed_loop(spec, record, methods=(args.method,),
                                             dis_calibrations={}, dis_flow=dis_flow,
                                             derotate=args.derotate)
        out.append(r)
        if progress_enabled(args):
            print(f"  {spec.name}: {r.t_s.size} frames in {r.seconds:.0f} s", file=sys.stderr)
    return out


def _print_closed_loop_fits(cals: dict[str, Any], meta: dict[str, Any]) -> None:
    for name, entry in meta["fits"].items():
        if name in meta["mirrored"]:
            print(f"receptive field {name}: not fitted ({entry.get('failed')}); takes the "
                  f"curve of {meta['mirrored'][name]} (mirrored about the perpendicular)")
        elif name in cals:
            c = cals[name]
            print(f"receptive field {name}: A={c.A:.6g} K={c.K:.6g} B={c.B:.6g} Q={c.Q:.6g} "
                  f"V={c.V:.6g}; {len(entry['bins']['tti'])} bins, {entry['frames']} frames, "
                  f"rms residual {entry['rms_residual']:.3g}")
        else:
            why = entry.get("skipped") or entry.get("failed")
            print(f"receptive field {name}: not fitted ({why})")


def _baseline(args: argparse.Namespace, proc_values: dict[str, Any], names: list[str],
              dis_flow: Any, base_cals: dict[str, Any] | None
              ) -> tuple[dict[str, Any] | None, str | None]:
    """The curves the new fit is compared with on the held-out worlds, and their label
    (``--baseline``, else the processor's own calibration; with DIS only ``--baseline``)."""
    if dis_flow is not None:
        if base_cals is None:
            return None, None
        return {n: base_cals.get(n) for n in names}, str(args.baseline)
    if args.baseline:
        base = load_calibrations(args.baseline)
        base_label = str(args.baseline)
    else:
        choice = resolve_calibration(proc_values, names)
        base = {n: c for n, c in choice.curves.items()}
        base_label = choice.path or choice.source
    return {n: base.get(n) for n in names}, base_label


def _closed_loop_metadata(args: argparse.Namespace, meta: dict[str, Any],
                          proc_values: dict[str, Any], dis_flow: Any, rfs: list[Any],
                          cals: dict[str, Any], held: list[Any], base_label: str | None,
                          table: dict[str, Any]) -> None:
    """The calibration file's metadata (in ``meta``): what was fitted, how, and how the
    curves did on the held-out worlds."""
    # lazy: start-up time -- the closed loop pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop import metrics

    if dis_flow is not None:
        # "pipeline": a processor given this file by mistake reports the mismatch
        meta.update(algorithm="dis", dis_flow=dis_flow.to_dict(), preset=dis_flow.preset,
                    pipeline={"algorithm": "dis"})
    else:
        meta.update(algorithm=int(proc_values["algorithm"]),
                    field_tau_s=float(proc_values["field_tau_s"]),
                    pipeline=pipeline_provenance(proc_values))
    meta.update(fixed={"V": 1.0, "A": "no-motion median", **_fixed(args.fix)},
                source="closed_loop", min_flow_angle_deg=float(proc_values["min_flow_angle_deg"]),
                derotate=bool(args.derotate),
                receptive_fields={rf.name: rf.spec() for rf in rfs if rf.name in cals},
                held_out={"runs": [r.spec.to_dict() for r in held], "baseline": base_label,
                          "metrics": {lab: {sub: {k: b[k] for k in metrics.METRIC_KEYS}
                                            for sub, b in t.items()}
                                      for lab, t in table.items()}})


def calibrate_closed_loop(args: argparse.Namespace, values: dict[str, Any]) -> int:
    """``--closed-loop``: drive, fit, judge on held-out worlds, write (module docstring)."""
    # lazy: start-up time -- the closed loop pulls in the simulator and OpenCV
    from ttimpact_ros.evaluate.closed_loop import calibration_fit
    from ttimpact_ros.evaluate.jsonio import json_safe

    proc_values, record = _closed_loop_values(args, values)
    fit_seeds = int_list(args.fit_seeds, "fit-seeds", "0,1,2,3")
    fit_runs, held_runs = calibration_fit.calibration_runs(quick=args.quick, fit_seeds=fit_seeds)
    rfs = parse_receptive_fields(proc_values["receptive_fields"])
    gap = float(proc_values["min_flow_angle_deg"])
    skip = [rf.name for rf in rfs if field_in_flow_gap(rf, gap)]
    dis_flow, base_cals = _dis_flow_and_baseline(args)
    what = (f"algorithm {proc_values['algorithm']}" if dis_flow is None
            else dis_flow.describe())
    print(f"ttimpact calibrate --closed-loop: {what}, "
          f"{len(rfs)} receptive fields; fitting on {[r.name for r in fit_runs]}",
          file=sys.stderr)
    fitted = _drive(args, fit_runs, record, dis_flow)
    cals, meta = calibration_fit.fit_closed_loop_calibration(
        fitted, skip=skip, fixed=_fixed(args.fix),
        azimuths={rf.name: rf.azimuth_deg for rf in rfs}, method=args.method)
    _print_closed_loop_fits(cals, meta)
    print(f"held out: {[r.name for r in held_runs]}", file=sys.stderr)
    held = _drive(args, held_runs, record, dis_flow)
    names = [rf.name for rf in rfs]
    candidates = {"closed_loop": {n: cals.get(n) for n in names}}
    baseline, base_label = _baseline(args, proc_values, names, dis_flow, base_cals)
    if baseline is not None:
        candidates["baseline"] = baseline
    subsets = {"all": names}
    if {"left", "right"} <= set(names):
        subsets["left_right"] = ["left", "right"]
    table = calibration_fit.compare_calibrations(held, proc_values, candidates, subsets=subsets,
                                     method=args.method)
    _print_comparison(table)
    _closed_loop_metadata(args, meta, proc_values, dis_flow, rfs, cals, held, base_label, table)
    out = Path(args.out)
    if args.merge and out.exists():
        cals = _merged(out, cals, meta)
    if not cals:
        raise ValueError("no receptive field could be fitted (see above); nothing written")
    save_calibrations(out, cals, metadata=json_safe(meta))
    if args.json:
        Path(args.json).write_text(json.dumps(json_safe(
            {"baseline": base_label, "held_out": [r.spec.to_dict() for r in held],
             "fit": [r.spec.to_dict() for r in fitted], "comparison": table,
             "fits": meta["fits"]}), indent=1))
    print(f"wrote {out} ({', '.join(cals)})", file=sys.stderr)
    return 0


def _merged(out: Path, cals: dict[str, Any], meta: dict[str, Any]) -> dict[str, Any]:
    """``--merge``: the curves of ``out`` updated with ``cals``, and ``meta``'s
    ``receptive_fields`` (the curves' windows) updated over ``out``'s; ``ValueError`` when
    ``out`` records another pipeline (one file's curves must map one pipeline's energies)."""
    merged, old_meta = load_calibration_file(out)
    old, new = old_meta.get("pipeline"), meta.get("pipeline")
    if isinstance(old, Mapping) and new is not None:
        diff = differing_parameters(old, new)
        if diff:
            raise ValueError(f"--merge: {out} was fitted with other pipeline parameters "
                             f"({', '.join(diff)}); write a new file instead")
    if old_meta.get("dis_flow") != meta.get("dis_flow"):
        raise ValueError(f"--merge: {out} maps another DIS flow ({old_meta.get('dis_flow')}, "
                         f"this fit {meta.get('dis_flow')}); write a new file instead")
    windows, old_windows = meta.get("receptive_fields"), old_meta.get("receptive_fields")
    if windows is not None and isinstance(old_windows, Mapping):
        meta["receptive_fields"] = {**{str(k): str(v) for k, v in old_windows.items()},
                                    **windows}
    merged.update(cals)
    return merged


def run(args: argparse.Namespace) -> int:
    fixed = _fixed(args.fix)
    values: dict[str, Any] = {}
    if args.params:
        values = read_parameter_file(args.params)
    algorithm = args.algorithm or int(values.get("algorithm", DEFAULT_ALGORITHM))
    specs = args.receptive_fields or values.get("receptive_fields")
    rfs = parse_receptive_fields(specs) if specs else None
    meta: dict[str, Any] = {"algorithm": algorithm, "fixed": fixed}
    if args.closed_loop:
        return calibrate_closed_loop(args, values)
    if args.responses:
        data = responses_from_file(args.responses, args.algorithm)
        if rfs:
            names = [rf.name for rf in rfs]
            missing = [n for n in names if n not in data]
            if missing:
                raise ValueError(f"{args.responses}: no responses for {missing} "
                                 f"(has {sorted(data)})")
            data = {n: data[n] for n in names}
        meta["source"] = str(args.responses)
    else:
        if args.grid is None and args.manifest is None:
            raise ValueError("give --grid, --manifest or --responses")
        pipe = pipeline_parameters(values, algorithm=algorithm)
        ev = build_grid_evaluation(args, receptive_fields=rfs)
        print(f"ttimpact calibrate: algorithm {algorithm} on {len(ev.plans)} recordings "
              f"({ev.rendered_frames} frames rendered)", file=sys.stderr)
        resp = ev.responses(algorithm, pipe)
        tti = [p.tti_s for p in ev.plans]
        data = {name: (tti, r.target.tolist()) for name, r in resp.items()}
        meta.update(source=ev.source_name, params=pipe, warmup_s=ev.warmup_s,
                    lag_s=ev.lag_s,
                    pipeline=pipeline_provenance(processor_values({**pipe,
                                                                   "algorithm": algorithm})),
                    receptive_fields={rf.name: rf.spec() for rf in
                                      (rfs or [paper_receptive_field()])})
    cals = {}
    report: dict[str, Any] = {}
    for name, (tti, y) in data.items():
        try:
            fit = fit_logistic(tti, y, fixed=fixed, name=name)
        except ValueError as exc:
            raise ValueError(f"receptive field {name!r}: {exc}") from None
        cals[name] = fit.calibration
        report[name] = {"rms_residual": fit.rms_residual, "chi2": fit.chi2,
                        "residuals": fit.residuals.tolist(),
                        "table4": [r.to_dict() for r in fit.table4]}
        c = fit.calibration
        print(f"receptive field {name}: A={c.A:.6g} K={c.K:.6g} B={c.B:.6g} C={c.C:.6g} "
              f"Q={c.Q:.6g} V={c.V:.6g}; weighted chi2 {fit.chi2:.3g}, rms residual "
              f"{fit.rms_residual:.3g}")
        print("  TTI (s)   n   mean energy   sigma      residual   est(+sigma) est(mean) "
              "est(-sigma)")
        for r, res in zip(fit.table4, fit.residuals):
            print(f"  {r.tti:7.3f} {r.n:3d}   {r.energy_mean:11.5g} {r.energy_sigma:10.4g} "
                  f"{res:10.3g}   {_fmt(r.estimate_plus_sigma):>10} {_fmt(r.estimate_mean):>9} "
                  f"{_fmt(r.estimate_minus_sigma):>10}")
    mirrors = _mirrors(args.mirror, cals)
    for dst, src in mirrors.items():
        cals[dst] = cals[src]
    if mirrors:
        meta["mirrored"] = mirrors
    out = Path(args.out)
    if args.merge and out.exists():
        cals = _merged(out, cals, meta)
    meta["fits"] = report
    save_calibrations(out, cals, metadata=meta)
    print(f"wrote {out} ({', '.join(cals)}); use it with processor_node "
          f"-p calibration_file:={out}", file=sys.stderr)
    return 0

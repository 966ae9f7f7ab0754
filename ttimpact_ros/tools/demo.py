"""``ttimpact demo``: the main job of ``make demo``.

Runs the simulated camera (a robot driving its loop past textured posts) through the
processor -- ``ttimpact_composed`` in a child process, or ``camera_node`` and
``processor_node`` as two processes with ``--processes`` -- and prints the live estimates
(receptive field, seconds to impact, alert level) in the terminal until interrupted or for
``--duration`` seconds. DDS stays on loopback: the environment must come from
``config/loopback.env`` (``make demo`` does that).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from ttimpact_ros.core.config_files import REPO_CONFIG_DIR
from ttimpact_ros.core.presets import DEFAULT_ALGORITHM
from ttimpact_ros.core.schema import ALGORITHMS
from ttimpact_ros.processing.estimation import LEVEL_NAMES, resolve_calibration
from ttimpact_ros.processing.processor_schema import processor_values

COMMAND = "demo"
HELP = "run the simulated camera through the processor and print live time-to-impact estimates"

CONFIG_DIR = REPO_CONFIG_DIR
RECEPTIVE_FIELDS = ["left:90:0:2:8", "right:-90:0:2:8", "front:0:0:4:8", "rear:180:0:4:8"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=20.0,
                        help="seconds to run (0: until interrupted)")
    parser.add_argument("--algorithm", type=int, default=DEFAULT_ALGORITHM, choices=ALGORITHMS,
                        help="processor parameters from config/algorithmN.yaml (default "
                             f"{DEFAULT_ALGORITHM}, the processor's)")
    parser.add_argument("--rate", type=float, default=100.0, help="camera frame rate (Hz)")
    parser.add_argument("--print-hz", type=float, default=2.0, help="lines printed per second")
    parser.add_argument("--processes", action="store_true",
                        help="camera and processor as two processes (default: composed)")
    parser.add_argument("--calibration", type=Path,
                        help="calibration YAML for the processor (default: the processor's "
                             "'auto', config/calibration_algorithmN.yaml)")


def _fmt_tti(t: float) -> str:
    if math.isnan(t):
        return "   n/a"
    if math.isinf(t):
        return "   inf"
    return f"{t:6.2f}"


def run(args: argparse.Namespace) -> int:
    if args.rate <= 0 or args.print_hz <= 0 or args.duration < 0:
        raise ValueError("--rate and --print-hz must be positive, --duration >= 0")
    # lazy: start-up time (rclpy and the node harness), and ROS only after the loopback check
    from ttimpact_ros.nodes.node_bench import require_loopback

    require_loopback()
    from ttimpact_msgs.msg import TimeToImpactArray  # lazy: see above
    from ttimpact_ros.nodes import qos  # lazy: see above
    from ttimpact_ros.nodes.harness import NodeProcess, Probe  # lazy: see above

    params: dict[str, Any] = {"receptive_fields": RECEPTIVE_FIELDS, "rate_hz": float(args.rate)}
    if args.calibration:
        params["calibration_file"] = str(args.calibration.resolve())
    # what the processor will use (the shipped fit of the algorithm unless --calibration)
    calibration = resolve_calibration(
        processor_values({k: v for k, v in params.items() if k != "rate_hz"},
                         algorithm=args.algorithm), [s.split(":")[0] for s in RECEPTIVE_FIELDS])
    pfile = CONFIG_DIR / f"algorithm{args.algorithm}.yaml"
    if args.processes:
        procs = [NodeProcess("processor", {k: v for k, v in params.items() if k != "rate_hz"},
                             params_file=pfile),
                 NodeProcess("camera", {"rate_hz": float(args.rate)})]
    else:
        procs = [NodeProcess("composed", params, params_file=pfile)]
    print(f"ttimpact demo: simulated robot passing textured posts at {args.rate:g} fps -> "
          f"processor (algorithm #{args.algorithm}, "
          f"{'two processes' if args.processes else 'composed'}); Ctrl-C to stop", flush=True)
    print(f"calibration: {calibration.describe()}", flush=True)
    probe = Probe("ttimpact_demo")
    est = probe.subscribe(TimeToImpactArray, qos.ESTIMATE_TOPIC, qos.reliable_qos(10))
    for p in procs:
        p.start()
    start = time.monotonic()
    next_print = 0.0
    shown = 0
    header_done = False
    try:
        while args.duration <= 0 or time.monotonic() - start < args.duration:
            time.sleep(0.02)
            if any(not p.alive() for p in procs):
                dead = next(p for p in procs if not p.alive())
                print(f"ttimpact demo: {dead.kind} exited:\n{dead.output()[-2000:]}",
                      file=sys.stderr)
                return 1
            now = time.monotonic() - start
            if now < next_print or len(est) == shown:
                continue
            next_print = now + 1.0 / args.print_hz
            shown = len(est)
            m = est.messages[-1]
            if not header_done:
                print(f"{'t [s]':>6}  " + "  ".join(
                    f"{e.receptive_field + ' [s]':>10} {'level':<7}" for e in m.estimates))
                header_done = True
            cells = "  ".join(f"{_fmt_tti(e.time_to_impact_s):>10} "
                              f"{LEVEL_NAMES.get(e.level, str(e.level)):<7}"
                              for e in m.estimates)
            print(f"{now:6.1f}  {cells}", flush=True)
            if len(est) > 1000:
                est.trim(10)
                shown = len(est)
    except KeyboardInterrupt:
        print("ttimpact demo: interrupted", file=sys.stderr)
    finally:
        for p in procs:
            p.close()
        probe.close()
    if not header_done:
        print("ttimpact demo: no estimates received", file=sys.stderr)
        return 1
    return 0

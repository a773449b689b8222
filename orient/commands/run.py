"""Orient one oocyte's polar body to the target, on the emulated bench by default.

This version brings up the whole emulated wire (stage, both manipulators, the pump,
each behind its own pty, on the simulated clock) and talks to every device through its
driver; the closed-loop orchestrator (issue 6) is not built yet, so it stops there and
says so.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time

from orient.errors import InputError

EXAMPLE = "orient run --seed 7 --target 12 --controller lqr --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=None, help="seed of the emulated oocyte (printed when drawn)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML for the emulated bench")
    parser.add_argument("--target", default="12", help="target orientation: degrees, or 12 / 6 o'clock (default 12)")
    parser.add_argument("--controller", choices=("lqr", "pid", "none"), default="lqr")
    parser.add_argument("--rig", metavar="FILE", help="a real bench's rig configuration (wall clock)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON document")


def run(args: argparse.Namespace) -> int:
    if args.rig is not None:
        raise InputError("--rig: driving a real bench needs the orchestrator, which is not built yet (issue 6)")
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    print(f"seed {seed}", file=sys.stderr)
    from rig.emulated import probe_emulated_wire

    started = time.perf_counter()
    report = probe_emulated_wire(seed)
    summary = {
        "reached": False,
        "fault": None,
        "seed": seed,
        "controller": args.controller,
        "wire": report,
        "wall_time_s": time.perf_counter() - started,
        "not_implemented": "closed-loop orientation (orchestrator, issue 6)",
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for name, info in report.items():
            print(f"{name:10s} {info}", file=sys.stderr)
        print("The emulated wire is up and every device answered through its driver; "
              "closed-loop orientation is not built yet (issue 6), so nothing was oriented.", file=sys.stderr)
    return 1

"""Check a rig's wiring against its rig file, before anything moves.

Opens each device's port, identifies what answers there from its own replies (the
ProScan's VERSION and `?` block, the MC-2000 nodes' status replies and framing, the
NE-1000's VER), and compares it with the file: the device on that port, its baud rate,
the MC-2000's echo and leading-terminator switches, its nodes and travel limits (which
tell holding from injection), the ProScan's focus drive and stage travel, the pump's
address and syringe diameter. One line per device: ok, or what is wrong and the fix.
Only queries are sent: nothing moves.

Exit status: 0 all ok, 1 something to fix, 2 bad rig file, 3 a port unusable (cannot be
opened, or nothing answers on it).
"""

from __future__ import annotations

import argparse
import json
import sys

from orient.errors import InputError

EXAMPLE = "orient check --rig docs/rig.example.toml --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", metavar="FILE", required=True, help="the rig configuration to check (TOML)")
    parser.add_argument("--json", action="store_true", help="print the findings as one JSON document")


def run(args: argparse.Namespace) -> int:
    from rig.config import ConfigError, load_rig_config
    from rig.wiring_check import check_rig, exit_status

    try:
        config = load_rig_config(args.rig)
        findings = check_rig(config)
    except (ConfigError, ValueError) as exc:
        raise InputError(f"{args.rig}: {exc}" if not str(exc).startswith(args.rig) else str(exc)) from exc
    status = exit_status(findings)
    for finding in findings:
        print(finding.line(), file=sys.stderr)
    verdict = {0: "all ok", 1: "something to fix", 3: "a port is unusable"}[status]
    print(f"{config.name}: {verdict}", file=sys.stderr)
    if args.json:
        print(json.dumps({"rig": args.rig, "name": config.name, "status": verdict, "exit": status,
                          "devices": [f.to_dict() for f in findings]}, default=str))
    return status

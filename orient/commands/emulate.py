"""Serve the emulated bench devices (stage, two manipulators, pump) on pseudo-terminals.

Any serial program can open the printed ports as it would the real ones. The devices
run in wall time here, so that outside programs that wait in wall time work. Serves
until interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import tomllib
from pathlib import Path

from orient.errors import InputError

EXAMPLE = "orient emulate --link-dir /tmp/bench --json   # then e.g. python -m serial.tools.miniterm /tmp/bench/stage 9600"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--link-dir", help="also make stable symlinks DIR/stage, DIR/holding, DIR/injection, DIR/pump")
    parser.add_argument("--faults", metavar="FILE",
                        help="TOML with a table per device of fault settings (latency_s, drop_prob, corrupt_prob, "
                             "error_replies, stall_moves, disconnect_at_s; the pump's alarm_at_s, alarm, "
                             "alarm_repeats)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault draws (default 0)")
    parser.add_argument("--no-pace", dest="pace", action="store_false",
                        help="write replies at once instead of at each port's baud rate (stage 9600, "
                             "manipulators 38400, pump 19200, as a real line sends them)")
    parser.add_argument("--json", action="store_true", help="print one JSON line mapping device names to ports")
    parser.add_argument("--serve-s", type=float, default=None, help=argparse.SUPPRESS)  # bounded serving, for tests


def _faults(path: str | None) -> dict:
    if path is None:
        return {}
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read fault file: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    from rig.config import RigConfig
    from rig.emulated import real_time_scheduler, serve_devices

    faults = _faults(args.faults)
    scheduler = real_time_scheduler()
    config = RigConfig()
    pace = {name: getattr(config, name).baudrate for name in ("stage", "holding", "injection", "pump")} \
        if args.pace else None
    try:
        servers = serve_devices(scheduler, link_dir=args.link_dir, faults=faults, seed=args.seed, pace_baud=pace)
    except ValueError as exc:
        scheduler.close()
        raise InputError(str(exc)) from exc
    ports = {name: server.path for name, server in servers.items()}
    if args.json:
        print(json.dumps(ports), flush=True)
    else:
        for name, path in ports.items():
            print(f"{name:10s} {path}", file=sys.stderr)
        print("serving; Ctrl-C to stop", file=sys.stderr, flush=True)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.serve_s)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        for server in servers.values():
            server.close()
        scheduler.close()
    return 0

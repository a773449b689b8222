"""Serve the emulated bench (stage, two manipulators, pump on pseudo-terminals; with
`--link-dir`, its camera on DIR/camera) in wall time.

Any serial program can open the printed ports as it would the real ones; replies leave
at each port's baud rate (`--no-pace`: at once). The devices and the camera show one
emulated world, so `orient run --rig docs/rig.emulated.toml` against
`orient emulate --link-dir /tmp/bench` is the real-rig code path end to end. Serves until
interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from orient.commands.fault_file import load_faults, read_tables
from orient.errors import InputError

EXAMPLE = ("orient emulate --link-dir /tmp/bench --json   # then e.g. python -m serial.tools.miniterm /tmp/bench/stage 9600,"
           " or orient run --rig docs/rig.emulated.toml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--link-dir", help="also make stable symlinks DIR/stage, DIR/holding, DIR/injection, DIR/pump")
    parser.add_argument("--faults", metavar="FILE",
                        help="TOML with a table per device of fault settings (latency_s, drop_prob, corrupt_prob, "
                             "error_replies, stall_moves, disconnect_at_s, silent_at_s; the pump's alarm_at_s, alarm, "
                             "alarm_repeats)")
    parser.add_argument("--options", metavar="FILE",
                        help="TOML with a table per device of emulator options over the bench's own, e.g. "
                             "[stage] focus_fitted = false (a ProScan without a focus drive), "
                             "[holding] echo = false, [pump] diameter_mm = 14.43")
    parser.add_argument("--seed", type=int, default=0, help="seed of the emulated oocyte and of the fault draws (default 0)")
    parser.add_argument("--no-pace", dest="pace", action="store_false",
                        help="write replies at once instead of at each port's baud rate (stage 9600, "
                             "manipulators 38400, pump 19200, as a real line sends them)")
    parser.add_argument("--hidden-geometry", action="store_true",
                        help="mount the camera and manipulators as a real bench's are: scale, rotation, axes and "
                             "the injection tip drawn from --seed and hidden (for `orient calibrate`)")
    parser.add_argument("--json", action="store_true", help="print one JSON line mapping device names to ports")
    parser.add_argument("--serve-s", type=float, default=None, help=argparse.SUPPRESS)  # bounded serving, for tests


def _device_options(path: str | None) -> dict[str, dict]:
    """The emulated bench's own device settings (those of the default rig file), with the file's over them."""
    from rig.config import RigConfig
    from rig.emulated import bench_device_options

    options = bench_device_options(RigConfig())
    for name, table in (read_tables(path, "--options", "options file") if path else {}).items():
        if not isinstance(table, dict):
            raise InputError(f"{path}: [{name}] must be a table of emulator options")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        options.setdefault(name, {}).update(values)
    return options


def run(args: argparse.Namespace) -> int:
    from rig.config import RigConfig
    from rig.emulated import ServedBench

    faults = load_faults(args.faults) if args.faults is not None else {}
    options = _device_options(args.options)
    config = RigConfig()
    pace = {name: getattr(config, name).baudrate for name in ("stage", "holding", "injection", "pump")} \
        if args.pace else None
    try:
        # check_baud: a client at another speed than a device's own reads garbage, as on the bench
        bench = ServedBench(args.seed, link_dir=args.link_dir, faults=faults, pace_baud=pace,
                            device_options=options, check_baud=True, hidden_geometry=args.hidden_geometry)
    except (ValueError, TypeError) as exc:
        raise InputError(str(exc)) from exc
    ports = bench.ports()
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
        bench.close()
    return 0

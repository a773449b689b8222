"""Re-drive a recorded session through the same controller and compare what it sends.

The orchestrator, controller and drivers run again against replay ports (the recorded
replies; every byte the controller sends is checked against the recording), the
recorded frames and the recorded clock, with the recorded configuration, controller,
gains and target. Vision is replayed from the recording (its recorded estimates)
unless `--vision rerun` (lossless recordings only).

Reports identical, or the first divergence: time, port, expected and actual bytes, the
state and the last estimate before it. A truncated recording (cut as after a crash)
replays up to where it ends, and says so. `--param SECTION.NAME=VALUE` replays with a
changed parameter (e.g. `pid.kp_um_per_rad=0.5`, `lqr.w1=40`) to see where it first
changes what the controller does.

A session stopped by SIGINT/SIGTERM replays up to where the signal came, is stopped there
the same way, and reports "interrupted at t s" (identical up to there; its safe stop is
compared as well, `safe_stop_identical`); one cut short (killed) reports "truncated at t s".

JSON keys: identical, messages, first_divergence (null or {t_s, port, action, seq,
expected, actual, state, last_estimate}), truncated, complete, closed, interrupted (null or
{signal, t_s, messages}), safe_stop_identical, ended, end_s, file, ...
Exit status: 0 identical, 1 diverged, 2 unreadable or corrupt recording (named).
"""

from __future__ import annotations

import argparse
import json
import sys

from orient.errors import InputError

EXAMPLE = "orient replay recordings/lqr_seed5.mcap --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP recording of a session")
    parser.add_argument("--json", action="store_true", help="print the verdict as one JSON document")
    parser.add_argument("--vision", choices=("recorded", "rerun"), default="recorded",
                        help="feed back the recorded estimates (default) or re-run vision on the frames")
    parser.add_argument("--param", action="append", default=[], metavar="SECTION.NAME=VALUE",
                        help="replay with a changed parameter (repeatable)")


def changed_parameters(base: dict, changes: list[str]):
    """The recorded parameters with `section.name=value` changes applied."""
    from orient.parameters import Parameters

    values = {k: dict(v) for k, v in base.items()}
    for change in changes:
        key, sep, value = change.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise InputError(f"--param {change!r}: give SECTION.NAME=VALUE, e.g. pid.kp_um_per_rad=0.5")
        if section not in values or name not in values[section]:
            raise InputError(f"--param {change!r}: no parameter {key!r} in the recording")
        try:
            values[section][name] = float(value)
        except ValueError as exc:
            raise InputError(f"--param {change!r}: {value!r} is not a number") from exc
    try:
        return Parameters.from_mapping(values)
    except ValueError as exc:
        raise InputError(f"--param: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    from orient.recording import replay
    from rig.replay import RecordingError, metadata_json, read_recording

    params = None
    try:
        if args.param:
            meta = metadata_json(read_recording(args.file), "session")
            params = changed_parameters(meta.get("params") or {}, args.param)
        verdict = replay(args.file, params=params, vision=args.vision)
    except RecordingError as exc:
        raise InputError(str(exc)) from exc
    except (KeyError, ValueError) as exc:
        raise InputError(f"{args.file}: cannot replay this recording: {type(exc).__name__}: {exc}") from exc
    if args.json:
        print(json.dumps(verdict, indent=2))
    _tell(verdict)
    return 0 if verdict["identical"] else 1


def _tell(v: dict) -> None:
    lines = []
    stop = v.get("interrupted")
    if v["identical"] and stop is not None:
        safe = "replayed identical too" if v.get("safe_stop_identical") else \
            f"differs: {json.dumps(v.get('safe_stop_divergence'))[:300]}"
        lines.append(f"interrupted at t = {stop['t_s']:.6f} s by {stop['signal']}: identical up to there "
                     f"({stop['messages']} port message(s), {v['file']}); its safe stop {safe}")
    elif v["identical"] and v.get("truncated"):
        lines.append(f"truncated at t = {v.get('end_s', 0.0):.6f} s: identical up to there "
                     f"({v['messages']} port message(s), {v['file']})")
    elif v["identical"]:
        lines.append(f"identical: {v['messages']} port message(s) replayed as recorded ({v['file']})")
    else:
        d = v["first_divergence"]
        lines.append(f"DIVERGED after {v['messages']} matching port message(s), at t = {d['t_s']:.6f} s "
                     f"on {d['port']} (state {d.get('state')})")
        exp, act = d.get("expected"), d.get("actual")
        if d.get("message"):
            lines.append(f"  {d['message']}")
        lines.append(f"  expected: {None if exp is None else repr(exp['data'])} "
                     f"{'' if exp is None else '(' + exp['direction'] + ' on ' + exp['port'] + ')'}")
        lines.append(f"  actual:   {None if act is None else repr(act['data'])}")
        if d.get("last_estimate") is not None:
            e = d["last_estimate"]
            lines.append(f"  last estimate: t = {e.get('t_s', 0):.3f} s, orientation {e.get('orientation_rad')} rad")
    if v.get("truncated"):
        lines.append(f"recording truncated: {v.get('ended') or v.get('problem')}")
    print("\n".join(lines), file=sys.stderr)

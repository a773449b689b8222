"""`orient run --record FILE / --no-record`: the run's entry points, recording by default.

By default a run is recorded to `sessions/` in the working directory (created), one file
per run named after its start (UTC), seed and controller, e.g.
`sessions/20261213T031500Z_seed6_lqr.mcap`. The summary says where (`recording`).
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path
from typing import Any, Callable

SESSIONS_DIR = "sessions"


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--record", metavar="FILE",
                       help=f"record the session to this MCAP file (default: ./{SESSIONS_DIR}/<time>_seed<N>_<controller>.mcap)")
    group.add_argument("--no-record", action="store_true", help="do not record the session")


def session_path(args: argparse.Namespace, seed: int | None, controller: str) -> Path:
    if getattr(args, "record", None):
        return Path(args.record)
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Path.cwd() / SESSIONS_DIR / f"{stamp}_seed{seed if seed is not None else 'x'}_{controller}.mcap"


def recording_entry_points(args: argparse.Namespace) -> tuple[Callable[..., dict], Callable[..., dict]]:
    """(run_emulated, run_on_rig) as `orient run` calls them: recorded unless `--no-record`."""
    from orient.orchestrator import run_emulated, run_on_rig

    if getattr(args, "no_record", False):
        return run_emulated, run_on_rig

    def emulated(seed: int, **kwargs: Any) -> dict:
        from orient.recording.session import record_emulated

        path = session_path(args, seed, kwargs.get("controller", "lqr"))
        summary = record_emulated(path, seed, **kwargs)
        print(f"recorded to {path}", file=sys.stderr)
        return summary

    def on_rig(rig: Any, **kwargs: Any) -> dict:
        from orient.recording.session import record_on_rig

        path = session_path(args, kwargs.get("seed"), kwargs.get("controller", "lqr"))
        summary = record_on_rig(path, rig, **kwargs)
        print(f"recorded to {path}", file=sys.stderr)
        return summary

    return emulated, on_rig

"""`orient run --record FILE / --no-record`: the run's entry points, recording by default.

By default a run is recorded to `sessions/` in the working directory (created), one file
per run named after its start (UTC), seed and controller, e.g.
`sessions/20261213T031500Z_seed6_lqr.mcap`. The summary says where (`recording`).
`--live [PORT]` also serves the session live to Foxglove as it is recorded (orient/live.py).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

from orient.errors import InputError

SESSIONS_DIR = "sessions"


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--record", metavar="FILE",
                       help=f"record the session to this MCAP file (default: ./{SESSIONS_DIR}/<time>_seed<N>_<controller>.mcap)")
    group.add_argument("--no-record", action="store_true", help="do not record the session")
    parser.add_argument("--live", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                        help="serve the session live to Foxglove while it runs (WebSocket, read-only; default "
                             "port 8765, 0: any free port; layout docs/foxglove_layout.json); needs the 'live' extra")
    parser.add_argument("--live-host", default="127.0.0.1", metavar="ADDR",
                        help="address the live view listens on (default 127.0.0.1: this machine only)")


def session_path(args: argparse.Namespace, seed: int | None, controller: str) -> Path:
    if getattr(args, "record", None):
        return Path(args.record)
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Path.cwd() / SESSIONS_DIR / f"{stamp}_seed{seed if seed is not None else 'x'}_{controller}.mcap"


def recording_entry_points(args: argparse.Namespace) -> tuple[Callable[..., dict], Callable[..., dict]]:
    """(run_emulated, run_on_rig) as `orient run` calls them: recorded unless `--no-record`."""
    from orient.orchestrator import run_emulated, run_on_rig

    live = getattr(args, "live", None)
    if getattr(args, "no_record", False):
        if live is not None:
            raise InputError("--live serves what the recorder writes: drop --no-record")
        return run_emulated, run_on_rig

    def emulated(seed: int, **kwargs: Any) -> dict:
        from orient.recording.session import record_emulated

        path = session_path(args, seed, kwargs.get("controller", "lqr"))
        with live_view(args) as sinks:
            summary = record_emulated(path, seed, sinks=sinks, **kwargs)
        print(f"recorded to {path}", file=sys.stderr)
        return summary

    def on_rig(rig: Any, **kwargs: Any) -> dict:
        from orient.recording.session import record_on_rig

        path = session_path(args, kwargs.get("seed"), kwargs.get("controller", "lqr"))
        with live_view(args) as sinks:
            summary = record_on_rig(path, rig, sinks=sinks, **kwargs)
        print(f"recorded to {path}", file=sys.stderr)
        return summary

    return emulated, on_rig


@contextlib.contextmanager
def live_view(args: argparse.Namespace) -> Iterator[list]:
    """`--live [PORT]`: the live view as the recorder's sink while the run goes (none without --live)."""
    if getattr(args, "live", None) is None:
        yield []
        return
    from orient.live import LAYOUT, LiveView, LiveViewError

    if not 0 <= args.live <= 65535:
        raise InputError(f"--live {args.live}: a TCP port is 0..65535")
    try:
        view = LiveView(port=args.live, host=args.live_host)
    except LiveViewError as exc:
        raise InputError(f"--live {args.live}: {exc}") from exc
    print(f"live view: {view.url} (Foxglove: open connection, Foxglove WebSocket; layout {LAYOUT})",
          file=sys.stderr, flush=True)
    try:
        yield [view]
    finally:
        view.close()

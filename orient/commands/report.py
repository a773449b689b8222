"""Draw the paper's Fig. 8 panels for one recorded session, and print its summary table.

Writes PNG files into `--out` (default: a folder named after the recording, beside it):
tip_path.png (a: the tip's path over the oocyte outline), orientation.png (b: orientation
against time with the desired curve, the truth where recorded), error.png (c: orientation
error per step), indentation.png (d: d, d' and the true indentation per step), states.png
(the state timeline). The summary table goes to stderr; `--json` prints
{"file", "figures": {panel: path}, "summary": {row: value}} on stdout.
A truncated recording is drawn as far as it goes; an unreadable one is exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from orient.errors import InputError

EXAMPLE = "orient report recordings/lqr_seed5.mcap --out /tmp/lqr_report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE", help="an MCAP recording of a session")
    parser.add_argument("--out", metavar="DIR", help="folder for the PNG files (default: FILE without .mcap)")
    parser.add_argument("--json", action="store_true", help="print figures and summary as one JSON document")


def run(args: argparse.Namespace) -> int:
    from orient.recording.report import summary_rows, write_report
    from rig.replay import RecordingError, read_recording

    try:
        rec = read_recording(args.file)
    except RecordingError as exc:
        raise InputError(str(exc)) from exc
    out = Path(args.out) if args.out else Path(args.file).with_suffix("")
    try:
        figures = write_report(rec, out)
        rows = summary_rows(rec)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{args.file}: cannot draw this recording: {type(exc).__name__}: {exc}") from exc
    _table(rows)
    print("\n".join(f"wrote {p}" for p in figures.values()), file=sys.stderr)
    if args.json:
        print(json.dumps({"file": args.file, "figures": {k: str(v) for k, v in figures.items()},
                          "summary": dict(rows)}, indent=2))
    return 0


def _table(rows: list[tuple[str, str]]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # pragma: no cover
        print("\n".join(f"{k:30s} {v}" for k, v in rows), file=sys.stderr)
        return
    table = Table(title="session summary", show_header=False)
    table.add_column(style="bold")
    table.add_column()
    for k, v in rows:
        table.add_row(k, v)
    Console(stderr=True, width=140).print(table)

"""The runs of a design or a sweep, on an engine, with their progress: what the commands call.

    records = run_experiment(design, ("lqr", "pid"), workers=2, engine="ray", on_record=log.append)

Progress (runs done of total, time left) goes to stderr through rich, only when stderr is a terminal.
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Sequence

from .design import Design
from .engines import run_on
from .harness import tasks_of


def run_experiment(design: Design, controllers: Sequence[str], *, workers: int = 2,
                   baseline_oocytes: int | None = None, progress: bool | None = None,
                   on_record: Callable[[dict[str, Any]], None] | None = None, engine: str = "local",
                   address: str | None = None) -> list[dict[str, Any]]:
    """All runs of the design, sorted by (oocyte, trial, controller order); `workers` processes.

    `progress=None` shows a rich progress bar on stderr when it is a terminal.
    """
    records = run_tasks(tasks_of(design, controllers, baseline_oocytes), workers=workers, progress=progress,
                        on_record=on_record, engine=engine, address=address)
    return sort_records(records, controllers)


def sort_records(records: Sequence[dict[str, Any]], controllers: Sequence[str]) -> list[dict[str, Any]]:
    """Sweep point, oocyte, trial, then the controllers in their given order."""
    order = {c: i for i, c in enumerate(controllers)}
    return sorted(records, key=lambda r: (r.get("point") or 0, r["oocyte"], r["trial"],
                                          order.get(r["controller"], len(order))))


def run_tasks(tasks: Sequence[dict[str, Any]], *, workers: int = 2, progress: bool | None = None,
              on_record: Callable[[dict[str, Any]], None] | None = None, engine: str = "local",
              address: str | None = None) -> list[dict[str, Any]]:
    """Every task's record, in the order they finished, on the named engine (orient/experiment/engines.py)."""
    show = sys.stderr.isatty() if progress is None else progress
    bar = _Progress(len(tasks)) if show and tasks else None
    records: list[dict[str, Any]] = []

    def done(record: dict[str, Any]) -> None:
        records.append(record)
        if on_record is not None:
            on_record(record)
        if bar is not None:
            bar.advance(record)

    try:
        if tasks:
            run_on(engine, list(tasks), workers=max(1, int(workers)), address=address, on_record=done)
    finally:
        if bar is not None:
            bar.close()
    return records


class _Progress:
    """Runs done of total and the time left, on stderr (rich)."""

    def __init__(self, total: int) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
            TimeRemainingColumn

        self.faults = 0
        self.progress = Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(), TextColumn("elapsed"),
                                 TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                                 TextColumn("{task.fields[note]}"), console=Console(stderr=True))
        self.progress.start()
        self.task = self.progress.add_task("runs", total=total, note="")

    def advance(self, record: dict[str, Any]) -> None:
        self.faults += record.get("fault") is not None
        note = f"faults {self.faults}" if self.faults else ""
        self.progress.update(self.task, advance=1, note=note)

    def close(self) -> None:
        self.progress.stop()

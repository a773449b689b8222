"""Run every controller on every trial of a design, in parallel worker processes.

Each run is one `orient.orchestrator.run_emulated` on the trial's scenario dict and run
seed, in a worker started with `spawn` (no state inherited from the parent; torch and
OpenCV limited to one thread per worker, so N workers use N cores). A run that raises is
recorded as a faulted run with the exception as its reason: it counts as a failure,
never disappears. Progress (runs done of total, time left) goes to stderr through rich,
only when stderr is a terminal.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable, Sequence

from .design import Design

# summary keys kept per run (the tip path and state log stay in the worker)
KEEP = ("reached", "fault", "final_error_deg", "max_deformation_um", "total_deformation_um",
        "total_deformation_to_zero_error_um", "time_to_zero_error_s", "cycles", "steps", "sim_time_s",
        "wall_time_s", "seed", "controller", "truth", "outcome", "not_reached_reason", "slipping",
        "steps_to_zero_error")


def _watch_parent(parent_pid: int) -> None:
    """Exit this worker when the process that started it is gone (killed: no orphans left running)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def _init_worker() -> None:
    import threading

    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True, name="parent-watch").start()
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover
        pass
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """One run of one controller on one trial (worker side); a slim record of its summary."""
    started = time.perf_counter()
    record: dict[str, Any] = {k: task[k] for k in ("oocyte", "trial", "controller", "seed")}
    try:
        from orient.orchestrator import run_emulated

        summary = run_emulated(task["seed"], scenario=task["scenario"], controller=task["controller"],
                               target_rad=task["target_rad"])
        record.update({k: summary.get(k) for k in KEEP if k in summary})
    except Exception as exc:  # noqa: BLE001 - a run that raises is a failed run, said so
        record.update(reached=False, fault=f"harness: {type(exc).__name__}: {exc}", truth=None,
                      wall_time_s=time.perf_counter() - started)
    record["controller"] = task["controller"]
    record["worker_wall_s"] = time.perf_counter() - started
    return record


def tasks_of(design: Design, controllers: Sequence[str], baseline_oocytes: int | None = None) -> list[dict[str, Any]]:
    """Every (trial, controller) run, trial-major so that partial progress covers all controllers.

    `baseline_oocytes=K`: every controller but LQR runs on the first K oocytes only (the
    paper: LQR on 15 oocytes, PID on 5 of them); None or 0: every controller on every oocyte.
    """
    def runs(c: str, oocyte: int) -> bool:
        return c == "lqr" or not baseline_oocytes or oocyte < baseline_oocytes

    return [{"oocyte": t.oocyte, "trial": t.trial, "seed": t.seed, "scenario": t.scenario,
             "controller": c, "target_rad": design.target_rad}
            for t in design.trials for c in controllers if runs(c, t.oocyte)]


def run_experiment(design: Design, controllers: Sequence[str], *, workers: int = 2,
                   baseline_oocytes: int | None = None, progress: bool | None = None,
                   on_record: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """All runs of the design, sorted by (oocyte, trial, controller order); `workers` processes.

    `progress=None` shows a rich progress bar on stderr when it is a terminal.
    """
    tasks = tasks_of(design, controllers, baseline_oocytes)
    show = sys.stderr.isatty() if progress is None else progress
    order = {c: i for i, c in enumerate(controllers)}
    records: list[dict[str, Any]] = []
    bar = _Progress(len(tasks)) if show else None
    try:
        with ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_init_worker) as pool:
            futures = {pool.submit(run_one, task): task for task in tasks}
            for future in as_completed(futures):
                task = futures[future]
                try:
                    record = future.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died is a failed run
                    record = {k: task[k] for k in ("oocyte", "trial", "controller", "seed")}
                    record.update(reached=False, fault=f"harness: worker died: {type(exc).__name__}: {exc}",
                                  truth=None, wall_time_s=None)
                records.append(record)
                if on_record is not None:
                    on_record(record)
                if bar is not None:
                    bar.advance(record)
    finally:
        if bar is not None:
            bar.close()
    records.sort(key=lambda r: (r["oocyte"], r["trial"], order.get(r["controller"], len(order))))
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

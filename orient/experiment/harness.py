"""The tasks of a design (every controller on every trial) and the worker's side of one run.

Each run is one `orient.orchestrator.run_emulated` on the task's scenario dict and run seed
(`run_arguments` is the one place a task meets the orchestrator's API), in a worker process
of the engine chosen (orient/experiment/engines.py: a local process pool, or Ray). A worker
keeps torch, the CNN and OpenCV loaded between its runs (one thread each, so N workers use N
cores); every run gets a fresh vision pipeline. A run that raises is recorded as a faulted
run with the exception as its reason: it counts as a failure, never disappears.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from typing import Any, Iterator, Sequence

from .design import Design
from .runlog import conditions_of
from .watchdog import HANG_PREFIX, RunHung, wall_time_limit

# summary keys kept per run (the tip path and state log stay in the worker)
KEEP = ("reached", "fault", "final_error_deg", "max_deformation_um", "total_deformation_um",
        "total_deformation_to_zero_error_um", "time_to_zero_error_s", "cycles", "steps", "sim_time_s",
        "wall_time_s", "seed", "controller", "truth", "outcome", "not_reached_reason", "slipping",
        "steps_to_zero_error", "estimated_young_modulus_kpa", "estimated_young_modulus_kpa_sd", "estimated_mu_injection",
        "estimated_mu_injection_sd", "estimated_mu_holding", "estimated_mu_holding_sd", "estimated_readings",
        "suction_lowered_by_pa", "suction_topped_up_pa", "searches", "bench_time_by_state_s")
# a sweep's labels of a run, and a fault campaign's (the run's fault table and whether every fault in it is
# recoverable), copied from its task into its record (a plain experiment's tasks have none)
LABELS = ("point", "values", "faults", "recoverable")


def _watch_parent(parent_pid: int) -> None:
    """Exit this worker when the process that started it is gone (killed: no orphans left running)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            os._exit(1)


def init_threads() -> None:
    """One thread for torch and OpenCV in this worker, so N workers use N cores (idempotent)."""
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


def init_pool_worker() -> None:
    """A local pool worker: gone with its parent, one thread each."""
    import threading

    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True, name="parent-watch").start()
    init_threads()


def _estimator(settings: Any = None) -> Any:
    """A fresh vision pipeline on the models the run's settings name (None: the shipped), loaded once per worker
    (orient/vision/models.py); None (the run's own load, and its fault) if they cannot load."""
    from orient.orchestrator.settings import RunSettings

    vision = (settings or RunSettings()).vision
    try:
        from orient.vision.models import pipeline

        return pipeline(vision.detector_model, vision.centre_model)
    except Exception:  # noqa: BLE001 - the run itself loads again and records why it cannot
        return None


def run_arguments(task: dict[str, Any]) -> dict[str, Any]:
    """The keyword arguments of `run_emulated` for a task: the one place tasks meet the orchestrator's API.

    A task may carry `faults` ({device: fault plan}), `params` ({section: {field: value}} over
    the run's default parameters: controller settings, limits) and `settings` (RunSettings.to_dict(),
    from `orient experiment --settings/--set`); an experiment's tasks with the shipped settings carry none."""
    kwargs: dict[str, Any] = {"scenario": task["scenario"], "controller": task["controller"],
                              "target_rad": task["target_rad"]}
    if task.get("faults"):
        kwargs["faults"] = task["faults"]
    if task.get("params"):
        kwargs["params"] = run_parameters_with(task["params"])
    if task.get("settings"):
        from orient.orchestrator.settings import RunSettings

        kwargs["settings"] = RunSettings.from_dict(task["settings"])
    kwargs["estimator"] = _estimator(kwargs.get("settings"))
    return kwargs


def run_parameters_with(overrides: dict[str, dict[str, float]]) -> Any:
    """The orchestrator's run parameters with some fields replaced; a ValueError names a wrong one."""
    from dataclasses import fields, replace

    from orient.orchestrator.tuning import RUN_PARAMETERS

    changed = {}
    for section, values in overrides.items():
        base = getattr(RUN_PARAMETERS, section, None)
        if base is None or section not in {f.name for f in fields(RUN_PARAMETERS)}:
            raise ValueError(f"params.{section}: no such parameter section")
        known = {f.name for f in fields(base)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"params.{section}.{unknown[0]}: no such parameter; known: {', '.join(sorted(known))}")
        changed[section] = replace(base, **{k: float(v) for k, v in values.items()})
    return replace(RUN_PARAMETERS, **changed)


def run_one(task: dict[str, Any]) -> dict[str, Any]:
    """One run of one controller on one trial (worker side); a slim record of its summary."""
    started = time.perf_counter()
    record = labelled(task)
    try:
        from orient.orchestrator import run_emulated

        # the model's load (torch's first import in a fresh process) before the limit is armed: a RunHung raised
        # inside a C extension's import leaves it half made, and the worker's next run crashed on it
        kwargs = run_arguments(task)
        with wall_time_limit(task.get("timeout_s")), _quiet_retries(bool(task.get("faults"))):
            summary = run_emulated(task["seed"], **kwargs)
        record.update({k: summary.get(k) for k in KEEP if k in summary})
    except (RunHung, Exception) as exc:  # noqa: BLE001 - a run that raises or hangs is a failed run, said so
        fault = f"{HANG_PREFIX} {exc}" if isinstance(exc, RunHung) else f"harness: {type(exc).__name__}: {exc}"
        record.update(reached=False, fault=fault, truth=None, wall_time_s=time.perf_counter() - started)
    record["controller"] = task["controller"]
    record["worker_wall_s"] = time.perf_counter() - started
    return record


def labelled(task: dict[str, Any]) -> dict[str, Any]:
    """A run's record before it runs: its key, its task's labels and the digest of its conditions."""
    record: dict[str, Any] = {k: task[k] for k in ("oocyte", "trial", "controller", "seed")}
    record.update({k: task[k] for k in LABELS if k in task})
    record["conditions"] = conditions_of(task)
    return record


@contextlib.contextmanager
def _quiet_retries(quiet: bool) -> Iterator[None]:
    """Under injected faults the drivers' retries and recoveries are expected (WARNING on `rig.*`): keep
    them off the campaign's stderr; the run's errors and its fault still show."""
    rig_log = logging.getLogger("rig")
    level = rig_log.level
    if quiet:
        rig_log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        rig_log.setLevel(level)


def died(task: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    """The record of a run whose worker died under it: a failed run, never a missing one."""
    record = labelled(task)
    record.update(reached=False, fault=f"harness: worker died: {type(exc).__name__}: {exc}", truth=None,
                  wall_time_s=None)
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

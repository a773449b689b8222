"""Where the runs run: a local process pool (the default) or Ray (`--engine ray`, a local Ray or a cluster).

Both engines run the same `harness.run_one` on the same tasks, so a run's record is the same
bytes whichever ran it (its wall-time fields aside). Records come back as runs finish and go
to `on_record` at once (the caller streams them to runs.jsonl).

- `local`: `workers` processes started with `spawn` (nothing inherited from the parent),
  each gone when its parent is.
- `ray`: each run a Ray task of one CPU. Without an address a local Ray is started for the call
  with `num_cpus = workers` and stopped after it; with `--address` (`auto`, `ray://host:10001`,
  `host:6379`), or without it the environment's `RAY_ADDRESS` (Ray's own convention), the runs go to that cluster, whose nodes need oocyte-orient installed (the same
  version). Ray reuses its worker processes, so torch and the CNN load once per worker. At most
  twice the cluster's CPUs are in flight at once (a sweep of 10⁴ runs is not 10⁴ queued objects).
  Ray is an optional extra: `pip install 'oocyte-orient[cluster]'`.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Callable

from orient.errors import InputError

from .harness import died, init_pool_worker, init_threads, run_one

ENGINES = ("local", "ray")
RAY_MISSING = "--engine ray needs Ray, an optional extra: pip install 'oocyte-orient[cluster]'"

OnRecord = Callable[[dict[str, Any]], None]


def run_on(engine: str, tasks: list[dict[str, Any]], *, workers: int, address: str | None,
           on_record: OnRecord) -> None:
    """Run every task on the named engine; each record to `on_record` as its run ends."""
    if engine == "local":
        if address is not None:
            raise InputError("--address is for --engine ray; the local pool runs on this machine")
        run_local(tasks, workers=workers, on_record=on_record)
    elif engine == "ray":
        run_ray(tasks, workers=workers, address=address, on_record=on_record)
    else:
        raise InputError(f"--engine {engine!r}: one of {', '.join(ENGINES)}")


def run_local(tasks: list[dict[str, Any]], *, workers: int, on_record: OnRecord) -> None:
    """The runs in `workers` spawned processes of this machine."""
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=init_pool_worker) as pool:
        futures = {pool.submit(run_one, task): task for task in tasks}
        for future in as_completed(futures):
            try:
                record = future.result()
            except Exception as exc:  # noqa: BLE001 - a worker that died is a failed run
                record = died(futures[future], exc)
            on_record(record)


def ray_task(task: dict[str, Any]) -> dict[str, Any]:
    """One run in a Ray worker (the worker process is kept between tasks: its torch and CNN too)."""
    init_threads()
    return run_one(task)


def cluster_address(address: str | None) -> str | None:
    """The cluster to run on: `--address`, else the environment's RAY_ADDRESS (unset or empty: a local Ray)."""
    return address if address is not None else (os.environ.get("RAY_ADDRESS") or None)


def run_ray(tasks: list[dict[str, Any]], *, workers: int, address: str | None, on_record: OnRecord) -> None:
    """The runs as Ray tasks: on a local Ray of `workers` CPUs started for the call, or on `address`."""
    try:
        import ray
    except ImportError as exc:
        raise InputError(RAY_MISSING) from exc
    address = cluster_address(address)
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"log_to_driver": False}  # a worker's prints never reach our stdout
        if address is None:
            options.update(num_cpus=workers, include_dashboard=False)
        else:
            options["address"] = address
        try:
            ray.init(**options)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            raise InputError(f"--address {address}: cannot reach a Ray cluster ({exc})") from exc
    try:
        remote = ray.remote(num_cpus=1)(ray_task)
        window = max(2 * int(ray.cluster_resources().get("CPU", workers)), 4)
        queue = list(reversed(tasks))
        in_flight: dict[Any, dict[str, Any]] = {}
        while queue or in_flight:
            while queue and len(in_flight) < window:
                task = queue.pop()
                in_flight[remote.remote(task)] = task
            ready, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in ready:
                task = in_flight.pop(ref)
                try:
                    record = ray.get(ref)
                except ray.exceptions.RayError as exc:  # a worker or node that died is a failed run
                    record = died(task, exc)
                on_record(record)
    finally:
        if started_here:
            ray.shutdown()

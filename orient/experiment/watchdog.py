"""A wall-time bound on one run in a worker: a run that never ends is recorded as a hang.

A fault campaign must count a hang, not wait for it: `wall_time_limit(s)` arms the
process's real-time timer (SIGALRM) around one run, and when it fires `RunHung` is raised
in the run's own thread wherever it waits (a Python-level wait: a read loop, a sleep, a
lock taken with a timeout). `RunHung` is a BaseException, so the orchestrator's fault path
(which takes `Exception`) does not take it for a device fault; `harness.run_one` records
it as `harness: hang: ...`. Only in a process's main thread (a pool worker's, a Ray
worker's); elsewhere, or with no limit, nothing is armed. Arm it after the worker's one-time loads
(`harness.run_one` loads the model first): a RunHung raised inside a C extension's first import
(torch's) leaves the module half made, and the next run in that process crashed on it.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

HANG_PREFIX = "harness: hang:"


class RunHung(BaseException):
    """The run did not end within its wall-time limit."""


@contextmanager
def wall_time_limit(seconds: float | None) -> Iterator[None]:
    """Raise RunHung in this thread if the block runs longer than `seconds` of wall time (None: no limit)."""
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return

    def fire(signum: int, frame: object) -> None:
        raise RunHung(f"no end after {seconds:g} s of wall time")

    previous = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)

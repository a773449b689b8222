"""Clocks for the simulated world: a discrete-event simulated clock and a real-time scheduler.

Both offer the clock contract of the architecture (`now()`, `sleep(dt)`) plus the
scheduling the emulated firmware needs (`call_at`, `call_later`, `cancel`).

The simulated clock is the heart of deterministic runs: time moves only when the
controller sleeps; a sleep first lets every emulator finish the bytes already sent to
it (`settle`), then fires every event that falls due, in time order, on the sleeping
thread. So the `R` of a stage move due at t goes out on the pty exactly when a driver's
wait passes t, whatever the threads' wall-clock timing.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol


class Scheduler(Protocol):
    """What an emulated device needs of a clock."""

    def now(self) -> float: ...

    def sleep(self, dt_s: float) -> None: ...

    def call_at(self, t_s: float, fn: Callable[[], None]) -> "Timer": ...

    def call_later(self, dt_s: float, fn: Callable[[], None]) -> "Timer": ...


@dataclass(order=True)
class Timer:
    """A scheduled event; `cancel()` stops it from firing."""

    t_s: float
    seq: int
    fn: Callable[[], None] = field(compare=False)
    cancelled: bool = field(default=False, compare=False)

    def cancel(self) -> None:
        self.cancelled = True


class SimClock:
    """Simulated clock, advanced only by `sleep`/`advance_to`; fires due events in order.

    Deterministic: events at equal times fire in the order they were scheduled.
    `add_settle_hook` registers a callable (an emulator's "have I processed all my
    input?") that is run before time moves, so that a command written to a pty is
    handled at the simulated time it was sent.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._now = float(start_s)
        self._queue: list[Timer] = []
        self._seq = itertools.count()
        # Two locks: the queue lock is held only briefly (emulator threads schedule
        # under their own locks), the advance lock serialises whoever moves time.
        self._qlock = threading.Lock()
        self._advance_lock = threading.RLock()
        self._settle_hooks: list[Callable[[], None]] = []

    def now(self) -> float:
        return self._now

    def call_at(self, t_s: float, fn: Callable[[], None]) -> Timer:
        with self._qlock:
            timer = Timer(max(float(t_s), self._now), next(self._seq), fn)
            heapq.heappush(self._queue, timer)
            return timer

    def call_later(self, dt_s: float, fn: Callable[[], None]) -> Timer:
        return self.call_at(self._now + max(0.0, float(dt_s)), fn)

    def add_settle_hook(self, hook: Callable[[], None]) -> None:
        self._settle_hooks.append(hook)

    def remove_settle_hook(self, hook: Callable[[], None]) -> None:
        if hook in self._settle_hooks:
            self._settle_hooks.remove(hook)

    def settle(self) -> None:
        """Let every emulator process what it has already received."""
        for hook in list(self._settle_hooks):
            hook()

    def sleep(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot sleep a negative time: {dt_s} s")
        self.advance_to(self._now + dt_s)

    def advance_to(self, t_s: float) -> None:
        """Fire every event due up to `t_s`, settling the emulators between events."""
        with self._advance_lock:
            self.settle()
            while True:
                with self._qlock:
                    if not self._queue or self._queue[0].t_s > t_s:
                        break
                    timer = heapq.heappop(self._queue)
                if timer.cancelled:
                    continue
                self._now = max(self._now, timer.t_s)
                timer.fn()
                self.settle()
            self._now = max(self._now, t_s)

    def next_event_s(self) -> float | None:
        """When the next event falls due, or None: lets a waiter jump straight to it."""
        with self._qlock:
            while self._queue and self._queue[0].cancelled:
                heapq.heappop(self._queue)
            return self._queue[0].t_s if self._queue else None

    def pending_events(self) -> int:
        with self._qlock:
            return sum(1 for t in self._queue if not t.cancelled)


class RealTimeScheduler:
    """Wall-clock scheduler for standalone emulators (`orient emulate`): events fire on a thread."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._queue: list[Timer] = []
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="emulator-scheduler", daemon=True)
        self._thread.start()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot sleep a negative time: {dt_s} s")
        threading.Event().wait(dt_s)

    def call_at(self, t_s: float, fn: Callable[[], None]) -> Timer:
        with self._cv:
            timer = Timer(float(t_s), next(self._seq), fn)
            heapq.heappush(self._queue, timer)
            self._cv.notify()
            return timer

    def call_later(self, dt_s: float, fn: Callable[[], None]) -> Timer:
        return self.call_at(self.now() + max(0.0, dt_s), fn)

    def add_settle_hook(self, hook: Callable[[], None]) -> None:
        """Wall time needs no settling; accepted so both clocks wire the same way."""

    def remove_settle_hook(self, hook: Callable[[], None]) -> None:
        pass

    def close(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stopped and (not self._queue or self._queue[0].t_s > self.now()):
                    timeout = None if not self._queue else max(0.0, self._queue[0].t_s - self.now())
                    self._cv.wait(timeout)
                if self._stopped:
                    return
                timer = heapq.heappop(self._queue)
            if not timer.cancelled:
                try:
                    timer.fn()
                except Exception:  # an event must never kill the scheduler
                    import traceback

                    traceback.print_exc()

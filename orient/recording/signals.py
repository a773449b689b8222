"""SIGINT and SIGTERM around a run: the run stops safely, and the session says it was interrupted (issue 24).

    with StopSignals() as stop:                 # installs the handlers; restores them on exit
        summary = run_emulated(seed, observers=[stop, ...])

The first signal raises `rig.errors.RunInterrupted` in the main thread, which the
orchestrator takes as a failure of the current state: `fault`, whose safe stop retracts
the injection tip out of contact and holds the suction, with the reason `interrupted by
SIGINT`; the run then returns normally, so the summary and the recording close. Exit
status 128 + the signal's number (130, 143), as a shell reports it.

It is raised at a safe point, never from the handler itself: the handler only notes the
signal, and the stop is raised at the run's next notification to its observers (a state
entered, an estimate, a decision, a frame; `StopSignals` is one of the observers), which
the orchestrator sends between commands, never inside the wire's or the simulated world's
own machinery (emulated firmware and clock, serial transport, pyserial, recorder, state
machine), where an exception would lose an emulator's event or cut a command in half.
(An earlier version raised from the handler when the main thread's stack looked clear and
asked again every 2 ms with SIGALRM: on a quick machine the stack was almost never clear,
and the timer's EINTR broke the serial transport's reads and tcdrain.) Before the
machine's first state (the bench coming up, the model loading) the signal waits for it.

A second signal is what a user means as "abort now": raised at once wherever the main
thread is (if the first was still waiting for a safe point, the stop starts there), it
propagates out of the safe stop; the session closes its recording (the end
record says so) and `orient run` says so on stderr. After the run's end (summary,
closing the file) signals are only noted.

`stop.on_interrupt(callback)` registers `callback(signal_name, abort)`, called in the
main thread as the exception is raised (the recorder logs `/session/interrupt` there:
where in the port traffic the run was stopped, which replay needs). `active()` is the
`StopSignals` installed now, if any.
"""

from __future__ import annotations

import signal
import sys
import threading
from types import FrameType
from typing import Callable

from rig.errors import RunInterrupted

_active: list["StopSignals"] = []


def active() -> "StopSignals | None":
    """The handlers installed now (innermost), or None."""
    return _active[-1] if _active else None


def exit_status(signal_name: str) -> int:
    """128 + the signal's number: 130 for SIGINT, 143 for SIGTERM."""
    return 128 + int(getattr(signal, signal_name))


class StopSignals:
    """SIGINT/SIGTERM handlers for one run (a context manager; also an observer: armed at the first state)."""

    def __init__(self, signals: tuple[str, ...] = ("SIGINT", "SIGTERM")) -> None:
        self.names = signals
        self.received: list[str] = []
        self.first: str | None = None      # the signal that stopped the run
        self.aborted: str | None = None    # a second one: the safe stop was cut short
        self.raised = False
        self.armed = False
        self.over = False
        self._callbacks: list[Callable[[str, bool], None]] = []
        self._previous: dict[int, object] = {}

    # --- the run's side ----------------------------------------------------------------

    def on_interrupt(self, callback: Callable[[str, bool], None]) -> None:
        self._callbacks.append(callback)

    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        """The machine entered a state: from the first on, a signal stops the run (a waiting one now)."""
        self.armed = True
        self.checkpoint()

    def checkpoint(self, *_: object) -> None:
        """A safe point of the run (an observer notification): a signal noted since stops it here."""
        if self.armed and not self.over and self.first is not None and not self.raised:
            self._raise(self.first, abort=False)

    def __getattr__(self, name: str) -> Callable[..., None]:
        """Every other observer notification (`on_estimate`, `on_decision`, ...) is a safe point too."""
        if name.startswith("on_") and name != "on_interrupt":
            return self.checkpoint
        raise AttributeError(name)

    def finished(self) -> None:
        """The run is over (summary, closing): signals from now on are only noted."""
        self.over = True

    @property
    def status(self) -> int | None:
        """The exit status the signal asks for, or None when none came."""
        return None if self.first is None else exit_status(self.first)

    # --- installing -----------------------------------------------------------------------

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("StopSignals must be installed from the main thread")
        for name in self.names:
            number = getattr(signal, name)
            self._previous[number] = signal.signal(number, self._handle)
        _active.append(self)
        return self

    def __exit__(self, *exc: object) -> None:
        for number, previous in self._previous.items():
            signal.signal(number, previous)  # type: ignore[arg-type]
        if self in _active:
            _active.remove(self)

    # --- the handlers -------------------------------------------------------------------------

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        self.received.append(name)
        if self.over:
            return
        if self.first is None:
            self.first = name               # raised at the run's next safe point (`checkpoint`)
            return
        if not self.raised and self.armed:   # the first is still waiting for a safe point: now, wherever it is
            self._raise(self.first, abort=False)
        if self.aborted is None:
            self.aborted = name
            print(f"orient: second {name}: aborting at once, the safe stop is cut short", file=sys.stderr)
            self._raise(name, abort=True)

    def _raise(self, name: str, *, abort: bool) -> None:
        self.raised = True
        for callback in self._callbacks:
            try:
                callback(name, abort)
            except Exception as exc:  # noqa: BLE001 - a callback must not keep the run from stopping
                print(f"orient: on {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
        raise RunInterrupted(name)

"""What a run tells its observers (the recorder of issue 7, progress displays, tests).

`RunObserver` is a Protocol: an observer implements the methods it wants (a missing one is
skipped). Besides the frames and decisions, the run's results: `on_cycle` after each in-plane
cycle (summary.cycle_result), `on_search` after each out-of-plane search (summary.search_result)
and `on_result` once, with the run's summary (summary.py, the same dict `orient run --json` prints,
without its tip path), so that a live view or a recorder shows them without recomputing them. Every payload is a JSON-serialisable dict and every time is on the rig clock
(simulated seconds on the emulated bench). An observer that raises does not stop the
run: the error is noted in `RunContext.observer_errors` and the observer is dropped.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class RunObserver(Protocol):
    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        """Entered `state` (reason: the fault's reason, else None)."""

    def on_estimate(self, t_s: float, estimate: dict) -> None:
        """Vision's estimate: zona ellipse (bench µm), polar body (µm) or None, orientation_rad."""

    def on_decision(self, t_s: float, decision: dict) -> None:
        """A step's decision: cycle, step, expected/measured increment, error e, d, d', P (tip target µm)."""

    def on_truth(self, t_s: float, truth: dict) -> None:
        """The hidden bench's truth (emulated bench only)."""

    def on_cycle(self, t_s: float, result: dict) -> None:
        """An in-plane cycle ended: cycle, event, direction, steps, its d' (max, sum), the remaining angle."""

    def on_search(self, t_s: float, result: dict) -> None:
        """An out-of-plane search ended: its event or fault, time, cycles, the way that found the polar body."""

    def on_result(self, t_s: float, summary: dict) -> None:
        """The run ended: its summary (outcome, final error, deformation, cycles, truth on the emulated bench)."""


def notify(observers: list, errors: list[str], method: str, t_s: float, *args: Any) -> None:
    """Call `method` on every observer; one that raises is noted and dropped, the run goes on."""
    for obs in list(observers):
        fn = getattr(obs, method, None)
        if fn is None:
            continue
        try:
            fn(float(t_s), *args)
        except Exception as exc:  # noqa: BLE001 - an observer must never break the run
            errors.append(f"{type(obs).__name__}.{method}: {type(exc).__name__}: {exc}")
            observers.remove(obs)


def jsonable(value: Any) -> Any:
    """Plain JSON types (floats, lists, dicts) from numpy scalars, tuples, dataclasses' dicts."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, int):
        return int(value)
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)

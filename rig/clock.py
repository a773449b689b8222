"""The clock contract the drivers wait through, and the wall clock of the real bench.

Drivers never call `time.sleep`: they wait through a `Clock`, so that on the emulated
bench the one simulated clock (which the wiring module hands to both sides of the
wire) moves only when the controller waits, and a run is deterministic.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds since an arbitrary origin, and a way to let time pass."""

    def now(self) -> float: ...

    def sleep(self, dt_s: float) -> None: ...


class WallClock:
    """The real bench's clock: monotonic wall time."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"cannot sleep a negative time: {dt_s} s")
        time.sleep(dt_s)

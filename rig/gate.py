"""What the rig checks before every injection-manipulator command leaves it.

The gate is installed on the injection manipulator (its `check_target` hook), so every
move, whoever sends it (a push, an approach, a retract, a move between cycles, a
withdraw along the approach axis), passes it before a byte leaves:

- the safety limits on the whole tip in the bench frame (X/Y/Z and the approach axis
  together, through the manipulator's calibration), and the limits' speed ceiling;
- the holding line: the pump's status is polled at most every `watch_interval_s` of
  bench time, each reply awaited at most `watch_timeout_s`. A lost or silent pump, or an alarm that comes back when asked again (or any alarm
  while the pump was meant to be pumping), raises `HoldingLineFault` naming the pump;
  the orchestrator's fault path then retracts the tip (the gate no longer polls a pump
  it has given up on, so the retract is not refused). An alarm that clears on the next
  poll while the pump stood still (a power blip's `A?R`, a one-off `A?S`) is noted in
  `recovered` and the run goes on: the line was not driven, so the hold is as it was.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

from .errors import DeviceReportedError, DeviceTimeout, HoldingLineFault, PortLost, ProtocolError
from .pump import PumpAlarm
from .transport import NO_RETRY

# What a lost pump looks like on its port (a replay's divergence, also a DeviceError, is not one)
_LOST = (PortLost, DeviceTimeout, ProtocolError, DeviceReportedError)

log = logging.getLogger(__name__)

_CLOCK_MARGIN_S = 1e-6


@dataclass
class InjectionGate:
    """The rig's checks before each injection-manipulator command (see the module doc)."""

    rig: Any      # the rig.rig.Rig it guards (its injection manipulator, pump, frames, limits and clock)
    watch_interval_s: float = 0.5
    # Each watch poll waits at most this long for the pump's reply (the port's own timeout, 1 s, is
    # for commands): 6 attempts (rig/transport.py RetryPolicy) and their back-off give a silent pump
    # up in 6 x 0.2 + 0.31 = 1.51 s of bench time instead of ~6 s. A reply takes ~5 ms at 19200 baud,
    # and the recoverable faults' latency is at most 50 ms (benchmarks/fault_campaign.py), so a live
    # pump is never taken for a lost one.
    watch_timeout_s: float = 0.2
    polls: int = 0
    recovered: list[str] = field(default_factory=list)
    tripped: HoldingLineFault | None = None
    _last_poll_s: float = -math.inf

    def install(self) -> "InjectionGate":
        """Hook the gate in front of the injection manipulator's moves (after any hook already there)."""
        previous = self.rig.injection.check_target

        def check(axes_um: dict[str, float]) -> None:
            if previous is not None:
                previous(axes_um)
            self.before_injection_move(axes_um)

        self.rig.injection.check_target = check
        return self

    def before_injection_move(self, axes_um: dict[str, float]) -> None:
        """Refuse a move past a limit, or while the holding line is lost (raises)."""
        rig = self.rig
        full = self._tip_axes_um(axes_um)
        bench_um = rig.frames["injection"].to_bench(full)
        rig.limits.check_position("injection", bench_um)
        rig.limits.check_speed("injection", rig.injection.speed_um_s)
        self.watch_holding_line()

    def _tip_axes_um(self, axes_um: dict[str, float]) -> dict[str, float]:
        """Every axis where the move leaves it: the targets, and the others where they rest."""
        m = self.rig.injection
        full = dict(axes_um)
        missing = [a for a in ("x", "y", "z", "t") if a in m.nodes and a not in full]
        for axis in missing:
            rest = m.resting_um(axis)
            full[axis] = rest if rest is not None else m.position()[axis]
        return full

    def watch_holding_line(self) -> None:
        """Poll the pump (at most every `watch_interval_s`); raise HoldingLineFault if it is lost."""
        if self.tripped is not None:
            return
        now = self.rig.clock.now()
        # The interval is compared with a margin of a microsecond: a replay's clock sums the
        # recorded sleeps and may sit 1e-11 s short of the recorded time, and a poll due at
        # exactly one interval must be due in the replay too.
        if now - self._last_poll_s < self.watch_interval_s - _CLOCK_MARGIN_S:
            return
        self._last_poll_s = now
        self.polls += 1
        try:
            self.rig.pump.status(timeout_s=self.watch_timeout_s)
        except PumpAlarm as alarm:
            self._settle_alarm(alarm)
        except _LOST as exc:
            raise self._trip(f"the holding line's pump is lost ({_reason(exc)})", lost=True) from exc

    def _settle_alarm(self, alarm: Any) -> None:
        """An alarm (acknowledged by its own reply): recover if the pump stood still and it clears."""
        pump = self.rig.pump
        if pump.flowing(self.rig.clock.now()):
            raise self._trip(f"pump alarm {alarm.code} ({alarm.text}) while it drove the holding line") from alarm
        try:
            pump.status(timeout_s=self.watch_timeout_s)
        except PumpAlarm as again:
            raise self._trip(f"pump alarm {again.code} ({again.text}) does not clear") from again
        except _LOST as exc:
            raise self._trip(f"the holding line's pump is lost after alarm {alarm.code} ({_reason(exc)})",
                             lost=True) from exc
        note = f"t = {self.rig.clock.now():.3f} s: pump alarm {alarm.code} ({alarm.text}) cleared; the pump stood still"
        log.warning("%s", note)
        self.recovered.append(note)

    def _trip(self, message: str, *, lost: bool = False) -> HoldingLineFault:
        """The fault to raise; a pump given up as lost is asked once, with the watch's short timeout, from now on
        (the cleanup's stop is best effort: it should not wait out every retry of a pump that is gone)."""
        fault = HoldingLineFault(message, port=self.rig.pump.name,
                                 last_exchange=self.rig.pump.transport.last_exchange)
        if lost:
            self.rig.pump.reply_timeout_s = self.watch_timeout_s
            self.rig.pump.retry = NO_RETRY
        log.error("%s", fault)
        self.tripped = fault
        return fault


def _reason(exc: BaseException) -> str:
    """What went wrong, without the port and last exchange the wrapping fault names itself."""
    return getattr(exc, "reason", None) or str(exc)

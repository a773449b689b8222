"""Driver for the New Era NE-1000 syringe pump on the holding-pipette line (Basic mode), and
the calibration that turns its commanded volumes into an estimate of the holding suction.

The pump knows only volumes and rates. How much suction a withdrawn volume makes at the
pipette tip is a property of the line, measured on the bench and kept in a
`SuctionCalibration` (pascal per microlitre of net withdrawn volume, and the time
constant of the leak through the tip); the driver logs every commanded flow with its
clock time and the calibration integrates that history.

Error policy: before each request, stale bytes are discarded and anything before the
reply's STX is dropped (resynchronisation). The device's errors become
DeviceReportedError with its own code (`?OOR`, `?NA`, `?`, `?COM`, `?IGN`); alarms
(`A?R`, `A?S`, `A?T`, ...) become PumpAlarm. A garbled or missing reply is retried
for queries and idempotent settings as `retry` (a `RetryPolicy`) says (back-off on the
clock, counted in `transport.retries`, logged to `rig.retry`), and a `?COM` (the pump saw
a bad packet and did nothing) is resent once for any command; `RUN` and `STP` are never
resent blindly after a missing reply: the driver asks the status first (and, for a `RUN` found
stopped, the dispensed counters read before it: a short run may have acted and ended) and resends
only when the command plainly did not act.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from protocols import newera as ne
from protocols.newera import Alarm, PumpStatus, ReplyError

from .clock import Clock
from .errors import DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from .transport import NO_RETRY, RetryPolicy, SerialTransport, note_retry

if TYPE_CHECKING:
    from .config import PumpConfig
    from .safety import SafetyLimits

log = logging.getLogger(__name__)

_ETX = bytes([ne.ETX])
_STX = bytes([ne.STX])


class PumpAlarm(DeviceReportedError):
    """The pump answered with an alarm (`A?S` motor stalled, ...); the reply acknowledged it."""

    def __init__(self, alarm: Alarm, *, port: str, last_exchange: str) -> None:
        self.alarm = alarm
        super().__init__(f"pump alarm: {ne.ALARM_TEXT[alarm]}", code=f"A?{alarm.value}", text=ne.ALARM_TEXT[alarm],
                         port=port, last_exchange=last_exchange)


@dataclass(frozen=True)
class PumpState:
    """What a status poll tells: the prompt letter."""

    status: PumpStatus

    @property
    def pumping(self) -> bool:
        return self.status.pumping


@dataclass(frozen=True)
class DispensedVolumes:
    infused_ul: float
    withdrawn_ul: float


@dataclass(frozen=True)
class FlowSegment:
    """A commanded flow: `q_ul_s` (positive = withdraw) from `t_start_s` to `t_end_s` (inf: until stopped)."""

    t_start_s: float
    q_ul_s: float
    t_end_s: float


@dataclass(frozen=True)
class SuctionCalibration:
    """Holding-line calibration: suction = `pa_per_ul` x net withdrawn volume, relaxing through the
    tip's leak with time constant `leak_tau_s` (math.inf: a tight seal). Positive = suction."""

    pa_per_ul: float = 100.0
    leak_tau_s: float = 120.0

    def __post_init__(self) -> None:
        if not self.pa_per_ul > 0 or not self.leak_tau_s > 0:
            raise ValueError(f"SuctionCalibration needs pa_per_ul > 0 and leak_tau_s > 0, got {self}")

    def suction_pa(self, history: list[FlowSegment], t_s: float, initial_pa: float = 0.0) -> float:
        """The suction at `t_s` after the commanded flows in `history` (in time order)."""
        s, t = initial_pa, history[0].t_start_s if history else t_s
        for seg in history:
            if seg.t_start_s >= t_s:
                break
            s = self._relax(s, max(0.0, seg.t_start_s - t))
            end = min(seg.t_end_s, t_s)
            s = self._flow(s, seg.q_ul_s, end - seg.t_start_s)
            t = end
        return self._relax(s, max(0.0, t_s - t))

    def volume_for_suction_ul(self, suction_pa: float) -> float:
        """Net volume to withdraw (µL) for `suction_pa` at once, before the leak relaxes it."""
        return suction_pa / self.pa_per_ul

    def _relax(self, s: float, dt: float) -> float:
        return s if math.isinf(self.leak_tau_s) else s * math.exp(-dt / self.leak_tau_s)

    def _flow(self, s: float, q: float, dt: float) -> float:
        if math.isinf(self.leak_tau_s):
            return s + self.pa_per_ul * q * dt
        s_inf = self.pa_per_ul * q * self.leak_tau_s
        return s_inf + (s - s_inf) * math.exp(-dt / self.leak_tau_s)


class NewEraPump:
    """An NE-1000 (or compatible: AL-1000, LA-100) on its own port."""

    def __init__(
        self,
        transport: SerialTransport,
        *,
        clock: Clock | None = None,
        address: int | None = None,
        diameter_mm: float | None = None,
        calibration: SuctionCalibration | None = None,
        max_rate_ul_min: float | None = None,
        max_suction_pa: float | None = None,
        limits: "SafetyLimits | None" = None,
        device: str | None = None,
        poll_s: float = 0.05,
        retry: RetryPolicy | None = None,
    ) -> None:
        if address is not None and not 0 <= address <= ne.MAX_ADDRESS:
            raise ValueError(f"{transport.name}: address must be 0..{ne.MAX_ADDRESS}, got {address}")
        if diameter_mm is not None and not 0.1 <= diameter_mm <= 80.0:
            raise ValueError(f"{transport.name}: syringe diameter must be 0.1..80 mm, got {diameter_mm}")
        self.transport = transport
        self.retry = retry or RetryPolicy()
        self.clock = clock if clock is not None else transport.clock
        self.address = address
        self.diameter_mm = diameter_mm
        self.calibration = calibration or SuctionCalibration()
        self.max_rate_ul_min = max_rate_ul_min
        self.max_suction_pa = max_suction_pa
        self.poll_s = float(poll_s)
        self.limits = limits
        self.device = device or transport.name
        self.version: ne.Version | None = None
        self.history: list[FlowSegment] = []
        # How long each request waits for its reply when not told (None: the port's own timeout). The
        # rig's holding-line watch shortens it once it has given the pump up as lost, so the fault
        # path's `stop` is still sent (a pump whose replies alone are lost still stops) without ~5 s
        # of waiting on a silent line.
        self.reply_timeout_s: float | None = None

    @classmethod
    def from_config(cls, transport: SerialTransport, config: "PumpConfig", *, limits: "SafetyLimits | None" = None,
                    **kwargs: object) -> "NewEraPump":
        """A driver set up from the rig configuration's `[pump]` table."""
        calibration = SuctionCalibration(config.suction.pa_per_ul, config.suction.leak_tau_s)
        return cls(transport, address=config.address, diameter_mm=config.syringe_diameter_mm,
                   calibration=calibration, limits=limits, **kwargs)  # type: ignore[arg-type]

    @property
    def name(self) -> str:
        return self.transport.name

    # -- public API ------------------------------------------------------------------

    def initialise(self) -> ne.Version:
        """Acknowledge the power-up reset alarm, read the model, stop, set the syringe diameter; an alarm that clears
        once reported (a stall during `DIA` ended campaign 27 8 at start-up) is acknowledged and the steps sent again."""
        for _ in range(2):
            try:
                self._exchange("", retry=True)
                break
            except PumpAlarm as alarm:
                if alarm.alarm != Alarm.RESET:
                    log.warning("%s: alarm at start-up acknowledged: %s", self.name, alarm)
        for attempt in range(2):     # an alarm met here was not acted on: the steps are idempotent, once more
            try:
                self.version = self._query("VER", ne.parse_version)
                self.stop()
                if self.diameter_mm is not None:
                    self._exchange("DIA", ne.format_number(self.diameter_mm), retry=True)
                return self.version
            except PumpAlarm as alarm:
                if attempt:
                    raise                # it came back: an alarm that stays
                log.warning("%s: alarm during start-up acknowledged, start-up once more: %s", self.name, alarm)
        raise AssertionError("unreachable")

    def withdraw(self, volume_ul: float, rate_ul_min: float) -> None:
        """Withdraw `volume_ul` (0: until stopped) at `rate_ul_min`: suction on the holding line."""
        self._run("WDR", volume_ul, rate_ul_min)

    def infuse(self, volume_ul: float, rate_ul_min: float) -> None:
        """Infuse `volume_ul` (0: until stopped) at `rate_ul_min`: releases suction / pushes out."""
        self._run("INF", volume_ul, rate_ul_min)

    def stop(self) -> None:
        """Stop the plunger (a pause `P` is stopped once more, so the next run starts afresh)."""
        reply, _ = self._motion_command("STP", pumping=False)
        if reply.status == PumpStatus.PAUSED:
            reply, _ = self._motion_command("STP", pumping=False)
        self._close_flow(self.clock.now())

    def flowing(self, t_s: float) -> bool:
        """Whether a commanded run is still under way at `t_s` (from the driver's own log)."""
        return bool(self.history) and self.history[-1].t_end_s > t_s

    def _motion_command(self, command: str, *, pumping: bool,
                        ran: Callable[[], bool] | None = None) -> tuple[ne.Reply, float | None]:
        """`RUN` or `STP`, never resent blindly: after a lost or garbled reply the driver asks the status.
        Pumping as wanted (or, for STP, stopped or paused): done. Stopped after a `RUN`, the run may have
        acted and already ended (a top-up of 0.1 µL lasts about a second: campaign 4 5 at 75d5d8e withdrew it
        twice and then faulted): `ran` asks the pump's counters whether it did. Otherwise the command did not
        act and is sent again, at most as often as `retry` allows. The reply, and when the command that acted
        was sent (None: its own reply came back, or it did not act)."""
        attempts = max(2, self.retry.attempts)
        for sent in range(attempts):
            sent_at_s = self.clock.now()
            try:
                return self._exchange(command, retry=False), None
            except PumpAlarm as alarm:
                if alarm.alarm != Alarm.RESET or sent == attempts - 1:
                    raise
                # the power-up alarm took the command's place (and is acknowledged): send it again
                log.warning("%s: %s answered with the power-up alarm; acknowledged, sending it again",
                            self.name, command)
            except (ProtocolError, DeviceTimeout) as exc:
                note_retry(self.transport, self.retry, sent + 1, command.encode(), f"{exc}; asking the pump's status")
                reply = self._exchange("", retry=True)
                assert reply.status is not None
                if reply.status.pumping == pumping:
                    return reply, sent_at_s
                if ran is not None and ran():
                    log.warning("%s: %s acted and has already ended (the counters moved); not sent again",
                                self.name, command)
                    return reply, sent_at_s
                if sent == attempts - 1:
                    raise
                log.warning("%s: %s did not act (status %s); sending it once more", self.name, command,
                            reply.status.value)
        raise AssertionError("unreachable")  # pragma: no cover

    def status(self, timeout_s: float | None = None) -> PumpState:
        """The pump's prompt (stopped, infusing, withdrawing, paused, ...); retried as `retry` says.

        `timeout_s` bounds the wait for each attempt's reply (default: the port's own): the rig's
        holding-line watch asks with a short one, so a silent pump is given up on in under a second."""
        reply = self._exchange("", retry=True, timeout_s=timeout_s)
        assert reply.status is not None
        if not reply.status.pumping:
            self._close_flow(self.clock.now())
        return PumpState(reply.status)

    def dispensed(self) -> DispensedVolumes:
        """Volumes infused and withdrawn (µL) since the counters were cleared."""
        d = self._query("DIS", ne.parse_dispensed)
        return DispensedVolumes(d.infused_ul(), d.withdrawn_ul())

    def clear_dispensed(self) -> None:
        self._exchange("CLD", "INF", retry=True)
        self._exchange("CLD", "WDR", retry=True)

    def wait_idle(self, timeout_s: float = 60.0) -> None:
        """Poll the status through the clock until the plunger stops; DeviceTimeout (after STP) if it does not."""
        deadline = self.clock.now() + timeout_s
        while self.status().pumping:
            if self.clock.now() >= deadline:
                self.stop()
                raise DeviceTimeout(f"pump still running after {timeout_s:g} s; stopped", port=self.name,
                                    last_exchange=self.transport.last_exchange)
            self.clock.sleep(self.poll_s)

    def suction_estimate_pa(self, t_s: float | None = None) -> float:
        """Holding suction (positive) estimated from the commanded history with the calibration."""
        return self.calibration.suction_pa(self.history, self.clock.now() if t_s is None else t_s)

    # -- runs ------------------------------------------------------------------------------

    def _run(self, direction: str, volume_ul: float, rate_ul_min: float) -> None:
        if self.max_rate_ul_min is not None and rate_ul_min > self.max_rate_ul_min:
            raise SafetyLimitError(f"rate {rate_ul_min:g} µL/min above the ceiling {self.max_rate_ul_min:g}",
                                   port=self.name)
        if volume_ul < 0:
            raise ValueError(f"{self.name}: volume must be >= 0 µL, got {volume_ul}")
        if self.max_suction_pa is not None or self.limits is not None:
            self._check_suction(direction, volume_ul, rate_ul_min)
        try:
            rate_units, rate_text = ne.choose_rate_units(rate_ul_min)
            volume_units, volume_text = ne.choose_volume_units(volume_ul) if volume_ul > 0 else ("UL", "0")
        except ne.NewEraCodecError as exc:
            raise ValueError(f"{self.name}: {exc}") from exc
        self.stop()
        self._exchange("DIR", direction, retry=True)
        self._exchange("RAT", rate_text + rate_units, retry=True)
        self._exchange("VOL", volume_units, retry=True)
        self._exchange("VOL", volume_text, retry=True)
        counted = self._counted(direction) if volume_ul > 0 else None
        ran = None if counted is None else (lambda: self._counted(direction) > counted)
        reply, sent_at_s = self._motion_command("RUN", pumping=True, ran=ran)
        q = float(rate_text) * ne.RATE_UNITS_UL_MIN[rate_units] / 60.0
        q = q if direction == "WDR" else -q
        volume = float(volume_text) * ne.VOLUME_UNITS_UL[volume_units]
        if sent_at_s is not None:            # its reply was lost: the run started when the RUN that acted was sent
            self.history.append(FlowSegment(sent_at_s, q, sent_at_s + volume / abs(q) if volume > 0 else math.inf))
            return
        now = self.clock.now()
        end = now + volume / abs(q) if volume > 0 else math.inf
        if reply.status is not None and reply.status.pumping:
            self.history.append(FlowSegment(now, q, end))

    def _counted(self, direction: str) -> float:
        """The pump's own count of what it has moved in `direction` (µL): `DIS`, idempotent."""
        d = self.dispensed()
        return d.withdrawn_ul if direction == "WDR" else d.infused_ul

    def _check_suction(self, direction: str, volume_ul: float, rate_ul_min: float) -> None:
        """Refuse a run whose estimated suction at its end would pass `max_suction_pa` (either sign)
        or the safety limits' suction range. Under a constant flow the suction moves
        monotonically, so the end of the run is its extreme."""
        now = self.clock.now()
        q = rate_ul_min / 60.0 * (1 if direction == "WDR" else -1)
        if volume_ul == 0:
            raise SafetyLimitError("a continuous run cannot be bounded in suction; give a volume", port=self.name)
        trial = [*self._closed_history(now), FlowSegment(now, q, now + volume_ul / abs(q))]
        peak = self.calibration.suction_pa(trial, now + volume_ul / abs(q))
        if self.max_suction_pa is not None and abs(peak) > self.max_suction_pa:
            raise SafetyLimitError(f"run would reach {peak:.0f} Pa, beyond ±{self.max_suction_pa:g} Pa",
                                   port=self.name)
        if self.limits is not None:
            self.limits.check_suction(peak, self.device)

    def _closed_history(self, t_s: float) -> list[FlowSegment]:
        return [FlowSegment(s.t_start_s, s.q_ul_s, min(s.t_end_s, t_s)) for s in self.history]

    def _close_flow(self, t_s: float) -> None:
        if self.history and self.history[-1].t_end_s > t_s:
            last = self.history[-1]
            self.history[-1] = FlowSegment(last.t_start_s, last.q_ul_s, max(t_s, last.t_start_s))

    # -- wire --------------------------------------------------------------------------------

    def _query(self, command: str, parser):  # type: ignore[no-untyped-def]
        """A query's typed data; a reply whose frame held but whose data does not parse (a flipped bit
        inside it: `NE1 00V3.928`) is asked again as a garbled reply is (`retry`)."""
        for attempt in range(1, self.retry.attempts + 1):
            reply = self._exchange(command, retry=True)   # its own retries for a lost or broken frame
            try:
                return self._parse(parser, reply)
            except ProtocolError as exc:
                if attempt == self.retry.attempts:
                    raise
                note_retry(self.transport, self.retry, attempt, command.encode(), exc)
        raise AssertionError("unreachable")  # pragma: no cover

    def _parse(self, parser, reply: ne.Reply):  # type: ignore[no-untyped-def]
        """Typed reply data, or ProtocolError naming what did not parse."""
        try:
            return parser(reply.data)
        except ne.NewEraCodecError as exc:
            raise ProtocolError(str(exc), port=self.name, last_exchange=self.transport.last_exchange) from exc

    def _read_reply(self, timeout_s: float | None = None) -> ne.Reply:
        frame = self.transport.read_until(_ETX, timeout_s)
        start = frame.rfind(_STX)
        if start < 0:
            raise ProtocolError(f"reply without STX: {frame!r}", port=self.name,
                                last_exchange=self.transport.last_exchange)
        if start > 0:
            log.warning("%s: dropped %r before the reply", self.name, frame[:start])
        try:
            reply = ne.parse_reply(frame[start:])
        except ne.NewEraCodecError as exc:
            raise ProtocolError(str(exc), port=self.name, last_exchange=self.transport.last_exchange) from exc
        if self.address is not None and reply.address != self.address:
            raise ProtocolError(f"reply from address {reply.address}, expected {self.address}", port=self.name,
                                last_exchange=self.transport.last_exchange)
        return reply

    def _exchange(self, command: str, data: str = "", *, retry: bool, timeout_s: float | None = None) -> ne.Reply:
        """One request and its reply (each attempt waiting at most `timeout_s`, default the port's);
        errors and alarms raised as typed exceptions."""
        request = ne.encode_request(command, data, self.address)
        timeout_s = timeout_s if timeout_s is not None else self.reply_timeout_s
        resent_com = False
        policy = self.retry if retry else NO_RETRY
        attempt = 0
        with self.transport.lock:
            while True:
                stale = self.transport.discard_input()
                if stale:
                    log.warning("%s: discarded %r before %r", self.name, stale, request)
                self.transport.write(request)
                try:
                    reply = self._read_reply(timeout_s)
                except (ProtocolError, DeviceTimeout) as exc:
                    attempt += 1
                    if attempt < policy.attempts:
                        note_retry(self.transport, policy, attempt, request, exc)
                        continue
                    raise
                if reply.alarm is not None:
                    if reply.alarm == Alarm.STALLED:
                        self._close_flow(self.clock.now())
                    raise PumpAlarm(reply.alarm, port=self.name, last_exchange=self.transport.last_exchange)
                if reply.error == ReplyError.COMMUNICATION and not resent_com:
                    resent_com = True  # the pump did nothing with a bad packet: resending is safe
                    log.warning("%s: %r got ?COM; resending once", self.name, request)
                    continue
                if reply.error is not None:
                    raise DeviceReportedError(f"{request!r} refused: {reply.error.text}", code=reply.error.value,
                                              text=reply.error.text, port=self.name,
                                              last_exchange=self.transport.last_exchange)
                return reply


__all__ = ["NewEraPump", "PumpAlarm", "PumpState", "DispensedVolumes", "FlowSegment", "SuctionCalibration"]

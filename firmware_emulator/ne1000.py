"""New Era NE-1000 syringe pump, emulated (Basic mode, and safe-mode packets), driving the holding line.

The plunger follows the commanded rate on the clock, evaluated lazily: the volumes
infused and withdrawn, the status letter and the holding line's suction (`suction_pa()`,
positive = aspiration; the line is given, or built from `pa_per_ul` / `leak_tau_s`, see
holding_line.py) are exact at any `clock.now()`. A run (`RUN`) dispenses `VOL` (0 = until stopped); `STP` pauses a run
(`P`), a second `STP` stops it (`S`); `RUN` from `P` resumes the rest of the volume.

Behaviour where the manual is silent [INFERRED]:
- A request without an address is for this pump; a request for another address is
  ignored; a broadcast (`*`) is executed without a reply.
- After power-up the first request of any kind (that parses) gets `A?R` instead of
  being executed, and acknowledges the alarm (nesp-lib resends it). Stall (`A?S`) and
  safe-mode timeout (`A?T`) alarms stop the pump and are reported, once, the same way.
- Numbers with more than 4 digits or 3 decimals, and values outside a setting's range,
  get `?OOR`; text that is not a number where one is needed gets `?`.
- `VOL UL` / `VOL ML` change the units and keep the number.
- Reply numbers always carry 4 digits and a point (`14.43`, `0.210`, `5.000`).
- The syringe diameter a bare emulator starts with is 14.43 mm, the value of the manual's
  and the clients' literal `DIA` exchange (design/protocols.md §3): a client test sees what
  they show. The emulated bench is not a bare pump: `rig.emulated.bench_device_options`
  starts it with the rig file's `[pump] syringe_diameter_mm` (4.61 mm by default, the
  holding line's syringe), as the bench's engineer set the pump; the driver also sends
  `DIA` at start-up, and `orient check` reads it back against the rig file
  (tests/test_check.py: 4.61 on the served bench, a wrong file value found).
- Rate limits follow the plunger speed range of the NE-1000 spec sheet, roughly
  7e-4 to 45.9 mm/min over the syringe's cross-section (constructor options).
- A safe-mode packet is accepted in Basic mode; the reply is framed in the mode in
  force after the command (so `SAF0` is answered in Basic mode, `SAF5` in safe mode).
  A partial safe packet is dropped after `packet_timeout_s` of clock time.

Faults (`self.faults`): `stall_moves`: a run starts (status `I`/`W`) but the plunger does
not move, and after `stall_after_s` the motor stalls (`A?S`). `error_replies`: each of
the next N requests is answered with `?COM` (as if corrupted in transit) and not executed.
A line pressure whose magnitude reaches `stall_pressure_pa` also stalls the motor.
`alarm_at_s` (with `alarm`, `alarm_repeats`): at that clock time the pump stops any run and
raises that alarm, answering the next `alarm_repeats` requests with it (`raise_alarm`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocols import newera as ne
from protocols.newera import Alarm, PumpStatus, ReplyError

from .clock import Scheduler
from .holding_line import HoldingLine
from .ne1000_settings import PumpSettings
from .pty_port import Firmware


@dataclass
class _Run:
    """The plunger's present motion: from t0 at rate q (µL/s, + withdraws) until t_stop."""

    t0: float
    q_ul_s: float
    t_stop: float
    stop_alarm: Alarm | None  # why it stops at t_stop: None = volume done


class NE1000Firmware(Firmware):
    """One NE-1000 on one port (address 0..99)."""

    max_line = 64

    def __init__(
        self,
        clock: Scheduler,
        *,
        address: int = 0,
        version: str = "NE1000V3.928",
        diameter_mm: float = 14.43,
        line: HoldingLine | None = None,
        pa_per_ul: float = 100.0,
        leak_tau_s: float = 120.0,
        stall_pressure_pa: float = 80_000.0,
        max_plunger_mm_min: float = 45.9,
        min_plunger_mm_min: float = 7.0e-4,
        stall_after_s: float = 0.5,
        power_up_alarm: bool = True,
        packet_timeout_s: float = 0.5,
        baud: int = 19200,
    ) -> None:
        super().__init__(clock)
        if not 0 <= address <= ne.MAX_ADDRESS:
            raise ValueError(f"NE1000Firmware: address must be 0..{ne.MAX_ADDRESS}, got {address}")
        ne.parse_version(version)  # validates
        if not 0.1 <= diameter_mm <= 80.0:
            raise ValueError(f"NE1000Firmware: diameter_mm must be 0.1..80, got {diameter_mm}")
        self.address = address
        self.baud = int(baud)  # the pump's own setting; the wire checks it only if told to
        self.version = version
        # The holding line the plunger drives: given, or built from pa_per_ul / leak_tau_s
        # (so that a scenario file's plain options can set it).
        self.line = line if line is not None else HoldingLine(clock, pa_per_ul=pa_per_ul, leak_tau_s=leak_tau_s)
        self.stall_pressure_pa = float(stall_pressure_pa)
        self.max_plunger_mm_min = float(max_plunger_mm_min)
        self.min_plunger_mm_min = float(min_plunger_mm_min)
        self.stall_after_s = float(stall_after_s)
        self.packet_timeout_s = float(packet_timeout_s)
        self.diameter_mm = float(diameter_mm)
        self.rate_value = 0.21 if diameter_mm > 1 else 0.001
        self.rate_units = "MM"
        self.volume_value = 0.0
        self.volume_units = self._default_volume_units()
        self.direction = "INF"
        self.safe_timeout_s = 0
        self.phase: PumpStatus = PumpStatus.STOPPED
        self.alarm: Alarm | None = Alarm.RESET if power_up_alarm else None
        self.infused_ul = 0.0
        self.withdrawn_ul = 0.0
        self._remaining_ul: float | None = None  # of the present run; None = continuous
        self._run: _Run | None = None
        self._last_packet_s = clock.now()
        self._buffer = bytearray()
        self._packet: bytearray | None = None
        self._packet_t = 0.0
        self._alarm_repeats = 0
        self.settings = PumpSettings()  # the rest of the command table (AL, TRG, IN, OUT, ...)

    # -- what the simulated bench reads ------------------------------------------------

    def pressure_pa(self) -> float:
        """The holding line's gauge pressure now (negative = suction)."""
        with self.lock:
            return self.line.pressure_pa()

    def suction_pa(self) -> float:
        """The holding line's suction now (positive = aspiration), what the simulated bench reads."""
        with self.lock:
            return self.line.suction_pa()

    def dispensed_ul(self) -> tuple[float, float]:
        """(infused, withdrawn) µL now."""
        with self.lock:
            self._update()
            return self._counters_now()

    def raise_alarm(self, kind: str, repeats: int = 1) -> None:
        """An alarm now (a fault plan's `alarm_at_s`): the plunger stops where it is, and the
        next `repeats` requests are answered with `A?<kind>` instead of being executed."""
        with self.lock:
            self._update()
            if self._run is not None:
                self._accumulate(self.clock.now())
                self._run = None
                self._remaining_ul = None
                self.line.set_flow(0.0)
            self.phase = PumpStatus.STOPPED
            self.alarm = Alarm(kind)
            self._alarm_repeats = max(0, int(repeats) - 1)

    def status(self) -> PumpStatus:
        with self.lock:
            self._update()
            return self.phase

    # -- geometry ----------------------------------------------------------------------

    @property
    def area_mm2(self) -> float:
        return math.pi * (self.diameter_mm / 2.0) ** 2

    def _default_volume_units(self) -> str:
        return "UL" if self.diameter_mm <= 14.0 else "ML"

    def rate_limits_ul_min(self) -> tuple[float, float]:
        """(min, max) rate for the present syringe (1 mm³ = 1 µL)."""
        return self.min_plunger_mm_min * self.area_mm2, self.max_plunger_mm_min * self.area_mm2

    def _rate_ul_s(self) -> float:
        return self.rate_value * ne.RATE_UNITS_UL_MIN[self.rate_units] / 60.0

    # -- the plunger on the clock --------------------------------------------------------

    def _counters_now(self) -> tuple[float, float]:
        infused, withdrawn = self.infused_ul, self.withdrawn_ul
        run = self._run
        if run is not None:
            moved = run.q_ul_s * (min(self.clock.now(), self._effective_stop(run)[0]) - run.t0)
            if moved >= 0:
                withdrawn += moved
            else:
                infused -= moved
        return infused, withdrawn

    def _accumulate(self, t: float) -> None:
        """Book the volume moved up to `t` and restart the run's bookkeeping there."""
        run = self._run
        if run is None:
            return
        t = min(t, run.t_stop)
        moved = run.q_ul_s * (t - run.t0)
        if moved >= 0:
            self.withdrawn_ul += moved
        else:
            self.infused_ul -= moved
        if self._remaining_ul is not None and self.phase != PumpStatus.PURGING:
            self._remaining_ul = max(0.0, self._remaining_ul - abs(moved))
        run.t0 = t

    def _update(self) -> None:
        """Apply a stop that has fallen due (volume done, stall, safe-mode timeout)."""
        now = self.clock.now()
        run = self._run
        if run is None:
            return
        t_stop, alarm = self._effective_stop(run)
        if now < t_stop:
            return
        run.t_stop = t_stop
        self._accumulate(t_stop)
        self._run = None
        self.phase = PumpStatus.STOPPED
        self._remaining_ul = None
        if alarm is not None:
            self.alarm = alarm

    def _effective_stop(self, run: _Run) -> tuple[float, Alarm | None]:
        """When and why the run stops: its own end, or the safe-mode deadline if sooner."""
        if self.safe_timeout_s:
            deadline = self._last_packet_s + self.safe_timeout_s
            if deadline < run.t_stop:
                return deadline, Alarm.SAFE_TIMEOUT
        return run.t_stop, run.stop_alarm

    def _refresh_line(self) -> None:
        """Tell the line when the present flow ends (a new safe-mode packet moves the deadline)."""
        if self._run is not None:
            t_stop, _ = self._effective_stop(self._run)
            self.line.set_flow(self._run.q_ul_s, until_s=None if math.isinf(t_stop) else t_stop)

    def _plan(self, stalled: bool = False) -> None:
        """(Re)start the plunger from now in the present phase, direction and rate."""
        now = self.clock.now()
        self._accumulate(now)
        if self.phase not in (PumpStatus.INFUSING, PumpStatus.WITHDRAWING, PumpStatus.PURGING):
            self._run = None
            self.line.set_flow(0.0)
            return
        withdraw = self.direction == "WDR"
        if self.phase == PumpStatus.PURGING:
            q = self.rate_limits_ul_min()[1] / 60.0
        else:
            q = self._rate_ul_s()
        q = q if withdraw else -q
        if stalled:
            self._run = _Run(now, 0.0, now + self.stall_after_s, Alarm.STALLED)
            self.line.set_flow(0.0)
            return
        t_stop, alarm = math.inf, None
        if self._remaining_ul is not None and self.phase != PumpStatus.PURGING and q != 0:
            t_stop = now + self._remaining_ul / abs(q)
        self.line.set_flow(q, until_s=None if math.isinf(t_stop) else t_stop)
        t_stall = self.line.time_to_reach(self.stall_pressure_pa)
        if t_stall is not None and t_stall < t_stop:
            t_stop, alarm = t_stall, Alarm.STALLED
            self.line.set_flow(q, until_s=t_stop)
        self._run = _Run(now, q, t_stop, alarm)
        if self.safe_timeout_s:
            self._refresh_line()
        self._update()

    # -- wire ------------------------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        for byte in data:
            if self._packet is not None:
                if self.clock.now() - self._packet_t > self.packet_timeout_s:
                    self._packet = None  # stale partial packet
                else:
                    self._packet.append(byte)
                    if len(self._packet) >= 2 and len(self._packet) >= self._packet[1] + 1:
                        packet, self._packet = bytes(self._packet), None
                        self._safe_packet(packet)
                    continue
            if byte == ne.STX and not self._buffer:
                self._packet = bytearray([byte])
                self._packet_t = self.clock.now()
            elif byte == 0x0D:
                line = bytes(self._buffer)
                self._buffer.clear()
                if not self.safe_timeout_s:
                    self._basic_line(line)
            elif len(self._buffer) < self.max_line:
                self._buffer.append(byte)

    def _basic_line(self, line: bytes) -> None:
        reply = self._request(line)
        if reply is not None:
            self._send_framed(reply)

    def _safe_packet(self, packet: bytes) -> None:
        try:
            payload = ne.parse_safe(packet)
        except ne.NewEraCodecError:
            with_status = ne.encode_reply_text(self.address, self._status_letter(), error=ReplyError.COMMUNICATION)
            self._send_framed(with_status)
            return
        self._update()  # a safe-mode timeout that fell due before this packet stands
        self._last_packet_s = self.clock.now()
        reply = self._request(payload)
        if self.safe_timeout_s:
            self._refresh_line()
        if reply is not None:
            self._send_framed(reply)

    def _send_framed(self, text: str) -> None:
        inner = text.encode("ascii")
        self.send(ne.encode_safe(inner) if self.safe_timeout_s else bytes([ne.STX]) + inner + bytes([ne.ETX]))

    def _status_letter(self) -> PumpStatus:
        self._update()
        return self.phase

    def _request(self, raw: bytes) -> str | None:
        """Handle one request; the inside of the reply (`00S14.43`), or None for no reply."""
        self._update()
        try:
            req = ne.parse_request(raw)
        except ne.NewEraCodecError:
            if not ne.clean_request(raw):
                return None
            return ne.encode_reply_text(self.address, self.phase, error=ReplyError.NOT_RECOGNIZED)
        if req.address not in (None, self.address, ne.BROADCAST):
            return None
        if self.alarm is not None:
            alarm = self.alarm
            if self._alarm_repeats > 0:
                self._alarm_repeats -= 1  # a latched fault: it comes back
            else:
                self.alarm = None
            return None if req.address == ne.BROADCAST else ne.encode_reply_text(self.address, alarm=alarm)
        if self.faults.take_error():
            return ne.encode_reply_text(self.address, self.phase, error=ReplyError.COMMUNICATION)
        result = self._execute(req)
        if req.address == ne.BROADCAST:
            return None
        self._update()
        if self.alarm is not None and result == "":
            # a stall that fell due while handling: report it now
            alarm, self.alarm = self.alarm, None
            return ne.encode_reply_text(self.address, alarm=alarm)
        if isinstance(result, ReplyError):
            return ne.encode_reply_text(self.address, self.phase, error=result)
        return ne.encode_reply_text(self.address, self.phase, result)

    # -- commands ----------------------------------------------------------------------------

    def _execute(self, req: ne.Request) -> str | ReplyError:
        cmd, data = req.command, req.data
        pumping = self.phase in (PumpStatus.INFUSING, PumpStatus.WITHDRAWING, PumpStatus.PURGING)
        if cmd == "":
            return ""
        if cmd == "VER":
            return self.version if not data else ReplyError.NOT_RECOGNIZED
        if cmd == "DIA":
            if not data:
                return ne.format_reply_number(self.diameter_mm)
            if pumping:
                return ReplyError.NOT_APPLICABLE
            value = self._number(data)
            if isinstance(value, ReplyError):
                return value
            if not 0.1 <= value <= 80.0:
                return ReplyError.OUT_OF_RANGE
            self.diameter_mm = value
            self.volume_units = self._default_volume_units()
            return ""
        if cmd == "RAT":
            return self._rate(data, pumping)
        if cmd == "VOL":
            if not data:
                return ne.format_reply_number(self.volume_value) + self.volume_units
            if data in ne.VOLUME_UNITS_UL:
                self.volume_units = data
                return ""
            if pumping:
                return ReplyError.NOT_APPLICABLE
            value = self._number(data)
            if isinstance(value, ReplyError):
                return value
            self.volume_value = value
            return ""
        if cmd == "DIR":
            if not data:
                return self.direction
            if data not in ne.DIRECTIONS:
                return ReplyError.OUT_OF_RANGE
            new = data if data != "REV" else ("WDR" if self.direction == "INF" else "INF")
            if new != self.direction:
                self._accumulate(self.clock.now())
                self.direction = new
                if self.phase in (PumpStatus.INFUSING, PumpStatus.WITHDRAWING):
                    self.phase = PumpStatus.WITHDRAWING if new == "WDR" else PumpStatus.INFUSING
                if pumping:
                    self._plan()
            return ""
        if cmd == "RUN":
            # `RUN <phase data>` starts at that phase [INFERRED: phases are not executed, phase 1 runs]
            if data and not (data.isascii() and data.isdigit() and 1 <= int(data) <= 41):
                return ReplyError.OUT_OF_RANGE
            if pumping:
                return ""
            lo, hi = self.rate_limits_ul_min()
            if not lo <= self._rate_ul_s() * 60.0 <= hi:
                return ReplyError.OUT_OF_RANGE
            if self.phase != PumpStatus.PAUSED:
                vol_ul = self.volume_value * ne.VOLUME_UNITS_UL[self.volume_units]
                self._remaining_ul = vol_ul if vol_ul > 0 else None
            self.phase = PumpStatus.WITHDRAWING if self.direction == "WDR" else PumpStatus.INFUSING
            self._plan(stalled=self.faults.stall_moves)
            return ""
        if cmd == "PUR":
            if data:
                return ReplyError.NOT_RECOGNIZED
            if pumping and self.phase != PumpStatus.PURGING:
                return ReplyError.NOT_APPLICABLE
            self.phase = PumpStatus.PURGING
            self._remaining_ul = None
            self._plan(stalled=self.faults.stall_moves)
            return ""
        if cmd == "STP":
            if data:
                return ReplyError.NOT_RECOGNIZED
            self._accumulate(self.clock.now())
            if pumping and self.phase != PumpStatus.PURGING:
                self.phase = PumpStatus.PAUSED
            else:
                self.phase = PumpStatus.STOPPED
                self._remaining_ul = None
            self._plan()
            return ""
        if cmd == "DIS":
            if data:
                return ReplyError.NOT_RECOGNIZED
            infused, withdrawn = self._counters_now()
            scale = ne.VOLUME_UNITS_UL[self.volume_units]
            try:
                return (f"I{ne.format_reply_number(infused / scale)}"
                        f"W{ne.format_reply_number(withdrawn / scale)}{self.volume_units}")
            except ne.NewEraCodecError:
                return ReplyError.OUT_OF_RANGE
        if cmd == "CLD":
            if data not in ("INF", "WDR"):
                return ReplyError.OUT_OF_RANGE
            self._accumulate(self.clock.now())
            if data == "INF":
                self.infused_ul = 0.0
            else:
                self.withdrawn_ul = 0.0
            return ""
        if cmd == "SAF":
            if not data:
                return str(self.safe_timeout_s)
            if not data.isdigit() or int(data) > 255:
                return ReplyError.OUT_OF_RANGE
            self.safe_timeout_s = int(data)
            self._last_packet_s = self.clock.now()
            return ""
        if cmd == "ADR":
            if not data:
                return str(self.address)
            if not data.isdigit() or int(data) > ne.MAX_ADDRESS:
                return ReplyError.OUT_OF_RANGE
            self.address = int(data)
            return ""
        handled = self.settings.handle(cmd, data)
        return ReplyError.NOT_RECOGNIZED if handled is None else handled

    def _number(self, text: str) -> float | ReplyError:
        if not text or not all(c.isdigit() or c == "." for c in text) or text.count(".") > 1 or text == ".":
            return ReplyError.NOT_RECOGNIZED
        try:
            return ne.parse_number(text)
        except ne.NewEraCodecError:
            return ReplyError.OUT_OF_RANGE

    def _rate(self, data: str, pumping: bool) -> str | ReplyError:
        if not data:
            return ne.format_reply_number(self.rate_value) + self.rate_units
        units = self.rate_units
        number = data
        if data[-2:] in ne.RATE_UNITS_UL_MIN:
            units, number = data[-2:], data[:-2]
        if units != self.rate_units and pumping:
            return ReplyError.NOT_APPLICABLE
        if not number:
            if pumping:
                return ReplyError.NOT_APPLICABLE
            self.rate_units = units
            return ""
        value = self._number(number)
        if isinstance(value, ReplyError):
            return value
        lo, hi = self.rate_limits_ul_min()
        rate_ul_min = value * ne.RATE_UNITS_UL_MIN[units]
        if not lo <= rate_ul_min <= hi:
            return ReplyError.OUT_OF_RANGE
        self._accumulate(self.clock.now())
        self.rate_value, self.rate_units = value, units
        if pumping:
            self._plan()
        return ""

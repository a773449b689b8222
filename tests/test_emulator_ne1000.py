"""The NE-1000 emulator and the holding line: over real ptys with pyserial on a simulated clock,
driven by the independent client nesp-lib in wall time, and fuzzed."""

from __future__ import annotations

import math
import random

import nesp_lib
import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_emulator.clock import RealTimeScheduler, SimClock
from firmware_emulator.holding_line import HoldingLine
from firmware_emulator.ne1000 import NE1000Firmware
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from protocols import newera as ne


class Client:
    """Plain pyserial on the pump's pty, settled by byte count on the simulated clock."""

    def __init__(self, server: DeviceServer, clock: SimClock) -> None:
        self.port = serial.Serial(server.path, 19200, timeout=1.0)
        self.server = server
        self.written = 0
        clock.add_settle_hook(lambda: server.wait_received(self.written))

    def raw(self, data: bytes) -> None:
        self.written += self.port.write(data)

    def ask(self, request: bytes) -> bytes:
        self.raw(request)
        return self.port.read_until(b"\x03")

    def reply(self, request: bytes) -> ne.Reply:
        return ne.parse_reply(self.ask(request))

    def silent(self) -> bool:
        self.port.timeout = 0.05
        try:
            return self.port.read(10) == b""
        finally:
            self.port.timeout = 1.0


@pytest.fixture
def pump(tmp_path):
    made: list[tuple[DeviceServer, Client]] = []

    def make(line: HoldingLine | None = None, faults: FaultPlan | None = None, clock: SimClock | None = None,
             ack_reset: bool = True, **options):
        clock = clock or SimClock()
        fw = NE1000Firmware(clock, line=line, **options)
        if faults is not None:
            fw.faults = faults
        server = DeviceServer(f"ne1000-{len(made)}", fw, link_dir=tmp_path)
        client = Client(server, clock)
        made.append((server, client))
        if ack_reset:
            assert client.reply(b"\r").alarm == ne.Alarm.RESET
        return clock, fw, client

    yield make
    for server, client in made:
        client.port.close()
        server.close()


def test_literal_exchanges_of_section_3_4(pump) -> None:
    clock, fw, c = pump(ack_reset=False)
    assert c.ask(b"VER\r") == b"\x0200A?R\x03"  # item 9: the first command after power-up
    assert c.ask(b"VER\r") == b"\x0200SNE1000V3.928\x03"  # item 1
    assert c.ask(b"DIA\r") == b"\x0200S14.43\x03"  # item 2
    assert c.ask(b"RAT\r") == b"\x0200S0.210MM\x03"  # item 3
    assert c.ask(b"RAT 99999 UM\r") == b"\x0200S?OOR\x03"  # item 8
    assert c.ask(b"RAT1.5UM\r") == b"\x0200S\x03"  # item 4
    assert c.ask(b"DIR WDR\r") == b"\x0200S\x03"  # item 5
    assert c.ask(b"DIR\r") == b"\x0200SWDR\x03"
    assert c.ask(b"RUN\r") == b"\x0200W\x03"  # item 6
    assert c.ask(b"\r") == b"\x0200W\x03"
    assert c.ask(b"0 DIA 14.43\r") == b"\x0200W?NA\x03"  # not while pumping


def test_volume_follows_the_rate_on_the_clock(pump) -> None:
    clock = SimClock()
    line = HoldingLine(clock, pa_per_ul=100.0, leak_tau_s=math.inf)
    clock, fw, c = pump(line=line, clock=clock)
    for request in (b"DIA 4.699\r", b"RAT 60 UM\r", b"VOL 5\r", b"DIR WDR\r"):
        assert c.reply(request).error is None
    assert c.ask(b"VOL\r") == b"\x0200S5.000UL\x03"  # DIA <= 14 mm: µL
    assert c.reply(b"RUN\r").status == ne.PumpStatus.WITHDRAWING
    clock.sleep(2.0)
    assert c.ask(b"DIS\r") == b"\x0200WI0.000W2.000UL\x03"
    assert line.suction_pa() == pytest.approx(200.0)
    assert fw.pressure_pa() == pytest.approx(-200.0)
    clock.sleep(10.0)
    assert c.ask(b"DIS\r") == b"\x0200SI0.000W5.000UL\x03"  # run done: stopped
    assert line.suction_pa() == pytest.approx(500.0)
    assert c.reply(b"CLD WDR\r").error is None
    assert c.ask(b"DIS\r") == b"\x0200SI0.000W0.000UL\x03"
    assert line.suction_pa() == pytest.approx(500.0)  # clearing a counter moves no liquid


def test_stop_pauses_run_resumes_second_stop_stops(pump) -> None:
    clock, fw, c = pump(diameter_mm=4.699)
    for request in (b"RAT 60 UM\r", b"VOL 4\r", b"DIR INF\r", b"RUN\r"):
        c.reply(request)
    clock.sleep(1.0)
    assert c.reply(b"STP\r").status == ne.PumpStatus.PAUSED
    clock.sleep(5.0)
    assert ne.parse_dispensed(c.reply(b"DIS\r").data).infused_ul() == pytest.approx(1.0)
    assert c.reply(b"RUN\r").status == ne.PumpStatus.INFUSING
    clock.sleep(10.0)
    assert ne.parse_dispensed(c.reply(b"DIS\r").data).infused_ul() == pytest.approx(4.0)
    c.reply(b"RUN\r")
    clock.sleep(1.0)
    assert c.reply(b"STP\r").status == ne.PumpStatus.PAUSED
    assert c.reply(b"STP\r").status == ne.PumpStatus.STOPPED
    assert c.reply(b"RUN\r").status == ne.PumpStatus.INFUSING  # a fresh run: the whole volume again
    clock.sleep(10.0)
    assert ne.parse_dispensed(c.reply(b"DIS\r").data).infused_ul() == pytest.approx(9.0)


@pytest.mark.parametrize("request_bytes,error", [
    (b"DIA 100\r", ne.ReplyError.OUT_OF_RANGE),
    (b"DIA abc\r", ne.ReplyError.NOT_RECOGNIZED),
    (b"RAT 9000 MM\r", ne.ReplyError.OUT_OF_RANGE),
    (b"DIR SIDEWAYS\r", ne.ReplyError.OUT_OF_RANGE),
    (b"CLD\r", ne.ReplyError.OUT_OF_RANGE),
    (b"XYZ\r", ne.ReplyError.NOT_RECOGNIZED),
    (b"12345\r", ne.ReplyError.NOT_RECOGNIZED),
    (b"SAF 300\r", ne.ReplyError.OUT_OF_RANGE),
])
def test_errors_where_they_apply(pump, request_bytes: bytes, error: ne.ReplyError) -> None:
    clock, fw, c = pump()
    assert c.reply(request_bytes) == ne.Reply(0, ne.PumpStatus.STOPPED, error=error)


def test_units_cannot_change_while_pumping_but_the_rate_can(pump) -> None:
    clock, fw, c = pump(diameter_mm=4.699)
    for request in (b"RAT 60 UM\r", b"VOL 0\r", b"DIR WDR\r", b"RUN\r"):
        c.reply(request)
    clock.sleep(1.0)
    assert c.reply(b"RAT 1 MM\r").error == ne.ReplyError.NOT_APPLICABLE
    assert c.reply(b"RAT 120\r").error is None
    clock.sleep(1.0)
    assert ne.parse_dispensed(c.reply(b"DIS\r").data).withdrawn_ul() == pytest.approx(3.0)
    assert c.reply(b"RAT\r").data == "120.0UM"


def test_stall_fault_raises_the_stall_alarm_once(pump) -> None:
    clock, fw, c = pump(faults=FaultPlan(stall_moves=True), diameter_mm=4.699)
    c.reply(b"DIR WDR\r")
    assert c.reply(b"RUN\r").status == ne.PumpStatus.WITHDRAWING
    clock.sleep(1.0)
    assert c.ask(b"\r") == b"\x0200A?S\x03"  # acknowledged by this request
    assert c.ask(b"DIS\r") == b"\x0200SI0.000W0.000UL\x03"


def test_line_pressure_over_the_limit_stalls_the_motor(pump) -> None:
    clock = SimClock()
    line = HoldingLine(clock, pa_per_ul=100.0, leak_tau_s=math.inf)
    clock, fw, c = pump(line=line, clock=clock, diameter_mm=4.699, stall_pressure_pa=1000.0)
    for request in (b"RAT 60 UM\r", b"VOL 0\r", b"DIR WDR\r", b"RUN\r"):
        c.reply(request)
    clock.sleep(20.0)
    assert c.reply(b"\r").alarm == ne.Alarm.STALLED
    assert ne.parse_dispensed(c.reply(b"DIS\r").data).withdrawn_ul() == pytest.approx(10.0)
    assert line.suction_pa() == pytest.approx(1000.0)


def test_error_replies_fault_answers_com(pump) -> None:
    clock, fw, c = pump(faults=FaultPlan(error_replies=2))
    assert c.ask(b"DIA 10\r") == b"\x0200S?COM\x03"
    assert c.ask(b"DIA 10\r") == b"\x0200S?COM\x03"
    assert c.ask(b"DIA 10\r") == b"\x0200S\x03"
    assert c.ask(b"DIA\r") == b"\x0200S10.00\x03"


def test_addresses_and_broadcast(pump) -> None:
    clock, fw, c = pump(address=3)
    assert c.ask(b"3VER\r") == b"\x0203SNE1000V3.928\x03"
    c.raw(b"4VER\r")
    assert c.silent()
    c.raw(b"*DIR WDR\r")
    assert c.silent()
    assert c.ask(b"DIR\r") == b"\x0203SWDR\x03"


def _safe_reply(c: Client) -> bytes:
    head = c.port.read(2)
    assert head[:1] == bytes([ne.STX]) and len(head) == 2, head
    return ne.parse_safe(head + c.port.read(head[1] - 1))


def test_safe_mode_round_trip_and_timeout_alarm(pump) -> None:
    clock, fw, c = pump(diameter_mm=4.699)
    assert c.ask(b"RAT 60 UM\r") == b"\x0200S\x03"
    c.raw(b"SAF 2\r")
    assert _safe_reply(c) == b"00S"  # answered in safe mode
    c.raw(ne.encode_safe(b"DIA"))
    assert _safe_reply(c) == b"00S4.699"
    c.raw(b"VER\r")  # Basic requests are ignored in safe mode
    assert c.silent()
    c.raw(ne.encode_safe(b"RUN"))
    assert _safe_reply(c) == b"00I"
    clock.sleep(3.0)  # no packet for longer than the timeout: the pump stops, alarm T
    c.raw(ne.encode_safe(b"DIS"))
    assert _safe_reply(c) == b"00A?T"
    c.raw(ne.encode_safe(b"DIS"))
    assert _safe_reply(c) == b"00SI2.000W0.000UL"
    bad = bytearray(ne.encode_safe(b"VER"))
    bad[3] ^= 0x01
    c.raw(bytes(bad))
    assert _safe_reply(c) == b"00S?COM"
    assert c.ask(ne.SAF0_PACKET) == b"\x0200S\x03"  # back to Basic mode, answered in Basic
    assert c.ask(b"VER\r") == b"\x0200SNE1000V3.928\x03"


# -- the holding line model -------------------------------------------------------------


def test_holding_line_closed_form_matches_integration() -> None:
    clock = SimClock()
    line = HoldingLine(clock, pa_per_ul=80.0, leak_tau_s=30.0)
    line.set_flow(0.5, until_s=20.0)
    s, dt = 0.0, 0.001
    for i in range(40_000):
        t = i * dt
        q = 0.5 if t < 20.0 else 0.0
        s += (80.0 * q - s / 30.0) * dt
    assert line.suction_pa(40.0) == pytest.approx(s, rel=1e-3)
    t_hit = line.time_to_reach(500.0)
    assert t_hit is not None and line.suction_pa(t_hit) == pytest.approx(500.0)
    assert line.time_to_reach(5000.0) is None  # above the flow's steady state
    infusing = HoldingLine(clock, pa_per_ul=80.0, leak_tau_s=math.inf)
    infusing.set_flow(-1.0)  # into the closed line: over-pressure
    assert infusing.time_to_reach(100.0) == pytest.approx(1.25)
    assert infusing.pressure_pa(1.25) == pytest.approx(100.0)


def test_the_pump_builds_its_line_from_plain_options() -> None:
    clock = SimClock()
    fw = NE1000Firmware(clock, pa_per_ul=50.0, leak_tau_s=math.inf, diameter_mm=4.699, power_up_alarm=False)
    out: list[bytes] = []
    fw.attach(out.append)
    for request in (b"RAT 60 UM\r", b"VOL 2\r", b"DIR WDR\r", b"RUN\r"):
        fw.receive(request)
    clock.sleep(5.0)
    assert fw.suction_pa() == pytest.approx(100.0) and fw.pressure_pa() == pytest.approx(-100.0)


def test_holding_line_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="pa_per_ul"):
        HoldingLine(SimClock(), pa_per_ul=0)
    with pytest.raises(ValueError, match="leak_tau_s"):
        HoldingLine(SimClock(), leak_tau_s=-1)


# -- fuzzing -----------------------------------------------------------------------------------


def _frames_well_formed(stream: bytes) -> bool:
    while stream:
        if stream[0] != ne.STX:
            return False
        end = stream.find(bytes([ne.ETX]))
        if end < 0:
            return False
        try:
            ne.parse_reply(stream[: end + 1])
        except ne.NewEraCodecError:
            return False
        stream = stream[end + 1:]
    return True


requests = st.builds(lambda a, c, d: a + c + d + b"\r",
                     st.sampled_from([b"", b"0", b"00", b"7", b"*", b"123"]),
                     st.sampled_from([b"VER", b"DIA", b"RAT", b"VOL", b"DIR", b"RUN", b"STP", b"PUR", b"DIS",
                                      b"CLD", b"ADR", b"FOO", b"", b"ru n"]),
                     st.sampled_from([b"", b"14.43", b" 1.5 UM", b"WDR", b"INF", b"UL", b"99999", b"1..2", b"0",
                                      b"MM", b"\x00\x01"]))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(requests, st.binary(max_size=10).filter(lambda b: b"\x02" not in b)), max_size=12),
       st.lists(st.floats(0, 5), max_size=12))
def test_fuzzed_requests_give_well_formed_replies_or_silence(chunks: list[bytes], sleeps: list[float]) -> None:
    clock = SimClock()
    fw = NE1000Firmware(clock, line=HoldingLine(clock), diameter_mm=4.699)
    out: list[bytes] = []
    fw.attach(out.append)
    for i, chunk in enumerate(chunks):
        fw.receive(chunk)
        if i < len(sleeps):
            clock.sleep(sleeps[i])
    fw.receive(b"\r")
    assert _frames_well_formed(b"".join(out)), out
    fw.safe_timeout_s = 0
    fw.receive(b"%dVER\r" % fw.address)
    out.clear()
    fw.receive(b"%dVER\r" % fw.address)
    assert ne.parse_reply(b"".join(out)).data == "NE1000V3.928"


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=60))
def test_any_bytes_including_stx_never_break_the_pump(data: bytes) -> None:
    clock = SimClock()
    fw = NE1000Firmware(clock, power_up_alarm=False)
    out: list[bytes] = []
    fw.attach(out.append)
    fw.receive(data)
    clock.sleep(1.0)  # a partial safe packet goes stale
    fw.safe_timeout_s = 0  # whatever the fuzz set, return to Basic mode for the check
    fw.address = 0
    fw.receive(b"\r")
    out.clear()
    fw.receive(b"VER\r")
    assert b"".join(out) == b"\x0200SNE1000V3.928\x03"


def test_fuzz_over_a_real_pty_then_it_still_answers(pump) -> None:
    clock, fw, c = pump()
    rng = random.Random(11)
    for _ in range(40):
        c.raw(bytes(rng.choice(b"0123456789RATDIVOLUNSPW .?\r\x00\x7f\xff") for _ in range(rng.randrange(1, 16))))
        clock.sleep(0.01)
    c.raw(b"\r")
    clock.sleep(1.0)
    c.port.timeout = 0.2
    junk = c.port.read(100000)
    c.port.timeout = 1.0
    assert _frames_well_formed(junk)
    c.raw(b"SAF0\r")  # in case the fuzz chose safe mode, leave it the documented way
    c.ask(ne.SAF0_PACKET)
    c.port.timeout = 0.1
    c.port.read(1000)
    c.port.timeout = 1.0
    assert c.server.errors == []
    address = fw.address
    assert c.reply(b"%dVER\r" % address).data == "NE1000V3.928"


# -- the independent client ---------------------------------------------------------------------


def test_nesp_lib_drives_the_emulated_pump(tmp_path) -> None:
    """nesp-lib (florian-lapp/nesp-lib-py) waits in wall time: serve it on the real-time scheduler."""
    scheduler = RealTimeScheduler()
    line = HoldingLine(scheduler, pa_per_ul=100.0, leak_tau_s=math.inf)
    fw = NE1000Firmware(scheduler, line=line, diameter_mm=4.699)
    server = DeviceServer("ne1000-nesp", fw, link_dir=tmp_path)
    try:
        with nesp_lib.Port(server.path, 19200) as port:
            pump = nesp_lib.Pump(port)  # SAF0 as a safe packet, acknowledging A?R, then VER
            assert pump.model_number == 1000 and pump.firmware_version == (3, 928)
            assert pump.syringe_diameter_mm == pytest.approx(4.699)
            pump.syringe_diameter_mm = 4.61
            assert pump.syringe_diameter_mm == pytest.approx(4.61)
            pump.pumping_direction = nesp_lib.PumpingDirection.WITHDRAW
            assert pump.pumping_direction == nesp_lib.PumpingDirection.WITHDRAW
            pump.pumping_volume_ml = 0.004
            assert pump.pumping_volume_ml == pytest.approx(0.004)
            pump.pumping_rate_ml_per_min = 0.6
            assert pump.pumping_rate_ml_per_min == pytest.approx(0.6)
            pump.volume_withdrawn_clear()
            pump.run(wait_while_running=True)  # 4 µL at 600 µL/min: 0.4 s of wall time
            assert pump.status == nesp_lib.Status.STOPPED
            assert pump.volume_withdrawn_ml == pytest.approx(0.004)
            assert pump.volume_infused_ml == 0.0
            assert line.suction_pa() == pytest.approx(400.0, rel=1e-3)
            with pytest.raises(ValueError):
                pump.syringe_diameter_mm = 80.0  # fine for nesp-lib's own check...
                pump.pumping_rate_ml_per_min = 9000.0  # ...but out of the pump's range: ?OOR
            assert server.errors == []
    finally:
        server.close()
        scheduler.close()

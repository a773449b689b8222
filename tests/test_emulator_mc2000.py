"""The MC-2000 emulator on a simulated clock, over real ptys with plain pyserial, and fuzzed in-process."""

from __future__ import annotations

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_emulator.clock import SimClock
from firmware_emulator.mc2000 import MC2000Firmware
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from protocols import mvp2001 as mvp
from protocols.mvp2001 import Status

IDLE = Status.IN_POSITION | Status.ANALOG_INPUT  # 0x000A, the manual's "0004 000A"
MOVING = Status.MOVE_IN_PROGRESS | Status.ANALOG_INPUT


class Client:
    """Plain pyserial on the pty, settled by byte count on the simulated clock (as test_pty_port does)."""

    def __init__(self, server: DeviceServer, clock: SimClock, echo: bool = True, leading: bool = True) -> None:
        self.port = serial.Serial(server.path, 38400, timeout=1.0)
        self.server, self.clock, self.echo, self.leading = server, clock, echo, leading
        self.written = 0
        clock.add_settle_hook(lambda: server.wait_received(self.written))

    def send(self, line: bytes) -> bytes:
        """Write a set command; return its echo (if any)."""
        self.written += self.port.write(line)
        return self.port.read(len(line)) if self.echo else b""

    def query(self, line: bytes) -> mvp.Reply:
        echo = self.send(line)
        if self.echo:
            assert echo == line
        if self.leading:
            assert self.port.read(2) == b"\r\n"
        reply = mvp.parse_reply(self.port.read_until(b"\r\n"))
        assert isinstance(reply, mvp.Reply)
        return reply

    def status(self, node: int = 2) -> Status:
        return Status(self.query(b"%d st\r\n" % node).value & 0xFFFF)

    def pos(self, node: int = 2) -> int:
        return self.query(b"%d pos\r\n" % node).value

    def close(self) -> None:
        self.port.close()


@pytest.fixture
def rig(tmp_path):
    made: list[tuple[DeviceServer, Client]] = []

    def make(**options) -> tuple[SimClock, MC2000Firmware, Client]:
        clock = SimClock()
        faults = options.pop("faults", None)
        firmware = MC2000Firmware(clock, **options)
        if faults is not None:
            firmware.faults = faults
        server = DeviceServer(f"mc2000-{len(made)}", firmware, link_dir=tmp_path)
        client = Client(server, clock, options.get("echo", True), options.get("leading_terminator", True))
        made.append((server, client))
        return clock, firmware, client

    yield make
    for server, client in made:
        client.close()
        server.close()


def test_power_up_disabled_then_relative_move_follows_the_profile(rig) -> None:
    """§2.4 item 1, moveRelative; status bits before, during and after the move."""
    clock, fw, c = rig()
    assert c.status() == IDLE | Status.DRIVE_DISABLED  # 0x010A: FAQ p.39
    for line in (b"2 en\r\n", b"2 lr 992360\r\n", b"2 sp 1000\r\n", b"2 ac 25\r\n"):
        assert c.send(line) == line  # echoed, otherwise silent
    assert c.status() == IDLE
    c.send(b"2 m\r\n")
    assert c.status() == MOVING
    clock.sleep(1.0)
    assert c.status() == MOVING and fw.is_moving(2)
    mid = c.pos()
    assert 30_000 < mid < 40_000  # ~33 333 counts/s at SP 1000
    assert fw.position_um(2) == pytest.approx(mid / 198.472, abs=0.01)
    clock.sleep(40.0)
    assert c.status() == IDLE and not fw.is_moving(2)
    assert c.pos() == 992360
    assert fw.positions_um()[2] == pytest.approx(5000.0)
    assert fw.positions_um()[3] == 0.0


def test_absolute_move_and_m_with_the_drive_disabled_does_nothing(rig) -> None:
    clock, fw, c = rig()
    c.send(b"2 la 20000\r\n")
    c.send(b"2 m\r\n")
    clock.sleep(2.0)
    assert c.pos() == 0 and c.status() & Status.DRIVE_DISABLED
    c.send(b"2 en\r\n")
    c.send(b"2 m\r\n")
    clock.sleep(2.0)
    assert c.pos() == 20000 and c.status() == IDLE
    assert c.query(b"2 la\r\n").value == 20000


def test_velocity_mode_to_the_negative_hard_stop(rig) -> None:
    """§2.4 item 3 (moveNegLimit): V mode runs until the limit switch, which sets bit 15."""
    clock, fw, c = rig(hard_limits_counts=(-50_000, 50_000))
    for line in (b"2 en\r\n", b"2 ac 25\r\n", b"2 v -1000\r\n"):
        c.send(line)
    clock.sleep(0.5)
    assert c.status() == MOVING | Status.VELOCITY_MODE
    clock.sleep(2.0)
    status = c.status()
    assert status & Status.NEGATIVE_LIMIT and not status & Status.MOVE_IN_PROGRESS
    assert c.pos() == -50_000
    c.send(b"2 v -1000\r\n")  # further into the stop: does not start
    clock.sleep(0.5)
    assert c.pos() == -50_000
    c.send(b"2 la -40000\r\n")
    c.send(b"2 m\r\n")  # away from it: fine, and the limit bit clears
    clock.sleep(2.0)
    assert c.pos() == -40_000 and c.status() == IDLE


def test_soft_range_limit_stops_a_move(rig) -> None:
    clock, fw, c = rig()
    c.send(b"3 en\r\n")
    c.send(b"3 ll 30000\r\n")
    assert c.query(b"3 ll\r\n").value == 30000
    assert c.query(b"3 ll -\r\n").value == -4_200_000
    c.send(b"3 la 100000\r\n")
    c.send(b"3 m\r\n")
    clock.sleep(5.0)
    assert c.pos(3) == 30000 and c.status(3) & Status.RANGE_LIMIT


def test_abort_ramps_down_and_home_rezeroes_without_moving(rig) -> None:
    clock, fw, c = rig()
    c.send(b"2 en\r\n")
    c.send(b"2 la 900000\r\n")
    c.send(b"2 m\r\n")
    clock.sleep(1.0)
    c.send(b"2 ab\r\n")
    clock.sleep(0.1)
    assert c.status() == IDLE
    stopped = c.pos()
    assert 30_000 < stopped < 40_000
    physical = fw.position_um(2)
    c.send(b"2 ho\r\n")
    assert c.pos() == 0 and fw.position_um(2) == physical
    c.send(b"2 ho 500\r\n")
    assert c.pos() == 500
    assert c.query(b"1 sr\r\n") == mvp.Reply(1, 500, 4)  # §2.4 item 7
    c.send(b"2 rn\r\n")
    assert c.status() == IDLE | Status.DRIVE_DISABLED and c.pos() == 0


def test_echo_and_leading_terminator_switches(rig) -> None:
    for echo in (True, False):
        for leading in (True, False):
            clock, fw, c = rig(echo=echo, leading_terminator=leading)
            c.written += c.port.write(b"2 pos\r\n")
            expected = (b"2 pos\r\n" if echo else b"") + (b"\r\n" if leading else b"") + b"0002 00000000\r\n"
            assert c.port.read(len(expected)) == expected
            c.port.timeout = 0.05
            assert c.port.read(10) == b""
            # EPICS framing: CR only, upper case
            c.written += c.port.write(b"1 SR\r")
            expected = (b"1 SR\r" if echo else b"") + (b"\r\n" if leading else b"") + b"0001 01F4\r\n"
            c.port.timeout = 1.0
            assert c.port.read(len(expected)) == expected


def test_banner_ok_acknowledgements_comma_lists_and_broadcast(rig) -> None:
    clock, fw, c = rig(banner=True, echo=False)
    # the power-up banner went out before the port was opened (pyserial flushes input on open);
    # a node reset sends it again
    c.send(b"2 rn\r")
    assert c.port.read_until(b"READY\r\n") == b"\r\nMVP2001 READY\r\n"
    c.send(b"2 ok 1\r")
    assert c.port.read(6) == b"\r\nok\r\n"
    c.send(b"2 en\r")
    assert c.port.read(6) == b"\r\nok\r\n"
    c.send(b"2 ok 0\r")
    c.send(b"0 en\r")
    c.send(b"1,3 sr 250\r")
    c.written += c.port.write(b"1,3 sr\r")
    assert c.port.read(30) == b"\r\n0001 00FA\r\n\r\n0003 00FA\r\n"
    assert not any(c.status(n) & Status.DRIVE_DISABLED for n in (1, 2, 3, 4))
    c.send(b"9 en\r")  # absent node, unknown command, garbage: all silent
    c.send(b"2 xyzzy\r")
    c.send(b"\x00\xff!!\r")
    c.port.timeout = 0.05
    assert c.port.read(10) == b""


def test_stalled_move_keeps_the_in_progress_bit(rig) -> None:
    clock, fw, c = rig(faults=FaultPlan(stall_moves=True))
    c.send(b"4 en\r\n")
    c.send(b"4 la 10000\r\n")
    c.send(b"4 m\r\n")
    clock.sleep(30.0)
    assert c.status(4) == MOVING and c.pos(4) == 0
    c.send(b"4 ab\r\n")
    assert c.status(4) == IDLE


def test_error_fault_trips_the_node_until_abort(rig) -> None:
    clock, fw, c = rig(faults=FaultPlan(error_replies=1))
    c.send(b"2 en\r\n")
    c.send(b"2 la 100000\r\n")
    c.send(b"2 m\r\n")
    clock.sleep(1.0)
    status = c.status()
    assert status & Status.FOLLOWING_ERROR and status & Status.DRIVE_DISABLED
    assert not status & (Status.MOVE_IN_PROGRESS | Status.IN_POSITION)
    assert 0 < c.pos() < 5000  # it moved for trip_after_s
    c.send(b"2 en\r\n")  # refused while the fault is latched
    assert c.status() & Status.DRIVE_DISABLED
    c.send(b"2 ab\r\n")
    c.send(b"2 en\r\n")
    assert c.status() == Status.ANALOG_INPUT  # enabled, idle, not in position: status 0x0008
    c.send(b"2 m\r\n")
    clock.sleep(4.0)
    assert c.pos() == 100000 and c.status() == IDLE


def _well_formed(stream: bytes) -> bool:
    """Only framed reply lines (leading CRLF, body, CRLF) that parse."""
    while stream:
        if not stream.startswith(b"\r\n"):
            return False
        end = stream.find(b"\r\n", 2)
        if end < 0:
            return False
        try:
            mvp.parse_reply(stream[2:end])
        except mvp.MVPCodecError:
            return False
        stream = stream[end + 2:]
    return True


commands = st.sampled_from([b"pos", b"st", b"en", b"di", b"m", b"ab", b"ho", b"rn", b"la", b"lr", b"sp",
                            b"ac", b"dc", b"v", b"ll", b"ok", b"sr", b"err", b"sd", b"xx", b"LA"])
lines = st.builds(lambda n, c, a, t: n + b" " + c + a + t,
                  st.sampled_from([b"0", b"1", b"2", b"4", b"1,2", b"9", b"x", b""]), commands,
                  st.sampled_from([b"", b" 0", b" -5", b" 1000", b" 99999999999", b" -", b" 1 2", b" abc"]),
                  st.sampled_from([b"\r", b"\r\n", b"\n"]))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(lines, st.binary(max_size=12)), max_size=12), st.lists(st.floats(0, 2), max_size=12))
def test_fuzzed_input_gives_well_formed_replies_or_silence(chunks: list[bytes], sleeps: list[float]) -> None:
    clock = SimClock()
    fw = MC2000Firmware(clock, echo=False)
    out: list[bytes] = []
    fw.attach(out.append)
    for i, chunk in enumerate(chunks):
        fw.receive(chunk)
        if i < len(sleeps):
            clock.sleep(sleeps[i])
    fw.receive(b"\r")  # end whatever partial line the fuzz left
    assert _well_formed(b"".join(out)), out
    out.clear()
    fw.receive(b"2 pos\r\n")
    reply = b"".join(out)
    assert _well_formed(reply) and mvp.parse_reply(reply).node == 2  # type: ignore[union-attr]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(lines, st.binary(max_size=12)), max_size=10))
def test_fuzzed_input_with_echo_never_raises_and_echoes_every_line(chunks: list[bytes]) -> None:
    clock = SimClock()
    fw = MC2000Firmware(clock, echo=True)
    out: list[bytes] = []
    fw.attach(out.append)
    for chunk in chunks:
        fw.receive(chunk)
    fw.receive(b"\r")
    out.clear()
    fw.receive(b"2 pos\r\n")
    stream = b"".join(out)
    assert stream.startswith(b"2 pos\r\n")
    assert _well_formed(stream[len(b"2 pos\r\n"):])


def test_fuzz_over_a_real_pty_then_it_still_answers(rig) -> None:
    import random

    clock, fw, c = rig(echo=False)
    rng = random.Random(7)
    for _ in range(40):
        c.written += c.port.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 24))))
        clock.sleep(0.01)
    c.written += c.port.write(b"\r")
    clock.sleep(0.01)
    c.port.timeout = 0.1
    junk = c.port.read(100000)
    assert _well_formed(junk)
    c.port.timeout = 1.0
    assert isinstance(c.pos(), int)  # it still answers (wherever the fuzz may have sent it)
    assert c.server.errors == []

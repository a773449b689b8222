"""The driver-side transport over real ptys: clock-timed reads, exactness on the simulated clock, clean errors."""

from __future__ import annotations

import pytest

from firmware_emulator.clock import RealTimeScheduler, SimClock
from firmware_emulator.pty_port import DeviceServer, FaultPlan, LineFirmware
from rig.clock import WallClock
from rig.emulated import connect_emulated_port
from rig.errors import DeviceTimeout, PortLost
from rig.transport import SerialTransport


class Delayed(LineFirmware):
    """`ok <line>` at once, `done <line>` 0.25 s of clock time later; `quiet` gets no reply."""

    def handle_line(self, line: bytes) -> None:
        if line == b"quiet":
            return
        self.send(b"ok " + line + b"\r")
        self.schedule(0.25, lambda: self.send(b"done " + line + b"\r"))


@pytest.fixture
def sim():
    clock = SimClock()
    server = DeviceServer("dev", Delayed(clock))
    transport = connect_emulated_port(server, clock, name="dev", baudrate=9600)
    yield clock, server, transport
    transport.close()
    server.close()


def test_a_reply_due_later_arrives_when_simulated_time_reaches_it(sim) -> None:
    clock, _, t = sim
    t.write(b"move\r")
    assert t.read_until(b"\r") == b"ok move\r"
    assert clock.now() == 0.0  # an immediate reply takes no simulated time
    assert t.read_until(b"\r", timeout_s=1.0) == b"done move\r"
    assert clock.now() == 0.25


def test_timeout_is_clock_time_and_names_the_port(sim) -> None:
    clock, _, t = sim
    t.write(b"quiet\r")
    with pytest.raises(DeviceTimeout) as info:
        t.read_until(b"\r", timeout_s=0.5)
    assert "dev" in str(info.value) and "quiet" in str(info.value)
    assert clock.now() == 0.5


def test_the_same_exchange_gives_the_same_times(sim) -> None:
    clock, _, t = sim
    times = []
    for i in range(30):
        t.write(b"c%d\r" % i)
        t.read_until(b"\r")
        t.read_until(b"\r")
        times.append(clock.now())
    steps = {round(b - a, 9) for a, b in zip(times, times[1:])}
    assert len(steps) == 1, steps


def test_garbage_is_discarded_before_a_request(sim) -> None:
    clock, server, t = sim
    server.firmware.send(b"\x00\xffjunk")
    assert t.discard_input() == b"\x00\xffjunk"
    t.write(b"x\r")
    assert t.read_until(b"\r") == b"ok x\r"


def test_a_dropped_reply_is_a_timeout_not_a_hang(sim) -> None:
    clock, server, t = sim
    server.set_faults(FaultPlan(drop_prob=1.0))
    t.write(b"x\r")
    with pytest.raises(DeviceTimeout):
        t.read_until(b"\r", timeout_s=0.3)


def test_a_vanished_port_is_port_lost(sim) -> None:
    clock, server, t = sim
    server.disconnect()
    with pytest.raises(PortLost):
        t.write(b"x\r")
        t.read_until(b"\r", timeout_s=0.2)


def test_unopenable_port_is_port_lost() -> None:
    with pytest.raises(PortLost) as info:
        SerialTransport("/dev/does-not-exist", name="stage", baudrate=9600, clock=WallClock())
    assert "stage" in str(info.value)


def test_wall_clock_transport_against_a_real_time_emulator() -> None:
    scheduler = RealTimeScheduler()
    server = DeviceServer("dev", Delayed(scheduler))
    try:
        with SerialTransport(server.path, name="dev", baudrate=9600, clock=WallClock()) as t:
            t.write(b"a\r")
            assert t.read_until(b"\r") == b"ok a\r"
            assert t.read_until(b"\r", timeout_s=2.0) == b"done a\r"
    finally:
        server.close()
        scheduler.close()


def test_taps_see_both_directions(sim) -> None:
    _, _, t = sim
    seen = []
    t.taps.append(lambda port, direction, data, ts: seen.append((port, direction, data)))
    t.write(b"x\r")
    t.read_until(b"\r")
    assert seen == [("dev", "tx", b"x\r"), ("dev", "rx", b"ok x\r")]


def test_retry_policy_backs_off_bounded_and_refuses_nonsense() -> None:
    from rig.transport import RetryPolicy

    policy = RetryPolicy(attempts=5, backoff_s=0.01, factor=2.0, max_backoff_s=0.03)
    assert [policy.delay_s(k) for k in (1, 2, 3, 4)] == [0.01, 0.02, 0.03, 0.03]
    for bad in ({"attempts": 0}, {"backoff_s": -1.0}, {"factor": 0.5}):
        with pytest.raises(ValueError, match="RetryPolicy"):
            RetryPolicy(**bad)

"""The pty port and the simulated clock, through real ptys and pyserial."""

from __future__ import annotations

import serial

from firmware_emulator.clock import SimClock
from firmware_emulator.pty_port import DeviceServer, FaultPlan, LineFirmware


class DelayedEcho(LineFirmware):
    """Answers each line at once with `ok`, and with `done` 1 s of clock time later."""

    def handle_line(self, line: bytes) -> None:
        # schedule first: once the client has read `ok`, the `done` event is on the clock
        self.schedule(1.0, lambda: self.send(b"done " + line + b"\r"))
        self.send(b"ok " + line + b"\r")


def test_sim_clock_fires_events_in_time_order() -> None:
    clock = SimClock()
    fired: list[tuple[float, str]] = []
    clock.call_at(2.0, lambda: fired.append((clock.now(), "b")))
    clock.call_at(1.0, lambda: fired.append((clock.now(), "a")))
    clock.call_at(2.0, lambda: fired.append((clock.now(), "c")))
    clock.sleep(1.5)
    assert fired == [(1.0, "a")]
    clock.sleep(1.0)
    assert fired == [(1.0, "a"), (2.0, "b"), (2.0, "c")]
    assert clock.now() == 2.5


def test_reply_due_at_t_arrives_when_the_clock_passes_t(tmp_path) -> None:
    clock = SimClock()
    server = DeviceServer("echo", DelayedEcho(clock), link_dir=tmp_path)
    try:
        with serial.Serial(server.path, 9600, timeout=1.0) as port:
            port.write(b"hello\r")
            assert port.read_until(b"\r") == b"ok hello\r"
            clock.sleep(0.5)
            port.timeout = 0.05
            assert port.read(100) == b""
            clock.sleep(0.6)
            port.timeout = 1.0
            assert port.read_until(b"\r") == b"done hello\r"
    finally:
        server.close()


def test_a_command_is_handled_at_the_time_it_was_sent(tmp_path) -> None:
    """Settling by byte count: a write followed at once by a sleep is handled before time moves."""
    clock = SimClock()
    server = DeviceServer("echo", DelayedEcho(clock), link_dir=tmp_path)
    written = 0
    clock.add_settle_hook(lambda: server.wait_received(written))
    try:
        with serial.Serial(server.path, 9600, timeout=1.0) as port:
            for i in range(20):
                written += port.write(b"x%d\r" % i)
                clock.sleep(1.0)  # the `done` of this line falls due exactly now
            data = b""
            while data.count(b"\r") < 40:
                chunk = port.read(4096)
                assert chunk, data
                data += chunk
            lines = data.split(b"\r")[:-1]
            assert lines[:3] == [b"ok x0", b"done x0", b"ok x1"]
    finally:
        server.close()


def test_dropped_replies_and_a_vanished_port(tmp_path) -> None:
    clock = SimClock()
    firmware = DelayedEcho(clock)
    firmware.faults = FaultPlan(drop_prob=1.0)
    server = DeviceServer("echo", firmware, link_dir=tmp_path)
    with serial.Serial(server.path, 9600, timeout=0.1) as port:
        port.write(b"a\r")
        assert port.read(10) == b""
        server.disconnect()
        try:
            port.read(10)
            port.write(b"b\r")
            port.read(10)
        except (serial.SerialException, OSError):
            pass  # a vanished port is an error for the client, never a hang
    server.close()

"""rig/identify.py: each emulated controller told from its own replies, behind real ptys and pyserial;
and the emulator switches it relies on (a client at the wrong baud reads garbage; programmed travel limits)."""

from __future__ import annotations

import time

import pytest
import serial

from rig.config import RigConfig
from rig.emulated import bench_device_options, real_time_scheduler, serve_devices
from rig.identify import MC2000, NE1000, PROSCAN, identify_port


@pytest.fixture
def devices(tmp_path):
    """The four emulated devices on ptys, in wall time, the baud checked; the holding's MC-2000
    with echo and the leading CRLF off, the stage without a focus drive."""
    options = bench_device_options(RigConfig())
    options["holding"].update(echo=False, leading_terminator=False)
    options["stage"] = {"focus_fitted": False}
    scheduler = real_time_scheduler()
    servers = serve_devices(scheduler, link_dir=str(tmp_path), options=options, check_baud=True)
    yield servers
    for server in servers.values():
        server.close()
    scheduler.close()


def test_each_device_is_told_from_its_own_replies(devices) -> None:
    stage = identify_port(devices["stage"].path, expect=PROSCAN, baudrate=9600)
    assert stage.kind == PROSCAN and stage.version == "103" and stage.stage == "H117P1N4/F"
    assert not stage.focus_fitted and (stage.size_x_mm, stage.size_y_mm) == (114.0, 75.0)
    holding = identify_port(devices["holding"].path, expect=MC2000, baudrate=38400)
    assert holding.kind == MC2000 and holding.nodes == (1, 2, 3, 4)
    assert (holding.echo, holding.leading_terminator) == (False, False)
    assert set(holding.travel_counts.values()) == {(-1984720, 1984720)}  # ±10 mm at 198.472 counts/µm
    injection = identify_port(devices["injection"].path, expect=MC2000, baudrate=38400)
    assert (injection.echo, injection.leading_terminator) == (True, True)
    assert set(injection.travel_counts.values()) == {(-3969440, 3969440)}
    pump = identify_port(devices["pump"].path, expect=NE1000, baudrate=19200)
    assert pump.kind == NE1000 and pump.version == "NE1000V3.928" and pump.address == 0
    assert pump.diameter_mm == pytest.approx(4.61)


def test_a_device_is_found_whatever_is_expected_and_at_its_own_rate(devices) -> None:
    """Expecting the wrong device at the wrong rate still finds what is there, at the rate it answers."""
    found = identify_port(devices["pump"].path, expect=PROSCAN, baudrate=115200)
    assert found.kind == NE1000 and found.baudrate == 19200
    found = identify_port(devices["injection"].path, expect=NE1000, baudrate=9600, nodes=(2,))
    assert found.kind == MC2000 and found.baudrate == 38400 and found.nodes == (2,)


def _exchange(path: str, baud: int, request: bytes) -> bytes:
    with serial.Serial(path, baud, timeout=0.5) as port:
        port.write(request)
        time.sleep(0.3)
        return port.read(port.in_waiting or 1)


def test_a_client_at_another_speed_reads_garbage_and_the_device_understands_nothing(devices) -> None:
    path = devices["injection"].path
    assert _exchange(path, 9600, b"2 pos\r\n") == b""  # the request arrives garbled: no line, no reply
    reply = _exchange(path, 38400, b"\r2 pos\r\n")  # a CR ends the garbage first
    assert b"0002 00000000" in reply
    for baud, readable in ((9600, True), (19200, False)):
        with serial.Serial(devices["stage"].path, baud, timeout=0.5) as port:
            devices["stage"].firmware.send(b"R\r")  # a reply the ProScan sends by itself (a move's end)
            time.sleep(0.2)
            got = port.read(port.in_waiting or 1)
        if readable:
            assert got == b"R\r"
        else:  # at 19200 the same bytes arrive garbled: never a character or a terminator
            assert len(got) == 2 and all(b >= 0x80 for b in got)


def test_programmed_travel_limits_hold_at_power_up_and_after_a_reset() -> None:
    from firmware_emulator.clock import SimClock
    from firmware_emulator.mc2000 import MC2000Firmware

    firmware = MC2000Firmware(SimClock(), range_limits_counts=(-1000, 2000), echo=False)
    sent: list[bytes] = []
    firmware.attach(sent.append)
    firmware.receive(b"1 ll -\r1 rn\r1 ll\r1 ll -\r")
    assert [line.strip() for line in sent] == [b"0001 FFFFFC18", b"0001 000007D0", b"0001 FFFFFC18"]
    with pytest.raises(ValueError, match="range_limits_counts"):
        MC2000Firmware(SimClock(), range_limits_counts=(5, -5))


def test_the_two_mixed_framings_are_told_apart(tmp_path) -> None:
    """Echo without the leading CRLF, and the leading CRLF without echo: the bytes before the reply
    are CRLF in both, and only the echo says which."""
    options = bench_device_options(RigConfig())
    options["holding"].update(echo=True, leading_terminator=False)
    options["injection"].update(echo=False, leading_terminator=True)
    scheduler = real_time_scheduler()
    servers = serve_devices(scheduler, link_dir=str(tmp_path), options=options, check_baud=True)
    try:
        holding = identify_port(servers["holding"].path, expect=MC2000, baudrate=38400)
        injection = identify_port(servers["injection"].path, expect=MC2000, baudrate=38400)
    finally:
        for server in servers.values():
            server.close()
        scheduler.close()
    assert (holding.echo, holding.leading_terminator) == (True, False)
    assert (injection.echo, injection.leading_terminator) == (False, True)

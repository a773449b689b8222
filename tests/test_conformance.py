"""Other programs' clients against the emulators, in wall time, with wire pacing on: the
NE-1000 manual's 2-letter commands (and the rest of its table), the ProScan III focus
commands (bare `U`/`D` of the `C` step, `C`, `SCZ`), multi-line replies read line by line
at the line's pace, and python-microscope / nesp-lib on paced ports."""

from __future__ import annotations

import math
import time

import pytest
import serial

from firmware_emulator.clock import RealTimeScheduler
from firmware_emulator.holding_line import HoldingLine
from firmware_emulator.ne1000 import NE1000Firmware
from firmware_emulator.prior_proscan import ProScanFirmware
from firmware_emulator.pty_port import DeviceServer


@pytest.fixture
def served(tmp_path):
    made = []

    def serve(name: str, firmware_of, baud: int):
        clock = RealTimeScheduler()
        server = DeviceServer(name, firmware_of(clock), link_dir=tmp_path, pace_baud=baud)
        port = serial.Serial(server.path, baud, timeout=1.0)
        made.append((clock, server, port))
        return server, port

    yield serve
    for clock, server, port in made:
        port.close()
        server.close()
        clock.close()


def _pump_reply(port: serial.Serial, request: bytes) -> bytes:
    port.write(request)
    return port.read_until(b"\x03")


@pytest.mark.parametrize("request_, reply", [
    (b"AL 1\r", b"\x0200S\x03"), (b"AL\r", b"\x0200S1\x03"), (b"AL 7\r", b"\x0200S?OOR\x03"),
    (b"TRG LE\r", b"\x0200S\x03"), (b"TRG\r", b"\x0200SLE\x03"), (b"TRG QQ\r", b"\x0200S?OOR\x03"),
    (b"IN 2\r", b"\x0200S1\x03"), (b"IN 5\r", b"\x0200S?OOR\x03"),
    (b"OUT 5 1\r", b"\x0200S\x03"), (b"OUT 5\r", b"\x0200S1\x03"), (b"OUT 3 1\r", b"\x0200S?OOR\x03"),
    (b"PF 1\r", b"\x0200S\x03"), (b"PF\r", b"\x0200S1\x03"), (b"LN\r", b"\x0200S0\x03"),
    (b"BP 1\r", b"\x0200S\x03"), (b"DIN\r", b"\x0200S0\x03"), (b"ROM 1\r", b"\x0200S\x03"),
    (b"LOC 1\r", b"\x0200S\x03"), (b"LOC\r", b"\x0200S1\x03"), (b"LOC P 1\r", b"\x0200S\x03"),
    (b"BUZ 1 3\r", b"\x0200S\x03"), (b"BUZ\r", b"\x0200S1\x03"),
    (b"PHN 2\r", b"\x0200S\x03"), (b"PHN\r", b"\x0200S02\x03"), (b"FUN RAT\r", b"\x0200S\x03"),
    (b"FUN\r", b"\x0200SRAT\x03"), (b"PHN 42\r", b"\x0200S?OOR\x03"),
])
def test_the_pump_answers_the_manuals_command_table(served, request_, reply) -> None:
    server, port = served("pump", lambda clock: NE1000Firmware(clock, power_up_alarm=False), 19200)
    if request_ in (b"AL\r", b"TRG\r", b"OUT 5\r", b"PF\r", b"LOC\r", b"BUZ\r", b"PHN\r", b"FUN\r"):
        setting = {b"AL\r": b"AL1\r", b"TRG\r": b"TRGLE\r", b"OUT 5\r": b"OUT51\r", b"PF\r": b"PF1\r",
                   b"LOC\r": b"LOC1\r", b"BUZ\r": b"BUZ1\r", b"PHN\r": b"PHN2\r", b"FUN\r": b"FUNRAT\r"}
        assert _pump_reply(port, setting[request_]) == b"\x0200S\x03"
    assert _pump_reply(port, request_) == reply
    assert server.errors == []


def test_a_client_that_opens_with_AL_TRG_and_IN_gets_status_replies_at_the_lines_pace(served) -> None:
    server, port = served("pump", lambda clock: NE1000Firmware(clock), 19200)
    assert _pump_reply(port, b"AL 1\r") == b"\x0200A?R\x03"  # the power-up alarm first, acknowledged
    t0 = time.monotonic()
    replies = [_pump_reply(port, r) for r in (b"AL 1\r", b"TRG LE\r", b"IN 2\r", b"VER\r")]
    wall_s = time.monotonic() - t0
    assert replies == [b"\x0200S\x03", b"\x0200S\x03", b"\x0200S1\x03", b"\x0200SNE1000V3.928\x03"]
    assert wall_s >= sum(map(len, replies)) * 10 / 19200 * 0.9


def _stage_line(port: serial.Serial, request: bytes) -> bytes:
    port.write(request)
    return port.read_until(b"\r")


def test_the_stage_steps_its_focus_by_C_with_bare_U_and_D_and_answers_SCZ(served) -> None:
    server, port = served("stage", lambda clock: ProScanFirmware(clock), 9600)
    assert _stage_line(port, b"C\r") == b"1000\r"
    assert _stage_line(port, b"C,50\r") == b"0\r"
    assert _stage_line(port, b"C\r") == b"50\r"
    assert _stage_line(port, b"C,0\r").startswith(b"E,")
    assert _stage_line(port, b"PZ\r") == b"0\r"
    port.timeout = 5.0
    assert _stage_line(port, b"U\r") == b"R\r"          # one C step up, its R at the end of the move
    assert _stage_line(port, b"PZ\r") == b"50\r"
    assert _stage_line(port, b"D\r") == b"R\r"
    assert _stage_line(port, b"D\r") == b"R\r"
    assert _stage_line(port, b"PZ\r") == b"-50\r"
    assert _stage_line(port, b"SCZ\r") == b"100\r"
    assert _stage_line(port, b"SCZ,40\r") == b"0\r"
    assert _stage_line(port, b"SCZ\r") == b"40\r"
    assert server.errors == []


def test_multi_line_replies_come_line_by_line_at_9600_baud(served) -> None:
    server, port = served("stage", lambda clock: ProScanFirmware(clock), 9600)
    port.write(b"?\r")
    first = port.read_until(b"\r")
    t_first = time.monotonic()
    waiting_after_first = port.in_waiting
    lines = [first]
    while lines[-1] != b"END\r":
        lines.append(port.read_until(b"\r"))
        assert lines[-1], lines
    rest_s = time.monotonic() - t_first
    rest_bytes = sum(map(len, lines[1:]))
    assert first.startswith(b"PROSCAN") and len(lines) > 3
    assert waiting_after_first < rest_bytes                 # the block had not all arrived yet
    assert rest_s >= rest_bytes * 10 / 9600 * 0.8           # it came at the line's pace


def test_python_microscope_and_nesp_lib_still_open_paced_ports(tmp_path) -> None:
    import nesp_lib
    from microscope.controllers.prior import ProScanIII

    clock = RealTimeScheduler()
    stage = DeviceServer("stage", ProScanFirmware(clock), link_dir=tmp_path, pace_baud=9600)
    line = HoldingLine(clock, pa_per_ul=100.0, leak_tau_s=math.inf)
    pump = DeviceServer("pump", NE1000Firmware(clock, line=line, diameter_mm=4.699), link_dir=tmp_path,
                        pace_baud=19200)
    try:
        controller = ProScanIII(stage.path, baudrate=9600, timeout=0.5)
        assert dict(controller.devices) == {}
        conn = controller._conn
        conn.move_command(b"G,100,50")
        assert conn.get_command(b"PS") == b"100,50\r"
        controller.shutdown()
        conn._serial.close()
        with nesp_lib.Port(pump.path, 19200) as port:
            client = nesp_lib.Pump(port)
            assert client.model_number == 1000
            client.syringe_diameter_mm = 4.61
            assert client.syringe_diameter_mm == pytest.approx(4.61)
        assert stage.errors == [] and pump.errors == []
    finally:
        stage.close()
        pump.close()
        clock.close()

"""The emulated ProScan III + H117: in-process for the logic, over real ptys with plain
pyserial on the simulated clock for timing, and opened by an independent client."""

from __future__ import annotations

import re

import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_emulator.clock import RealTimeScheduler, SimClock
from firmware_emulator.prior_proscan import ProScanFirmware, ProScanOptions
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from protocols import prior as P


class Bench:
    """The firmware in-process: `cmd` sends one line and returns what came back at once."""

    def __init__(self, **options) -> None:
        self.clock = SimClock()
        self.fw = ProScanFirmware(self.clock, ProScanOptions(**options))
        self.out: list[bytes] = []
        self.fw.attach(self.out.append)

    def cmd(self, line: bytes | str) -> bytes:
        if isinstance(line, str):
            line = line.encode()
        self.out.clear()
        with self.fw.lock:
            self.fw.receive(line + b"\r")
        return self.take()

    def take(self) -> bytes:
        data = b"".join(self.out)
        self.out.clear()
        return data


def move_time_s(distance_um: float, speed_um_s: float = 5000.0, accel_um_s2: float = 25000.0) -> float:
    if distance_um <= speed_um_s**2 / accel_um_s2:
        return 2 * (distance_um / accel_um_s2) ** 0.5
    return distance_um / speed_um_s + speed_um_s / accel_um_s2


# ---------------------------------------------------------- literal exchanges (§1.6)


@pytest.mark.parametrize("setup,request_,reply", [
    ([], "COMP 0", b"0\r"),
    ([], "SMS", b"100\r"),
    ([], "SMS,100", b"0\r"),
    (["RES,s,0.1"], "RES,s", b"0.1\r"),
    ([], "RES,s,0.1", b"0\r"),
    ([], "PS,0,0", b"0\r"),
    (["PS,1000,2000"], "PX", b"1000\r"),
    (["PS,1000,2000"], "PY", b"2000\r"),
    ([], "$", b"0\r"),
    ([], "K", b"R\r"),
    ([], "I", b"R\r"),
    ([], "P", b"0,0,0\r"),
    ([], "FOO", b"E,5\r"),
    ([], "", b"0,0,0\r"),
    ([], "VERSION", b"103\r"),
    ([], "SERIAL", b"1216304\r"),
    ([], "X", b"1000,1000\r"),
    ([], "BLSH", b"1,125\r"),
    ([], "=", b"0\r"),
    ([], "LMT", b"00\r"),
    ([], "ERRORSTAT", b"NONE\rEND\r"),
    ([], "COMP", b"0\r"),
    ([], "H,1", b"0\r"),
    ([], "J", b"0\r"),
    ([], "V", b"R\r"),
    ([], "XD", b"E,4\r"),
    ([], "G,1.5,2", b"E,4\r"),
    ([], "G,1", b"E,4\r"),
    ([], "RES,z", b"0.1\r"),
    ([], "PZ", b"0\r"),
    ([], "SMS,0", b"E,10\r"),
    ([], "BAUD,38", b"0\r"),
    ([], "FILTER 1", b"FILTER_1 = NONE\rEND\r"),
    (["ERROR,1"], "NOPE", b"ERROR 5\r"),
])
def test_literal_exchanges(setup: list[str], request_: str, reply: bytes) -> None:
    bench = Bench()
    for line in setup:
        bench.cmd(line)
    assert bench.cmd(request_) == reply


@pytest.mark.parametrize("line", ["G,100,200", "G 100 200", "G, 100, 200", "G,,100,200", "g;100:200"])
def test_delimiters_and_case(line: str) -> None:
    bench = Bench()
    assert bench.cmd(line) == b""
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\r"
    assert bench.cmd("PS") == b"100,200\r"


def test_identity_blocks() -> None:
    bench = Bench()
    info = P.parse_info(_lines(bench.cmd("?")))
    assert "STAGE = H117P1N4/F" in info and "JOYSTICK ACTIVE" in info
    bench.cmd("H")
    assert "JOYSTICK NOT ACTIVE" in P.parse_info(_lines(bench.cmd("?")))
    stage = P.parse_stage_info(_lines(bench.cmd("stage")))
    assert stage.name == "H117P1N4/F" and stage.microsteps_per_micron == 25
    date = P.parse_date(_lines(bench.cmd("DATE")))
    assert date.controller.startswith("Prior Scientific Instruments ProScan")
    assert Bench(microsteps_per_micron=50).cmd("STAGE").count(b"MICROSTEPS/MICRON = 50\r") == 1


def _lines(data: bytes) -> list[bytes]:
    return [line + b"\r" for line in data.split(b"\r")[:-1]]


# ---------------------------------------------------------------- focus drive (Z)


@pytest.mark.parametrize("request_,reply", [
    ("FOCUS", b"FOCUS = NONE\rEND\r"),
    ("RES,z", b"E,7\r"),
    ("PZ", b"E,7\r"),
    ("U,10", b"E,7\r"),
    ("D,10", b"E,7\r"),
    ("V,10", b"E,7\r"),
    ("V", b"R\r"),      # a bare V answers R whatever is fitted (a real H117, MEBP notes)
    ("P", b"0,0,0\r"),
    ("SMZ", b"E,7\r"),
])
def test_without_a_focus_drive_Z_commands_answer_NO_FOCUS(request_: str, reply: bytes) -> None:
    bench = Bench(focus_fitted=False)
    assert bench.cmd(request_) == reply
    assert b"FOCUS = NONE" in bench.cmd("?")


def test_focus_block_and_info_name_the_drive() -> None:
    bench = Bench()
    focus = P.parse_focus_info(_lines(bench.cmd("FOCUS")))
    assert focus.fitted and focus.name == "PS3H122R"
    assert P.info_focus_name(P.parse_info(_lines(bench.cmd("?")))) == "PS3H122R"
    assert not P.parse_focus_info(_lines(Bench(focus_fitted=False).cmd("FOCUS"))).fitted


def test_focus_moves_take_time_set_Z_bit_and_answer_R_at_the_end() -> None:
    bench = Bench()
    assert bench.cmd("U,100") == b""            # 10 µm up in 0.1 µm units
    t_end = move_time_s(10.0, 300.0, 3000.0)
    assert bench.cmd("$") == b"4\r" and bench.cmd("$,Z") == b"1\r" and bench.cmd("$,S") == b"0\r"
    bench.clock.sleep(t_end / 2)
    assert bench.cmd("PZ") == b"50\r" and bench.cmd("P") == b"0,0,50\r"
    assert bench.fw.focus_um() == pytest.approx(5.0, abs=0.05)
    bench.clock.sleep(t_end / 2 - 1e-4)
    assert bench.take() == b""
    bench.clock.sleep(2e-4)
    assert bench.take() == b"R\r"
    assert bench.cmd("$") == b"0\r" and bench.cmd("PZ") == b"100\r"
    bench.cmd("D,250")
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\r" and bench.cmd("PZ") == b"-150\r"
    bench.cmd("V,30")
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\r" and bench.cmd("PZ") == b"30\r"
    assert bench.fw.position_um()[2] == pytest.approx(3.0)


def test_focus_runs_alongside_an_xy_move_and_both_answer_R() -> None:
    bench = Bench()
    bench.cmd("G,1000,0")
    bench.cmd("U,10")
    assert bench.cmd("$") == b"5\r"            # X and Z
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\rR\r"
    serial_bench = Bench(focus_concurrent=False)  # the switch: Z waits behind the XY move
    serial_bench.cmd("G,1000,0")
    serial_bench.cmd("U,10")
    assert serial_bench.cmd("$") == b"1\r"
    serial_bench.clock.sleep(move_time_s(1000.0) + 1e-3)
    assert serial_bench.take() == b"R\r" and serial_bench.cmd("$") == b"4\r"
    serial_bench.clock.sleep(1.0)
    assert serial_bench.take() == b"R\r" and serial_bench.cmd("PZ") == b"10\r"


def test_focus_user_unit_direction_redefine_speed_and_limits() -> None:
    bench = Bench(focus_limits_um=(-20.0, 20.0))
    assert bench.cmd("RES,z,1") == b"0\r" and bench.cmd("RES,z") == b"1\r"
    bench.cmd("U,5")
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\r" and bench.cmd("PZ") == b"5\r"
    assert bench.fw.focus_um() == pytest.approx(5.0)
    assert bench.cmd("PZ,0") == b"0\r" and bench.cmd("PZ") == b"0\r" and bench.fw.focus_um() == pytest.approx(5.0)
    assert bench.cmd("SMZ,50") == b"0\r" and bench.cmd("SMZ") == b"50\r"
    bench.cmd("U,100")                            # past the +20 µm limit: stops there, latches +Z
    bench.clock.sleep(2.0)
    assert bench.take() == b"R\r" and bench.fw.focus_um() == pytest.approx(20.0)
    assert P.parse_limit_latch(bench.cmd("=")) == P.LimitBit.PLUS_Z
    assert P.parse_limits_active(bench.cmd("LMT")) & P.LimitBit.PLUS_Z
    flipped = Bench(focus_up_is_plus=False)
    flipped.cmd("U,10")
    flipped.clock.sleep(1.0)
    assert flipped.take() == b"R\r" and flipped.cmd("PZ") == b"-10\r"
    stepped = Bench()
    assert stepped.cmd("C,25") == b"0\r" and stepped.cmd("U") == b""   # bare U: one C step (manual §4.4)
    stepped.clock.sleep(1.0)
    assert stepped.take() == b"R\r" and stepped.cmd("PZ") == b"25\r"


def test_K_stops_the_focus_too() -> None:
    bench = Bench()
    bench.cmd("U,10000")                          # 1 mm: takes seconds
    bench.clock.sleep(0.5)
    assert bench.cmd("K") == b"R\r"
    z = bench.fw.focus_um()
    bench.clock.sleep(5.0)
    assert bench.take() == b"" and bench.fw.focus_um() == z and bench.cmd("$") == b"0\r"


# ---------------------------------------------------------------- motion model


def test_move_profile_status_and_interpolated_position() -> None:
    bench = Bench()
    assert bench.cmd("G,3000,0") == b""
    t_end = move_time_s(3000)
    assert bench.cmd("$") == b"1\r" and bench.cmd("$,S") == b"1\r"
    assert bench.cmd("$,X") == b"1\r" and bench.cmd("$,Y") == b"0\r"
    bench.clock.sleep(0.1)  # accelerating: s = a t²/2 = 125 µm
    assert bench.cmd("PX") == b"125\r"
    bench.clock.sleep(t_end / 2 - 0.1)  # symmetric profile: half-way at half time
    assert bench.cmd("PX") == b"1500\r"
    assert bench.fw.is_moving() and bench.fw.position_um()[0] == pytest.approx(1500.0)
    bench.clock.advance_to(t_end - 1e-6)
    assert bench.take() == b"" and bench.cmd("$") == b"1\r"
    bench.clock.advance_to(t_end)
    assert bench.take() == b"R\r"
    assert bench.cmd("$") == b"0\r" and bench.cmd("P") == b"3000,0,0\r" and not bench.fw.is_moving()


def test_speed_setting_changes_move_time() -> None:
    bench = Bench()
    bench.cmd("SMS,50")
    bench.cmd("GR,0,5000")
    t_end = move_time_s(5000, speed_um_s=2500.0)
    bench.clock.advance_to(t_end - 1e-6)
    assert bench.cmd("$") == b"2\r"
    bench.clock.advance_to(t_end)
    assert bench.take() == b"R\r" and bench.cmd("PS") == b"0,5000\r"


def test_user_units_follow_RES() -> None:
    bench = Bench()
    bench.cmd("RES,s,0.1")
    bench.cmd("G,1000,-2000")  # 100 µm, -200 µm
    bench.clock.sleep(1.0)
    assert bench.take() == b"R\r"
    assert bench.fw.position_um()[:2] == pytest.approx((100.0, -200.0))
    assert bench.cmd("PS") == b"1000,-2000\r"
    bench.cmd("RES,s,1")
    assert bench.cmd("PS") == b"100,-200\r"


def test_queue_runs_in_order_then_full() -> None:
    bench = Bench()
    for _ in range(1 + 100):  # one running, 100 waiting
        assert bench.cmd("GR,10,0") == b""
    assert bench.cmd("GR,10,0") == b"E,18\r"
    bench.clock.sleep(100.0)
    assert bench.take() == b"R\r" * 101
    assert bench.cmd("PX") == b"1010\r"


def test_K_stops_at_once_and_empties_the_queue() -> None:
    bench = Bench()
    bench.cmd("G,10000,0")
    bench.cmd("G,0,0")
    bench.clock.sleep(0.5)
    x = bench.fw.position_um()[0]
    assert bench.cmd("K") == b"R\r"
    assert bench.cmd("$") == b"0\r"
    bench.clock.sleep(10.0)
    assert bench.take() == b""  # no R of the aborted move (extra_r_after_stop off)
    assert bench.fw.position_um()[0] == pytest.approx(x) and bench.cmd("PX") == b"%d\r" % round(x)


def test_K_with_extra_R_switch() -> None:
    bench = Bench(extra_r_after_stop=True)
    bench.cmd("G,10000,0")
    bench.clock.sleep(0.5)
    assert bench.cmd("K") == b"R\rR\r"


def test_I_decelerates_then_stops() -> None:
    bench = Bench()
    bench.cmd("G,10000,0")
    bench.clock.sleep(1.0)  # cruising at 5000 µm/s
    x = bench.fw.position_um()[0]
    assert bench.cmd("I") == b"R\r"
    assert bench.cmd("$") == b"1\r"  # still decelerating for 0.2 s
    bench.clock.sleep(0.3)
    assert bench.cmd("$") == b"0\r"
    assert bench.fw.position_um()[0] == pytest.approx(x + 500.0)  # v²/2a
    assert Bench(r_after_controlled_stop=True).cmd("I") == b"R\r"


def test_R_at_once_switch_keeps_status_honest() -> None:
    bench = Bench(r_at_end_of_move=False)
    assert bench.cmd("G,1000,0") == b"R\r"
    assert bench.cmd("$") == b"1\r"
    bench.clock.sleep(1.0)
    assert bench.take() == b"" and bench.cmd("$") == b"0\r"


def test_redefine_refused_while_moving() -> None:
    bench = Bench()
    bench.cmd("G,1000,0")
    for line in ("PS,0,0", "PX,5", "PY,5", "P,1,2", "Z"):
        assert bench.cmd(line) == b"E,2\r"
    bench.clock.sleep(1.0)
    bench.take()
    assert bench.cmd("PS,5,6") == b"0\r" and bench.cmd("P") == b"5,6,0\r"
    assert bench.cmd("Z") == b"0\r" and bench.cmd("PS") == b"0,0\r"
    assert bench.fw.position_um()[:2] == pytest.approx((1000.0, 0.0))


def test_single_axis_moves_steps_and_M() -> None:
    bench = Bench()
    bench.cmd("GX,300")
    bench.cmd("GY,-400")
    bench.cmd("R")
    bench.cmd("F")
    bench.clock.sleep(5.0)
    assert bench.take() == b"R\r" * 4
    assert bench.cmd("PS") == b"1300,600\r"
    bench.cmd("X,10,20")
    bench.cmd("L")
    bench.cmd("B")
    bench.clock.sleep(1.0)
    assert bench.cmd("PS") == b"1290,580\r"
    bench.cmd("M")
    bench.clock.sleep(2.0)
    assert bench.cmd("PS") == b"0,0\r"


def test_hard_limits_latch_and_LMT() -> None:
    bench = Bench(x_limits_um=(-1000.0, 1000.0), y_limits_um=(-500.0, 500.0))
    bench.cmd("G,5000,-5000")
    bench.clock.sleep(5.0)
    assert bench.take() == b"R\r"
    assert bench.cmd("PS") == b"1000,-500\r"
    assert bench.cmd("LMT") == b"09\r"  # +X, -Y active now
    assert bench.cmd("=") == b"9\r" and bench.cmd("=") == b"0\r"  # cleared by the read
    bench.cmd("G,0,0")
    bench.clock.sleep(5.0)
    assert bench.cmd("LMT") == b"00\r"


def test_SIS_homes_to_the_negative_limits_and_zeroes_there() -> None:
    bench = Bench(x_limits_um=(-1000.0, 1000.0), y_limits_um=(-500.0, 500.0))
    assert bench.cmd("SIS") == b""
    bench.clock.sleep(5.0)
    assert bench.take() == b"R\r"
    assert bench.cmd("PS") == b"0,0\r"
    assert bench.fw.position_um()[:2] == pytest.approx((-1000.0, -500.0))


def test_velocity_mode() -> None:
    bench = Bench(x_limits_um=(-1000.0, 1000.0))
    assert bench.cmd("VS,100,0") == b"R\r"
    bench.clock.sleep(2.0)
    assert bench.cmd("$") == b"1\r" and bench.cmd("PX") == b"200\r"
    assert bench.cmd("G,0,0") == b"E,2\r"
    assert bench.cmd("VS,0,0") == b"R\r" and bench.cmd("$") == b"0\r"
    bench.cmd("VS,1000,0")
    bench.clock.sleep(5.0)  # runs into +X at 1000 µm
    assert bench.cmd("$") == b"0\r" and bench.cmd("PX") == b"1000\r" and bench.cmd("=") == b"1\r"


def test_direction_flip() -> None:
    bench = Bench()
    assert bench.cmd("XD,-1") == b"0\r"
    bench.cmd("G,100,0")
    bench.clock.sleep(1.0)
    assert bench.cmd("PX") == b"100\r" and bench.fw.position_um()[0] == pytest.approx(-100.0)


def test_compatibility_mode_has_no_queue() -> None:
    bench = Bench()
    assert bench.cmd("COMP,1") == b"0\r" and bench.cmd("COMP") == b"1\r"
    bench.cmd("G,1000,0")
    assert bench.cmd("G,0,0") == b"E,19\r"


def test_fault_error_replies_and_stall() -> None:
    bench = Bench()
    bench.fw.faults = FaultPlan(error_replies=2)
    assert bench.cmd("PX") == b"E,4\r" and bench.cmd("VERSION") == b"E,4\r"
    assert bench.cmd("VERSION") == b"103\r"
    bench.fw.faults = FaultPlan(stall_moves=True)
    bench.cmd("G,1000,0")
    bench.clock.sleep(60.0)
    assert bench.take() == b"" and bench.cmd("$") == b"1\r" and bench.cmd("PX") == b"0\r"
    assert bench.cmd("K") == b"R\r" and bench.cmd("$") == b"0\r"


def test_unsupported_commands_answer_E5() -> None:
    bench = Bench(unsupported_commands=("scs",))
    assert bench.cmd("SCS") == b"E,5\r" and bench.cmd("SAS") == b"100\r"
    assert Bench().cmd("SCS") == b"100\r"


def test_bad_options_are_named() -> None:
    with pytest.raises(ValueError, match="resolution_um"):
        ProScanOptions(resolution_um=0)
    with pytest.raises(ValueError, match="start_position_um"):
        ProScanOptions(start_position_um=(1e9, 0))


# ---------------------------------------------------------- over a real pty, SimClock


@pytest.fixture
def served(tmp_path):
    clock = SimClock()
    fw = ProScanFirmware(clock)
    server = DeviceServer("stage", fw, link_dir=tmp_path)
    written = [0]
    clock.add_settle_hook(lambda: server.wait_received(written[0]))
    port = serial.Serial(server.path, 9600, timeout=1.0)
    original_write = port.write

    def write(data: bytes) -> int:
        n = original_write(data)
        written[0] += n
        return n

    port.write = write  # count what was written, so time moves only once it was handled
    yield clock, fw, server, port
    port.close()
    server.close()


def test_over_pty_R_arrives_only_when_the_clock_passes_the_end(served) -> None:
    clock, fw, server, port = served
    port.write(b"G,1000,2000\r")
    t_end = move_time_s((1000**2 + 2000**2) ** 0.5)
    port.write(b"$\r")
    assert port.read_until(b"\r") == b"3\r"
    clock.advance_to(t_end / 2)
    port.write(b"P\r")
    assert port.read_until(b"\r") == b"500,1000,0\r"
    clock.advance_to(t_end - 1e-4)
    port.timeout = 0.05
    assert port.read(10) == b""
    clock.advance_to(t_end + 1e-4)
    port.timeout = 1.0
    assert port.read_until(b"\r") == b"R\r"
    port.write(b"$\r")
    assert port.read_until(b"\r") == b"0\r"
    assert server.errors == []


def test_over_pty_queue_full_and_K(served) -> None:
    clock, fw, server, port = served
    port.write(b"GR,100,0\r" * 101)
    port.write(b"GR,100,0\r")
    assert port.read_until(b"\r") == b"E,18\r"
    clock.sleep(0.05)
    port.write(b"K\r")
    assert port.read_until(b"\r") == b"R\r"
    clock.sleep(10.0)
    port.timeout = 0.05
    assert port.read(10) == b""
    port.write(b"$\r")
    port.timeout = 1.0
    assert port.read_until(b"\r") == b"0\r"


# -------------------------------------------------------- an independent client


def test_python_microscope_ProScanIII_opens_the_emulator(tmp_path) -> None:
    """python-microscope sends `?` (wants `PROSCAN INFORMATION` … `END`), then probes
    `FILTER 1`..`FILTER 3` (wants `FILTER_n = ` … `END`); it waits in wall time."""
    from microscope.controllers.prior import ProScanIII

    clock = RealTimeScheduler()
    fw = ProScanFirmware(clock)
    server = DeviceServer("stage", fw, link_dir=tmp_path)
    seen: list[bytes] = []
    original = fw.handle_line
    fw.handle_line = lambda line: (seen.append(line), original(line))[1]
    try:
        controller = ProScanIII(server.path, baudrate=9600, timeout=0.5)
        assert dict(controller.devices) == {}  # no filter wheels fitted
        assert seen == [b"?", b"FILTER 1", b"FILTER 2", b"FILTER 3"]
        conn = controller._conn
        conn.move_command(b"G,100,50")  # blocks on the R at the end of the move (wall time)
        assert conn.get_command(b"PS") == b"100,50\r"
        conn.set_command(b"SMS,100")
        controller.shutdown()
        conn._serial.close()
        assert server.errors == []
    finally:
        server.close()
        clock.close()


# ------------------------------------------------------------------ fuzzing (b)



_VALUE = re.compile(rb"0|R|E,\d+|ERROR \d+|-?\d+(,-?\d+){0,2}|[0-9A-F]{2}|\d+(\.\d+)?")


FUZZ_OPTIONS = dict(x_limits_um=(-5000.0, 5000.0), y_limits_um=(-5000.0, 5000.0))


def _block_lines() -> set[bytes]:
    """Every line the identity blocks and DATE may send (the text replies)."""
    bench = Bench(**FUZZ_OPTIONS)
    lines: set[bytes] = set()
    for command in ("?", "H", "?", "J", "STAGE", "FOCUS", "FILTER,1", "FILTER,2", "FILTER,3", "ERRORSTAT", "DATE"):
        lines |= set(bench.cmd(command).split(b"\r"))
    return lines - {b""}


_TEXT_LINES = _block_lines()


def _well_formed(data: bytes) -> bool:
    """CR-terminated lines, each a reply class (0, R, E,n, a number or position) or a block line."""
    if data and not data.endswith(b"\r"):
        return False
    return all(_VALUE.fullmatch(line) or line in _TEXT_LINES for line in data.split(b"\r")[:-1])


_commands = st.sampled_from(["G", "GR", "GX", "GY", "M", "P", "PS", "PX", "PY", "$", "K", "I", "Z",
                             "RES", "SMS", "SAS", "SCS", "X", "L", "R", "F", "B", "VS", "SIS", "H", "J",
                             "=", "LMT", "BLSH", "?", "STAGE", "VERSION", "DATE", "SERIAL", "ERRORSTAT",
                             "BAUD", "COMP", "XD", "YD", "ERROR", "FILTER", "V", "FOO", "",
                             "U", "D", "PZ", "SMZ", "SAZ", "FOCUS"])
_args = st.lists(st.one_of(st.integers(-10**20, 10**20).map(str), st.sampled_from(["s", "x", "z", "S", "1e400", ".", "-"]),
                           st.text(alphabet="0123456789.-eE", max_size=6)), max_size=3)
_delims = st.sampled_from([",", " ", "\t", ";", ":", ",,", ", "])
_line = st.builds(lambda c, a, d: (c + (d if a else "") + d.join(a)).encode(), _commands, _args, _delims)
_chunk = st.one_of(_line.map(lambda b: b + b"\r"), st.binary(max_size=20))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(chunks=st.lists(_chunk, max_size=12), steps=st.lists(st.floats(0, 2.0), max_size=12))
def test_fuzz_handler_in_process(chunks: list[bytes], steps: list[float]) -> None:
    bench = Bench(**FUZZ_OPTIONS)
    replies = b""
    for i, chunk in enumerate(chunks):
        with bench.fw.lock:
            bench.fw.receive(chunk)
        if i < len(steps):
            bench.clock.sleep(steps[i])
        replies += bench.take()
    assert _well_formed(replies), replies
    bench.fw.faults = FaultPlan()
    bench.cmd(b"")  # a CR ends any partial line
    assert bench.cmd("VERSION") == b"103\r"


def test_fuzz_over_the_pty_briefly(served) -> None:
    clock, fw, server, port = served
    import random

    rng = random.Random(7)
    for _ in range(40):
        n = rng.randrange(1, 30)
        port.write(bytes(rng.randrange(256) for _ in range(n)) + b"\r")
        clock.sleep(rng.random() * 0.2)
    clock.sleep(100.0)
    port.write(b"K\r")
    clock.sleep(0.01)
    port.timeout = 0.2
    data = b""
    while chunk := port.read(4096):
        data += chunk
    assert _well_formed(data), data
    port.reset_input_buffer()
    port.timeout = 1.0
    port.write(b"VERSION\r")
    assert port.read_until(b"\r") == b"103\r"
    assert server.errors == []

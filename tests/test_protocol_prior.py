"""The Prior ProScan codec: every literal exchange of protocols.md §1.6 (and the other
literal replies of §1.2) pins both the driver side and the emulator side."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import prior as P


@dataclass(frozen=True)
class Vector:
    """One literal exchange: the request and reply bytes, and what each side makes of them."""

    label: str
    request: bytes
    command: P.Command  # what the emulator's parser must make of the request
    reply: bytes  # every reply line, CR-terminated
    encode_request: Callable[[], bytes]  # driver side
    encode_reply: Callable[[], bytes]  # emulator side
    parse_reply: Callable[[bytes], Any]  # driver side (one line, or the list of lines)
    value: Any  # the typed result the driver must get
    canonical: bytes | None = None  # what the driver sends when the literal uses other delimiters


def _lines(data: bytes) -> list[bytes]:
    return [line + b"\r" for line in data.split(b"\r")[:-1]]


def _block(parser: Callable[[list[bytes]], Any]) -> Callable[[bytes], Any]:
    return lambda data: parser(_lines(data))


INFO_LINES = ["PROSCAN INFORMATION", "DSP_1 IS NOT FITTED", "DSP_2 IS 3 AXIS STEPPER VERSION 0.0",
              "DRIVE CHIPS 111000", "JOYSTICK NOT FITTED", "STAGE = NONE", "FOCUS = NONE",
              "FOURTH = NONE", "FILTER_1 = NONE", "FILTER_2 = NONE", "SHUTTERS = 001", "LED = 0000",
              "AUTOFOCUS = NONE", "VIDEO = NONE", "HARDWARE REV A"]
STAGE_LINES = ["STAGE = H117P1N4/F", "TYPE = 25", "MICROSTEPS/MICRON = 25"]
DATE_LINES = ("Prior Scientific Instruments ProScan H31XYZEF controller",
              "Version 1.16 compiled Feb 16 2016 13:43:31")

VECTORS = [
    # §1.6
    Vector("1 COMP 0", b"COMP 0\r", P.Command("COMP", ("0",)), b"0\r",
           lambda: P.encode_command("COMP", 0), P.encode_ack, P.parse_ack, P.Ack(), canonical=b"COMP,0\r"),
    Vector("2 SMS query", b"SMS\r", P.Command("SMS"), b"100\r",
           lambda: P.encode_command("SMS"), lambda: P.encode_int(100), P.parse_int, 100),
    Vector("2 SMS set", b"SMS,100\r", P.Command("SMS", ("100",)), b"0\r",
           lambda: P.encode_command("SMS", 100), P.encode_ack, P.parse_ack, P.Ack()),
    Vector("3 RES,s", b"RES,s\r", P.Command("RES", ("s",)), b"0.1\r",
           lambda: P.encode_command("RES", "s"), lambda: P.encode_float(0.1), P.parse_float, 0.1),
    Vector("3 RES,s,0.1", b"RES,s,0.1\r", P.Command("RES", ("s", "0.1")), b"0\r",
           lambda: P.encode_set_resolution(0.1), P.encode_ack, P.parse_ack, P.Ack()),
    Vector("4 G", b"G,1000,2000\r", P.Command("G", ("1000", "2000")), b"R\r",
           lambda: P.encode_move_to(1000, 2000), P.encode_move_done, P.parse_move_done, P.MoveDone()),
    Vector("5 $ moving", b"$\r", P.Command("$"), b"3\r",
           lambda: P.encode_command("$"), lambda: P.encode_status(3), P.parse_status,
           P.MotionStatus(P.MotionBit.X | P.MotionBit.Y)),
    Vector("5 $ idle", b"$\r", P.Command("$"), b"0\r",
           lambda: P.encode_command("$"), lambda: P.encode_status(0), P.parse_status,
           P.MotionStatus(P.MotionBit(0))),
    Vector("6 PX", b"PX\r", P.Command("PX"), b"1000\r",
           lambda: P.encode_command("PX"), lambda: P.encode_int(1000), P.parse_int, 1000),
    Vector("6 PY", b"PY\r", P.Command("PY"), b"2000\r",
           lambda: P.encode_command("PY"), lambda: P.encode_int(2000), P.parse_int, 2000),
    Vector("7 PS,0,0", b"PS,0,0\r", P.Command("PS", ("0", "0")), b"0\r",
           lambda: P.encode_set_position(0, 0), P.encode_ack, P.parse_ack, P.Ack()),
    Vector("8 K", b"K\r", P.Command("K"), b"R\r",
           lambda: P.encode_command("K"), P.encode_move_done, P.parse_move_done, P.MoveDone()),
    Vector("8 I", b"I\r", P.Command("I"), b"R\r",
           lambda: P.encode_command("I"), P.encode_move_done, P.parse_move_done, P.MoveDone()),
    Vector("9 ?", b"?\r", P.Command("?"), b"\r".join(l.encode() for l in INFO_LINES) + b"\rEND\r",
           lambda: P.encode_command("?"), lambda: P.encode_block(INFO_LINES), _block(P.parse_info),
           tuple(INFO_LINES[1:])),
    Vector("10 P", b"P\r", P.Command("P"), b"0,0,0\r",
           lambda: P.encode_command("P"), lambda: P.encode_position(0, 0, 0), P.parse_position,
           P.Position(0, 0, 0)),
    Vector("11 GR", b"GR,10,-5\r", P.Command("GR", ("10", "-5")), b"R\r",
           lambda: P.encode_move_by(10, -5), P.encode_move_done, P.parse_move_done, P.MoveDone()),
    Vector("12 SIS", b"SIS\r", P.Command("SIS"), b"R\r",
           lambda: P.encode_command("SIS"), P.encode_move_done, P.parse_move_done, P.MoveDone()),
    Vector("13 unknown", b"SCS\r", P.Command("SCS"), b"E,5\r",
           lambda: P.encode_command("SCS"), lambda: P.encode_error(5), P.parse_int, P.ErrorReply(5)),
    # other literal replies of §1.2
    Vector("PS query", b"PS\r", P.Command("PS"), b"1000,2000\r",
           lambda: P.encode_command("PS"), lambda: P.encode_position(1000, 2000),
           lambda b: P.parse_position(b, axes=2), P.Position(1000, 2000)),
    Vector("$,S", b"$,S\r", P.Command("$", ("S",)), b"3\r",
           lambda: P.encode_command("$", "S"), lambda: P.encode_status(3), P.parse_status,
           P.MotionStatus(P.MotionBit(3))),
    Vector("X query", b"X\r", P.Command("X"), b"1000,1000\r",
           lambda: P.encode_command("X"), lambda: P.encode_pair(1000, 1000), P.parse_pair, (1000, 1000)),
    Vector("LMT", b"LMT\r", P.Command("LMT"), b"0F\r",
           lambda: P.encode_command("LMT"), lambda: P.encode_limits_active(0x0F), P.parse_limits_active,
           P.LimitBit.PLUS_X | P.LimitBit.MINUS_X | P.LimitBit.PLUS_Y | P.LimitBit.MINUS_Y),
    Vector("= latch", b"=\r", P.Command("="), b"0\r",
           lambda: P.encode_command("="), lambda: P.encode_int(0), P.parse_limit_latch, P.LimitBit(0)),
    Vector("BLSH", b"BLSH\r", P.Command("BLSH"), b"1,125\r",
           lambda: P.encode_command("BLSH"), lambda: P.encode_pair(1, 125), P.parse_backlash,
           P.Backlash(True, 125)),
    Vector("VERSION", b"VERSION\r", P.Command("VERSION"), b"103\r",
           lambda: P.encode_command("VERSION"), lambda: P.encode_int(103), P.parse_version, P.Version("103")),
    Vector("SERIAL", b"SERIAL\r", P.Command("SERIAL"), b"1216304\r",
           lambda: P.encode_command("SERIAL"), lambda: P.encode_int(1216304), P.parse_serial_number, "1216304"),
    Vector("DATE", b"DATE\r", P.Command("DATE"), b"\r".join(l.encode() for l in DATE_LINES) + b"\r",
           lambda: P.encode_command("DATE"), lambda: P.encode_date(*DATE_LINES), _block(P.parse_date),
           P.DateInfo(*DATE_LINES)),
    Vector("STAGE", b"STAGE\r", P.Command("STAGE"), b"\r".join(l.encode() for l in STAGE_LINES) + b"\rEND\r",
           lambda: P.encode_command("STAGE"), lambda: P.encode_block(STAGE_LINES), _block(P.parse_stage_info),
           P.StageInfo((("STAGE", "H117P1N4/F"), ("TYPE", "25"), ("MICROSTEPS/MICRON", "25")))),
    Vector("ERRORSTAT", b"ERRORSTAT\r", P.Command("ERRORSTAT"), b"NONE\rEND\r",
           lambda: P.encode_command("ERRORSTAT"), lambda: P.encode_block(["NONE"]), _block(P.parse_block),
           ("NONE",)),
    Vector("queue full", b"G,1,1\r", P.Command("G", ("1", "1")), b"E,18\r",
           lambda: P.encode_move_to(1, 1), lambda: P.encode_error(18), P.parse_move_done, P.ErrorReply(18)),
    Vector("not idle", b"PS,0,0\r", P.Command("PS", ("0", "0")), b"E,2\r",
           lambda: P.encode_set_position(0, 0), lambda: P.encode_error(2), P.parse_ack, P.ErrorReply(2)),
    Vector("empty command", b"\r", P.Command(""), b"5,-7,0\r",
           lambda: b"\r", lambda: P.encode_position(5, -7, 0), P.parse_position, P.Position(5, -7, 0)),
    Vector("SAS set", b"SAS,50\r", P.Command("SAS", ("50",)), b"0\r",
           lambda: P.encode_command("SAS", 50), P.encode_ack, P.parse_ack, P.Ack()),
]


@pytest.mark.parametrize("v", VECTORS, ids=lambda v: v.label)
def test_driver_side_encodes_the_request(v: Vector) -> None:
    assert v.encode_request() == (v.canonical or v.request)
    assert P.parse_command(v.encode_request()) == v.command


@pytest.mark.parametrize("v", VECTORS, ids=lambda v: v.label)
def test_emulator_side_parses_the_request(v: Vector) -> None:
    assert P.parse_command(v.request) == v.command


@pytest.mark.parametrize("v", VECTORS, ids=lambda v: v.label)
def test_emulator_side_encodes_the_reply(v: Vector) -> None:
    assert v.encode_reply() == v.reply


@pytest.mark.parametrize("v", VECTORS, ids=lambda v: v.label)
def test_driver_side_parses_the_reply(v: Vector) -> None:
    assert v.parse_reply(v.reply) == v.value


@pytest.mark.parametrize("line", [b"G,100,200\r", b"G 100 200\r", b"G, 100, 200\r", b"G,,100,200\r",
                                  b"g;100:200\r", b"G\t100\t200\r", b"G,100,200", "G 100,200"])
def test_all_delimiters_and_empty_fields_mean_the_same(line: bytes | str) -> None:
    assert P.parse_command(line) == P.Command("G", ("100", "200"))


def test_selectors_keep_their_case_and_compare_upper() -> None:
    command = P.parse_command(b"res,s,0.1\r")
    assert command.name == "RES" and command.args == ("s", "0.1") and command.arg_upper(0) == "S"
    assert command.arg_upper(5) == ""


@pytest.mark.parametrize("reply,code", [(b"E,8\r", 8), (b"E8\r", 8), (b"E18\r", 18), (b"E 4\r", 4),
                                        (b"ERROR 5\r", 5), (b"E,128\r", 128)])
def test_error_reply_forms(reply: bytes, code: int) -> None:
    error = P.parse_error(reply)
    assert error == P.ErrorReply(code)
    assert P.classify_reply(reply) == error


def test_error_table_has_names() -> None:
    assert P.ErrorReply(18).text == "QUEUE FULL"
    assert P.ErrorCode(5).name == "COMMAND_NOT_FOUND"
    assert P.error_text(999) == "UNKNOWN ERROR 999"
    assert all(code in P.ERROR_TEXT for code in P.ErrorCode)
    assert P.encode_error(8, text_mode=True) == b"ERROR 8\r"


def test_classify_reply() -> None:
    assert P.classify_reply(b"0\r") == P.Ack()
    assert P.classify_reply(b"R\r") == P.MoveDone()
    assert P.classify_reply(b"1,2\r") == "1,2"


@pytest.mark.parametrize("parser,line", [
    (P.parse_ack, b"R\r"), (P.parse_move_done, b"0\r"), (P.parse_int, b"1.5\r"),
    (P.parse_int, b"12\xff\r"), (P.parse_position, b"1,2,3,4\r"), (P.parse_position, b"1,x\r"),
    (P.parse_status, b"-1\r"), (P.parse_limits_active, b"XYZ\r"), (P.parse_version, b"1.03\r"),
    (P.parse_int, b"1\r2\r"), (P.parse_int, b"9" * 5000),
])
def test_bad_replies_raise_the_codec_error_naming_what_and_where(parser, line) -> None:
    with pytest.raises(P.PriorParseError) as info:
        parser(line)
    assert "expected" in str(info.value) and info.value.data == line


def test_blocks_must_end_in_END() -> None:
    with pytest.raises(P.PriorParseError):
        P.parse_block([b"STAGE = H117\r", b"DONE\r"])
    assert P.parse_block([b"E,5\r"]) == P.ErrorReply(5)
    assert P.is_block_end(b"END\r") and not P.is_block_end(b"ENDX\r")
    with pytest.raises(P.PriorParseError):
        P.parse_info([b"NOT PROSCAN\r", b"END\r"])


def test_stage_block_gives_microsteps_per_micron() -> None:
    info = P.parse_stage_info(_lines(P.encode_block(STAGE_LINES)))
    assert info.name == "H117P1N4/F" and info.microsteps_per_micron == 25


def test_user_units() -> None:
    assert P.um_to_user_units(123.46, 0.1) == 1235
    assert P.user_units_to_um(1235, 0.1) == pytest.approx(123.5)
    with pytest.raises(ValueError, match="resolution"):
        P.um_to_user_units(1.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        P.um_to_user_units(float("nan"), 1.0)


def test_number_formatting() -> None:
    assert P.encode_float(1.0) == b"1\r"
    assert P.encode_float(0.04) == b"0.04\r"
    assert P.encode_command("RES", "s", 0.25) == b"RES,s,0.25\r"
    with pytest.raises(ValueError):
        P.encode_command("G", "1,2")
    with pytest.raises(ValueError):
        P.encode_command("G", float("inf"))


def test_request_arguments() -> None:
    command = P.parse_command(b"G,12,abc\r")
    assert P.parse_int_arg(command, 0) == 12
    with pytest.raises(P.PriorParseError, match="argument 2 of G"):
        P.parse_int_arg(command, 1)
    with pytest.raises(P.PriorParseError):
        P.parse_int_arg(command, 2)
    assert P.parse_float_arg(P.parse_command("RES s .5"), 1) == 0.5


# ------------------------------------------------------------------ fuzzing (a)

REPLY_PARSERS = [P.parse_ack, P.parse_move_done, P.parse_int, P.parse_float, P.parse_position,
                 P.parse_status, P.parse_limit_latch, P.parse_limits_active, P.parse_pair,
                 P.parse_backlash, P.parse_version, P.parse_serial_number, P.classify_reply,
                 P.parse_error, P.is_block_end, P.parse_command]
BLOCK_PARSERS = [P.parse_block, P.parse_info, P.parse_stage_info, P.parse_date]
_wireish = st.one_of(st.binary(max_size=40),
                     st.text(alphabet="0123456789,;: \t-+.ERDNXYS$=?\r", max_size=30).map(str.encode))


@settings(max_examples=300, deadline=None)
@given(data=_wireish, which=st.sampled_from(REPLY_PARSERS))
def test_fuzz_line_parsers_give_a_result_or_the_codec_error(data: bytes, which) -> None:
    try:
        which(data)
    except P.PriorParseError:
        pass


@settings(max_examples=200, deadline=None)
@given(lines=st.lists(_wireish, max_size=5), which=st.sampled_from(BLOCK_PARSERS))
def test_fuzz_block_parsers_give_a_result_or_the_codec_error(lines: list[bytes], which) -> None:
    try:
        which(lines)
    except P.PriorParseError:
        pass


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(["G", "GR", "PS", "SMS", "RES", "$"]),
       args=st.lists(st.one_of(st.integers(-10**9, 10**9), st.sampled_from(["s", "S", "x"])), max_size=3))
def test_fuzz_encode_then_parse_round_trips(name: str, args: list) -> None:
    command = P.parse_command(P.encode_command(name, *args))
    assert command == P.Command(name, tuple(str(a) for a in args))


def test_focus_requests_and_replies() -> None:
    assert P.encode_focus_by(25) == b"U,25\r" and P.encode_focus_by(-25) == b"D,25\r"
    assert P.encode_focus_by(0) == b"U,0\r"
    assert P.encode_focus_to(-30) == b"V,-30\r"
    assert P.parse_status(b"4\r").focus_busy and not P.parse_status(b"4\r").stage_busy
    assert not P.parse_status(b"3\r").focus_busy
    info = P.parse_focus_info([b"FOCUS = PS3H122R\r", b"MICROSTEPS/MICRON = 250\r", b"END\r"])
    assert info.fitted and info.name == "PS3H122R"
    assert not P.parse_focus_info([b"FOCUS = NONE\r", b"END\r"]).fitted
    assert P.parse_focus_info([b"E,5\r"]) == P.ErrorReply(5)
    with pytest.raises(P.PriorParseError):
        P.parse_focus_info([b"STAGE = H117\r", b"END\r"])
    assert P.info_focus_name(("DSP_1 IS 4 AXIS", "FOCUS = NONE")) == "NONE"
    assert P.info_focus_name(("DSP_1 IS 4 AXIS",)) is None


def test_a_number_too_large_for_a_float_is_a_parse_error_not_inf() -> None:
    from protocols import prior

    for text in (b"1e999\r", b"-1e999\r", "1e400"):
        with pytest.raises(prior.PriorParseError, match="finite"):
            prior.parse_float(text)
    with pytest.raises(prior.PriorParseError):
        prior.parse_int("١٢")

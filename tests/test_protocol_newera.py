"""New Era Basic-mode codec: the literal exchanges of design/protocols.md §3.4, both sides, and fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import newera as ne
from protocols.newera import Alarm, PumpStatus, Reply, ReplyError, Request

# (request bytes, parsed request, reply bytes, parsed reply) -- §3.4 items 1-6, 8, 9
EXCHANGES = [
    (b"VER\r", Request(None, "VER"), b"\x0200SNE1000V3.928\x03", Reply(0, PumpStatus.STOPPED, data="NE1000V3.928")),
    (b"DIA\r", Request(None, "DIA"), b"\x0200S14.43\x03", Reply(0, PumpStatus.STOPPED, data="14.43")),
    (b"RAT\r", Request(None, "RAT"), b"\x0200S0.210MM\x03", Reply(0, PumpStatus.STOPPED, data="0.210MM")),
    (b"RAT1.5UM\r", Request(None, "RAT", "1.5UM"), b"\x0200S\x03", Reply(0, PumpStatus.STOPPED)),
    (b"DIR WDR\r", Request(None, "DIR", "WDR"), b"\x0200S\x03", Reply(0, PumpStatus.STOPPED)),
    (b"DIR\r", Request(None, "DIR"), b"\x0200SWDR\x03", Reply(0, PumpStatus.STOPPED, data="WDR")),
    (b"RUN\r", Request(None, "RUN"), b"\x0200W\x03", Reply(0, PumpStatus.WITHDRAWING)),
    (b"\r", Request(None, ""), b"\x0200W\x03", Reply(0, PumpStatus.WITHDRAWING)),
    (b"RAT 99999 UM\r", Request(None, "RAT", "99999UM"), b"\x0200S?OOR\x03",
     Reply(0, PumpStatus.STOPPED, error=ReplyError.OUT_OF_RANGE)),
    (b"DIA\r", Request(None, "DIA"), b"\x0200A?R\x03", Reply(0, None, alarm=Alarm.RESET)),
]


@pytest.mark.parametrize("request_bytes,req,reply_bytes,reply", EXCHANGES,
                         ids=[f"{e[0]!r}->{e[2]!r}" for e in EXCHANGES])
def test_exchange_vectors_both_sides(request_bytes: bytes, req: Request, reply_bytes: bytes, reply: Reply) -> None:
    # emulator side: parse the request, encode the reply
    assert ne.parse_request(request_bytes) == req
    assert ne.encode_reply(reply.address, reply.status, reply.data, alarm=reply.alarm, error=reply.error) == reply_bytes
    # driver side: encode the request (spaces are the client's own; the pump strips them), parse the reply
    assert ne.parse_request(ne.encode_request(req.command, req.data)) == req
    assert ne.parse_reply(reply_bytes) == reply


# §3.4 item 7: the public parser test vectors
PARSER_VECTORS = [
    (b"\x0200A?S\x03", Reply(0, None, alarm=Alarm.STALLED)),
    (b"\x0200P0.21MM\x03", Reply(0, PumpStatus.PAUSED, data="0.21MM")),
    (b"\x0200S\x03", Reply(0, PumpStatus.STOPPED)),
    (b"\x0200P?\x03", Reply(0, PumpStatus.PAUSED, error=ReplyError.NOT_RECOGNIZED)),
    (b"\x0200P?COM\x03", Reply(0, PumpStatus.PAUSED, error=ReplyError.COMMUNICATION)),
    (b"\x0200IWDR\x03", Reply(0, PumpStatus.INFUSING, data="WDR")),
]


@pytest.mark.parametrize("frame,reply", PARSER_VECTORS, ids=[repr(v[0]) for v in PARSER_VECTORS])
def test_parser_vectors_both_sides(frame: bytes, reply: Reply) -> None:
    assert ne.parse_reply(frame) == reply
    assert ne.encode_reply(reply.address, reply.status, reply.data, alarm=reply.alarm, error=reply.error) == frame


def test_the_pump_strips_spaces_and_control_characters_and_upper_cases() -> None:
    same = [b"DIA 14.43\r", b"DIA14.43\r", b"0 DIA 14.43\r", b"dia\t14.43\r"]
    parsed = [ne.parse_request(r) for r in same]
    assert parsed[0] == parsed[1] == parsed[3] == Request(None, "DIA", "14.43")
    assert parsed[2] == Request(0, "DIA", "14.43")
    assert ne.parse_request(b"*RUN\r") == Request("*", "RUN")
    assert ne.parse_request(b"12 vol ul\r") == Request(12, "VOL", "UL")
    assert ne.encode_request("DIA", "14.43", address=0) == b"0DIA14.43\r"


def test_numbers_four_digits_three_decimals() -> None:
    assert [ne.format_number(v) for v in (14.43, 1.5, 0.21, 1500, 0.001, 9999, 12.3456)] == \
        ["14.43", "1.5", "0.21", "1500", "0.001", "9999", "12.35"]
    assert [ne.format_reply_number(v) for v in (14.43, 0.21, 5, 150.26, 1500)] == \
        ["14.43", "0.210", "5.000", "150.3", "1500."]
    assert ne.parse_number("0.210") == 0.21 and ne.parse_number("1500.") == 1500.0
    for bad in ("99999", "1.2345", "", "1..2", "-1", "1e3"):
        with pytest.raises(ne.NewEraCodecError):
            ne.parse_number(bad)
    for bad in (-1.0, 10_000.0, 0.0001):
        with pytest.raises(ne.NewEraCodecError):
            ne.format_number(bad)


def test_typed_results() -> None:
    assert ne.parse_rate("0.210MM") == ne.Quantity(0.21, "MM")
    assert ne.parse_volume("5.000UL") == ne.Quantity(5.0, "UL")
    dis = ne.parse_dispensed("I0.125W1.500ML")
    assert (dis.infused_ul(), dis.withdrawn_ul()) == (125.0, 1500.0)
    version = ne.parse_version("NE1000V3.928")
    assert (version.model, version.major, version.minor, version.upgrade) == (1000, 3, 928, None)
    assert version.text() == "NE1000V3.928"
    assert ne.parse_version("NE500X2V1.0").upgrade == 2
    with pytest.raises(ne.NewEraCodecError):
        ne.parse_rate("0.210XX")


def test_unit_choice_keeps_precision() -> None:
    assert ne.choose_rate_units(1.5) == ("UM", "1.5")
    assert ne.choose_rate_units(0.05) == ("UM", "0.05")
    assert ne.choose_rate_units(0.0123) == ("UH", "0.738")
    assert ne.choose_rate_units(20_000) == ("MM", "20")
    assert ne.choose_volume_units(2.5) == ("UL", "2.5")
    assert ne.choose_volume_units(25_000) == ("ML", "25")


def test_safe_mode_saf0_packet() -> None:
    """NE-1000 manual §10.2.2: `02 08 'SAF0' 55 43 03` returns the pump to Basic mode."""
    assert ne.SAF0_PACKET == bytes([0x02, 0x08]) + b"SAF0" + bytes([0x55, 0x43, 0x03])
    assert ne.parse_safe(ne.SAF0_PACKET) == b"SAF0"
    corrupted = ne.SAF0_PACKET[:3] + b"B" + ne.SAF0_PACKET[4:]
    with pytest.raises(ne.NewEraCodecError, match="CRC"):
        ne.parse_safe(corrupted)


@pytest.mark.parametrize("bad", [b"", b"\x02\x03", b"\x0200\x03", b"\x0200Z\x03", b"\x0200A?Q\x03",
                                 b"\x0200S?XYZ\x03", b"\x0200S", b"\x02AAS\x03", b"\x0200S\x01\x03"])
def test_malformed_replies_are_clean_errors(bad: bytes) -> None:
    with pytest.raises(ne.NewEraCodecError):
        ne.parse_reply(bad)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=30))
def test_any_bytes_parse_or_fail_cleanly(data: bytes) -> None:
    for parse in (ne.parse_reply, ne.parse_request, ne.parse_safe):
        try:
            result = parse(data)
        except ne.NewEraCodecError:
            continue
        assert isinstance(result, (Reply, Request, bytes))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 99), st.sampled_from(list(PumpStatus)), st.text("0123456789.ABCDEFGHIJKLMNOPQRSTUVWXYZ", max_size=12))
def test_reply_round_trip(address: int, status: PumpStatus, data: str) -> None:
    if data.startswith("?"):
        return
    assert ne.parse_reply(ne.encode_reply(address, status, data)) == Reply(address, status, data=data)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=20))
def test_safe_round_trip(payload: bytes) -> None:
    assert ne.parse_safe(ne.encode_safe(payload)) == payload


@settings(max_examples=200, deadline=None)
@given(st.floats(0.001, 9999.0))
def test_number_text_is_valid_and_close(value: float) -> None:
    text = ne.format_number(value)
    assert abs(ne.parse_number(text) - value) <= max(0.0005, value * 6e-4) + 0.5 * (value >= 1000)


def test_non_ascii_digits_are_no_numbers() -> None:
    from protocols import newera

    for parse, text in ((newera.parse_number, "١٢"), (newera.parse_rate, "١٢MM"), (newera.parse_volume, "٥UL"),
                        (newera.parse_dispensed, "I١W٢UL"), (newera.parse_version, "NE١٠٠٠V3.928"),
                        (newera.parse_reply_text, "٠٠S")):
        with pytest.raises(newera.NewEraCodecError):
            parse(text)


def test_two_letter_commands_of_the_table_are_split_from_their_data() -> None:
    from protocols import newera

    assert newera.parse_request(b"AL 1\r") == newera.Request(address=None, command="AL", data="1")
    assert newera.parse_request(b"0 IN 2\r") == newera.Request(address=0, command="IN", data="2")
    assert newera.parse_request(b"TRG LE\r").command == "TRG"
    assert newera.parse_request(b"LN\r").command == "LN"
    assert newera.encode_request("AL", "1") == b"AL1\r"
    with pytest.raises(newera.NewEraCodecError):
        newera.parse_request(b"QQ\r")

"""MVP 2001 codec: the literal exchanges of design/protocols.md §2.4, both sides, and fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import mvp2001 as mvp
from protocols.mvp2001 import Ack, Banner, Reply, Request, Status

# (wire bytes as the client sends them, node(s), command, argument) -- §2.4 items 1-3, 6-8
REQUESTS = [
    (b"2 en\r\n", (2,), "EN", None),
    (b"2 lr 992360\r\n", (2,), "LR", "992360"),
    (b"2 sp 1000\r\n", (2,), "SP", "1000"),
    (b"2 ac 25\r\n", (2,), "AC", "25"),
    (b"2 m\r\n", (2,), "M", None),
    (b"2 la 0\r\n", (2,), "LA", "0"),
    (b"2 v -1000\r\n", (2,), "V", "-1000"),
    (b"2 pos\r\n", (2,), "POS", None),
    (b"2 st\r\n", (2,), "ST", None),
    (b"2 ho\r\n", (2,), "HO", None),
    (b"2 rn\r\n", (2,), "RN", None),
    (b"1 LP 0\r", (1,), "LP", "0"),
    (b"1 HO\r", (1,), "HO", None),
    (b"1 SR\r", (1,), "SR", None),
    (b"1 V 0\r", (1,), "V", "0"),
    (b"1 EN\r", (1,), "EN", None),
    (b"1 LL -\r", (1,), "LL", "-"),
    (b"1 LL\r", (1,), "LL", None),
    (b"1 AB\r", (1,), "AB", None),
    (b"1,2 sr 500\r\n", (1, 2), "SR", "500"),
    (b"4 la 500000\r", (4,), "LA", "500000"),
    (b"0 en\r", (0,), "EN", None),
]


@pytest.mark.parametrize("wire,nodes,command,argument", REQUESTS, ids=[r[0].decode().strip() for r in REQUESTS])
def test_request_vectors_both_sides(wire: bytes, nodes: tuple[int, ...], command: str, argument: str | None) -> None:
    # emulator side
    assert mvp.parse_request(wire) == Request(nodes, command, argument)
    # driver side: the Siskiyou client's lower case + CRLF, EPICS's upper case + CR
    lower = not wire.split(b" ")[1][:1].isupper()
    terminator = mvp.CRLF if wire.endswith(b"\r\n") else mvp.CR
    assert mvp.encode_request(nodes, command, argument, terminator=terminator, lower=lower) == wire


# (reply body, node, value, digits) -- §2.4 items 4, 5, 7 and the manual's examples
REPLIES = [
    (b"0001 01F4", 1, 500, 4),
    (b"0002 0001E240", 2, 123456, 8),
    (b"0002 000A", 2, 0x000A, 4),
    (b"0004 010A", 4, 0x010A, 4),
    (b"0001 FFFFFC18", 1, -1000, 8),
    (b"0001 FFBFE9C0", 1, -4_200_000, 8),
    (b"0001 00401640", 1, 4_200_000, 8),
]


@pytest.mark.parametrize("body,node,value,digits", REPLIES, ids=[r[0].decode() for r in REPLIES])
def test_reply_vectors_both_sides(body: bytes, node: int, value: int, digits: int) -> None:
    assert mvp.encode_reply(node, value, digits) == body
    assert mvp.parse_reply(body) == Reply(node, value, digits)
    assert mvp.parse_reply(mvp.frame_reply(body), digits) == Reply(node, value, digits)


def test_status_bits_as_the_manual_names_them() -> None:
    faq = Status(mvp.parse_reply(b"0004 010A").value)  # FAQ p.39
    assert faq == Status.IN_POSITION | Status.ANALOG_INPUT | Status.DRIVE_DISABLED
    assert Status.MOVE_IN_PROGRESS == 0x1 and Status.POSITIVE_LIMIT == 0x2000
    assert Status.NEGATIVE_LIMIT == 0x8000 and Status.DRIVE_DISABLED == 0x100
    assert Status.RANGE_LIMIT == 0x200 and Status.FOLLOWING_ERROR == 0x80


def test_echo_and_leading_terminator_framing() -> None:
    """§2.2's byte stream for `2 pos`: echo, then CRLF, then the reply and CRLF."""
    request = mvp.encode_request(2, "pos")
    stream = request + mvp.frame_reply(b"0002 0001E240")
    assert stream == b"2 pos\r\n\r\n0002 0001E240\r\n"
    assert mvp.extract_reply(stream, request) == (b"0002 0001E240", b"")
    assert mvp.extract_reply(b"0002 000A\r\nrest", echo=False, leading_terminator=False) == (b"0002 000A", b"rest")
    with pytest.raises(mvp.MVPCodecError):
        mvp.extract_reply(b"\r\n0002 000A\r\n", request)  # echo missing
    with pytest.raises(mvp.MVPCodecError):
        mvp.extract_reply(request + b"0002 000A\r\n", request)  # leading terminator missing


def test_ok_acknowledgement_and_banner() -> None:
    assert mvp.encode_ok() == b"\r\nok\r\n"
    assert mvp.parse_reply(mvp.encode_ok()) == Ack()
    assert mvp.parse_reply(b"MVP2001 READY\r\n") == Banner()


@pytest.mark.parametrize("bad", [b"", b"pos", b"x pos", b"2 p0s", b"2 la 1 2", b"999 st", b"2 st\xff", b"2,,3 st"])
def test_malformed_requests_are_clean_errors(bad: bytes) -> None:
    with pytest.raises(mvp.MVPCodecError):
        mvp.parse_request(bad)


@pytest.mark.parametrize("bad", [b"", b"0002", b"0002 01", b"0002 0001E24", b"000G 0001", b"2 pos"])
def test_malformed_replies_are_clean_errors(bad: bytes) -> None:
    with pytest.raises(mvp.MVPCodecError):
        mvp.parse_reply(bad)


def test_encoder_refuses_bad_input_naming_it() -> None:
    with pytest.raises(mvp.MVPCodecError, match="node"):
        mvp.encode_request(300, "pos")
    with pytest.raises(mvp.MVPCodecError, match="command"):
        mvp.encode_request(2, "po s")
    with pytest.raises(mvp.MVPCodecError, match="argument"):
        mvp.encode_request(2, "la", "1 2")
    with pytest.raises(mvp.MVPCodecError, match="fit"):
        mvp.encode_reply(2, 1 << 16, 4)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_any_bytes_parse_or_fail_cleanly(data: bytes) -> None:
    for parse in (mvp.parse_request, mvp.parse_reply):
        try:
            result = parse(data)
        except mvp.MVPCodecError:
            continue
        assert isinstance(result, (Request, Reply, Ack, Banner))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 0xFFFF), st.sampled_from([4, 8]), st.data())
def test_reply_round_trip(node: int, digits: int, data: st.DataObject) -> None:
    bits = digits * 4
    value = data.draw(st.integers(-(1 << (bits - 1)), (1 << (bits - 1)) - 1))
    assert mvp.parse_reply(mvp.encode_reply(node, value, digits), digits) == Reply(node, value, digits)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 254), min_size=1, max_size=4), st.sampled_from(["pos", "LA", "sp", "V"]),
       st.one_of(st.none(), st.integers(-(2**31), 2**31 - 1)))
def test_request_round_trip(nodes: list[int], command: str, argument: int | None) -> None:
    wire = mvp.encode_request(nodes, command, argument)
    req = mvp.parse_request(wire)
    assert req.nodes == tuple(nodes) and req.command == command.upper()
    assert req.argument == (None if argument is None else str(argument))

"""MicroMo MVP 2001 ASCII protocol (the nodes inside a Siskiyou MC-2000): a pure codec, both directions.

Requests are `<node> <CMD> [arg]` plus CR (CRLF accepted); node 0 addresses every
node and a comma list (`1,2 sr 500`) several. Commands are case-insensitive.
Replies are `NNNN XXXX` (16-bit values) or `NNNN XXXXXXXX` (32-bit, two's
complement), in hex, ending in CRLF. Two framing details are switches
(design/protocols.md §2.2), both on by default:

- echo: the controller repeats each request line back before anything else;
- leading terminator: each reply is preceded by CRLF (`\\r\\n0002 0001E240\\r\\n`).

Set commands are silent unless the node was told `OK 1`, after which it answers
`ok` [INFERRED: the text of the acknowledgement line; the manual says only "ok"].

Driver side: `encode_request`, `parse_reply`, `extract_reply`. Emulator side:
`parse_request`, `encode_reply`, `frame_reply`, `encode_ok`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntFlag

CR = b"\r"
CRLF = b"\r\n"
BANNER = b"MVP2001 READY"
"""Power-up message (manual FAQ p.38); its framing is unknown, so it is sent like a reply."""
ACK = b"ok"
"""The acknowledgement a node sends to accepted commands after `OK 1` [INFERRED text]."""
MAX_NODE = 254
"""Highest node address accepted by this codec [INFERRED bound]."""
BROADCAST = 0


class MVPCodecError(ValueError):
    """Bytes that are not a well-formed MVP 2001 request or reply (says what and where)."""


class Status(IntFlag):
    """The 16-bit `ST` word (manual p.15)."""

    MOVE_IN_PROGRESS = 1 << 0
    IN_POSITION = 1 << 1
    VELOCITY_MODE = 1 << 2
    ANALOG_INPUT = 1 << 3
    """Analog-input logic state; always 1 when ANM = 0."""
    TRAJECTORY_PERCENT = 1 << 4
    DEVICENET_ACTIVE = 1 << 5
    DEVICENET_ERROR = 1 << 6
    FOLLOWING_ERROR = 1 << 7
    DRIVE_DISABLED = 1 << 8
    RANGE_LIMIT = 1 << 9
    LOCAL_MODE = 1 << 10
    E_STOP = 1 << 11
    EXTERNAL_EVENT_1 = 1 << 12
    POSITIVE_LIMIT = 1 << 13
    EXTERNAL_EVENT_2 = 1 << 14
    NEGATIVE_LIMIT = 1 << 15


# Width of a query's reply value in hex digits. ST, SR (16-bit) and POS, LL (32-bit) are
# [CERTAIN] (EPICS parses them so); the others follow the same rule by their range [INFERRED].
VALUE_DIGITS: dict[str, int] = {
    "ST": 4, "SR": 4, "SP": 4, "AC": 4, "DC": 4, "OK": 4, "ERR": 4, "SD": 4, "AA": 4, "SA": 4,
    "POS": 8, "LL": 8, "LA": 8, "LR": 8, "V": 8, "POR": 4, "I": 4, "DER": 4,
}


@dataclass(frozen=True)
class Request:
    """One request line: the addressed nodes (0 = all), the command (upper case) and its raw argument."""

    nodes: tuple[int, ...]
    command: str
    argument: str | None = None

    @property
    def is_query(self) -> bool:
        """A command without an argument reports its present setting (manual p.23)."""
        return self.argument is None

    def int_argument(self) -> int:
        """The argument as a signed decimal integer; MVPCodecError if it is none or not one."""
        if self.argument is None or not _INT.fullmatch(self.argument):
            raise MVPCodecError(f"{self.command}: expected an integer argument, got {self.argument!r}")
        return int(self.argument)


@dataclass(frozen=True)
class Reply:
    """One reply line: the responding node and its value (signed by the value's width)."""

    node: int
    value: int
    digits: int


@dataclass(frozen=True)
class Ack:
    """An `ok` acknowledgement (only after `OK 1`)."""


@dataclass(frozen=True)
class Banner:
    """The power-up `MVP2001 READY` message."""


_INT = re.compile(r"[+-]?\d{1,10}")
_NODES = re.compile(r"\d{1,3}(,\d{1,3})*")
_COMMAND = re.compile(r"[A-Za-z]{1,4}")
_REPLY = re.compile(rb"([0-9A-Fa-f]{4}) ([0-9A-Fa-f]{4}|[0-9A-Fa-f]{8})")


# -- driver side -------------------------------------------------------------


def encode_request(nodes: int | tuple[int, ...] | list[int], command: str, argument: int | str | None = None,
                   *, terminator: bytes = CRLF, lower: bool = True) -> bytes:
    """`2 pos\\r\\n`, `1,2 sr 500\\r\\n`: what a host sends. Lower case as the Siskiyou client sends it."""
    node_list = (nodes,) if isinstance(nodes, int) else tuple(nodes)
    if not node_list:
        raise MVPCodecError("encode_request: no node given")
    for node in node_list:
        if not isinstance(node, int) or not 0 <= node <= MAX_NODE:
            raise MVPCodecError(f"encode_request: node must be 0..{MAX_NODE}, got {node!r}")
    if not _COMMAND.fullmatch(command):
        raise MVPCodecError(f"encode_request: command must be 1-4 letters, got {command!r}")
    if terminator not in (CR, CRLF):
        raise MVPCodecError(f"encode_request: terminator must be CR or CRLF, got {terminator!r}")
    text = ",".join(str(n) for n in node_list) + " " + (command.lower() if lower else command.upper())
    if argument is not None:
        arg = str(argument)
        if not arg or any(c.isspace() for c in arg) or not arg.isascii():
            raise MVPCodecError(f"encode_request: bad argument {argument!r} for {command}")
        text += " " + arg
    return text.encode("ascii") + terminator


def parse_reply(line: bytes, digits: int | None = None) -> Reply | Ack | Banner:
    """A reply line (terminators and surrounding whitespace ignored) as a typed value.

    `digits` (4 or 8), if given, is the width expected; the value is read as two's
    complement of that width (`FFFFFFFF` -> -1).
    """
    body = line.strip(b"\r\n \x00")
    if body.lower() == ACK:
        return Ack()
    if body == BANNER:
        return Banner()
    match = _REPLY.fullmatch(body)
    if not match:
        raise MVPCodecError(f"not an MVP 2001 reply: {line!r} (expected 'NNNN XXXX' or 'NNNN XXXXXXXX')")
    node = int(match.group(1), 16)
    width = len(match.group(2))
    if digits is not None and width != digits:
        raise MVPCodecError(f"reply {line!r} has {width} hex digits, expected {digits}")
    raw = int(match.group(2), 16)
    bits = width * 4
    value = raw - (1 << bits) if raw >= 1 << (bits - 1) else raw
    return Reply(node=node, value=value, digits=width)


def extract_reply(stream: bytes, request: bytes | None = None, *, echo: bool = True,
                  leading_terminator: bool = True) -> tuple[bytes, bytes]:
    """Split what a query brought back into (reply line without terminators, bytes left over).

    With `echo`, the stream must begin with `request`; with `leading_terminator`, the
    reply must be preceded by CRLF. MVPCodecError when the stream is not so framed.
    """
    rest = stream
    if echo:
        if request is None:
            raise MVPCodecError("extract_reply: echo expected but no request given")
        if not rest.startswith(request):
            raise MVPCodecError(f"expected the echo {request!r}, got {stream[:len(request)]!r}")
        rest = rest[len(request):]
    if leading_terminator:
        if not rest.startswith(CRLF):
            raise MVPCodecError(f"expected the reply's leading CRLF, got {rest[:2]!r}")
        rest = rest[2:]
    end = rest.find(CRLF)
    if end < 0:
        raise MVPCodecError(f"reply not terminated by CRLF: {rest!r}")
    return rest[:end], rest[end + 2:]


# -- emulator side -----------------------------------------------------------


def parse_request(line: bytes) -> Request:
    """One received line (terminator optional) as a Request; MVPCodecError if malformed."""
    try:
        text = line.rstrip(b"\r\n").decode("ascii")
    except UnicodeDecodeError as exc:
        raise MVPCodecError(f"request is not ASCII: {line!r}") from exc
    fields = text.split()
    if len(fields) < 2:
        raise MVPCodecError(f"request needs '<node> <command>': {line!r}")
    if len(fields) > 3:
        raise MVPCodecError(f"request has more than one argument: {line!r}")
    node_field, command = fields[0], fields[1]
    if not _NODES.fullmatch(node_field):
        raise MVPCodecError(f"bad node field {node_field!r} in {line!r}")
    nodes = tuple(int(n) for n in node_field.split(","))
    if any(n > MAX_NODE for n in nodes):
        raise MVPCodecError(f"node out of range 0..{MAX_NODE} in {line!r}")
    if not _COMMAND.fullmatch(command):
        raise MVPCodecError(f"bad command {command!r} in {line!r}")
    argument = fields[2] if len(fields) == 3 else None
    return Request(nodes=nodes, command=command.upper(), argument=argument)


def encode_reply(node: int, value: int, digits: int = 4) -> bytes:
    """`0002 0001E240`: the reply body, without terminators; negative values in two's complement."""
    if digits not in (4, 8):
        raise MVPCodecError(f"encode_reply: digits must be 4 or 8, got {digits}")
    if not 0 <= node <= 0xFFFF:
        raise MVPCodecError(f"encode_reply: node out of range: {node}")
    bits = digits * 4
    if not -(1 << (bits - 1)) <= value < (1 << bits):
        raise MVPCodecError(f"encode_reply: value {value} does not fit {bits} bits")
    return b"%04X %0*X" % (node, digits, value & ((1 << bits) - 1))


def frame_reply(body: bytes, *, leading_terminator: bool = True) -> bytes:
    """The bytes on the wire for one reply line: `\\r\\n` + body + `\\r\\n` (or without the first CRLF)."""
    return (CRLF if leading_terminator else b"") + body + CRLF


def encode_ok(*, leading_terminator: bool = True) -> bytes:
    """The acknowledgement line a node sends after `OK 1` [INFERRED framing: like a reply]."""
    return frame_reply(ACK, leading_terminator=leading_terminator)


def value_digits(command: str) -> int:
    """How many hex digits the reply to a query of `command` carries (4 unless known to be 32-bit)."""
    return VALUE_DIGITS.get(command.upper(), 4)

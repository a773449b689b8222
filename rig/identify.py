"""What answers on a serial port, told from the device's own replies to queries.

`orient check` asks each port of a rig file what is there before anything moves: a
Prior ProScan answers `VERSION` with three digits and `?` with its `PROSCAN
INFORMATION` block (which names the stage and the focus drive); an MC-2000's MVP 2001
nodes answer `n st` with `000n xxxx`, with or without the echo of the request and the
leading CRLF (the controller's two framing switches), and `n ll` / `n ll -` with the
software travel limits the engineer programmed; a New Era NE-1000 answers `VER` with its
model (`NE1000V3.928`) and `DIA` with the syringe diameter it is set to.

Only queries go out, at any baud rate tried (a wrong speed garbles both ways, so each
rate is tried in turn, the rig file's first): nothing here moves, sets or zeroes a
device (tests/test_check.py reads the bytes on the wire to hold that). The probes of the
other two languages are harmless to each device: unknown to it, they are refused
(`E,5`, `?`) or ignored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable, Iterable

from protocols import mvp2001 as mvp
from protocols import newera as ne
from protocols import prior as P

from .clock import Clock, WallClock
from .errors import DeviceTimeout
from .transport import SerialTransport

BAUD_RATES = (9600, 19200, 38400, 57600, 115200)
"""The rates the three controllers can be set to (ProScan `BAUD`, MVP DIP switches, NE-1000 menu)."""

PROSCAN, MC2000, NE1000 = "proscan", "mc2000", "ne1000"
KIND_NAMES = {PROSCAN: "a Prior ProScan", MC2000: "a Siskiyou MC-2000 (MVP 2001 nodes)",
              NE1000: "a New Era NE-1000 pump"}

_MVP_REPLY = re.compile(rb"([0-9A-Fa-f]{4}) ([0-9A-Fa-f]{4}|[0-9A-Fa-f]{8})\r\n")
_PROSCAN_VERSION = re.compile(rb"(?:^|\r)(\d{3})\r")


@dataclass(frozen=True)
class ProScanIdentity:
    """A Prior ProScan: firmware version, the stage and focus drive it reports, its travel."""

    port: str
    baudrate: int
    version: str
    stage: str | None
    focus: str  # the focus drive's name, "NONE" when none is fitted
    size_x_mm: float | None
    size_y_mm: float | None
    kind: str = PROSCAN

    @property
    def focus_fitted(self) -> bool:
        return self.focus.upper() not in ("", "NONE")

    def describe(self) -> str:
        focus = f"focus drive {self.focus}" if self.focus_fitted else "no focus drive"
        size = f" ({self.size_x_mm:g} x {self.size_y_mm:g} mm)" if self.size_x_mm and self.size_y_mm else ""
        return f"Prior ProScan, VERSION {self.version}, stage {self.stage or '?'}{size}, {focus}, {self.baudrate} baud"


@dataclass(frozen=True)
class MC2000Identity:
    """An MC-2000's MVP 2001 nodes: which answer, the framing switches, each node's travel limits."""

    port: str
    baudrate: int
    echo: bool
    leading_terminator: bool
    nodes: tuple[int, ...]  # the nodes asked that answered
    travel_counts: dict[int, tuple[int, int]] = field(default_factory=dict)  # node -> (LL -, LL)
    kind: str = MC2000

    def describe(self) -> str:
        nodes = ",".join(str(n) for n in self.nodes) or "none"
        return (f"Siskiyou MC-2000, nodes {nodes}, echo {'on' if self.echo else 'off'}, leading CRLF "
                f"{'on' if self.leading_terminator else 'off'}, {self.baudrate} baud")


@dataclass(frozen=True)
class PumpIdentity:
    """A New Era pump: its model and firmware, address, and the syringe diameter it is set to."""

    port: str
    baudrate: int
    version: str
    address: int
    diameter_mm: float | None
    kind: str = NE1000

    def describe(self) -> str:
        dia = f"syringe {self.diameter_mm:g} mm" if self.diameter_mm is not None else "syringe ?"
        return f"New Era {self.version}, address {self.address}, {dia}, {self.baudrate} baud"


Identity = ProScanIdentity | MC2000Identity | PumpIdentity


# -- one exchange ------------------------------------------------------------------


def _collect(t: SerialTransport, request: bytes, done: Callable[[bytes], bool], timeout_s: float) -> bytes:
    """Send one query and gather what comes back until `done(data)` or the timeout (no raise)."""
    t.discard_input()
    t.write(request)
    data = b""
    deadline = t.clock.now() + timeout_s
    while not done(data):
        remaining = deadline - t.clock.now()
        if remaining <= 0:
            break
        try:
            data += t.read_exact(1, timeout_s=remaining)
        except DeviceTimeout:
            break
        data += t.read_available()
    return data


def _settle_line(t: SerialTransport, settle_s: float) -> None:
    """End whatever a garbled earlier probe left in the device's line buffer (a bare CR is a
    query to all three), and drop what it answers."""
    t.discard_input()
    t.write(b"\r")
    t.clock.sleep(settle_s)
    t.discard_input()


# -- the three languages -----------------------------------------------------------


def _lines(data: bytes) -> list[bytes]:
    return [line for line in data.split(b"\r") if line]


def probe_proscan(t: SerialTransport, timeout_s: float, follow_s: float | None = None) -> ProScanIdentity | None:
    """`VERSION` (three digits), then the `?` block (stage, focus) and the `STAGE` block (travel).

    `timeout_s` waits for the first reply; `follow_s` (default the same) for the rest, once
    the device has answered as a ProScan."""
    follow_s = timeout_s if follow_s is None else follow_s
    reply = _collect(t, P.encode_command("VERSION"), lambda d: bool(_PROSCAN_VERSION.search(d)), timeout_s)
    match = _PROSCAN_VERSION.search(reply)
    if match is None:
        return None
    version = match.group(1).decode()
    block_done = lambda d: d.endswith(b"END\r")  # noqa: E731
    info = _collect(t, P.encode_command("?"), block_done, follow_s)
    try:
        body = P.parse_info(_lines(info))
    except P.PriorParseError:
        return None  # three digits, but no PROSCAN INFORMATION: not a ProScan
    if isinstance(body, P.ErrorReply):
        return None
    pairs = dict(P.parse_key_values(body))
    stage_block = _collect(t, P.encode_command("STAGE"), block_done, follow_s)
    size_x = size_y = None
    try:
        stage = P.parse_stage_info(_lines(stage_block))
        if not isinstance(stage, P.ErrorReply):
            size_x, size_y = _mm(stage.get("SIZE_X")), _mm(stage.get("SIZE_Y"))
    except P.PriorParseError:
        pass
    return ProScanIdentity(t.url, t.baudrate, version, pairs.get("STAGE"), pairs.get("FOCUS", "NONE"),
                           size_x, size_y)


def _mm(text: str | None) -> float | None:
    match = re.fullmatch(r"([\d.]+)\s*MM", (text or "").strip().upper())
    return float(match.group(1)) if match else None


def _mvp_query(t: SerialTransport, node: int, command: str, argument: str | None,
               timeout_s: float) -> tuple[bytes, bytes]:
    """One MVP query: (the request sent, what came back)."""
    request = mvp.encode_request(node, command, argument)
    return request, _collect(t, request, lambda d: bool(_MVP_REPLY.search(d)), timeout_s)


def probe_mc2000(t: SerialTransport, nodes: Iterable[int], timeout_s: float,
                 follow_s: float | None = None) -> MC2000Identity | None:
    """`n st` to each node (who answers, and the framing around the reply), then `n ll` and `n ll -`.

    `timeout_s` waits for the first node; `follow_s` (default the same) for the others and
    the limits, once a node has answered."""
    follow_s = timeout_s if follow_s is None else follow_s
    answering: list[int] = []
    framing: tuple[bool, bool] | None = None
    for node in nodes:
        request, reply = _mvp_query(t, node, "st", None, timeout_s if framing is None else follow_s)
        match = _MVP_REPLY.search(reply)
        if match is None or int(match.group(1), 16) != node:
            continue
        answering.append(node)
        if framing is None:
            # what came before the reply: the echo of the request (or not), then CRLF (or not);
            # a stray byte ahead of them (a late echo of the line-settling CR) changes neither
            before = reply[:match.start()]
            at = before.find(request)
            echo = at >= 0
            framing = (echo, before[at + len(request) if echo else 0:].endswith(mvp.CRLF))
    if framing is None:
        return None
    travel: dict[int, tuple[int, int]] = {}
    for node in answering:
        values = []
        for argument in ("-", None):
            _, reply = _mvp_query(t, node, "ll", argument, follow_s)
            match = _MVP_REPLY.search(reply)
            if match is not None:
                values.append(mvp.parse_reply(match.group(0), digits=8).value)  # type: ignore[union-attr]
        if len(values) == 2:
            travel[node] = (values[0], values[1])
    return MC2000Identity(t.url, t.baudrate, framing[0], framing[1], tuple(answering), travel)


def _pump_query(t: SerialTransport, command: str, timeout_s: float) -> ne.Reply | None:
    """One pump query; the power-up reset alarm (`A?R`, which the query acknowledges) is asked past."""
    for _ in range(2):
        data = _collect(t, ne.encode_request(command), lambda d: bytes([ne.ETX]) in d, timeout_s)
        start, end = data.find(bytes([ne.STX])), data.find(bytes([ne.ETX]))
        if start < 0 or end < start:
            return None
        try:
            reply = ne.parse_reply(data[start:end + 1])
        except ne.NewEraCodecError:
            return None
        if reply.alarm is None:
            return reply
    return None


def probe_ne1000(t: SerialTransport, timeout_s: float, follow_s: float | None = None) -> PumpIdentity | None:
    """`VER` (the model and firmware), then `DIA` (the syringe diameter it is set to); `follow_s`
    (default `timeout_s`) waits for `DIA`, once the device has answered as a pump."""
    follow_s = timeout_s if follow_s is None else follow_s
    reply = _pump_query(t, "VER", timeout_s)
    if reply is None or reply.error is not None:
        return None
    try:
        ne.parse_version(reply.data)
    except ne.NewEraCodecError:
        return None
    dia = _pump_query(t, "DIA", follow_s)
    diameter = None
    if dia is not None and dia.error is None:
        try:
            diameter = ne.parse_number(dia.data)
        except ne.NewEraCodecError:
            pass
    return PumpIdentity(t.url, t.baudrate, reply.data, reply.address, diameter)


# -- a port ------------------------------------------------------------------------


def identify_port(
    url: str,
    *,
    expect: str | None = None,
    baudrate: int | None = None,
    nodes: Iterable[int] = (1, 2, 3, 4),
    clock: Clock | None = None,
    timeout_s: float = 0.3,
    expected_timeout_s: float = 1.0,
    settle_s: float = 0.05,
) -> Identity | None:
    """What answers on `url`, or None if nothing does at any rate.

    The expected kind and rate (the rig file's) are tried first, waiting `expected_timeout_s`
    for the first reply, so a rig that is right is checked in one pass even on a slow line;
    the other kinds and rates wait `timeout_s`; once a device has answered, its other
    queries wait `expected_timeout_s`. Raises `PortLost` if the port cannot be opened at all.
    """
    clock = clock or WallClock()
    nodes = tuple(nodes)
    follow = expected_timeout_s
    probes: dict[str, Callable[[SerialTransport, float], Identity | None]] = {
        PROSCAN: lambda t, first: probe_proscan(t, first, follow),
        NE1000: lambda t, first: probe_ne1000(t, first, follow),
        MC2000: lambda t, first: probe_mc2000(t, nodes, first, follow),
    }
    order = sorted(probes, key=lambda kind: kind != expect)
    rates = sorted(BAUD_RATES, key=lambda rate: rate != baudrate)
    if baudrate is not None and baudrate not in rates:
        rates.insert(0, baudrate)
    for rate in rates:
        with SerialTransport(url, name=url, baudrate=rate, clock=clock, timeout_s=timeout_s) as t:
            _settle_line(t, settle_s)
            for kind in order:
                expected = kind == expect and rate == baudrate
                found = probes[kind](t, expected_timeout_s if expected else timeout_s)
                if found is not None:
                    return found
    return None

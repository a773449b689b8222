"""New Era NE-1000 family syringe pump, Basic-mode RS-232 protocol: a pure codec, both directions.

Request: `[<address>]<command>[<data>]<CR>`; the pump strips every space and control
character and upper-cases what is left, so `DIA 14.43`, `dia14.43` and `0 DIA 14.43`
are the same request. An empty request is a status query.

Reply: `<STX><address: 2 digits><status>[<data>]<ETX>`, no CR. The status is a prompt
letter (`PumpStatus`), or `A` followed by `?` and an alarm letter (`Alarm`). A command
error (`ReplyError`) follows the status letter as `?`, `?NA`, `?OOR`, `?COM` or `?IGN`.

Safe mode wraps a payload as `<STX><len><payload><CRC16-CCITT hi><lo><ETX>` where
`len` counts itself, the payload, the CRC and the ETX (so `SAF0` gives
`02 08 'SAF0' 55 43 03`, NE-1000 manual §10.2.2).

Numbers carry at most 4 digits and a decimal point, at most 3 digits after it.
"""

from __future__ import annotations

import binascii
import re
from dataclasses import dataclass
from enum import Enum

STX = 0x02
ETX = 0x03
CR = b"\r"
MAX_ADDRESS = 99
BROADCAST = "*"


class NewEraCodecError(ValueError):
    """Bytes or values that are not well-formed in the New Era protocol (says what and where)."""


class PumpStatus(str, Enum):
    """The prompt letter of a reply."""

    INFUSING = "I"
    WITHDRAWING = "W"
    STOPPED = "S"
    PAUSED = "P"
    PAUSE_PHASE = "T"
    USER_WAIT = "U"
    PURGING = "X"

    @property
    def pumping(self) -> bool:
        return self in (PumpStatus.INFUSING, PumpStatus.WITHDRAWING, PumpStatus.PURGING)


class Alarm(str, Enum):
    """The letter after `A?`: why the pump raised an alarm (acknowledged by the next valid command)."""

    RESET = "R"
    STALLED = "S"
    SAFE_TIMEOUT = "T"
    PROGRAM_ERROR = "E"
    PHASE_OUT_OF_RANGE = "O"


class ReplyError(str, Enum):
    """A command error, as it follows the status letter."""

    NOT_RECOGNIZED = "?"
    NOT_APPLICABLE = "?NA"
    OUT_OF_RANGE = "?OOR"
    COMMUNICATION = "?COM"
    IGNORED = "?IGN"

    @property
    def text(self) -> str:
        return _ERROR_TEXT[self]


_ERROR_TEXT = {
    ReplyError.NOT_RECOGNIZED: "command not recognized",
    ReplyError.NOT_APPLICABLE: "command not applicable now",
    ReplyError.OUT_OF_RANGE: "data out of range",
    ReplyError.COMMUNICATION: "invalid communications packet",
    ReplyError.IGNORED: "command ignored (a new phase started)",
}

ALARM_TEXT = {
    Alarm.RESET: "pump was reset (power interrupted)",
    Alarm.STALLED: "pumping motor stalled",
    Alarm.SAFE_TIMEOUT: "safe-mode communications timeout",
    Alarm.PROGRAM_ERROR: "pumping program error",
    Alarm.PHASE_OUT_OF_RANGE: "pumping program phase out of range",
}

RATE_UNITS_UL_MIN = {"UM": 1.0, "MM": 1000.0, "UH": 1.0 / 60.0, "MH": 1000.0 / 60.0}
"""Rate units and their size in µL/min."""
VOLUME_UNITS_UL = {"UL": 1.0, "ML": 1000.0}
"""Volume units and their size in µL."""
DIRECTIONS = ("INF", "WDR", "REV")


@dataclass(frozen=True)
class Request:
    """A request as the pump reads it: address (None if none, `*` for all), command, data."""

    address: int | str | None
    command: str
    data: str = ""


@dataclass(frozen=True)
class Reply:
    """A reply: address, status (None for an alarm), alarm, command error, data."""

    address: int
    status: PumpStatus | None
    alarm: Alarm | None = None
    error: ReplyError | None = None
    data: str = ""


@dataclass(frozen=True)
class Quantity:
    """A number with its units (`0.210MM` -> 0.21, "MM")."""

    value: float
    units: str


@dataclass(frozen=True)
class Dispensed:
    """`DIS`: volumes infused and withdrawn, in `units`."""

    infused: float
    withdrawn: float
    units: str

    def infused_ul(self) -> float:
        return self.infused * VOLUME_UNITS_UL[self.units]

    def withdrawn_ul(self) -> float:
        return self.withdrawn * VOLUME_UNITS_UL[self.units]


@dataclass(frozen=True)
class Version:
    """`VER`: `NE1000V3.928` -> model 1000, firmware 3.928 (upgrade letter X with an optional number)."""

    model: int
    major: int
    minor: int
    upgrade: int | None = None

    def text(self) -> str:
        up = "" if self.upgrade is None else ("X" if self.upgrade == 0 else f"X{self.upgrade}")
        return f"NE{self.model}{up}V{self.major}.{self.minor}"


# -- numbers -------------------------------------------------------------------

_NUMBER = re.compile(r"[0-9]+(\.[0-9]*)?|\.[0-9]+")  # ASCII digits only: "١٢" is no number


def format_number(value: float) -> str:
    """A host-side number: the shortest text with at most 4 digits (and at most 3 decimals)
    that is nearest to `value`. NewEraCodecError if it is negative, too large or rounds to 0
    while not being 0."""
    if value != value or value < 0:
        raise NewEraCodecError(f"number must be a finite value >= 0, got {value!r}")
    if value >= 9999.5:
        raise NewEraCodecError(f"number {value!r} does not fit 4 digits")
    for decimals in (3, 2, 1, 0):
        text = f"{value:.{decimals}f}"
        if len(text.replace(".", "")) <= 4 or decimals == 0:
            break
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    if not text:
        text = "0"
    if float(text) == 0 and value > 0:
        raise NewEraCodecError(f"number {value!r} rounds to 0 with 3 decimals; use smaller units")
    return text


def format_reply_number(value: float) -> str:
    """A pump-side number: always 4 digits and a point (`14.43`, `0.210`, `5.000`, `1500.`)
    [INFERRED for values >= 1000: the point is kept, as nesp-lib's parser requires one]."""
    if value != value or value < 0:
        raise NewEraCodecError(f"reply number must be >= 0, got {value!r}")
    for decimals in (3, 2, 1):
        text = f"{value:.{decimals}f}"
        if len(text) <= 5:
            return text
    text = f"{value:.0f}"
    if len(text) > 4:
        raise NewEraCodecError(f"reply number {value!r} does not fit 4 digits")
    return text + "."


def parse_number(text: str) -> float:
    """A number field (`14.43`, `5`, `.5`); NewEraCodecError if it is not one or has > 4 digits or > 3 decimals."""
    if not _NUMBER.fullmatch(text):
        raise NewEraCodecError(f"not a number: {text!r}")
    digits = text.replace(".", "")
    decimals = len(text.split(".", 1)[1]) if "." in text else 0
    if len(digits) > 4 or decimals > 3:
        raise NewEraCodecError(f"number {text!r} has more than 4 digits or more than 3 decimals")
    return float(text)


# -- driver side -----------------------------------------------------------------


COMMANDS_3 = frozenset({
    "DIA", "PHN", "FUN", "RAT", "VOL", "DIR", "RUN", "PUR", "STP", "DIS", "CLD", "SAF", "LOC", "TRG",
    "DIN", "ROM", "OUT", "BUZ", "VER", "ADR", "TIM"})
"""The 3-letter commands of the NE-1000 manual's RS-232 command set (§10.4)."""
COMMANDS_2 = frozenset({"AL", "PF", "LN", "BP", "IN"})
"""Its 2-letter commands (§10.4): alarm mode, power-failure mode, low-noise mode, key beep, TTL input.
Spaces are stripped before a command is read, so `AL 1` is `AL1`: a request is split at the
longest command of the table it starts with (a 3-letter one first)."""


def split_command(text: str) -> tuple[str, str]:
    """`AL1` → (`AL`, `1`), `RAT1.5UM` → (`RAT`, `1.5UM`): the command of the table the text starts
    with, 3 letters first; an unknown 3-letter word is kept as the command (the pump answers `?`).
    NewEraCodecError when the text starts with neither."""
    if text[:3] in COMMANDS_3:
        return text[:3], text[3:]
    if text[:2] in COMMANDS_2:
        return text[:2], text[2:]
    if re.fullmatch(r"[A-Z]{3}", text[:3]):
        return text[:3], text[3:]
    raise NewEraCodecError(f"not a command of the NE-1000 table: {text!r}")


def encode_request(command: str, data: str = "", address: int | str | None = None) -> bytes:
    """`RAT1.5UM\\r`, `0DIA14.43\\r`, `\\r` (status): what a host sends."""
    if address is not None and address != BROADCAST:
        if not isinstance(address, int) or not 0 <= address <= MAX_ADDRESS:
            raise NewEraCodecError(f"address must be 0..{MAX_ADDRESS} or '*', got {address!r}")
    if command and not (re.fullmatch(r"[A-Za-z]{3}", command) or command.upper() in COMMANDS_2):
        raise NewEraCodecError(f"command must be 3 letters or one of {sorted(COMMANDS_2)}, got {command!r}")
    if not data.isascii() or any(ord(c) < 0x20 for c in data):
        raise NewEraCodecError(f"data must be printable ASCII, got {data!r}")
    prefix = "" if address is None else str(address)
    return (prefix + command.upper() + data.upper()).encode("ascii") + CR


def parse_reply(frame: bytes) -> Reply:
    """A Basic-mode reply frame `STX addr status [data] ETX` (or its inside) as a typed Reply."""
    body = frame
    if body[:1] == bytes([STX]):
        body = body[1:]
        if body[-1:] != bytes([ETX]):
            raise NewEraCodecError(f"reply has no ETX: {frame!r}")
        body = body[:-1]
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError as exc:
        raise NewEraCodecError(f"reply is not ASCII: {frame!r}") from exc
    return parse_reply_text(text, frame)


def parse_reply_text(text: str, frame: bytes | str | None = None) -> Reply:
    """The inside of a reply (`00S14.43`) as a typed Reply."""
    where = frame if frame is not None else text
    if len(text) < 3 or not text[:2].isdigit() or not text[:2].isascii():
        raise NewEraCodecError(f"reply needs a 2-digit address and a status: {where!r}")
    address = int(text[:2])
    letter, rest = text[2], text[3:]
    if letter == "A":
        if len(rest) != 2 or rest[0] != "?":
            raise NewEraCodecError(f"bad alarm reply {where!r} (expected 'A?<type>')")
        try:
            alarm = Alarm(rest[1])
        except ValueError:
            raise NewEraCodecError(f"unknown alarm type {rest[1]!r} in {where!r}") from None
        return Reply(address=address, status=None, alarm=alarm)
    try:
        status = PumpStatus(letter)
    except ValueError:
        raise NewEraCodecError(f"unknown status letter {letter!r} in {where!r}") from None
    if rest.startswith("?"):
        try:
            error = ReplyError(rest)
        except ValueError:
            raise NewEraCodecError(f"unknown error {rest!r} in {where!r}") from None
        return Reply(address=address, status=status, error=error)
    if not all(0x20 <= ord(c) < 0x7F for c in rest):
        raise NewEraCodecError(f"reply data is not printable: {where!r}")
    return Reply(address=address, status=status, data=rest)


def parse_quantity(text: str, units: dict[str, float]) -> Quantity:
    """`0.210MM` or `5.000UL` as a Quantity with units from `units`."""
    match = re.fullmatch(r"([0-9.]+)([A-Z]{2})", text)
    if not match or match.group(2) not in units:
        raise NewEraCodecError(f"expected a number and units {sorted(units)}, got {text!r}")
    return Quantity(parse_number(match.group(1)), match.group(2))


def parse_rate(text: str) -> Quantity:
    return parse_quantity(text, RATE_UNITS_UL_MIN)


def parse_volume(text: str) -> Quantity:
    return parse_quantity(text, VOLUME_UNITS_UL)


def parse_dispensed(text: str) -> Dispensed:
    """`I0.125W1.500UL` as Dispensed."""
    match = re.fullmatch(r"I([0-9.]+)W([0-9.]+)(UL|ML)", text)
    if not match:
        raise NewEraCodecError(f"expected 'I<vol>W<vol><UL|ML>', got {text!r}")
    return Dispensed(parse_number(match.group(1)), parse_number(match.group(2)), match.group(3))


def parse_version(text: str) -> Version:
    """`NE1000V3.928` (also `NE500X2V1.0`) as Version."""
    match = re.fullmatch(r"NE([0-9]+)(X([0-9]+)?)?V([0-9]+)\.([0-9]+)", text)
    if not match:
        raise NewEraCodecError(f"expected 'NE<model>[X[n]]V<major>.<minor>', got {text!r}")
    upgrade = None if match.group(2) is None else int(match.group(3) or 0)
    return Version(int(match.group(1)), int(match.group(4)), int(match.group(5)), upgrade)


# -- emulator side ---------------------------------------------------------------


def clean_request(raw: bytes) -> str:
    """What the pump keeps of a request line: no spaces or control characters, upper case."""
    return "".join(chr(b) for b in raw if 0x20 < b < 0x7F).upper()


def parse_request(raw: bytes) -> Request:
    """A received line (CR optional) as a Request. NewEraCodecError for an address over 99 or
    a command that is neither 3 letters nor a 2-letter one of the table; an empty line is the
    status query (command '')."""
    text = clean_request(raw)
    match = re.match(r"(\*|[0-9]{1,2}(?![0-9]))?(.*)", text, re.S)
    assert match is not None
    addr_text, rest = match.group(1), match.group(2)
    if addr_text is None and rest[:1].isdigit() and rest[:1].isascii():
        raise NewEraCodecError(f"address out of range 0..{MAX_ADDRESS} in {raw!r}")
    address: int | str | None = None
    if addr_text == BROADCAST:
        address = BROADCAST
    elif addr_text is not None:
        address = int(addr_text)
    if not rest:
        return Request(address=address, command="")
    try:
        command, data = split_command(rest)
    except NewEraCodecError:
        raise NewEraCodecError(f"not a command of the NE-1000 table: {rest!r} in {raw!r}") from None
    return Request(address=address, command=command, data=data)


def encode_reply(address: int, status: PumpStatus | None = None, data: str = "", *,
                 alarm: Alarm | None = None, error: ReplyError | None = None) -> bytes:
    """`\\x0200S14.43\\x03`; an alarm reply when `alarm` is given, an error reply when `error` is."""
    return bytes([STX]) + encode_reply_text(address, status, data, alarm=alarm, error=error).encode("ascii") + bytes([ETX])


def encode_reply_text(address: int, status: PumpStatus | None = None, data: str = "", *,
                      alarm: Alarm | None = None, error: ReplyError | None = None) -> str:
    """The inside of a reply: `00S14.43`, `00A?R`, `00S?OOR`."""
    if not 0 <= address <= MAX_ADDRESS:
        raise NewEraCodecError(f"reply address must be 0..{MAX_ADDRESS}, got {address}")
    if alarm is not None:
        return f"{address:02d}A?{Alarm(alarm).value}"
    if status is None:
        raise NewEraCodecError("a reply needs a status or an alarm")
    text = f"{address:02d}{PumpStatus(status).value}"
    if error is not None:
        return text + ReplyError(error).value
    if not data.isascii() or any(not 0x20 <= ord(c) < 0x7F for c in data):
        raise NewEraCodecError(f"reply data must be printable ASCII, got {data!r}")
    return text + data


# -- safe mode ---------------------------------------------------------------------


def crc16(data: bytes) -> int:
    """CRC16-CCITT (XModem: polynomial 0x1021, initial 0), as the pump computes it."""
    return binascii.crc_hqx(data, 0)


def encode_safe(payload: bytes) -> bytes:
    """`<STX><len><payload><crc hi><crc lo><ETX>`; `len` counts itself, payload, CRC and ETX."""
    length = len(payload) + 4
    if length > 0xFF:
        raise NewEraCodecError(f"safe-mode payload too long: {len(payload)} bytes")
    return bytes([STX, length]) + payload + crc16(payload).to_bytes(2, "big") + bytes([ETX])


def parse_safe(packet: bytes) -> bytes:
    """The payload of a whole safe-mode packet; NewEraCodecError on bad framing or CRC (a `?COM`)."""
    if len(packet) < 5 or packet[0] != STX or packet[-1] != ETX:
        raise NewEraCodecError(f"not a safe-mode packet: {packet!r}")
    if packet[1] != len(packet) - 1:
        raise NewEraCodecError(f"safe-mode length byte {packet[1]} does not match {len(packet) - 1}: {packet!r}")
    payload, crc = packet[2:-3], int.from_bytes(packet[-3:-1], "big")
    if crc16(payload) != crc:
        raise NewEraCodecError(f"safe-mode CRC {crc:04X} != {crc16(payload):04X}: {packet!r}")
    return payload


SAF0_PACKET = encode_safe(b"SAF0")
"""The packet that returns a pump to Basic mode: `02 08 'SAF0' 55 43 03`."""


# -- conversions -------------------------------------------------------------------


def choose_rate_units(rate_ul_min: float) -> tuple[str, str]:
    """Units and number text that carry a rate in µL/min with the most precision in 4 digits."""
    if rate_ul_min <= 0:
        raise NewEraCodecError(f"rate must be > 0 µL/min, got {rate_ul_min!r}")
    best: tuple[float, str, str] | None = None
    for units in ("UM", "UH", "MM", "MH"):
        value = rate_ul_min / RATE_UNITS_UL_MIN[units]
        try:
            text = format_number(value)
        except NewEraCodecError:
            continue
        err = abs(float(text) - value) / value
        if best is None or err < best[0] - 1e-12:
            best = (err, units, text)
    if best is None:
        raise NewEraCodecError(f"rate {rate_ul_min!r} µL/min cannot be written in any units")
    return best[1], best[2]


def choose_volume_units(volume_ul: float) -> tuple[str, str]:
    """Units and number text for a volume in µL (µL below 10 mL's worth of 4 digits, else mL)."""
    if volume_ul < 0:
        raise NewEraCodecError(f"volume must be >= 0 µL, got {volume_ul!r}")
    best: tuple[float, str, str] | None = None
    for units in ("UL", "ML"):
        value = volume_ul / VOLUME_UNITS_UL[units]
        try:
            text = format_number(value)
        except NewEraCodecError:
            continue
        err = abs(float(text) - value) / value if value else 0.0
        if best is None or err < best[0] - 1e-12:
            best = (err, units, text)
    if best is None:
        raise NewEraCodecError(f"volume {volume_ul!r} µL cannot be written in any units")
    return best[1], best[2]

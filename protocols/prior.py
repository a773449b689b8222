"""Prior ProScan II/III command language (standard mode), both sides of the wire.

Pure codec, standard library only, no I/O (design/protocols.md §1 is the source):

- driver side: `encode_command` (and typed helpers such as `encode_move_to`) build a
  request; `parse_*` functions turn one reply line (or a block of lines) into a typed
  result, or an `ErrorReply` when the controller answered `E,n`;
- emulator side: `parse_command` splits a request into a `Command`; `encode_*`
  functions build the replies.

Every line ends in CR only. Command and arguments are separated by any of comma,
space, tab, semicolon or colon, and empty fields are ignored (manual §4.1). Command
names are matched case-insensitively ([INFERRED]; clients send upper case except the
`s` of `RES,s`). Positions are integers in user units; one user unit is `RES,s` µm.

Anything that does not parse raises `PriorParseError`, naming what was expected and
where in the input it failed; no other exception escapes the parsers.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass
from typing import Iterable, Sequence

TERMINATOR = b"\r"
DELIMITERS = ",; \t:"
BLOCK_END = "END"
_SPLIT = re.compile(r"[,; \t:]+")
_INT = re.compile(r"[+-]?[0-9]{1,18}")  # bounded: int() refuses >4300 digits
_FLOAT = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?")
# E,8 as standard; E8 and "E 8" as other clients accept (sweepme, QInstrument); the
# text error mode (`ERROR,1`) answers "ERROR 8" (sweepme simulator).
_ERROR = re.compile(r"(?:E|ERROR)[,; \t:]*([0-9]{1,4})")

# BAUD argument codes (manual §4.1 / NikonTiCtrl / MEBP).
BAUD_CODES: dict[int, int] = {96: 9600, 19: 19200, 38: 38400, 115: 115200}
QUEUE_CAPACITY = 100


class PriorParseError(ValueError):
    """Bytes that are not the ProScan language: `what` was expected, `where` it failed."""

    def __init__(self, what: str, data: bytes | str, where: int | None = None) -> None:
        self.what = what
        self.data = data
        self.where = where
        at = f" at offset {where}" if where is not None else ""
        super().__init__(f"Prior: expected {what}{at} in {data!r}")


class ErrorCode(enum.IntEnum):
    """The controller's `E,n` codes (manual §4.13; protocols.md §1.3)."""

    NO_STAGE = 1
    NOT_IDLE = 2
    NO_DRIVE = 3
    STRING_PARSE = 4
    COMMAND_NOT_FOUND = 5
    INVALID_SHUTTER = 6
    NO_FOCUS = 7
    VALUE_OUT_OF_RANGE = 8
    INVALID_WHEEL = 9
    ARG1_OUT_OF_RANGE = 10
    ARG2_OUT_OF_RANGE = 11
    ARG3_OUT_OF_RANGE = 12
    ARG4_OUT_OF_RANGE = 13
    ARG5_OUT_OF_RANGE = 14
    ARG6_OUT_OF_RANGE = 15
    INCORRECT_STATE = 16
    NO_FILTER_WHEEL = 17
    QUEUE_FULL = 18
    COMPATIBILITY_MODE_SET = 19
    SHUTTER_NOT_FITTED = 20
    INVALID_CHECKSUM = 21
    NOT_ROTARY = 22
    NO_FOURTH_AXIS = 40
    AUTOFOCUS_IN_PROG = 41
    NO_VIDEO = 42
    NO_ENCODER = 43
    SIS_NOT_DONE = 44
    NO_VACUUM_DETECTOR = 45
    NO_SHUTTLE = 46
    VACUUM_QUEUED = 47
    SIZ_NOT_DONE = 48
    NOT_SLIDE_LOADER = 49
    ALREADY_PRELOADED = 50
    STAGE_NOT_MAPPED = 51
    TRIGGER_NOT_FITTED = 52
    INTERPOLATOR_NOT_FITTED = 53
    ENCODER_ERROR = 60
    ENCODER_RUN_OFF = 61
    UNDOCUMENTED_128 = 128


ERROR_TEXT: dict[int, str] = {
    1: "NO STAGE", 2: "NOT IDLE", 3: "NO DRIVE", 4: "STRING PARSE",
    5: "COMMAND NOT FOUND", 6: "INVALID SHUTTER", 7: "NO FOCUS", 8: "VALUE OUT OF RANGE",
    9: "INVALID WHEEL", 10: "ARG1 OUT OF RANGE", 11: "ARG2 OUT OF RANGE",
    12: "ARG3 OUT OF RANGE", 13: "ARG4 OUT OF RANGE", 14: "ARG5 OUT OF RANGE",
    15: "ARG6 OUT OF RANGE", 16: "INCORRECT STATE", 17: "NO FILTER WHEEL",
    18: "QUEUE FULL", 19: "COMPATIBILITY MODE SET", 20: "SHUTTER NOT FITTED",
    21: "INVALID CHECKSUM", 22: "NOT ROTARY", 40: "NO FOURTH AXIS",
    41: "AUTOFOCUS IN PROG", 42: "NO VIDEO", 43: "NO ENCODER", 44: "SIS NOT DONE",
    45: "NO VACUUM DETECTOR", 46: "NO SHUTTLE", 47: "VACUUM QUEUED", 48: "SIZ NOT DONE",
    49: "NOT SLIDE LOADER", 50: "ALREADY PRELOADED", 51: "STAGE NOT MAPPED",
    52: "TRIGGER NOT FITTED", 53: "INTERPOLATOR NOT FITTED", 60: "ENCODER ERROR",
    61: "ENCODER RUN OFF", 128: "UNDOCUMENTED (firmware 1.03, OEM/NP commands)",
}


def error_text(code: int) -> str:
    """The manual's name for an error code (or 'UNKNOWN ERROR n')."""
    return ERROR_TEXT.get(code, f"UNKNOWN ERROR {code}")


class MotionBit(enum.IntFlag):
    """Bits of the `$` reply (D00 X … D08 F6)."""

    X = 1 << 0
    Y = 1 << 1
    Z = 1 << 2
    A = 1 << 3
    F1 = 1 << 4
    F2 = 1 << 5
    F4 = 1 << 6
    F5 = 1 << 7
    F6 = 1 << 8


class LimitBit(enum.IntFlag):
    """Bits of the `=` latch (decimal) and of `LMT` (two hex digits)."""

    PLUS_X = 1 << 0
    MINUS_X = 1 << 1
    PLUS_Y = 1 << 2
    MINUS_Y = 1 << 3
    PLUS_Z = 1 << 4
    MINUS_Z = 1 << 5
    PLUS_4TH = 1 << 6
    MINUS_4TH = 1 << 7


# --------------------------------------------------------------------- typed results


@dataclass(frozen=True)
class Command:
    """One request: upper-case name and its non-empty argument fields (as sent)."""

    name: str
    args: tuple[str, ...] = ()

    def arg_upper(self, i: int) -> str:
        """Argument `i` upper-cased (selectors such as the `s` of `RES,s`), '' if absent."""
        return self.args[i].upper() if i < len(self.args) else ""


@dataclass(frozen=True)
class ErrorReply:
    """`E,n`: the controller refused a command."""

    code: int

    @property
    def text(self) -> str:
        return error_text(self.code)


@dataclass(frozen=True)
class Ack:
    """`0`: a setter was accepted."""


@dataclass(frozen=True)
class MoveDone:
    """`R`: a movement command finished (or a stop completed)."""


@dataclass(frozen=True)
class Position:
    """Position in user units; `z` is None when the reply had only two fields."""

    x: int
    y: int
    z: int | None = None


@dataclass(frozen=True)
class MotionStatus:
    """The `$` bitfield."""

    bits: MotionBit

    @property
    def stage_busy(self) -> bool:
        """X or Y moving (what Micro-Manager's ControllerBusy tests)."""
        return bool(self.bits & (MotionBit.X | MotionBit.Y))

    @property
    def focus_busy(self) -> bool:
        """Z (the focus drive) moving: bit D02, what Micro-Manager's Prior ZStage::Busy tests."""
        return bool(self.bits & MotionBit.Z)

    @property
    def busy(self) -> bool:
        return bool(self.bits)


@dataclass(frozen=True)
class Version:
    """`VERSION`: three digits, e.g. `103` = 1.03."""

    text: str

    @property
    def major(self) -> int:
        return int(self.text[0])

    @property
    def minor(self) -> int:
        return int(self.text[1:])


@dataclass(frozen=True)
class DateInfo:
    """`DATE`: two lines, controller name then version and compile date."""

    controller: str
    build: str


@dataclass(frozen=True)
class Backlash:
    """`BLSH`: backlash correction on/off and its distance."""

    enabled: bool
    distance: int


@dataclass(frozen=True)
class StageInfo:
    """`STAGE` block: the `KEY = value` lines, with the fields clients use typed."""

    fields: tuple[tuple[str, str], ...]

    def get(self, key: str) -> str | None:
        for k, v in self.fields:
            if k == key.upper():
                return v
        return None

    @property
    def name(self) -> str | None:
        return self.get("STAGE")

    @property
    def microsteps_per_micron(self) -> int | None:
        value = self.get("MICROSTEPS/MICRON")
        return int(value) if value is not None and _INT.fullmatch(value) else None


@dataclass(frozen=True)
class FocusInfo:
    """`FOCUS` block: the drive's name (`FOCUS = NONE` when none is fitted) and its other lines."""

    fields: tuple[tuple[str, str], ...]

    @property
    def name(self) -> str:
        for k, v in self.fields:
            if k == "FOCUS":
                return v
        return ""

    @property
    def fitted(self) -> bool:
        return self.name.upper() not in ("", "NONE")


Reply = Ack | MoveDone | ErrorReply | str


# ----------------------------------------------------------- low-level line helpers


def _as_text(data: bytes | str, what: str) -> str:
    """Decode one line (without or with its CR) as ASCII; refuse anything else."""
    if isinstance(data, bytes):
        for i, b in enumerate(data):
            if b > 0x7E or (b < 0x20 and b not in (0x09, 0x0D)):
                raise PriorParseError(what + " (printable ASCII)", data, i)
        text = data.decode("ascii")
    elif isinstance(data, str):
        text = data
        for i, ch in enumerate(text):
            if ord(ch) > 0x7E or (ord(ch) < 0x20 and ch not in "\t\r"):
                raise PriorParseError(what + " (printable ASCII)", data, i)
    else:
        raise PriorParseError(what + " (bytes or str)", repr(data))
    if text.endswith("\r"):
        text = text[:-1]
    if "\r" in text:
        raise PriorParseError(what + " (a single CR-terminated line)", data, text.index("\r"))
    return text


def parse_error(line: bytes | str) -> ErrorReply | None:
    """`E,n` (or `E8`, `E 8`, `ERROR 8`) → ErrorReply; anything else → None."""
    try:
        text = _as_text(line, "a reply").strip()
    except PriorParseError:
        return None
    m = _ERROR.fullmatch(text)
    return ErrorReply(int(m.group(1))) if m else None


def classify_reply(line: bytes | str) -> Reply:
    """One reply line → Ack (`0`), MoveDone (`R`), ErrorReply (`E,n`) or the value text.

    A query whose value is 0 (`$` → `0`) classifies as Ack; typed parsers below know
    which reply they expect and should be preferred.
    """
    text = _as_text(line, "a reply line").strip()
    error = parse_error(text)
    if error is not None:
        return error
    if text == "0":
        return Ack()
    if text == "R":
        return MoveDone()
    return text


def _value(line: bytes | str, what: str) -> str | ErrorReply:
    text = _as_text(line, what)
    error = parse_error(text)
    if error is not None:
        return error
    return text.strip()


def _int_field(text: str, what: str, data: bytes | str, where: int | None = None) -> int:
    if not _INT.fullmatch(text):
        raise PriorParseError(what, data, where)
    return int(text)


# -------------------------------------------------------------- driver-side parsers


def parse_ack(line: bytes | str) -> Ack | ErrorReply:
    """The `0` a setter answers."""
    value = _value(line, "'0'")
    if isinstance(value, ErrorReply):
        return value
    if value != "0":
        raise PriorParseError("'0' (setter accepted)", line, 0)
    return Ack()


def parse_move_done(line: bytes | str) -> MoveDone | ErrorReply:
    """The `R` a movement command (or K/I) answers."""
    value = _value(line, "'R'")
    if isinstance(value, ErrorReply):
        return value
    if value != "R":
        raise PriorParseError("'R' (end of move)", line, 0)
    return MoveDone()


def parse_int(line: bytes | str) -> int | ErrorReply:
    """A signed decimal integer (PX, PY, SMS, SAS, SCS, COMP, =, SERIAL …)."""
    value = _value(line, "an integer")
    if isinstance(value, ErrorReply):
        return value
    return _int_field(value, "a signed decimal integer", line, 0)


def parse_float(line: bytes | str) -> float | ErrorReply:
    """A decimal number (RES)."""
    value = _value(line, "a number")
    if isinstance(value, ErrorReply):
        return value
    if not _FLOAT.fullmatch(value) or not math.isfinite(float(value)):
        raise PriorParseError("a finite decimal number", line, 0)
    return float(value)


def _fields(value: str) -> list[str]:
    return [f for f in _SPLIT.split(value) if f]


def parse_position(line: bytes | str, *, axes: int | None = None) -> Position | ErrorReply:
    """`x,y` (PS) or `x,y,z` (P and the empty command); `axes` demands 2 or 3 fields."""
    value = _value(line, "a position")
    if isinstance(value, ErrorReply):
        return value
    fields = value.split(",")
    if len(fields) not in (2, 3) or (axes is not None and len(fields) != axes):
        want = f"{axes} comma-separated integers" if axes else "x,y or x,y,z"
        raise PriorParseError(want, line, 0)
    offset = 0
    numbers = []
    for field in fields:
        numbers.append(_int_field(field.strip(), "an integer position", line, offset))
        offset += len(field) + 1
    return Position(*numbers)


def parse_status(line: bytes | str) -> MotionStatus | ErrorReply:
    """The `$` / `$,S` bitfield (decimal)."""
    value = parse_int(line)
    if isinstance(value, ErrorReply):
        return value
    if not 0 <= value < 1 << 9:
        raise PriorParseError("a motion bitfield 0..511", line, 0)
    return MotionStatus(MotionBit(value))


def parse_limit_latch(line: bytes | str) -> LimitBit | ErrorReply:
    """The `=` latch (decimal, cleared by the read)."""
    value = parse_int(line)
    if isinstance(value, ErrorReply):
        return value
    if not 0 <= value < 256:
        raise PriorParseError("a limit bitfield 0..255", line, 0)
    return LimitBit(value)


def parse_limits_active(line: bytes | str) -> LimitBit | ErrorReply:
    """`LMT`: the switches active now, as two hex digits (`0F`)."""
    value = _value(line, "two hex digits")
    if isinstance(value, ErrorReply):
        return value
    if not re.fullmatch(r"[0-9A-Fa-f]{1,2}", value):
        raise PriorParseError("two hexadecimal digits", line, 0)
    return LimitBit(int(value, 16))


def parse_pair(line: bytes | str) -> tuple[int, int] | ErrorReply:
    """Two integers `u,v` (X step size, BLSH)."""
    value = _value(line, "two integers")
    if isinstance(value, ErrorReply):
        return value
    fields = value.split(",")
    if len(fields) != 2:
        raise PriorParseError("two comma-separated integers", line, 0)
    return (_int_field(fields[0].strip(), "an integer", line, 0),
            _int_field(fields[1].strip(), "an integer", line, len(fields[0]) + 1))


def parse_backlash(line: bytes | str) -> Backlash | ErrorReply:
    pair = parse_pair(line)
    if isinstance(pair, ErrorReply):
        return pair
    if pair[0] not in (0, 1):
        raise PriorParseError("backlash flag 0 or 1", line, 0)
    return Backlash(bool(pair[0]), pair[1])


def parse_version(line: bytes | str) -> Version | ErrorReply:
    """`VERSION`: exactly three digits (pyfab and QInstrument check the length)."""
    value = _value(line, "a version")
    if isinstance(value, ErrorReply):
        return value
    if not re.fullmatch(r"[0-9]{3}", value):
        raise PriorParseError("three version digits (e.g. 103)", line, 0)
    return Version(value)


def parse_serial_number(line: bytes | str) -> str | ErrorReply:
    value = _value(line, "a serial number")
    if isinstance(value, ErrorReply):
        return value
    if not re.fullmatch(r"[0-9]+", value):
        raise PriorParseError("serial number digits", line, 0)
    return value


def is_block_end(line: bytes | str) -> bool:
    """True for the `END` line closing `?`, `STAGE`, `FOCUS`, `FILTER`, `ERRORSTAT`."""
    try:
        return _as_text(line, "a block line").strip() == BLOCK_END
    except PriorParseError:
        return False


def parse_block(lines: Sequence[bytes | str]) -> tuple[str, ...] | ErrorReply:
    """A multi-line reply: the lines before `END` (the `END` itself must be last).

    An `E,n` as the first line (the command was refused) gives the ErrorReply.
    """
    if not lines:
        raise PriorParseError("a block ending in END", b"")
    texts = [_as_text(line, "a block line") for line in lines]
    if len(texts) == 1:
        error = parse_error(texts[0])
        if error is not None:
            return error
    if texts[-1].strip() != BLOCK_END:
        raise PriorParseError("a block ending in END", "\r".join(texts), len(texts) - 1)
    body = tuple(t.strip() for t in texts[:-1])
    if BLOCK_END in body:
        raise PriorParseError("a single END, at the end", "\r".join(texts), body.index(BLOCK_END))
    return body


def parse_key_values(body: Iterable[str]) -> tuple[tuple[str, str], ...]:
    """`KEY = value` lines as pairs (keys upper-cased); lines without `=` keep value ''."""
    pairs = []
    for line in body:
        key, sep, value = line.partition("=")
        pairs.append((key.strip().upper(), value.strip() if sep else ""))
    return tuple(pairs)


def parse_stage_info(lines: Sequence[bytes | str]) -> StageInfo | ErrorReply:
    """The `STAGE` block (with its END line)."""
    pairs = _named_block(lines, "STAGE")
    return pairs if isinstance(pairs, ErrorReply) else StageInfo(pairs)


def parse_focus_info(lines: Sequence[bytes | str]) -> FocusInfo | ErrorReply:
    """The `FOCUS` block (with its END line): `FOCUS = <drive>` first, `FOCUS = NONE` if none.

    [INFERRED] the block's first line: protocols.md §1.2 lists `FOCUS` among the END-closed
    blocks and the `?` block has a `FOCUS = NONE` line; the lines after it are not documented.
    """
    pairs = _named_block(lines, "FOCUS")
    return pairs if isinstance(pairs, ErrorReply) else FocusInfo(pairs)


def _named_block(lines: Sequence[bytes | str], name: str) -> tuple[tuple[str, str], ...] | ErrorReply:
    """An END-closed block whose first line is `<name> = …`, as key/value pairs (or its error reply)."""
    body = parse_block(lines)
    if isinstance(body, ErrorReply):
        return body
    if not body or not body[0].upper().startswith(name):
        raise PriorParseError(f"a {name} block starting '{name} = '", "\r".join(map(str, body)), 0)
    return parse_key_values(body)


def info_focus_name(body: Iterable[str]) -> str | None:
    """The `FOCUS = …` line of a parsed `?` block (None if the block has none)."""
    for key, value in parse_key_values(body):
        if key == "FOCUS":
            return value
    return None


def parse_info(lines: Sequence[bytes | str]) -> tuple[str, ...] | ErrorReply:
    """The `?` block: first line `PROSCAN INFORMATION`; returns the lines after it."""
    body = parse_block(lines)
    if isinstance(body, ErrorReply):
        return body
    if not body or body[0] != "PROSCAN INFORMATION":
        raise PriorParseError("'PROSCAN INFORMATION' as the first line", "\r".join(body), 0)
    return body[1:]


def parse_date(lines: Sequence[bytes | str]) -> DateInfo | ErrorReply:
    """The two-line `DATE` reply (no END)."""
    if len(lines) == 1:
        error = parse_error(lines[0])
        if error is not None:
            return error
    if len(lines) != 2:
        raise PriorParseError("two DATE lines", repr(lines), len(lines))
    return DateInfo(_as_text(lines[0], "a DATE line").strip(), _as_text(lines[1], "a DATE line").strip())


# ------------------------------------------------------------ driver-side encoders


def format_number(value: int | float | str) -> str:
    """An argument as the controller reads it: integers plain, floats without trailing zeros."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"Prior: argument must be finite, got {value}")
        if value == int(value) and abs(value) < 1e15:
            return str(int(value))
        return f"{value:.6f}".rstrip("0").rstrip(".")
    if isinstance(value, str):
        if not value or any(ch in DELIMITERS or ch in "\r\n" for ch in value) or not value.isascii():
            raise ValueError(f"Prior: argument {value!r} must be a non-empty ASCII word without delimiters")
        return value
    raise TypeError(f"Prior: cannot send argument {value!r} of type {type(value).__name__}")


def encode_command(name: str, *args: int | float | str) -> bytes:
    """`NAME,arg1,arg2\\r` (comma-delimited, the form Micro-Manager sends)."""
    if not name or not name.isascii() or any(ch in DELIMITERS or ch in "\r\n" for ch in name):
        raise ValueError(f"Prior: bad command name {name!r}")
    fields = [name] + [format_number(a) for a in args]
    return ",".join(fields).encode("ascii") + TERMINATOR


def encode_move_to(x: int, y: int) -> bytes:
    """`G,x,y`: absolute move, user units; answered by `R` at the end of the move."""
    return encode_command("G", int(x), int(y))


def encode_move_by(dx: int, dy: int) -> bytes:
    """`GR,dx,dy`: relative move, user units."""
    return encode_command("GR", int(dx), int(dy))


def encode_set_position(x: int, y: int) -> bytes:
    """`PS,x,y`: redefine the current position (no motion)."""
    return encode_command("PS", int(x), int(y))


def encode_focus_by(dz: int) -> bytes:
    """`U,n` (up, dz > 0) or `D,n` (down): relative focus move in focus user units, `R` at its end.

    [CLIENT] Micro-Manager DeviceAdapters/Prior ZStage::SetPositionSteps sends `U,<delta>` or
    `D,<-delta>` and expects `R`; that up means +PZ is [INFERRED] (the emulator has a switch).
    """
    dz = int(dz)
    return encode_command("U", dz) if dz >= 0 else encode_command("D", -dz)


def encode_focus_to(z: int) -> bytes:
    """`V,z`: absolute focus move in focus user units, `R` at its end.

    [INFERRED] protocols.md §1.2 (bare `V` → `R` on a real H117; "V is a Z-move command").
    The driver moves the focus with `U`/`D` (seen in client code) and keeps this for tests.
    """
    return encode_command("V", int(z))


def encode_set_resolution(resolution_um: float) -> bytes:
    """`RES,s,r`: one user unit = r µm on the stage."""
    if not resolution_um > 0:
        raise ValueError(f"Prior: resolution must be > 0 µm, got {resolution_um}")
    return encode_command("RES", "s", float(resolution_um))


# ------------------------------------------------------------ emulator-side parsing


def parse_command(line: bytes | str) -> Command:
    """A request line (with or without its CR) → Command; the empty line → Command('').

    Raises PriorParseError for bytes outside printable ASCII.
    """
    text = _as_text(line, "a command")
    fields = [f for f in _SPLIT.split(text) if f]
    if not fields:
        return Command("")
    return Command(fields[0].upper(), tuple(fields[1:]))


def parse_int_arg(command: Command, i: int) -> int:
    """Argument `i` of a request as an integer; PriorParseError (→ E,4) if it is not one."""
    if i >= len(command.args):
        raise PriorParseError(f"argument {i + 1} of {command.name}", ",".join(command.args))
    return _int_field(command.args[i], f"an integer for argument {i + 1} of {command.name}",
                      ",".join(command.args), i)


def parse_float_arg(command: Command, i: int) -> float:
    if i >= len(command.args):
        raise PriorParseError(f"argument {i + 1} of {command.name}", ",".join(command.args))
    text = command.args[i]
    if not _FLOAT.fullmatch(text) or not math.isfinite(float(text)):
        raise PriorParseError(f"a finite number for argument {i + 1} of {command.name}", ",".join(command.args), i)
    return float(text)


# ------------------------------------------------------------ emulator-side encoders


def encode_line(text: str) -> bytes:
    """One reply line with its CR."""
    if "\r" in text or not text.isascii():
        raise ValueError(f"Prior: a reply line must be one ASCII line, got {text!r}")
    return text.encode("ascii") + TERMINATOR


def encode_ack() -> bytes:
    return b"0\r"


def encode_move_done() -> bytes:
    return b"R\r"


def encode_error(code: int, *, text_mode: bool = False) -> bytes:
    """`E,n` (the `ERROR,0` default), or `ERROR n` in the text mode selected by `ERROR,1`."""
    code = int(code)
    if not 0 < code < 10000:
        raise ValueError(f"Prior: error code must be 1..9999, got {code}")
    return (b"ERROR %d\r" if text_mode else b"E,%d\r") % code


def encode_int(value: int) -> bytes:
    return b"%d\r" % int(value)


def encode_float(value: float) -> bytes:
    """A number as `RES,s` answers it: `1`, `0.1`, `0.04`."""
    return encode_line(format_number(float(value)))


def encode_position(x: int, y: int, z: int | None = None) -> bytes:
    """`x,y` (PS) or `x,y,z` (P)."""
    fields = [int(x), int(y)] + ([] if z is None else [int(z)])
    return encode_line(",".join(str(f) for f in fields))


def encode_status(bits: int) -> bytes:
    return encode_int(int(bits))


def encode_limits_active(bits: int) -> bytes:
    """`LMT`: two upper-case hex digits."""
    return encode_line(f"{int(bits) & 0xFF:02X}")


def encode_pair(u: int, v: int) -> bytes:
    return encode_line(f"{int(u)},{int(v)}")


def encode_block(lines: Iterable[str]) -> bytes:
    """A multi-line reply: each line CR-terminated, then `END`."""
    return b"".join(encode_line(line) for line in lines) + encode_line(BLOCK_END)


def encode_date(controller: str, build: str) -> bytes:
    """`DATE`: two lines, no END."""
    return encode_line(controller) + encode_line(build)


# ------------------------------------------------------------------- user units


def um_to_user_units(value_um: float, resolution_um: float) -> int:
    """µm → the nearest integer user unit (one unit = `resolution_um`)."""
    if not resolution_um > 0:
        raise ValueError(f"Prior: resolution must be > 0 µm, got {resolution_um}")
    if not math.isfinite(value_um):
        raise ValueError(f"Prior: position must be finite, got {value_um} µm")
    return int(round(value_um / resolution_um))


def user_units_to_um(value: int, resolution_um: float) -> float:
    if not resolution_um > 0:
        raise ValueError(f"Prior: resolution must be > 0 µm, got {resolution_um}")
    return value * resolution_um

"""The NE-1000's settings that do not move the plunger: the rest of the manual's command table.

Source: NE-1000 manual (Publication #1200-01), §10.4 "RS-232 Command Set" and the syntax
legend of §10.2.1 (`<on-off>` = 1 | 0, `<TTL level>` = 1 | 0, `<phase data>` = 1..41,
`<count data>` = 1..99); clients: a New Era client whose constructor sends `AL 1`, `TRG LE`
and later `IN 2` (issue 21), Micro-Manager's Aladdin adapter (`FUN RAT`, `PHN 1`).
A command without data is a query answered in the format of its setting; a setting
answers status only; a value outside the syntax gets `?OOR`.

[INFERRED] (switches or defaults of this module, where the manual is silent or not seen):
the power-on values below; the TRG codes other than `LE` (the manual lists the trigger
modes; only `LE` is confirmed by a client here); TTL inputs read 1 (pulled up, nothing
wired) unless `inputs` says otherwise; `LOC P` locks the program keys; `PHN` answers two
digits; phase programs are stored, not executed (RUN runs the present rate as phase 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocols.newera import ReplyError

ON_OFF_COMMANDS = {
    "AL": "alarm mode: the buzzer sounds on an alarm",
    "PF": "power-failure mode: a run interrupted by a power failure resumes",
    "LN": "low-noise mode of the motor",
    "BP": "key beep",
    "DIN": "TTL directional input control",
    "ROM": "TTL 'pump motor operating' output",
}
TRIGGER_MODES = ("FT", "FH", "F2", "LE", "LH", "L2", "ST", "T2")  # [INFERRED] beyond LE
INPUT_PINS = ("2", "3", "4", "6")
OUTPUT_PIN = "5"
PHASE_FUNCTIONS = ("RAT", "INC", "DEC", "STP", "JMP", "PRI", "PRL", "LPS", "LPE", "PS", "EVN", "EVR", "EVS", "OUT")


@dataclass
class PumpSettings:
    """Every non-motion setting of one pump, answering its commands (`handle`)."""

    on_off: dict[str, bool] = field(default_factory=lambda: {name: False for name in ON_OFF_COMMANDS})
    trigger: str = "FT"
    keypad_locked: bool = False
    program_locked: bool = False
    buzzer: bool = False
    inputs: dict[str, int] = field(default_factory=lambda: {pin: 1 for pin in INPUT_PINS})
    output_level: int = 0
    phase: int = 1
    functions: dict[int, str] = field(default_factory=lambda: {1: "RAT"})

    def handle(self, command: str, data: str) -> str | ReplyError | None:
        """The reply data of `command` with `data`, a ReplyError, or None when it is not one of these."""
        if command in ON_OFF_COMMANDS:
            return self._on_off(self.on_off, command, data)
        handler = {"TRG": self._trigger, "LOC": self._lock, "IN": self._input, "OUT": self._output,
                   "BUZ": self._buzz, "PHN": self._phase, "FUN": self._function}.get(command)
        return None if handler is None else handler(data)

    @staticmethod
    def _on_off(table: dict[str, bool], key: str, data: str) -> str | ReplyError:
        if not data:
            return "1" if table[key] else "0"
        if data not in ("0", "1"):
            return ReplyError.OUT_OF_RANGE
        table[key] = data == "1"
        return ""

    def _trigger(self, data: str) -> str | ReplyError:
        if not data:
            return self.trigger
        if data not in TRIGGER_MODES:
            return ReplyError.OUT_OF_RANGE
        self.trigger = data
        return ""

    def _lock(self, data: str) -> str | ReplyError:
        locks = {"keypad": self.keypad_locked, "program": self.program_locked}
        key = "program" if data.startswith("P") else "keypad"
        reply = self._on_off(locks, key, data[1:] if key == "program" else data)
        self.keypad_locked, self.program_locked = locks["keypad"], locks["program"]
        return reply

    def _input(self, data: str) -> str | ReplyError:
        if not data:
            return ReplyError.NOT_RECOGNIZED
        if data not in INPUT_PINS:
            return ReplyError.OUT_OF_RANGE
        return str(self.inputs[data])

    def _output(self, data: str) -> str | ReplyError:
        if data[:1] != OUTPUT_PIN:
            return ReplyError.OUT_OF_RANGE if data else ReplyError.NOT_RECOGNIZED
        level = data[1:]
        if not level:
            return str(self.output_level)
        if level not in ("0", "1"):
            return ReplyError.OUT_OF_RANGE
        self.output_level = int(level)
        return ""

    def _buzz(self, data: str) -> str | ReplyError:
        if not data:
            return "1" if self.buzzer else "0"
        state, count = data[:1], data[1:]
        if state not in ("0", "1") or (count and not (count.isascii() and count.isdigit() and 1 <= int(count) <= 99)):
            return ReplyError.OUT_OF_RANGE
        self.buzzer = state == "1"
        return ""

    def _phase(self, data: str) -> str | ReplyError:
        if not data:
            return f"{self.phase:02d}"
        if not (data.isascii() and data.isdigit() and 1 <= int(data) <= 41):
            return ReplyError.OUT_OF_RANGE
        self.phase = int(data)
        return ""

    def _function(self, data: str) -> str | ReplyError:
        if not data:
            return self.functions.get(self.phase, "RAT")
        name = next((f for f in sorted(PHASE_FUNCTIONS, key=len, reverse=True) if data.startswith(f)), None)
        rest = data[len(name):] if name else ""
        if name is None or (rest and not (rest.isascii() and rest.isdigit() and int(rest) <= 99)):
            return ReplyError.OUT_OF_RANGE
        self.functions[self.phase] = data
        return ""

"""The run log: every run's record appended to `runs.jsonl` as it ends, read back to resume.

A killed experiment or sweep keeps every record it had written; `RunLog.open(path, resume=True)`
reads them back, drops a last line the kill cut in half (the file is cut back to the last whole
line, so the next record starts on a line of its own), and tells which runs are done, so that
only the others run again. Runs are told apart by `run_key`: the sweep point (None in an
experiment), oocyte, trial, controller and run seed. What a run ran under beyond its key (its fault
table, parameter overrides and settings) is its `conditions`, a digest kept in its record: a resume
under other `--faults`, `--settings` or `--set` than the records' is refused, not mixed in.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Hashable

from orient.errors import InputError


def run_key(run: dict[str, Any]) -> tuple[Hashable, ...]:
    """What tells one run apart from every other (a task and its record give the same key)."""
    return (run.get("point"), run["oocyte"], run["trial"], run["controller"], run["seed"])


CONDITIONS = ("faults", "params", "settings")


def conditions_of(task: dict[str, Any]) -> str:
    """A digest of what a run runs under beyond its key: its fault table, parameter overrides and settings."""
    given = {k: task[k] for k in CONDITIONS if task.get(k)}
    return hashlib.sha256(json.dumps(given, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_records(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The whole records of a runs.jsonl and the bytes they take; a last line the kill cut is left out.

    A line that is not a JSON object anywhere but after the last newline is damage, not a kill:
    an InputError names its line."""
    data = path.read_bytes()
    *whole, tail = data.split(b"\n")
    records: list[dict[str, Any]] = []
    for number, line in enumerate(whole, start=1):
        if not line.strip():
            continue
        record = _record(line)
        if record is None:
            raise InputError(f"{path}: line {number} is not a run record; only the last line may be cut")
        records.append(record)
    kept = len(data) - len(tail)
    last = _record(tail) if tail.strip() else None
    if last is not None:  # whole but for its newline (killed between the two): keep it
        records.append(last)
        kept = len(data)
    return records, kept


def _record(line: bytes) -> dict[str, Any] | None:
    try:
        value = json.loads(line)
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


@dataclass
class RunLog:
    """runs.jsonl of one experiment or sweep, open for appending; `done` holds the records read back."""

    path: Path
    done: list[dict[str, Any]] = field(default_factory=list)
    _stream: IO[str] | None = None

    @classmethod
    def open(cls, path: str | Path, *, resume: bool = False) -> "RunLog":
        """Start the log afresh, or (`resume`) keep the whole records already in it and append after them."""
        p = Path(path)
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            if resume and p.exists():
                done, good = read_records(p)
                with open(p, "r+b") as f:
                    f.truncate(good)
                    if good and not _ends_with_newline(f, good):
                        f.seek(good)
                        f.write(b"\n")
                log = cls(p, done)
                log._stream = open(p, "a", encoding="utf-8")
            else:
                log = cls(p)
                log._stream = open(p, "w", encoding="utf-8")
        except OSError as exc:
            raise InputError(f"{p}: {exc}") from exc
        return log

    def done_keys(self) -> set[tuple[Hashable, ...]]:
        return {run_key(r) for r in self.done}

    def append(self, record: dict[str, Any]) -> None:
        """One run's record, written and flushed at once (a kill after this keeps it)."""
        assert self._stream is not None, "the run log is closed"
        self._stream.write(json.dumps(record, default=str) + "\n")
        self._stream.flush()

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None


def _ends_with_newline(f: IO[bytes], length: int) -> bool:
    f.seek(length - 1)
    return f.read(1) == b"\n"


def pending(tasks: list[dict[str, Any]], log: RunLog) -> list[dict[str, Any]]:
    """The tasks whose runs are not in the log yet; an InputError when the log holds runs of another design."""
    keys = {run_key(t) for t in tasks}
    foreign = [r for r in log.done if run_key(r) not in keys]
    if foreign:
        r = foreign[0]
        raise InputError(f"--resume: {log.path} holds {len(foreign)} run(s) not in this design (first: oocyte "
                         f"{r.get('oocyte')} trial {r.get('trial')} {r.get('controller')} seed {r.get('seed')}); "
                         f"give the same seed and design as the run that wrote it, or another --out")
    by_key = {run_key(t): t for t in tasks}
    other = [r for r in log.done if "conditions" in r and r["conditions"] != conditions_of(by_key[run_key(r)])]
    if other:
        r = other[0]
        raise InputError(f"--resume: {log.path} holds {len(other)} run(s) made under other conditions than these "
                         f"(first: oocyte {r.get('oocyte')} trial {r.get('trial')} {r.get('controller')}: its "
                         f"{', '.join(CONDITIONS)} differ); give the same --faults, --settings and --set as the run "
                         f"that wrote it, or another --out")
    done = log.done_keys()
    return [t for t in tasks if run_key(t) not in done]

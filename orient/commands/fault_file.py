"""The one reader of the TOML files of per-device tables: `--faults FILE` (`orient run`,
`orient emulate`, `orient experiment`) and `orient emulate --options FILE`.

Errors are bad input (InputError, exit 2) naming the option and the file: unreadable, not
TOML, or (for faults) a table the emulators would refuse (rig.emulated.check_faults).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from orient.errors import InputError


def read_tables(path: str, flag: str, what: str) -> dict:
    """The TOML document at `path` (`flag` and `what` name it in errors)."""
    try:
        return tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot read the {what}: {exc.strerror or exc}") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{flag} {path}: not valid TOML: {exc}") from exc


def load_faults(path: str, flag: str = "--faults") -> dict:
    """The fault tables of a `--faults FILE` (a TOML table per device), checked as the emulators would."""
    from rig.emulated import check_faults

    faults = read_tables(path, flag, "fault file")
    try:
        check_faults(faults)
    except ValueError as exc:
        raise InputError(f"{flag} {path}: {exc}") from exc
    return faults

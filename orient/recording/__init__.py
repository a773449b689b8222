"""Recordings of sessions (issue 7): record a run to MCAP, replay it through the same controller, report it.

    from orient.recording import record_emulated, replay, write_report
    summary = record_emulated("sessions/s.mcap", seed=6, controller="lqr", target_rad=math.pi / 2)
    result = replay("sessions/s.mcap")          # {"identical", "messages", "first_divergence", ...}
    figures = write_report("sessions/s.mcap", "report/")

The recorder, the replay ports, camera and clock are in `rig/` (rig/recorder.py,
rig/replay.py): they stand in for the wire. This package composes them with the
orchestrator. Names are imported on first use (the CLI loads this package for every
command; MCAP, protobuf and matplotlib only when a recording is made or read).
"""

from __future__ import annotations

from typing import Any

_NAMES = {
    "replay": "replay_run", "RecordedEstimator": "replay_run",
    "record_emulated": "session", "record_on_rig": "session", "RecordingEstimator": "session",
    "session_metadata": "session", "write_report": "report", "summary_rows": "report",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str) -> Any:
    module = _NAMES.get(name)
    if module is None:
        raise AttributeError(f"module 'orient.recording' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(f"orient.recording.{module}"), name)

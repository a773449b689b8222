"""Recordings of sessions (issue 7): record a run to MCAP, replay it through the same controller, report it.

    from orient.recording import record_emulated, replay, write_report
    summary = record_emulated("sessions/s.mcap", seed=6, controller="lqr", target_rad=math.pi / 2)
    result = replay("sessions/s.mcap")          # {"identical", "messages", "first_divergence", ...}
    figures = write_report("sessions/s.mcap", "report/")

The recorder, the replay ports, camera and clock are in `rig/` (rig/recorder.py,
rig/replay.py): they stand in for the wire. This package composes them with the
orchestrator.
"""

from .replay_run import replay
from .session import RecordingEstimator, record_emulated, session_metadata

__all__ = ["RecordingEstimator", "record_emulated", "replay", "session_metadata", "write_report"]


def write_report(*args, **kwargs):  # noqa: ANN002, ANN003 - matplotlib only when a report is drawn
    """See orient.recording.report.write_report."""
    from .report import write_report as _write

    return _write(*args, **kwargs)

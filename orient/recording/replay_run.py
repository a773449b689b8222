"""Re-driving a recording through the orchestrator (`orient replay`).

The orchestrator, the controller and the real drivers run again, on the replay ports,
camera and clock of rig/replay.py, with the recorded configuration, controller,
parameters and target. Vision is replayed from the recording by default
(`RecordedEstimator` hands back the recorded image-pixel estimates in order), so the
check covers everything from the estimate to the bytes on the wire; `vision="rerun"`
runs the shipped vision on the recorded frames instead (lossless recordings only).

The verdict: `identical` (true when every port message matched, up to the end of a
truncated file), `messages` (port messages compared), `first_divergence` (null, or
time, port, expected and actual bytes, the state and the last estimate before it).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

from orient.orchestrator.settings import RunSettings, from_old_context
from orient.parameters import Parameters
from rig.recorder import IMAGE_ESTIMATE_TOPIC, SHARPNESS_TOPIC
from rig.replay import ReplaySession, metadata_json, read_recording


class RecordedEstimator:
    """The recorded estimates, in order, as objects the orchestrator reads (zona px, polar body px)."""

    def __init__(self, session: ReplaySession) -> None:
        self.session = session
        self.items = [m.json() for m in session.recording.messages if m.topic == IMAGE_ESTIMATE_TOPIC]
        self.index = 0
        self.sharpness_items = [m.json() for m in session.recording.messages if m.topic == SHARPNESS_TOPIC]
        self.sharpness_index = 0

    def sharpness(self, image: Any, x_px: float, y_px: float, half_px: float) -> float:
        """The recorded focus measures, in order (the refocus's sweep: orient/orchestrator/refocus.py)."""
        s = self.session
        if self.sharpness_index >= len(self.sharpness_items):
            raise s.out_of_records("vision", f"the controller asked for focus measure {self.sharpness_index}; "
                                             f"the recording has {len(self.sharpness_items)}")
        item = self.sharpness_items[self.sharpness_index]
        self.sharpness_index += 1
        return float(item["sharpness"])

    def outline_sharpness(self, image: Any, x_px: float, y_px: float, um_per_px: float) -> float:
        """The recorded outline measures, in the same sequence as `sharpness` (both the refocus's)."""
        return self.sharpness(image, x_px, y_px, 0.0)

    def estimate(self, frame: Any, um_per_px: float) -> Any:
        s = self.session
        if self.index >= len(self.items):
            raise s.out_of_records("vision", f"the controller asked for estimate {self.index}; "
                                             f"the recording has {len(self.items)}")
        item = self.items[self.index]
        self.index += 1
        z, pb = item.get("zona"), item.get("polar_body")
        return SimpleNamespace(
            zona=None if z is None else SimpleNamespace(**z),
            polar_body=None if pb is None else SimpleNamespace(**pb),
            orientation_rad=item.get("orientation_rad"), best_p=item.get("best_p"))


class _Tracker:
    """Notes the state and the last estimate on the session (for the divergence report)."""

    def __init__(self, session: ReplaySession) -> None:
        self.session = session
        self.states: list[str] = []

    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        self.session.state = state
        self.states.append(state)

    def on_estimate(self, t_s: float, estimate: dict) -> None:
        self.session.last_estimate = {"t_s": t_s, **estimate}


def recorded_settings(meta: dict) -> tuple[RunSettings, str]:
    """The settings the recording ran under, and how they were found: "recorded" (whole), "recorded as
    overrides" (a recording before issue 18: its `context` over today's defaults) or "not recorded: today's
    defaults"."""
    if meta.get("settings") is not None:
        return RunSettings.from_dict(meta["settings"]), "recorded"
    if meta.get("context"):
        return from_old_context(meta["context"]), "recorded as overrides of today's defaults"
    return RunSettings(), "not recorded: today's defaults"


def replay(path: str | Path, *, params: Parameters | None = None, controller: str | None = None,
           target_rad: float | None = None, vision: str = "recorded") -> dict[str, Any]:
    """Replay a recording; the verdict (see module doc). Raises rig.replay.RecordingError on an unreadable file."""
    from orient.orchestrator import run_on_rig

    rec = read_recording(path)
    meta = metadata_json(rec, "session")
    if not meta:
        from rig.replay import RecordingError

        raise RecordingError(f"{path}: no session metadata (not a recording made by oocyte-orient?)")
    session = ReplaySession(rec)
    rig = session.build_rig()
    params = params or Parameters.from_mapping(meta["params"])
    controller = controller or meta.get("controller", "lqr")
    target = meta["target_rad"] if target_rad is None else target_rad
    kwargs: dict[str, Any] = {}
    error = metadata_json(rec, "estimator").get("error")
    if error:
        kwargs["estimator_factory"] = lambda: (None, error)
    elif vision == "rerun":
        if not meta.get("frames", {}).get("lossless"):
            raise ValueError(f"{path}: frames were not recorded losslessly; vision cannot be re-run on them")
        try:
            from orient.vision.pipeline import VisionPipeline

            kwargs["estimator"] = VisionPipeline()
        except Exception as exc:  # noqa: BLE001 - a missing model is bad input for this replay, said so
            raise ValueError(f"vision cannot be re-run: {type(exc).__name__}: {exc}") from exc
    elif vision == "recorded":
        kwargs["estimator"] = RecordedEstimator(session)
    else:
        raise ValueError(f"vision must be 'recorded' or 'rerun', got {vision!r}")
    tracker = _Tracker(session)
    settings, settings_note = recorded_settings(meta)
    summary = run_on_rig(rig, controller=controller, target_rad=target, params=params, settings=settings,
                         observers=[tracker], seed=meta.get("seed"), **kwargs)
    verdict = session.finish()
    recorded_states = [p["state"] for _, p in rec.json("/orchestrator/state")]
    verdict.update({
        "file": str(path),
        "states_match": recorded_states == tracker.states[:len(recorded_states)] if rec.truncated
        else recorded_states == tracker.states,
        "replayed": {k: summary.get(k) for k in ("reached", "fault", "cycles", "steps", "states")},
        "recorded": {k: (rec.end_summary() or {}).get(k) for k in ("reached", "fault", "cycles", "steps")},
        "controller": controller, "seed": meta.get("seed"), "sim_time_s": session.clock.now(),
        "end_s": rec.end_s(),
        "settings": settings_note,
    })
    if session.ended is not None or (rec.truncated and verdict["first_divergence"] is None):
        verdict["ended"] = session.ended or f"the recording ends at t = {rec.end_s():.6f} s ({rec.problem})"
    return verdict

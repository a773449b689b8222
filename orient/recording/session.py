"""Recording one run: the recorder (rig/recorder.py) on the bench, the session's metadata, the estimates.

`record_emulated(path, seed, ...)` is `orient.orchestrator.run_emulated` with a
`Recorder` attached once the bench is up (every port tapped, the camera wrapped) and
among the observers (states, estimates, decisions, truth). `RecordingEstimator` wraps
vision and logs each raw estimate in image pixels on `/vision/image_estimate`: replay
feeds exactly these back to the orchestrator (so it checks control, planning, the
orchestrator and the drivers against the recorded wire, whatever the frames' encoding).
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any, Iterable

from orient import __version__
from orient.orchestrator.settings import RunSettings
from orient.parameters import DEFAULT, Parameters
from rig.recorder import IMAGE_ESTIMATE_TOPIC, SHARPNESS_TOPIC, FrameEncoding, Recorder

from .signals import StopSignals
from .signals import active as active_stop_signals

WALL_KEYS = ("wall_time_s", "realtime_factor")
ZONA_KEYS = ("cx_px", "cy_px", "a_px", "b_px", "angle_deg")


def image_estimate_payload(est: Any, index: int) -> dict:
    """Everything the orchestrator reads of a vision estimate (zona ellipse, polar body, orientation, the
    CNN's best p), in image pixels, as JSON: replay hands exactly this back."""
    zona = getattr(est, "zona", None)
    pb = getattr(est, "polar_body", None)
    out: dict[str, Any] = {
        "index": index,
        "zona": None if zona is None else {k: float(getattr(zona, k)) for k in ZONA_KEYS},
        "polar_body": None if pb is None else {"x_px": float(pb.x_px), "y_px": float(pb.y_px),
                                                "p": float(getattr(pb, "p", math.nan))}
    }
    orientation = getattr(est, "orientation_rad", None)
    out["orientation_rad"] = None if orientation is None else float(orientation)
    best_p = getattr(est, "best_p", None)   # the search centres a find on it (orient/orchestrator/steps.observe)
    out["best_p"] = None if best_p is None else float(best_p)
    return out


class RecordingEstimator:
    """Vision, with every estimate logged (image pixels) on the recorder."""

    def __init__(self, inner: Any, recorder: Recorder) -> None:
        self.inner = inner
        self.recorder = recorder
        self.count = 0
        self.sharpness_count = 0

    def estimate(self, frame: Any, um_per_px: float) -> Any:
        est = self.inner.estimate(frame, um_per_px)
        payload = image_estimate_payload(est, self.count)
        self.recorder.log(IMAGE_ESTIMATE_TOPIC, self.recorder.now(), payload)
        self.recorder.annotate(payload["zona"], payload["polar_body"])   # drawn over the frame (Foxglove)
        self.count += 1
        return est

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()

    def sharpness(self, image: Any, x_px: float, y_px: float, half_px: float) -> float:
        """The focus measure the refocus asks for (orient/orchestrator/refocus.py), logged for replay."""
        from orient.vision.sharpness import window_sharpness

        measure = getattr(self.inner, "sharpness", None) or window_sharpness
        return self._log_sharpness(x_px, y_px, half_px, float(measure(image, x_px, y_px, half_px)))

    def outline_sharpness(self, image: Any, x_px: float, y_px: float, um_per_px: float) -> float:
        """The refocus's coarse measure (the polar body's outline), logged for replay on the same
        topic as `sharpness`, in the order asked."""
        from orient.vision.sharpness import outline_sharpness

        measure = getattr(self.inner, "outline_sharpness", None) or outline_sharpness
        return self._log_sharpness(x_px, y_px, 0.0, float(measure(image, x_px, y_px, um_per_px)), "outline")

    def _log_sharpness(self, x_px: float, y_px: float, half_px: float, value: float,
                       measure: str | None = None) -> float:
        """One focus measure on /vision/sharpness, numbered in the order asked (replay feeds them back so)."""
        item = {"index": self.sharpness_count, "x_px": float(x_px), "y_px": float(y_px), "half_px": float(half_px)}
        if measure is not None:
            item["measure"] = measure
        item["sharpness"] = value
        self.recorder.log(SHARPNESS_TOPIC, self.recorder.now(), item)
        self.sharpness_count += 1
        return value


def run_parameters(params: Parameters | None) -> Parameters:
    """The parameters the run will use: as given, else the orchestrator's run defaults."""
    if params is not None:
        return params
    try:
        from orient.orchestrator.tuning import RUN_PARAMETERS
    except ImportError:  # an orchestrator without run defaults
        return DEFAULT
    return RUN_PARAMETERS


def controller_gains(controller: str, params: Parameters) -> dict[str, Any]:
    """The gains the controller runs with (LQR: K from the weights; PID: kP, kI, kD)."""
    if controller == "lqr":
        from orient.control import default_gains

        g = default_gains(params)
        return {"kp_um2_per_rad": g.kp_um2_per_rad, "kd_um2_s_per_rad": g.kd_um2_s_per_rad,
                "w1": g.w1, "w2": g.w2}
    if controller == "pid":
        return dict(vars(params.pid))
    return {}


def git_commit() -> str | None:
    """The source tree's git commit (with "+dirty" when it has changes), or None outside a git checkout."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "") if head else None


def session_metadata(*, seed: int | None, scenario: Any, controller: str, target_rad: float,
                     params: Parameters, faults: dict | None, estimator: str, settings: RunSettings | None,
                     frames: FrameEncoding) -> dict[str, dict[str, Any]]:
    """The `session` metadata record: what a replay and a report need to know about the run."""
    if isinstance(scenario, (str, Path)):
        path = Path(scenario)
        scen: Any = {"path": str(path), "text": path.read_text() if path.is_file() else None}
    else:
        scen = scenario
    return {"session": {
        "seed": seed, "scenario": scen, "controller": controller, "target_rad": target_rad,
        "params": params.to_dict(), "gains": controller_gains(controller, params), "faults": faults,
        "estimator": estimator, "settings": (settings or RunSettings()).to_dict(), "software_version": __version__,
        "git_commit": git_commit(),
        "frames": {"format": frames.format, "quality": frames.quality, "scale": frames.scale,
                   "every": frames.every, "lossless": frames.lossless},
        "wall_time_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }}


def record_emulated(path: str | Path, seed: int, *, scenario: Any = None, controller: str = "lqr",
                    target_rad: float = math.pi / 2, faults: dict | None = None, params: Parameters | None = None,
                    estimator: Any = None, frames: FrameEncoding | None = None, observers: Iterable = (),
                    on_state: Any = None, bench_hook: Any = None, sinks: Iterable = (),
                    settings: RunSettings | None = None, config: Any = None) -> dict:
    """One emulated run, recorded to `path`; the run's summary (with `recording`: the file).
    `sinks`: live views fed every message as it is written (orient/live.py)."""
    from orient.orchestrator import run_emulated

    params = run_parameters(params)
    frames = frames or FrameEncoding()
    name = "VisionPipeline" if estimator is None else getattr(estimator, "__name__", type(estimator).__name__)
    recorder = Recorder(path, frames=frames, metadata=session_metadata(
        seed=seed, scenario=scenario, controller=controller, target_rad=target_rad, params=params,
        faults=faults, estimator=name, settings=settings, frames=frames))
    recorder.sinks.extend(sinks)

    def hook(bench: Any) -> None:
        recorder.attach(bench.rig)
        drawn = getattr(bench, "scenario", None)
        try:
            recorder.add_metadata("scenario", {"drawn": asdict(drawn) if is_dataclass(drawn) else None})
        except (TypeError, ValueError):
            recorder.add_metadata("scenario", {"drawn": repr(drawn)})
        if bench_hook is not None:
            bench_hook(bench)

    kwargs = _estimator_kwargs(estimator, recorder, settings)
    stop = _listen(recorder)
    summary: dict | None = None
    try:
        summary = run_emulated(seed, scenario=scenario, controller=controller, target_rad=target_rad, faults=faults,
                               params=params, observers=[recorder, *observers], on_state=on_state,
                               bench_hook=hook, settings=settings, config=config, **kwargs)
    finally:
        _close(recorder, summary, stop)
    return _noted(summary, recorder)


def record_on_rig(path: str | Path, rig: Any, *, controller: str = "lqr", target_rad: float = math.pi / 2,
                  params: Parameters | None = None, estimator: Any = None, frames: FrameEncoding | None = None,
                  observers: Iterable = (), on_state: Any = None, seed: int | None = None, sinks: Iterable = (),
                  settings: RunSettings | None = None) -> dict:
    """`run_on_rig` on an open (real) rig, recorded to `path`; the summary (the caller closes the rig).
    `sinks`: live views fed every message as it is written (orient/live.py)."""
    from orient.orchestrator import run_on_rig

    params = run_parameters(params)
    frames = frames or FrameEncoding()
    name = "VisionPipeline" if estimator is None else type(estimator).__name__
    recorder = Recorder(path, frames=frames, metadata=session_metadata(
        seed=seed, scenario=None, controller=controller, target_rad=target_rad, params=params, faults=None,
        estimator=name, settings=settings, frames=frames))
    recorder.sinks.extend(sinks)
    recorder.attach(rig)
    stop = _listen(recorder)
    summary: dict | None = None
    try:
        summary = run_on_rig(rig, controller=controller, target_rad=target_rad, params=params, seed=seed,
                             observers=[recorder, *observers], on_state=on_state,
                             settings=settings, **_estimator_kwargs(estimator, recorder, settings))
    finally:
        _close(recorder, summary, stop)
    return _noted(summary, recorder)


def _estimator_kwargs(estimator: Any, recorder: Recorder, settings: RunSettings | None) -> dict[str, Any]:
    """Vision for the run (None: the models `settings` names), wrapped so that each estimate is recorded (a load
    failure is noted)."""
    from orient.orchestrator.api import default_estimator

    if estimator is None:
        def factory() -> tuple[Any, str | None]:
            est, why = default_estimator((settings or RunSettings()).vision)
            if why is not None:
                recorder.add_metadata("estimator", {"error": why})
                return None, why
            return RecordingEstimator(est, recorder), None

        return {"estimator_factory": factory}
    if isinstance(estimator, type) or (callable(estimator) and not hasattr(estimator, "estimate")):
        return {"estimator": lambda bench: RecordingEstimator(estimator(bench), recorder)}
    return {"estimator": RecordingEstimator(estimator, recorder)}


def _listen(recorder: Recorder) -> StopSignals | None:
    """The stop signals' handlers installed around this run (orient run installs them), told to note a
    signal on the recording (where replay stops)."""
    stop = active_stop_signals()
    if stop is not None:
        stop.on_interrupt(recorder.interrupt)
    return stop


def _close(recorder: Recorder, summary: dict | None, stop: StopSignals | None = None) -> None:
    """The session's end: its summary, and how a stop signal ended it (a signal in here is only noted)."""
    if stop is not None:
        stop.finished()
    interrupted = None
    if stop is not None and stop.first is not None:
        interrupted = {"signal": stop.first, "aborted": stop.aborted, "received": list(stop.received)}
        if summary is not None:
            summary["interrupted"] = stop.first
    if summary is not None:  # wall time in metadata only: the messages of a seed's run stay the same
        recorder.add_metadata("timing", {k: summary.get(k) for k in WALL_KEYS})
    recorder.close(None if summary is None else {k: v for k, v in summary.items() if k not in WALL_KEYS},
                   interrupted=interrupted, complete=summary is not None and interrupted is None)


def _noted(summary: dict, recorder: Recorder) -> dict:
    summary["recording"] = str(recorder.path)
    summary["recording_messages"] = recorder.messages
    summary["recording_s"] = recorder.encode_s
    summary["recording_writer_s"] = recorder.writer_s
    return summary

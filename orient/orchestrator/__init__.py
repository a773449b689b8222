"""The orchestrator (issue 6): a state machine sequencing plain step functions over (rig, estimator, controller).

Library API (the recorder of issue 7 and the experiment harness of issue 8 use it)::

    class RunObserver(Protocol):      # all payloads JSON-serialisable dicts, times on the rig clock
        def on_state(self, t_s: float, state: str, reason: str | None) -> None: ...
        def on_estimate(self, t_s: float, estimate: dict) -> None: ...   # zona ellipse (bench µm), polar body (µm) or None, orientation_rad
        def on_decision(self, t_s: float, decision: dict) -> None: ...   # cycle, step, expected/measured increment, error e, d, d', P (tip target µm)
        def on_truth(self, t_s: float, truth: dict) -> None: ...         # emulated bench only
        def on_cycle(self, t_s: float, result: dict) -> None: ...        # an in-plane cycle's result (summary.cycle_result)
        def on_search(self, t_s: float, result: dict) -> None: ...       # an out-of-plane search's (summary.search_result)
        def on_result(self, t_s: float, summary: dict) -> None: ...      # the run's summary, once, without tip_path
    RunContext.observers: list[RunObserver]   # notified by the steps/machine
    def run_emulated(seed: int, *, scenario=None, controller: str = "lqr", target_rad: float = math.pi/2,
                     faults: dict | None = None, params=None, settings: RunSettings | None = None,
                     observers=(), estimator=None) -> dict   # the summary dict (same keys as `orient run --json`)

The run's settings are data (settings.py: `RunSettings`, from TOML or `section.name=value` overrides);
docs/orchestrator.md draws the machine, its states and the settings each reads.

Payloads. on_estimate: {"frame_t_s", "zona": {"centre_x_um", "centre_y_um", "semi_major_um",
"semi_minor_um", "angle_rad"} | None, "polar_body_um": [x, y] | None, "orientation_rad": float | None}.
on_decision: {"cycle", "step", "direction", "expected_increment_rad", "measured_increment_rad",
"error_rad" (e, the controller's lag θd − θ), "error_rate_rad_s", "remaining_rad" (target − θ),
"d_um", "d_prime_um", "P_um": [x, y, z]}. on_truth: `EmulatedBench.truth()` as JSON.
on_cycle: {"cycle", "event", "direction", "duration_s", "steps", "max_d_prime_um", "total_d_prime_um",
"remaining_deg", "indentation_gain", "slip_steps", "settle_checks"}. on_search: {"event" ("found" or None),
"fault" (None or the reason), "duration_s", "searches_time_s", "found_way", "resweeps"}. on_result: the
summary `run_emulated` returns, less "tip_path".
An observer method that raises is dropped (noted in `RunContext.observer_errors`); the run goes on.

`run_emulated` also takes `estimator` as an object with `.estimate(image, um_per_px)` or a
factory `estimator(bench)`; None uses the shipped VisionPipeline (a fault with the reason
when the model cannot load). `run_on_rig(rig, ...)` is the same on an open (real) rig.
"""

from .api import run_emulated, run_on_rig
from .machine import OrientationMachine, run
from .context import RunContext
from .observer import RunObserver
from .settings import RunSettings
from .summary import summarise

__all__ = ["OrientationMachine", "RunContext", "RunObserver", "RunSettings", "run", "run_emulated", "run_on_rig",
           "summarise"]

"""Library entry points: one whole orientation run, returning the summary dict.

`run_emulated` brings up the emulated bench for a seed (rig.emulated), runs the machine
and closes the bench; `run_on_rig` does the same on a rig already open (a real bench).
Both return what `orient run --json` prints (orient/orchestrator/summary.py). Both take the run's
`settings` whole (orient/orchestrator/settings.py; None: the shipped `RunSettings()`) and the method's
`params` (None: orient/orchestrator/tuning.py's `RUN_PARAMETERS`), the controller's indentation clip
brought down to the rig's safety ceiling where that is lower (`clipped_to_rig`).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Iterable

from dataclasses import replace

from orient.control import make_controller
from orient.parameters import Parameters
from rig.errors import RunInterrupted

from .machine import run as run_machine
from .context import RunContext
from .primitives import safe_state
from .settings import RunSettings
from .summary import bench_now_s, result_payload, summarise
from .tuning import RUN_PARAMETERS


def default_estimator(vision: Any = None) -> tuple[Any, str | None]:
    """The vision pipeline on the models `vision` (settings' `[vision]`; None: the shipped ones) names, or None and
    the reason it cannot be loaded."""
    from .settings import VisionSettings

    vision = vision or VisionSettings()
    try:
        from orient.vision.models import pipeline

        return pipeline(vision.detector_model, vision.centre_model), None
    except Exception as exc:  # noqa: BLE001 - a missing/corrupt model is a fault of this run, said so
        return None, f"vision: cannot load the polar body model ({type(exc).__name__}: {exc})"


def clipped_to_rig(params: Parameters, rig: Any) -> Parameters:
    """`params` with the controller's indentation clip (`limits.ceiling_um`) at most the rig's safety ceiling
    (`rig.limits.indentation_ceiling_um`): the lower wins, so the controller never asks what the rig refuses."""
    rig_ceiling = getattr(getattr(rig, "limits", None), "indentation_ceiling_um", None)
    if rig_ceiling is None or float(rig_ceiling) >= params.limits.ceiling_um:
        return params
    return replace(params, limits=replace(params.limits, ceiling_um=float(rig_ceiling)))


def run_on_rig(rig: Any, *, controller: str = "lqr", target_rad: float = math.pi / 2,
               params: Parameters | None = None, settings: RunSettings | None = None, observers: Iterable = (),
               estimator: Any = None, seed: int | None = None, truth_probe: Callable[[], dict] | None = None,
               on_state: Callable | None = None, estimator_factory: Callable | None = None) -> dict:
    """Orient on an open rig; the summary dict (the caller closes the rig)."""
    params = clipped_to_rig(params or RUN_PARAMETERS, rig)
    settings = settings or RunSettings()
    started = time.perf_counter()
    sim_started = rig.clock.now()
    why = None
    if estimator is None:
        estimator, why = estimator_factory() if estimator_factory is not None else default_estimator(settings.vision)
    ctx = RunContext(rig, estimator, make_controller(controller, params), target_rad, params=params,
                     settings=settings, truth_probe=truth_probe, observers=list(observers),
                     controller_kind=controller)
    if why is None:
        run_interruptible(ctx, on_state)
    else:
        ctx.state.fault = why
        ctx.state.states.append("fault")
        ctx.state.state_entered_s.append(bench_now_s(ctx))
        ctx.notify("on_state", "fault", why)
    summary = summarise(ctx, seed=seed, controller=controller, sim_time_s=rig.clock.now() - sim_started,
                        wall_time_s=time.perf_counter() - started,
                        final_truth=truth_probe() if truth_probe is not None else None)
    summary["safety_refusals"] = list(getattr(getattr(rig, "limits", None), "refusals", []) or [])
    ctx.notify("on_result", result_payload(summary))
    return summary


def run_interruptible(ctx: RunContext, on_state: Callable | None) -> None:
    """`run_machine`, with a SIGINT/SIGTERM that came between two states' work (or while `done` retracts)
    taken to the same safe stop as one inside a state's work (issue 24); one during a safe stop propagates."""
    try:
        run_machine(ctx, on_state=on_state)
    except RunInterrupted as exc:
        if ctx.state.fault is not None:   # a safe stop was under way: abort
            raise
        ctx.state.fault = f"interrupted by {exc.signal_name}"
        safe_state(ctx)
        ctx.state.states.append("fault")
        ctx.notify("on_state", "fault", ctx.state.fault)


def run_emulated(seed: int, *, scenario: Any = None, controller: str = "lqr", target_rad: float = math.pi / 2,
                 faults: dict | None = None, params: Parameters | None = None, settings: RunSettings | None = None,
                 observers: Iterable = (), estimator: Any = None, on_state: Callable | None = None,
                 bench_hook: Callable | None = None, device_options: dict | None = None,
                 estimator_factory: Callable | None = None, config: Any = None) -> dict:
    """One orientation on the emulated bench for `seed` (scenario: dict, TOML path or None); the summary.

    `estimator=None` uses the shipped VisionPipeline (or `estimator_factory()`: (estimator, why not)); `bench_hook(bench)` is called once the
    bench is up, before the run (tests attach taps there); `device_options` goes to the
    emulators (e.g. `{"stage": {"focus_fitted": False}}`: a bench without a focus drive); `config` a
    `rig.config.RigConfig` to start from (e.g. with the [calibration] `orient calibrate` measured).
    """
    from rig.emulated import open_emulated_rig   # here: a run on a real rig never loads the emulators

    with open_emulated_rig(seed, scenario, faults=faults, device_options=device_options, config=config) as bench:
        if bench_hook is not None:
            bench_hook(bench)
        if isinstance(estimator, type) or (callable(estimator) and not hasattr(estimator, "estimate")):
            estimator = estimator(bench)      # a factory of the bench (test doubles)
        return run_on_rig(bench.rig, controller=controller, target_rad=target_rad, params=params,
                          settings=settings, observers=observers, estimator=estimator, seed=seed,
                          truth_probe=bench.truth, on_state=on_state, estimator_factory=estimator_factory)

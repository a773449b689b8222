"""The work of each orchestrator state: plain functions of a `RunContext` (rig, estimator, controller).

Each step function does its state's work and returns the name of the event the machine
should take next (`machine.py` only sequences them). The primitives they use (observe,
command the tip, retract, the safe state) are in primitives.py, the context in context.py.
"""

from __future__ import annotations

from dataclasses import replace

from orient.mechanics.suction import HoldWatch, SuctionControl, literature_minimum_pa
from orient.model.geometry import Ellipse
from orient.parameters import Parameters
from orient.planning import between_cycles_um, choose_start
from orient.planning.path import CyclePlan, PlanningError

from .context import OrchestratorError, RunContext
from .cycle import hold_lost, plan_cycle, run_cycle
from .focus_search import order_search_directions
from .primitives import (calibrate_on_held_zona, command_tip, current_tip_um, lose_polar_body, observe, observe_polar_body,
                         remaining_rad, retract)
from .search import search_out_of_plane
from .settle import focused_rest
from .summary import cycle_result, search_result


def minimum_suction_pa(params: Parameters) -> float:
    """(G − Fb)/μH over the holding pipette's area: the least suction that holds (literature values)."""
    return literature_minimum_pa(params)


# --- the states' work ----------------------------------------------------------------


def step_idle(ctx: RunContext) -> str:
    ctx.rig.initialise()
    ctx.state.tip_um = ctx.rig.frames["injection"].to_bench(ctx.rig.injection.position())
    return "start"


def step_aspirate(ctx: RunContext, rate_ul_min: float = 5.0) -> str:
    """Holding suction to `ctx.settings.aspirate.pressure_pa` (just above the minimum), or left as found when None.

    The pump's estimate only integrates what it pumped: it does not know the line's
    suction at start. Withdrawing "up to" a target from an estimate of 0 doubled the
    emulated line's suction and the holding friction with it (the oocyte never turned),
    so by default the line is kept as found; the model keeps its aspiration value.
    """
    pump = ctx.rig.pump
    if ctx.settings.aspirate.pressure_pa is None:
        watch_the_hold(ctx)
        ctx.sample_truth()
        return "held"
    target = max(ctx.settings.aspirate.pressure_pa, 1.5 * minimum_suction_pa(ctx.params))
    now = pump.suction_estimate_pa()
    missing = target - now
    if missing > 1e-6:
        volume = pump.calibration.volume_for_suction_ul(missing)
        pump.withdraw(volume, rate_ul_min)
        pump.wait_idle()
    ctx.state.suction_pa = pump.suction_estimate_pa()
    ctx.params = replace(ctx.params, pipettes=replace(ctx.params.pipettes, aspiration_pressure_pa=target))
    watch_the_hold(ctx)
    ctx.sample_truth()
    return "held"


def watch_the_hold(ctx: RunContext) -> None:
    """The suction as a second input from here on, and the watch on the hold (orient/mechanics/suction.py)."""
    m = ctx.state.mechanics
    m.suction = SuctionControl(ctx.rig.pump, ctx.params, ctx.settings.suction, ctx.clock.now())
    m.hold = HoldWatch(ctx.settings.suction.lost_hold_um)


def step_detect(ctx: RunContext) -> str:
    if ctx.state.calibration is None:
        calibrate_on_held_zona(ctx)
    obs = observe_polar_body(ctx)
    if obs.ellipse is None:
        raise OrchestratorError("vision: no zona in view")
    hold_lost(ctx, obs)          # the first look is the hold's reference (orient/mechanics/suction.py)
    if obs.orientation_rad is None:
        return "search"
    rest = remaining_rad(ctx, obs.orientation_rad)
    if abs(rest) <= ctx.settings.cycle.tolerance_rad and abs(focused_rest(ctx, rest)) <= ctx.settings.cycle.tolerance_rad:
        return "reached"
    return "found"


def step_out_of_plane_search(ctx: RunContext) -> str:
    """Turn the oocyte about the in-plane y axis, one way then the other, until the polar body shows (search.py).

    A polar body near the edge of focus can be lost and searched for again several times in a
    run; all the searches together get `search.total_max_s`, so such a run ends in bounded time."""
    left_s = ctx.settings.search.total_max_s - ctx.state.search.time_s
    if left_s <= 0:
        raise OrchestratorError(f"polar body lost again: the run's out-of-plane searches used their "
                                f"{ctx.settings.search.total_max_s:.0f} s")
    started = ctx.clock.now()
    injection, search_ac = ctx.rig.injection, ctx.settings.search.acceleration_ac
    rig_ac = injection.accel_ac if search_ac is not None else None
    event, fault = None, None
    try:
        if search_ac is not None:
            injection.set_acceleration(search_ac)
        order_search_directions(ctx)
        event = search_out_of_plane(ctx, max_s=min(ctx.settings.search.max_s, left_s))
    except BaseException as exc:
        fault = f"{type(exc).__name__}: {exc}"
        raise
    finally:
        ctx.state.search.time_s += ctx.clock.now() - started
        ctx.notify("on_search", search_result(ctx, event, started, fault))
    if rig_ac is not None:          # the in-plane steps at the rig's (they lag a faster tip)
        injection.set_acceleration(rig_ac)
    return event


def _start_plan(ctx: RunContext, ellipse: Ellipse, direction: int) -> CyclePlan:
    try:
        return choose_start(ellipse, ctx.params, direction)
    except PlanningError as exc:
        raise OrchestratorError(f"planning: {exc}") from exc


def _cycles_used_up(ctx: RunContext) -> str:
    """The run's cycle budget is used up: out of contact, not reached, with the reason."""
    retract(ctx)
    ctx.state.not_reached_reason = f"target not reached within {ctx.settings.cycle.max_cycles} cycles" + (
        f"; {ctx.state.slip.slip_note}" if ctx.state.slip.slip_note else "")
    return "give_up"


def between_cycles_path(ctx: RunContext, ellipse: Ellipse, tip_um: tuple[float, ...],
                        plan: CyclePlan) -> list[tuple[float, float]]:
    """Retract, round and approach the next start (planning.between_cycles_um)."""
    return between_cycles_um(ellipse, (tip_um[0], tip_um[1]), plan)


def step_in_plane_cycle(ctx: RunContext) -> str:
    """One cycle (Appendix B) under the controller, slip-aware (orient/orchestrator/cycle.py).

    The cycle budget is checked here too: after a lost polar body the run comes back through
    detect, not through the reset cycle."""
    if ctx.state.cycles >= ctx.settings.cycle.max_cycles:
        return _cycles_used_up(ctx)
    obs = ctx.state.observation
    if obs is None or obs.ellipse is None or obs.orientation_rad is None:
        return lose_polar_body(ctx)
    rest = remaining_rad(ctx, obs.orientation_rad)
    if abs(rest) <= ctx.settings.cycle.tolerance_rad:
        rest = focused_rest(ctx, rest)    # checked with the polar body in focus, where the rig can (settle.py)
        if abs(rest) <= ctx.settings.cycle.tolerance_rad:
            return "reached"
        obs = ctx.state.observation
    direction = +1 if rest > 0 else -1
    if ctx.state.plan is None or ctx.state.plan.direction != direction:
        ctx.state.direction = direction
        ctx.state.plan = _start_plan(ctx, obs.ellipse, direction)
        tip = current_tip_um(ctx)
        for p in between_cycles_path(ctx, obs.ellipse, tip, ctx.state.plan):
            command_tip(ctx, p)
        obs = observe_polar_body(ctx)
        if obs.ellipse is None or obs.orientation_rad is None:
            return lose_polar_body(ctx)
    ctx.controller.reset()
    ctx.state.cycles += 1
    ctx.state.slip.cycle_gain = None
    started_s, first_step = ctx.clock.now(), len(ctx.state.commanded_um)
    event = run_cycle(ctx, ctx.state.plan, obs)
    ctx.notify("on_cycle", cycle_result(ctx, event, started_s, first_step))
    if ctx.state.slip.cycle_gain is not None:
        ctx.state.slip.indentation_gain = ctx.state.slip.cycle_gain
    if event == "cycle_used_up" and ctx.state.slip.cycles_without_turn >= ctx.settings.cycle.max_slipping_cycles:
        ctx.state.not_reached_reason = (f"the pipette slips: the oocyte did not turn in {ctx.state.slip.cycles_without_turn} "
                                  f"cycle(s) ({ctx.state.slip.slip_note})")
        return "give_up"
    return event


def step_reset_cycle(ctx: RunContext) -> str:
    """Retract, move round to a new start point (never past 9 o'clock), approach."""
    if ctx.state.cycles >= ctx.settings.cycle.max_cycles:
        return _cycles_used_up(ctx)
    obs = observe_polar_body(ctx)
    if obs.ellipse is None:
        raise OrchestratorError("vision: no zona in view between cycles")
    if obs.orientation_rad is None:
        retract(ctx)
        ctx.state.plan = None
        return "lost_between"
    rest = remaining_rad(ctx, obs.orientation_rad)
    direction = +1 if rest > 0 else -1
    tip = current_tip_um(ctx)
    try:
        plan = plan_cycle(ctx, obs.ellipse, direction)
    except PlanningError as exc:
        raise OrchestratorError(f"planning: {exc}") from exc
    for p in between_cycles_path(ctx, obs.ellipse, tip, plan):
        command_tip(ctx, p)
    ctx.state.plan = plan
    ctx.state.direction = direction
    observe(ctx)
    return "next_cycle"


def leave_contact(ctx: RunContext) -> None:
    """The run ends without a fault (target reached, or given up): the tip out of contact, the truth sampled."""
    retract(ctx)
    if ctx.state.mechanics.suction is not None:
        ctx.state.mechanics.suction.restore()     # the tip has left: the suction back up
    ctx.sample_truth()

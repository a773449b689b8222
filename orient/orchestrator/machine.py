"""The orchestrator's state machine (python-statemachine `StateChart`); it only sequences.

    idle → aspirate → detect → out_of_plane_search → in_plane_cycle ⇄ reset_cycle → done
                         └──────────────────────────↗        └→ detect (polar body lost)
                                                              └→ not_reached (the pipette slips,
                                                                 cycles used up: no fault, exit 1)
    fault: reachable from every state (retract the injection pipette, hold the suction, say why)

`run(ctx)` drives it: the work of the current state is the plain function in `STEPS`
(orient/orchestrator/steps.py), which returns the event to send next. Any exception
raised by a step (a device error, a refused command, a planning failure) sends `fail`:
the machine enters `fault`, `steps.safe_state` brings the rig to a safe state and the
reason is recorded in `ctx.fault`. A transition budget guards against a loop.
"""

from __future__ import annotations

from typing import Callable

from statemachine import State, StateChart

from . import steps as st
from .primitives import safe_state


class OrientationMachine(StateChart):
    idle = State(initial=True)
    aspirate = State()
    detect = State()
    out_of_plane_search = State()
    in_plane_cycle = State()
    reset_cycle = State()
    done = State(final=True)
    not_reached = State(final=True)
    fault = State(final=True)

    start = idle.to(aspirate)
    held = aspirate.to(detect)
    search = detect.to(out_of_plane_search)
    search_again = out_of_plane_search.to(out_of_plane_search)
    found = detect.to(in_plane_cycle) | out_of_plane_search.to(in_plane_cycle)
    reached = detect.to(done) | in_plane_cycle.to(done)
    cycle_used_up = in_plane_cycle.to(reset_cycle)
    next_cycle = reset_cycle.to(in_plane_cycle)
    lost = in_plane_cycle.to(detect)
    lost_between = reset_cycle.to(detect)
    give_up = in_plane_cycle.to(not_reached) | reset_cycle.to(not_reached)
    fail = (idle.to(fault) | aspirate.to(fault) | detect.to(fault) | out_of_plane_search.to(fault)
            | in_plane_cycle.to(fault) | reset_cycle.to(fault))


STEPS: dict[str, Callable[[st.RunContext], str]] = {
    "idle": st.step_idle,
    "aspirate": st.step_aspirate,
    "detect": st.step_detect,
    "out_of_plane_search": st.step_out_of_plane_search,
    "in_plane_cycle": st.step_in_plane_cycle,
    "reset_cycle": st.step_reset_cycle,
}


def describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def run(ctx: st.RunContext, machine: OrientationMachine | None = None,
        steps: dict[str, Callable[[st.RunContext], str]] | None = None, max_transitions: int = 200,
        on_state: Callable[[str, st.RunContext], None] | None = None) -> st.RunContext:
    """Drive the machine to `done` or `fault`; returns the context with what happened."""
    machine = machine or OrientationMachine()
    steps = steps or STEPS
    for _ in range(max_transitions):
        state = next(iter(machine.configuration)).id
        ctx.states.append(state)
        ctx.notify("on_state", state, ctx.fault if state == "fault" else None)
        if on_state is not None:
            on_state(state, ctx)
        if state == "done":
            try:
                st.step_done(ctx)
            except Exception as exc:  # noqa: BLE001 - reached, but the tip could not leave
                ctx.fault = f"done: {describe(exc)}"
                safe_state(ctx)
            return ctx
        if state == "not_reached":
            try:
                st.step_not_reached(ctx)
            except Exception as exc:  # noqa: BLE001 - gave up, and the tip could not leave
                ctx.fault = f"not_reached: {describe(exc)}"
                safe_state(ctx)
            return ctx
        if state == "fault":
            return ctx
        try:
            event = steps[state](ctx)
            machine.send(event)
        except Exception as exc:  # noqa: BLE001 - every failure ends in fault, with its reason
            ctx.fault = f"{state}: {describe(exc)}"
            safe_state(ctx)
            machine.send("fail")
    ctx.fault = f"{ctx.states[-1]}: transition budget of {max_transitions} used up"
    safe_state(ctx)
    machine.send("fail")
    ctx.states.append("fault")
    ctx.notify("on_state", "fault", ctx.fault)
    return ctx

"""The orchestrator's state machine (python-statemachine `StateChart`): it sequences the states' work and owns
their failures.

    idle → aspirate → detect → out_of_plane_search → in_plane_cycle ⇄ reset_cycle → done
                         └──────────────────────────↗        └→ detect (polar body lost)
                                                              └→ not_reached (the pipette slips,
                                                                 cycles used up: no fault, exit 1)
    fault: reachable from every state that is not final (retract the injection pipette, hold the suction, say why)

One place runs the work: `on_enter_state`, called by the machine on entering each state, tells the observers,
runs the state's step (`STEPS`, orient/orchestrator/steps.py) and sends the event the step returns. Any failure
of that work (an exception, a device error, a refused command, a planning failure, an event the state does not
take, the transition budget used up, a `RunInterrupted` from SIGINT/SIGTERM) sends `fail`: the machine enters
`fault`, whose entry brings the rig to its safe state once and keeps the reason in `ctx.state.fault`. The final
states have no way out and no work that can fail: a step whose event ends the run (`reached`, `give_up`) first
takes the tip out of contact (`steps.leave_contact`), as part of its own state's work, so a failure there is a
fault of that state. A `RunInterrupted` raised during the safe stop itself propagates (a second Ctrl-C aborts).
"""

from __future__ import annotations

from typing import Any, Callable

from statemachine import State, StateChart

from rig.errors import RunInterrupted

from . import steps as st
from .context import RunContext
from .primitives import safe_state
from .summary import bench_now_s

Step = Callable[[RunContext], str]


class OrientationMachine(StateChart):
    """The run's states and events; constructed with a context, it runs to a final state (see module doc)."""

    catch_errors_as_events = False       # the machine turns its states' failures into `fail` itself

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

    def __init__(self, ctx: RunContext, steps: dict[str, Step] | None = None, max_transitions: int = 200,
                 on_state: Callable[[str, RunContext], None] | None = None) -> None:
        self.ctx = ctx
        self.steps = steps or STEPS
        self.max_transitions = max_transitions
        self.on_state = on_state
        self.entered = 0
        super().__init__()

    def on_enter_state(self, target: State, **_: Any) -> None:
        """Entered `target`: tell the observers, then do its work (a final state's entry only records)."""
        ctx, name = self.ctx, target.id
        if target.final:
            self._record(name)
            if name == "done":
                ctx.state.reached = True
            elif name == "fault":
                safe_state(ctx)         # once, on entry; a RunInterrupted raised here propagates
            return
        try:
            self._record(name)
            self.entered += 1
            if self.entered > self.max_transitions:
                raise RuntimeError(f"transition budget of {self.max_transitions} used up")
            event = self.steps[name](ctx)
            if event not in EVENTS_FROM[name]:
                raise RuntimeError(f"event {event!r} is not one {name} takes ({', '.join(sorted(EVENTS_FROM[name]))})")
            if event in ENDING_EVENTS:
                st.leave_contact(ctx)
        except RunInterrupted as exc:
            ctx.state.fault = f"interrupted by {exc.signal_name}"
            event = "fail"
        except Exception as exc:  # noqa: BLE001 - every failure of a state's work ends in fault, with its reason
            ctx.state.fault = f"{name}: {type(exc).__name__}: {exc}"
            event = "fail"
        self.send(event)

    def _record(self, name: str) -> None:
        ctx = self.ctx
        ctx.state.states.append(name)
        ctx.state.state_entered_s.append(bench_now_s(ctx))
        ctx.notify("on_state", name, ctx.state.fault if name == "fault" else None)
        if self.on_state is not None:
            self.on_state(name, ctx)


STEPS: dict[str, Step] = {
    "idle": st.step_idle,
    "aspirate": st.step_aspirate,
    "detect": st.step_detect,
    "out_of_plane_search": st.step_out_of_plane_search,
    "in_plane_cycle": st.step_in_plane_cycle,
    "reset_cycle": st.step_reset_cycle,
}

# the events each state takes, but `fail` (the machine's own), from the machine's transitions
EVENTS_FROM: dict[str, set[str]] = {
    s.id: {str(e) for t in s.transitions for e in t.events if str(e) != "fail"} for s in OrientationMachine.states}
# the events that end the run without a fault: the tip leaves contact first (`steps.leave_contact`)
ENDING_EVENTS = {str(e) for s in OrientationMachine.states for t in s.transitions for e in t.events
                 if t.target.final and str(e) != "fail"}


def run(ctx: RunContext, steps: dict[str, Step] | None = None, max_transitions: int = 200,
        on_state: Callable[[str, RunContext], None] | None = None) -> RunContext:
    """Drive the machine to `done`, `not_reached` or `fault`; returns the context with what happened."""
    OrientationMachine(ctx, steps=steps, max_transitions=max_transitions, on_state=on_state)
    return ctx


def mermaid() -> str:
    """The machine as a mermaid state diagram, from its own transitions (docs/orchestrator.md shows it)."""
    lines = ["stateDiagram-v2", f"    [*] --> {OrientationMachine.initial_state.id}"]
    for state in OrientationMachine.states:
        for t in state.transitions:
            for event in t.events:
                lines.append(f"    {state.id} --> {t.target.id}: {event}")
        if state.final:
            lines.append(f"    {state.id} --> [*]")
    return "\n".join(lines)

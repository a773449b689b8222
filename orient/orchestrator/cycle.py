"""One in-plane (or out-of-plane) cycle under the controller, with the slip bookkeeping.

The plan is the paper's desired curve (eq. 17 at θd = θ0 + k·Δθd), placed on the oocyte
as measured: the contour is the cycle's start ellipse turned by the rotation vision
measured since the cycle started, at the measured centre, and the tip sits at the
plan's contact γ plus the lead θd − θ, d' inside along the normal. While the pipette
slips the lead grows a step at a time (the tip slides ahead over the zona, where α is
larger and eq. (5) asks for less force) and the controller's lag grows with it, so d'
rises until the oocyte turns. `cycle.max_lead_steps` bounds that lead (the plan is held
while the oocyte lags by more); holding it at one step (tip one step ahead of the
material point) was tried and is worse on the emulated bench: a static grip cannot
be loaded past its spring travel (~1 µm), and the oocyte crept at 0.3–0.5°/step.

A cycle ends at its usable range (90° − (θ + γ), or where the normal turns
vertical), where the tip's normal passes the grip limit of a cone (`grip_limit_rad`:
90° − λ − 5°), at the target (decided on the settled oocyte: settle.py; past it, the cycle
ends and the next turns back), when the polar body is lost, or when the oocyte has not
turned for `cycle.stuck_steps` steps, or after `STEP_BUDGET_FACTOR` times the plan's steps (an
oocyte that crawls at 0.1–0.5 of a step per step, or vision noise of that size, neither
counts as stuck nor as turning, and the plan is held while it lags). A cycle that ended without the oocyte turning at all is
a slipping cycle (`ctx.state.slip.slip_note`, `ctx.state.slip.cycles_without_turn`). Near the target the tip
advances by the rest (at most Δθd) rather than stopping at the target's polar angle:
the slip it built up stays between tip and oocyte, and a tip held there left the oocyte
short (high_ellipticity.toml, seed 5: stuck 5.8° short for 30 steps).

Between cycles the controller is reset (its interface), but the run keeps what the
last cycle learnt: d'/d at the step where the oocyte first kept up
(`ctx.state.slip.indentation_gain`) scales the next cycles' contact-mechanics d, so each cycle
does not overcome the slip from scratch; after a slipping cycle, the largest d'/d it
commanded (it was not enough). The next start is planned where that gain times d fits
under the ceiling (`plan_cycle`). With `none` the gain stays 1 (d' = d).

Zero error (the paper's "until the error reaches 0"): the first `cycle.keep_up_steps`
consecutive steps whose measured increment is at least `cycle.keep_up_fraction`·Δθd (one
alone can be vision's noise); the deformation is summed from the first
push of the first cycle to that step (`RunContext.mark_zero_error`).
"""

from __future__ import annotations

import math
from dataclasses import replace

from orient.mechanics.estimator import MechanicsEstimator
from orient.model.force import friction_angle_rad
from orient.model.geometry import Ellipse, depth_inside_um, normal_angle_rad
from orient.parameters import Parameters
from orient.planning.path import CyclePlan, PlanningError, choose_start, next_cycle, setpoint, tip_position_um

from .context import Observation, OrchestratorError, RunContext
from .primitives import command_tip, decide, keep_suction, lose_polar_body, observe_polar_body, remaining_rad
from .settle import settled_verdict
from .turn_check import axis_turn_rad, false_across_cycles, false_polar_body, reject

# A cycle's steps are bounded by this many times its planned steps (plus stuck_steps).
STEP_BUDGET_FACTOR = 3
START_HEADROOM = 1.0                 # a later cycle's d budget: this share of ceiling / learnt gain (learnt_parameters)
MIN_RANGE_RAD = math.radians(25.0)   # a cycle's start at least this far before the grip limit (plan_cycle)
GRIP_MARGIN_RAD = math.radians(5.0)  # the grip limit this short of where the cone lies flat (grip_limit_rad)
# The oocyte turns with the tip and lags it: a step's measured turn more than this past the tip's lead (or
# back) is vision on another object, not a turn (lost). Taken as a turn past the target it ends the cycle
# "reached" (trial 4 6 with frames grabbed again: vision 51.9° to 147.0° in a cycle, the truth at 51.9°).
JUMP_MARGIN_RAD = math.radians(5.0)
# A glitch: a step's measured turn back by more than `ctx.settings.cycle.glitch_back_rad` (but within JUMP_MARGIN_RAD) while
# the tip pushes forward. Experiment 020e9d3, trial 4 4: the tracker lost the polar body, a fresh detection
# landed 12 px off (vision 3.7° behind the truth for one frame), the lag it implied raised the LQR's d' to
# 3.47 µm and the true indentation reached 4.03 µm. Such a frame is not given to the controller: d' is held
# and the next frame's turn is measured from the last good one. The `GLITCH_FRAMES`th in a row is taken as
# the oocyte's real turn back (a recoil), as every such frame was before.
GLITCH_FRAMES = 2


def contact_ellipse(plan: CyclePlan, measured: Ellipse, rotated_rad: float) -> Ellipse:
    """The plan's start oocyte turned by `rotated_rad` (its direction), at the measured centre (ccw frame)."""
    cy = measured.centre_y_um if plan.direction > 0 else -measured.centre_y_um
    return replace(plan.start, centre_x_um=measured.centre_x_um, centre_y_um=cy,
                   theta_rad=plan.start.theta_rad + rotated_rad)


def to_bench(point: tuple[float, float], direction: int) -> tuple[float, float]:
    return point if direction > 0 else (point[0], -point[1])


def rotated_since(start_rad: float, now_rad: float, direction: int) -> float:
    """The rotation from `start_rad` to `now_rad` in the cycle's direction (wrapped)."""
    return math.remainder(now_rad - start_rad, 2 * math.pi) * direction


def learnt_parameters(ctx: RunContext) -> Parameters:
    """The run's parameters with the start budget for d (eq. 6) cut to what the learnt gain leaves.

    A later cycle commands about `state.slip.indentation_gain`·d, so it starts where that fits under the
    ceiling: d ≤ START_HEADROOM·ceiling/gain. Eq. (5) asks for less force at larger α, so the
    start moves round the contour to where the last cycle's d'/d is enough, instead of sliding
    the tip there at the ceiling for several steps (soft_slippery.toml, seed 5: 7–9 such steps
    in each of 7 cycles, 14.7 s; with this 1–2, 12.6 s). The gain is d'/d where the oocyte
    first kept up, which includes the controller's overshoot, so a headroom below 1 (0.9) and
    a shorter least range (15°) started too late round: 12 cycles of ~12°.
    """
    p = ctx.params
    if ctx.controller_kind == "none" or ctx.state.slip.indentation_gain <= 1.0:
        return p
    budget = START_HEADROOM * p.limits.ceiling_um / ctx.state.slip.indentation_gain
    if budget >= p.planning.start_indentation_max_um:
        return p
    return replace(p, planning=replace(p.planning, start_indentation_max_um=budget))


def plan_cycle(ctx: RunContext, ellipse: Ellipse, direction: int) -> CyclePlan:
    """The next cycle's plan: a new start within the learnt budget, but never less than `MIN_RANGE_RAD`
    before the grip limit (there, the start at that α); the run's own start if none fits."""

    def choose(params: Parameters) -> CyclePlan:
        if ctx.state.plan is not None and direction == ctx.state.plan.direction:
            return next_cycle(ellipse, ctx.state.plan, params)
        return choose_start(ellipse, params, direction)

    learnt = learnt_parameters(ctx)
    if learnt is not ctx.params:
        cap = grip_limit_rad(ctx.params) - MIN_RANGE_RAD
        try:
            plan = choose(learnt)
            if normal_angle_rad(plan.start, plan.gamma_rad) <= cap:
                return plan
        except PlanningError:
            pass
        f = ctx.params.friction
        margin = cap - friction_angle_rad(f.mu_injection) - friction_angle_rad(f.mu_holding)
        if margin > ctx.params.planning.start_margin_rad:
            try:
                return choose(replace(ctx.params, planning=replace(ctx.params.planning, start_margin_rad=margin)))
            except PlanningError:
                pass
    return choose(ctx.params)


def grip_limit_rad(params: Parameters) -> float:
    """The normal angle α past which the conical tip no longer grips: 90° − λ less a margin.

    The paper's limit (α = 90°, the pipette tangent) is for a line; a cone of half-apex λ
    lies flat on the zona at 90° − λ, and its grip fades before that (on the emulated bench
    from 6° before). Pushing on there costs deformation and turns nothing: on
    high_ellipticity.toml (seed 5) every cycle ended with ~14 such steps before this limit.
    """
    return min(params.planning.normal_limit_rad, math.pi / 2 - params.pipettes.tip_half_apex_angle_rad
               - GRIP_MARGIN_RAD)


def within_seen_zona(point_um: tuple[float, float], seen: Ellipse, d_prime_um: float,
                     slack_um: float) -> tuple[tuple[float, float], float]:
    """The tip no deeper than d' + `slack_um` inside the zona as vision sees it now; and how far it was pulled out.

    The tip is placed on the start contour turned by the polar body's measured turn. When
    that turn is wrong (a false or stuck polar body: the zona turns, the reading does not),
    the tip stays on a contour the oocyte has left and digs in: experiment trial 4 4
    (e = 0.19) reached 8.5 µm true at d' 3.5 µm, 7.9 µm inside the contour vision fitted.
    The fitted contour is noisier than the turn (the slack keeps that noise out), but it
    is where the zona is: the tip is moved out along its normal."""
    depth, (nx, ny) = depth_inside_um(seen, *point_um)
    excess = depth - (d_prime_um + slack_um)
    if excess <= 0.0:
        return point_um, 0.0
    return (point_um[0] + excess * nx, point_um[1] + excess * ny), excess


def place_tip(ctx: RunContext, point_um: tuple[float, float], seen: Ellipse, d_prime_um: float) -> tuple[float, float]:
    """The planned tip, bounded by the zona vision sees (`within_seen_zona`); the bound counted in the context."""
    p, pulled = within_seen_zona(point_um, seen, d_prime_um, ctx.settings.cycle.seen_depth_slack_um)
    if pulled > 0.0:
        ctx.state.slip.depth_bounded_steps += 1
        ctx.state.slip.depth_bounded_max_um = max(ctx.state.slip.depth_bounded_max_um, pulled)
    return p


def mechanics_of(ctx: RunContext, plan: CyclePlan) -> MechanicsEstimator | None:
    """The run's estimate of the oocyte's mechanics (made at the first in-plane cycle), or None where it does not
    apply: `mechanics.enabled` off, the `none` baseline (d' = d of the literature), an out-of-plane cycle."""
    if not ctx.settings.mechanics.enabled or ctx.controller_kind == "none" or plan.out_of_plane:
        return None
    m = ctx.state.mechanics
    if m.estimator is None:
        m.estimator = MechanicsEstimator(ctx.params, ctx.settings.mechanics, ctx.clock.now())
    return m.estimator


def holding_force_un(ctx: RunContext) -> float:
    """Fh of eq. (5) as the run believes it (the suction control's, else the model's)."""
    suction = ctx.state.mechanics.suction
    return suction.aspiration_force_un() if suction is not None else ctx.params.pipettes.aspiration_force_un


def hold_lost(ctx: RunContext, o: Observation) -> None:
    """A `lost hold` fault once the zona has left the holding pipette (orient/mechanics/suction.py: HoldWatch)."""
    watch = ctx.state.mechanics.hold
    reason = None if watch is None else watch.lost(o.ellipse)
    if reason is not None:
        raise OrchestratorError(reason)


def note_slip(ctx: RunContext, steps_stuck: int) -> None:
    """A slipping cycle, counted and said: the oocyte did not turn for the last `steps_stuck` steps."""
    ctx.state.slip.slip_cycles += 1
    ctx.state.slip.slip_note = (f"cycle {ctx.state.cycles}: the pipette slipped, the oocyte did not turn for {steps_stuck} "
                     f"steps at d' up to {max(ctx.state.commanded_um[-steps_stuck:]):.2f} µm")


class InPlaceCycle:
    """One cycle's steps from the observation at its start, as the paper's loop: press in at the contact
    (`contact`), then each step plan the setpoint with its lead (`plan_step`), push to the controller's d'
    (`push`), look and judge the frame (`judge`), learn whether the oocyte kept up (`learn`); `run` returns
    the event for the machine."""

    def __init__(self, ctx: RunContext, plan: CyclePlan, first: Observation) -> None:
        self.ctx, self.plan, self.first = ctx, plan, first
        self.c = ctx.settings.cycle
        self.direction, self.step = plan.direction, plan.step_rad
        self.theta0 = first.orientation_rad
        self.range_rad = plan.max_steps * plan.step_rad
        self.step_budget = STEP_BUDGET_FACTOR * plan.max_steps + self.c.stuck_steps
        self.grip_limit = grip_limit_rad(plan.params)
        self.gain = ctx.state.slip.indentation_gain if ctx.controller_kind != "none" else 1.0
        self.prev: Observation = first
        self.stuck = self.streak = self.glitches = 0
        self.span = 1
        self.moved = False                 # the oocyte kept up at least once in this cycle
        self.peak_gain = self.gain         # the largest d'/d commanded while the oocyte has not turned
        self.k = 0
        self.planned = 0.0                 # the desired curve's rotation so far (θd − θ0), held while it lags
        self.increment = self.dt = 0.0
        self.d_prime = 0.0
        self.mech = mechanics_of(ctx, plan)
        self.alpha = 0.0                   # this step's normal angle (the estimate's reading is taken at it)
        self.literature_um = 0.0           # ... and eq. (6)'s d there, from the literature values
        self.not_turned_um: float | None = None   # the last d' the oocyte did not keep up at, in this cycle
        self.peak_um = self.peak_alpha = 0.0      # the largest d' while it has not turned, and where

    def base_indentation_um(self, sp) -> float:
        """The step's d: the estimate's least indentation that still turns, once it has a reading; else the
        contact mechanics' d times the learnt gain (the paper's d with `none`)."""
        if self.mech is not None and self.mech.readings:
            return self.mech.least_indentation_um(sp.alpha_rad, holding_force_un(self.ctx))
        return self.gain * sp.contact_indentation_um

    def geometry(self, obs: Observation, lead_rad: float) -> tuple[float, Ellipse, float]:
        """The contour and the tip's γ on it: the start contour turned by the polar body's measured turn, at the
        measured centre, γ plus the lead (with the CNN pipeline the fitted θ and axes are noisier than the turn:
        the contour as fitted ran the true indentation up to 6.4 µm on seed 12 against 4.5 µm)."""
        rotated = rotated_since(self.theta0, obs.orientation_rad, self.direction)
        return rotated, contact_ellipse(self.plan, obs.ellipse, rotated), self.plan.gamma_rad + lead_rad

    def contact(self) -> str | None:
        """In along the normal to the start contact, at the contact-mechanics d (no lead); None, or "lost"."""
        ctx, plan = self.ctx, self.plan
        _, el, gamma = self.geometry(self.first, 0.0)
        sp = setpoint(el, gamma, plan.params, plan.out_of_plane)
        keep_suction(ctx)
        if ctx.state.mechanics.suction is not None and not plan.out_of_plane:
            ctx.state.mechanics.suction.lower()    # the least suction that holds, before the first push
        d0 = ctx.params.limits.clip(self.base_indentation_um(sp))
        p0 = place_tip(ctx, to_bench(tip_position_um(el, gamma, d0), self.direction), self.first.ellipse, d0)
        command_tip(ctx, p0, d0)
        ctx.state.commanded_um.append(d0)
        ctx.mark_contact()
        decide(ctx, 0, None, None, sp.contact_indentation_um, d0, p0)
        self.prev = observe_polar_body(ctx)
        ctx.sample_truth()
        if self.prev.orientation_rad is None or self.prev.ellipse is None:
            return lose_polar_body(ctx)
        return None

    def used_up(self) -> str:
        """The cycle ends; one that never turned the oocyte is a slipping cycle, said so, and the next
        starts from the d'/d its controller had reached (not from scratch: it was not enough)."""
        ctx = self.ctx
        if not self.moved and self.k > 1:
            ctx.state.slip.cycles_without_turn += 1
            if self.mech is not None:
                self.mech.observe_no_turn(self.peak_alpha, holding_force_un(ctx), self.peak_um, ctx.clock.now())
            note_slip(ctx, max(self.stuck, 1))
            if ctx.controller_kind != "none":
                ctx.state.slip.cycle_gain = self.peak_gain
        return "cycle_used_up"

    def plan_step(self) -> tuple[str | None, tuple | None]:
        """The next setpoint: (event, None) when the cycle ends here, else (None, (el, γ, setpoint, lead)).

        The plan steps by Δθd, but never more than `cycle.max_lead_steps` ahead of the measured rotation, and the tip
        never by more than the rest (the slip it built up stays between tip and oocyte)."""
        ctx, step = self.ctx, self.step
        rest = remaining_rad(ctx, self.prev.orientation_rad) * self.direction
        if rest <= self.c.tolerance_rad:     # decided on the settled oocyte (settle.py)
            event, prev, rest = settled_verdict(ctx, self.direction)
            if event is not None:
                return event, None
            self.prev = prev
        rotated = rotated_since(self.theta0, self.prev.orientation_rad, self.direction)
        advance = min(step, max(rest, self.c.min_lead_steps * step))
        self.planned = min(self.planned + advance, rotated + self.c.max_lead_steps * step)
        lead = self.planned - rotated
        if rotated + lead > self.range_rad + 1e-9:
            return self.used_up(), None
        _, el, gamma = self.geometry(self.prev, lead)
        if normal_angle_rad(el, gamma) > self.grip_limit:
            return self.used_up(), None        # the cone's flank turns tangent here: the tip grips no more
        try:
            sp = setpoint(el, gamma, self.plan.params, self.plan.out_of_plane)
        except ValueError:
            return self.used_up(), None
        return None, (el, gamma, sp, lead)

    def push(self, el: Ellipse, gamma: float, sp, d: float) -> None:
        """The controller's d' (held after a glitch; the contact mechanics' at the first step), commanded."""
        ctx = self.ctx
        if self.k == 1:
            self.d_prime, measured = ctx.params.limits.clip(d), None
        elif self.glitches:
            measured = None          # the last frame was a glitch: d' held, nothing new for the controller
        else:
            measured = self.increment
            self.d_prime = ctx.controller.update(self.step * self.span, self.increment, self.dt, d,
                                                 sp.torque_coefficient_un_per_um)
        d_prime = self.d_prime
        p = place_tip(ctx, to_bench(tip_position_um(el, gamma, d_prime), self.direction), self.prev.ellipse, d_prime)
        command_tip(ctx, p, d_prime)
        ctx.state.commanded_um.append(d_prime)
        self.alpha, self.literature_um = sp.alpha_rad, sp.contact_indentation_um
        if not self.moved and sp.contact_indentation_um > 0:
            self.peak_gain = max(self.peak_gain, d_prime / sp.contact_indentation_um)
            if d_prime > self.peak_um:
                self.peak_um, self.peak_alpha = d_prime, sp.alpha_rad
        decide(ctx, self.k, self.step, measured, sp.contact_indentation_um, d_prime, p)
        if self.c.settle_s > 0:
            ctx.clock.sleep(self.c.settle_s)

    def judge(self, o: Observation, lead: float) -> str | None:
        """The frame after a push: "lost" (no polar body, a false one, a jump), "glitch" (turned back: the next
        frame measured from the last good one), or None (the increment is the oocyte's turn)."""
        ctx, direction = self.ctx, self.direction
        hold_lost(ctx, o)
        if o.orientation_rad is None or o.ellipse is None:
            return lose_polar_body(ctx)
        if false_polar_body(ctx, self.first, o, direction):   # the zona turned, the reading did not (turn_check.py)
            reject(ctx, o, axis_turn_rad(self.first.ellipse, o.ellipse, direction))
            return lose_polar_body(ctx)
        zona_turn = false_across_cycles(ctx, o)          # ... or did not over this cycle and the ones before
        if zona_turn is not None:
            reject(ctx, o, zona_turn)
            return lose_polar_body(ctx)
        self.increment = rotated_since(self.prev.orientation_rad, o.orientation_rad, direction)
        if self.increment > lead + JUMP_MARGIN_RAD or self.increment < -JUMP_MARGIN_RAD:
            return lose_polar_body(ctx)       # ahead of the tip, or back: vision has another object, not this turn
        back = self.c.glitch_back_rad
        if back is not None and self.increment < -back and self.glitches + 1 < GLITCH_FRAMES:
            self.glitches += 1
            ctx.state.slip.glitch_frames += 1
            return "glitch"
        return None

    def learn(self, o: Observation, d: float) -> str | None:
        """Whether the step kept up (the slip overcome, the gain learnt) or stuck (a cycle stuck too long ends)."""
        ctx = self.ctx
        self.span, self.glitches = self.glitches + 1, 0    # steps the next update's increment spans
        self.dt = max(o.t_s - self.prev.t_s, 1e-3)
        kept_up = self.increment >= self.c.keep_up_fraction * self.step
        self.streak = self.streak + 1 if kept_up else 0
        if kept_up and not self.moved and self.mech is not None:   # the turn's threshold: a reading of d*
            self.mech.observe_turn(self.alpha, holding_force_un(ctx), self.d_prime, self.not_turned_um, o.t_s)
        if not kept_up:
            self.not_turned_um = self.d_prime
        if kept_up:
            self.stuck = 0
            self.moved = True
            if ctx.state.slip.cycle_gain is None and self.literature_um > 0:   # d'/d of eq. (6), whatever d was given
                ctx.state.slip.cycle_gain = self.d_prime / self.literature_um
        if self.streak >= self.c.keep_up_steps and ctx.state.zero_error is None:   # one step alone can be noise
            ctx.mark_zero_error()
        elif self.increment < 0.1 * self.step:
            self.stuck += 1
            ctx.state.slip.slip_steps += 1
            if self.stuck >= self.c.stuck_steps:
                if self.moved:
                    note_slip(ctx, self.stuck)
                return self.used_up()
        self.prev = o
        return None

    def run(self) -> str:
        """The cycle, step by step; the event for the machine."""
        event = self.contact()
        if event is not None:
            return event
        while True:
            self.k += 1
            if self.k > self.step_budget:
                return self.used_up()
            event, planned = self.plan_step()
            if event is not None:
                return event
            el, gamma, sp, lead = planned
            d = self.base_indentation_um(sp)
            self.push(el, gamma, sp, d)
            o = observe_polar_body(self.ctx)
            self.ctx.state.steps += 1
            self.ctx.sample_truth()
            verdict = self.judge(o, lead)
            if verdict == "glitch":
                continue
            if verdict is not None:
                return verdict
            event = self.learn(o, d)
            if event is not None:
                return event


def run_cycle(ctx: RunContext, plan: CyclePlan, first: Observation) -> str:
    """Steps of one cycle from the observation at its start (`InPlaceCycle`); the event for the machine."""
    return InPlaceCycle(ctx, plan, first).run()

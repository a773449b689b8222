"""The work of each orchestrator state: plain functions of a `RunContext` (rig, estimator, controller).

Each step function does its state's work and returns the name of the event the machine
should take next (`machine.py` only sequences them). Every command to the injection
manipulator goes through `command_tip`, which checks the safety limits (indentation
ceiling, workspace box) before the command leaves; a refusal raises `SafetyLimitError`,
which the machine turns into the `fault` state (`safe_state` retracts and holds).

Frames: the estimator works in image pixels; `ImageCalibration` (orient/calibration.py)
maps its zona ellipse and polar body into the bench frame (µm, origin at the holding
pipette tip, x towards 3 o'clock, y towards 12 o'clock). Orientation is the polar body's
in-plane angle about the zona centre, counter-clockwise from 3 o'clock, in radians.

`RunContext.truth_probe` (emulated bench only) is sampled after each step for the
summary's truth section; no step reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Protocol

from orient.calibration import ImageCalibration
from orient.model.force import net_weight_un
from orient.model.geometry import Ellipse
from orient.parameters import DEFAULT, Parameters
from orient.planning import between_cycles_um, choose_start, next_cycle
from orient.planning.path import CyclePlan, PlanningError

from .observer import jsonable, notify


class Estimator(Protocol):
    """What the orchestrator needs of vision (orient.vision.pipeline.VisionPipeline offers it)."""

    def estimate(self, frame: Any, um_per_px: float) -> Any: ...


class OrchestratorError(RuntimeError):
    """The run cannot go on (no zona, polar body not found, cycle budget used up...)."""


def wrap(angle_rad: float) -> float:
    """Angle in (−π, π]."""
    return math.remainder(angle_rad, 2 * math.pi)


@dataclass
class Observation:
    t_s: float
    ellipse: Ellipse | None                 # bench frame
    orientation_rad: float | None           # None: polar body not found
    polar_body_um: tuple[float, float] | None


@dataclass
class RunContext:
    rig: Any
    estimator: Estimator
    controller: Any
    target_rad: float
    params: Parameters = DEFAULT
    calibration: ImageCalibration | None = None
    tolerance_rad: float = math.radians(0.5)
    max_cycles: int = 12
    max_search_cycles: int = 4
    aspirate_pa: float | None = None   # None: keep the line as found (the pump cannot know its start suction)
    truth_probe: Callable[[], dict] | None = None
    # what the run found and did
    observation: Observation | None = None
    plan: CyclePlan | None = None
    direction: int = +1
    tip_um: tuple[float, float, float] | None = None
    cycles: int = 0
    steps: int = 0
    reached: bool = False
    fault: str | None = None
    fault_cleanup: list[str] = field(default_factory=list)
    commanded_um: list[float] = field(default_factory=list)
    tip_path: list[dict] = field(default_factory=list)
    truth_samples: list[dict] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    suction_pa: float | None = None
    last_error_rad: float | None = None
    observers: list = field(default_factory=list)   # RunObserver (orient/orchestrator/observer.py)
    observer_errors: list[str] = field(default_factory=list)

    @property
    def um_per_px(self) -> float:
        return float(self.rig.config.camera.um_per_px)

    @property
    def clock(self):
        return self.rig.clock

    def sample_truth(self) -> None:
        if self.truth_probe is not None:
            truth = self.truth_probe()
            self.truth_samples.append(truth)
            self.notify("on_truth", jsonable(truth))

    def notify(self, method: str, *payload: Any) -> None:
        """Tell the observers (time: the rig clock now); see orient/orchestrator/observer.py."""
        if self.observers:
            notify(self.observers, self.observer_errors, method, self.clock.now(), *payload)


# --- primitives ------------------------------------------------------------------


def observe(ctx: RunContext) -> Observation:
    """Grab a frame and run vision on it; the result in the bench frame."""
    if ctx.rig.camera is None:
        raise OrchestratorError("no camera on this rig")
    frame = ctx.rig.camera.grab()
    est = ctx.estimator.estimate(frame.image, ctx.um_per_px)
    zona = getattr(est, "zona", None)
    if zona is None:
        obs = Observation(frame.t_s, None, None, None)
    else:
        if ctx.calibration is None:
            ctx.calibration = ImageCalibration.from_held_zona(zona, ctx.um_per_px)
        ellipse = ctx.calibration.ellipse_to_bench(zona)
        pb = getattr(est, "polar_body", None)
        if pb is None:
            obs = Observation(frame.t_s, ellipse, None, None)
        else:
            px, py = ctx.calibration.to_bench(pb.x_px, pb.y_px)
            angle = math.atan2(py - ellipse.centre_y_um, px - ellipse.centre_x_um)
            obs = Observation(frame.t_s, ellipse, angle, (px, py))
    ctx.observation = obs
    if obs.orientation_rad is not None:
        ctx.last_error_rad = wrap(ctx.target_rad - obs.orientation_rad)
    if ctx.observers:
        ctx.notify("on_estimate", estimate_payload(obs))
    return obs


def estimate_payload(obs: Observation) -> dict:
    """An observation as the observers see it (JSON types, bench µm, radians)."""
    el = obs.ellipse
    zona = None if el is None else {"centre_x_um": el.centre_x_um, "centre_y_um": el.centre_y_um,
                                    "semi_major_um": el.semi_major_um, "semi_minor_um": el.semi_minor_um,
                                    "angle_rad": el.theta_rad}
    return jsonable({"frame_t_s": obs.t_s, "zona": zona,
                     "polar_body_um": None if obs.polar_body_um is None else list(obs.polar_body_um),
                     "orientation_rad": obs.orientation_rad})


def command_tip(ctx: RunContext, point_um: tuple[float, ...], indentation_um: float | None = None) -> None:
    """Move the injection tip to a bench-frame point (z 0 unless given), limits checked first."""
    x, y = float(point_um[0]), float(point_um[1])
    z = float(point_um[2]) if len(point_um) > 2 else 0.0
    limits = ctx.rig.limits
    if indentation_um is not None:
        limits.check_indentation(indentation_um, "injection")
    limits.check_position("injection", (x, y, z))
    axes = ctx.rig.frames["injection"].to_axes((x, y, z))
    ctx.rig.injection.move_to(axes)
    ctx.tip_um = (x, y, z)
    ctx.tip_path.append({"t_s": ctx.clock.now(), "x_um": x, "y_um": y, "z_um": z,
                         "indentation_um": indentation_um})


def decide(ctx: RunContext, step: int, expected_rad: float | None, measured_rad: float | None,
           d_um: float, d_prime_um: float, tip_um: tuple[float, ...]) -> None:
    """Tell the observers one step's decision (cycle, step, increments, e, d, d', P)."""
    if not ctx.observers:
        return
    last = getattr(ctx.controller, "last", None)
    ctx.notify("on_decision", jsonable({
        "cycle": ctx.cycles, "step": step, "direction": ctx.direction,
        "expected_increment_rad": expected_rad, "measured_increment_rad": measured_rad,
        "error_rad": None if last is None else last.lag_rad,
        "error_rate_rad_s": None if last is None else last.lag_rate_rad_s,
        "remaining_rad": ctx.last_error_rad,
        "d_um": d_um, "d_prime_um": d_prime_um, "P_um": list(tip_um)}))


def current_tip_um(ctx: RunContext) -> tuple[float, float, float]:
    if ctx.tip_um is None:
        ctx.tip_um = ctx.rig.frames["injection"].to_bench(ctx.rig.injection.position())
    return ctx.tip_um


def retract(ctx: RunContext) -> None:
    """Take the tip radially out of contact to the planning clearance (bench frame)."""
    tip = current_tip_um(ctx)
    obs = ctx.observation
    clearance = ctx.params.planning.clearance_um
    if obs is None or obs.ellipse is None:
        command_tip(ctx, (tip[0] + clearance, tip[1], tip[2]))
        return
    cx, cy = obs.ellipse.centre_um
    dx, dy = tip[0] - cx, tip[1] - cy
    r = math.hypot(dx, dy) or 1.0
    out = obs.ellipse.semi_major_um + clearance
    command_tip(ctx, (cx + dx / r * max(out, r), cy + dy / r * max(out, r), 0.0 if tip[2] is None else tip[2]))


def safe_state(ctx: RunContext) -> None:
    """Fault: stop and retract the injection pipette, hold the suction; note what failed doing it."""
    rig = ctx.rig
    for what, action in (("stop injection", lambda: rig.injection.stop()),
                         ("retract injection", lambda: retract(ctx)),
                         ("hold suction (pump stop)", lambda: rig.pump.stop())):
        try:
            action()
            ctx.fault_cleanup.append(f"{what}: ok")
        except Exception as exc:  # noqa: BLE001 - keep going: every safety action is tried
            ctx.fault_cleanup.append(f"{what}: failed ({exc})")
            if what == "retract injection":
                try:
                    rig.injection.withdraw(50.0)
                    ctx.fault_cleanup.append("withdraw injection 50 µm along its approach axis: ok")
                except Exception as exc2:  # noqa: BLE001
                    ctx.fault_cleanup.append(f"withdraw injection: failed ({exc2})")


def minimum_suction_pa(params: Parameters) -> float:
    """(G − Fb)/μH over the holding pipette's area: the least suction that holds (literature values)."""
    o, p = params.oocyte, params.pipettes
    weight = net_weight_un(o.radius_um, o.cell_density_kg_m3, o.medium_density_kg_m3)
    area_um2 = math.pi * p.holding_inner_radius_um ** 2
    return weight / params.friction.mu_holding / area_um2 * 1e6


# --- the states' work ----------------------------------------------------------------


def step_idle(ctx: RunContext) -> str:
    ctx.rig.initialise()
    ctx.tip_um = ctx.rig.frames["injection"].to_bench(ctx.rig.injection.position())
    return "start"


def step_aspirate(ctx: RunContext, rate_ul_min: float = 5.0) -> str:
    """Holding suction to `ctx.aspirate_pa` (just above the minimum), or left as found when None.

    The pump's estimate only integrates what it pumped: it does not know the line's
    suction at start. Withdrawing "up to" a target from an estimate of 0 doubled the
    emulated line's suction and the holding friction with it (the oocyte never turned),
    so by default the line is kept as found; the model keeps its aspiration value.
    """
    pump = ctx.rig.pump
    if ctx.aspirate_pa is None:
        ctx.sample_truth()
        return "held"
    target = max(ctx.aspirate_pa, 1.5 * minimum_suction_pa(ctx.params))
    now = pump.suction_estimate_pa()
    missing = target - now
    if missing > 1e-6:
        volume = pump.calibration.volume_for_suction_ul(missing)
        pump.withdraw(volume, rate_ul_min)
        pump.wait_idle()
    ctx.suction_pa = pump.suction_estimate_pa()
    ctx.params = replace(ctx.params, pipettes=replace(ctx.params.pipettes, aspiration_pressure_pa=target))
    ctx.sample_truth()
    return "held"


def remaining_rad(ctx: RunContext, orientation_rad: float) -> float:
    return wrap(ctx.target_rad - orientation_rad)


def step_detect(ctx: RunContext) -> str:
    obs = observe(ctx)
    if obs.ellipse is None:
        raise OrchestratorError("vision: no zona in view")
    if obs.orientation_rad is None:
        return "search"
    if abs(remaining_rad(ctx, obs.orientation_rad)) <= ctx.tolerance_rad:
        return "reached"
    return "found"


def step_out_of_plane_search(ctx: RunContext) -> str:
    """Turn the oocyte about the in-plane y axis (push above the equator at 3 o'clock) until the polar body shows.

    The X–Z section is taken as a circle of the zona's mean radius; the push is open loop
    (contact-mechanics indentation), checking vision after every step.
    """
    obs = ctx.observation
    if obs is None or obs.ellipse is None:
        raise OrchestratorError("out-of-plane search without a zona")
    el = obs.ellipse
    radius = math.sqrt(el.semi_major_um * el.semi_minor_um)
    cx, cy = el.centre_um
    section = Ellipse.circle(radius, cx, 0.0)            # (x, z) plane
    for search in range(ctx.max_search_cycles):
        try:
            plan = choose_start(section, ctx.params, +1, True)
        except PlanningError as exc:
            raise OrchestratorError(f"out-of-plane search: {exc}") from exc
        approach = plan.approach_point_um()
        retract(ctx)
        command_tip(ctx, (approach[0], cy, approach[1]))
        for k in range(0, plan.max_steps + 1):
            sp = plan.setpoint(k)
            d = min(sp.contact_indentation_um, ctx.rig.limits.indentation_ceiling_um)
            px, pz = plan.tip_position_um(k, d)
            command_tip(ctx, (px, cy, pz), d)
            ctx.commanded_um.append(d)
            ctx.steps += 1
            o = observe(ctx)
            ctx.sample_truth()
            if o.orientation_rad is not None:
                retract(ctx)
                command_tip(ctx, (ctx.tip_um[0], ctx.tip_um[1], 0.0))
                observe(ctx)
                return "found" if ctx.observation.orientation_rad is not None else "search_again"
        retract(ctx)
        command_tip(ctx, (ctx.tip_um[0], cy, 0.0))
    raise OrchestratorError(f"polar body not found after {ctx.max_search_cycles} out-of-plane search cycles")


def _start_plan(ctx: RunContext, ellipse: Ellipse, direction: int) -> CyclePlan:
    try:
        return choose_start(ellipse, ctx.params, direction)
    except PlanningError as exc:
        raise OrchestratorError(f"planning: {exc}") from exc


def _lost(ctx: RunContext) -> str:
    """The polar body went out of view mid-cycle: out of contact, plan dropped, detect again."""
    retract(ctx)
    ctx.plan = None
    return "lost"


def step_in_plane_cycle(ctx: RunContext) -> str:
    """One cycle (Appendix B): 1° steps under the controller until the target or the cycle's range."""
    obs = ctx.observation
    if obs is None or obs.ellipse is None or obs.orientation_rad is None:
        return _lost(ctx)
    rest = remaining_rad(ctx, obs.orientation_rad)
    if abs(rest) <= ctx.tolerance_rad:
        return "reached"
    direction = +1 if rest > 0 else -1
    if ctx.plan is None or ctx.plan.direction != direction:
        ctx.direction = direction
        ctx.plan = _start_plan(ctx, obs.ellipse, direction)
        tip = current_tip_um(ctx)
        for p in between_cycles_um(obs.ellipse, (tip[0], tip[1]), ctx.plan):
            command_tip(ctx, p)
    plan = ctx.plan
    ctx.controller.reset()
    ctx.cycles += 1
    step = plan.step_rad
    # in along the normal to the start contact, then the first step at the contact-mechanics d
    sp0 = plan.setpoint(0, ellipse=obs.ellipse)
    p0 = plan.tip_position_um(0, sp0.contact_indentation_um, ellipse=obs.ellipse)
    command_tip(ctx, p0, sp0.contact_indentation_um)
    ctx.commanded_um.append(sp0.contact_indentation_um)
    decide(ctx, 0, None, None, sp0.contact_indentation_um, sp0.contact_indentation_um, p0)
    prev = observe(ctx)
    if prev.orientation_rad is None:
        return _lost(ctx)
    try:
        sp = plan.setpoint(1, ellipse=prev.ellipse)
    except ValueError:
        return "cycle_used_up"
    d = sp.contact_indentation_um
    p1 = plan.tip_position_um(1, d, ellipse=prev.ellipse)
    command_tip(ctx, p1, d)
    ctx.commanded_um.append(d)
    decide(ctx, 1, step, None, d, d, p1)
    for k in range(1, plan.max_steps + 1):
        o = observe(ctx)
        ctx.steps += 1
        ctx.sample_truth()
        if o.orientation_rad is None or o.ellipse is None:
            return _lost(ctx)
        rest = remaining_rad(ctx, o.orientation_rad) * direction
        if rest <= ctx.tolerance_rad:
            return "reached"
        if k == plan.max_steps:
            break
        increment = wrap(o.orientation_rad - prev.orientation_rad) * direction
        dt = max(o.t_s - prev.t_s, 1e-3)
        try:
            sp = plan.setpoint(k + 1, ellipse=o.ellipse)
        except ValueError:
            break
        d = ctx.controller.update(step, increment, dt, sp.contact_indentation_um, sp.torque_coefficient_un_per_um)
        pk = plan.tip_position_um(k + 1, d, ellipse=o.ellipse)
        command_tip(ctx, pk, d)
        ctx.commanded_um.append(d)
        decide(ctx, k + 1, step, increment, sp.contact_indentation_um, d, pk)
        prev = o
    return "cycle_used_up"


def step_reset_cycle(ctx: RunContext) -> str:
    """Retract, move round to a new start point (never past 9 o'clock), approach."""
    if ctx.cycles >= ctx.max_cycles:
        raise OrchestratorError(f"target not reached within {ctx.max_cycles} cycles")
    obs = observe(ctx)
    if obs.ellipse is None:
        raise OrchestratorError("vision: no zona in view between cycles")
    if obs.orientation_rad is None:
        retract(ctx)
        ctx.plan = None
        return "lost_between"
    rest = remaining_rad(ctx, obs.orientation_rad)
    direction = +1 if rest > 0 else -1
    tip = current_tip_um(ctx)
    try:
        if ctx.plan is not None and direction == ctx.plan.direction:
            plan = next_cycle(obs.ellipse, ctx.plan)
        else:
            plan = choose_start(obs.ellipse, ctx.params, direction)
    except PlanningError as exc:
        raise OrchestratorError(f"planning: {exc}") from exc
    for p in between_cycles_um(obs.ellipse, (tip[0], tip[1]), plan):
        command_tip(ctx, p)
    ctx.plan = plan
    ctx.direction = direction
    observe(ctx)
    return "next_cycle"


def step_done(ctx: RunContext) -> None:
    """Target reached: take the tip out of contact."""
    ctx.reached = True
    retract(ctx)
    ctx.sample_truth()

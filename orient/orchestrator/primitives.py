"""The orchestrator's primitives: observe, command the tip, retract, the safe state.

Every command to the injection manipulator goes through `command_tip`, which checks the safety
limits (indentation ceiling, workspace box) before the command leaves; a refusal raises
`SafetyLimitError`, which the machine turns into the `fault` state (`safe_state` retracts and holds).
The focus primitives (`forget_frames`, `focus_limits`, `look_at_plane`) serve the focus sweep, the
refocus and the surface look.
"""

from __future__ import annotations

import math
import statistics
from typing import Any
from dataclasses import replace

from orient.calibration import ImageCalibration

from .context import Observation, OrchestratorError, RunContext, wrap
from .observer import jsonable
from .turn_check import rejected

def look(ctx: RunContext) -> tuple[Any, Any]:
    """Grab a frame and run vision on it: (frame, estimate), in image pixels."""
    if ctx.rig.camera is None:
        raise OrchestratorError("no camera on this rig")
    frame = ctx.rig.camera.grab()
    return frame, ctx.estimator.estimate(frame.image, ctx.um_per_px)


def observe(ctx: RunContext) -> Observation:
    """Grab a frame and run vision on it; the result in the bench frame."""
    frame, est = look(ctx)
    zona = getattr(est, "zona", None)
    if zona is None:
        obs = Observation(frame.t_s, None, None, None)
    else:
        if ctx.state.calibration is None:
            ctx.state.calibration = ImageCalibration.from_held_zona(zona, ctx.um_per_px, ctx.camera_rotation_rad)
        ellipse = ctx.state.calibration.ellipse_to_bench(zona)
        pb = getattr(est, "polar_body", None)
        p = getattr(est, "best_p", None)
        p = None if p is None else float(p)
        bench_pb = None if pb is None else ctx.state.calibration.to_bench(pb.x_px, pb.y_px)
        if bench_pb is None or rejected(ctx, bench_pb):   # not there, or a false one (turn_check.py)
            obs = Observation(frame.t_s, ellipse, None, None, p)
        else:
            px, py = bench_pb
            angle = math.atan2(py - ellipse.centre_y_um, px - ellipse.centre_x_um)
            obs = Observation(frame.t_s, ellipse, angle, (px, py), p)
    ctx.state.observation = obs
    if obs.orientation_rad is not None:
        ctx.state.last_error_rad = wrap(ctx.target_rad - obs.orientation_rad)
    if ctx.observers:
        ctx.notify("on_estimate", estimate_payload(obs))
    return obs


def calibrate_on_held_zona(ctx: RunContext) -> None:
    """The image ↔ bench map from the held zona, as a user finds it (orient/calibration.py), over the first
    `calibration.held_zona_frames` frames: the median of each frame's holding-tip pixel. One frame's fit alone was
    once 7 µm too small and off centre (the vision pipeline's first frame, a body far out of focus), which put the
    tip 13 µm off and every push of the run that much deeper than commanded. No zona in any: left to `observe`."""
    found = []
    for _ in range(ctx.settings.calibration.held_zona_frames):
        zona = getattr(look(ctx)[1], "zona", None)
        if zona is not None:
            found.append(ImageCalibration.from_held_zona(zona, ctx.um_per_px, ctx.camera_rotation_rad))
    if found:
        ctx.state.calibration = replace(found[0], x0_px=statistics.median(c.x0_px for c in found),
                                        y0_px=statistics.median(c.y0_px for c in found))


def observe_polar_body(ctx: RunContext) -> Observation:
    """`observe`, grabbing up to `ctx.settings.cycle.dropout_frames` more frames while the zona shows but the polar body does not.

    Near the edge of focus (polar body elevation 4–10°) the CNN's probability sits at its
    threshold and single frames miss a polar body that the next frame finds again. Taken as
    lost, each miss ended the cycle, cost a detect (often an out-of-plane search) and a cycle of
    the budget: in the default experiment (seed 1) 20 of 150 LQR runs ended "not reached within
    12 cycles", and 229 of their 240 cycles had ended "lost" after 0–30 steps (the next detect,
    or a short search, found it again). Waiting 30 frames instead of 4 did worse on trial 1 0:
    long gaps remain at the edge of focus, which the search's centring of a find deals with (search.py). The tip holds
    still meanwhile; a polar body really gone is lost 4 frames (0.13 s) later.
    One found again more than `cycle.dropout_jump_um` from where it was last seen is taken as another
    object (after a miss vision detects afresh, over the whole zona): lost, as before, rather than
    a turn of the oocyte that the tip would follow (the polar body turns ~1 µm a step).
    """
    last = ctx.state.observation.polar_body_um if ctx.state.observation is not None else None
    last_error_rad = ctx.state.last_error_rad
    obs = observe(ctx)
    missed = 0
    while missed < ctx.settings.cycle.dropout_frames and obs.ellipse is not None and obs.orientation_rad is None:
        missed += 1
        ctx.state.slip.dropouts += 1
        obs = observe(ctx)
    if missed and last is not None and obs.polar_body_um is not None \
            and math.dist(last, obs.polar_body_um) > ctx.settings.cycle.dropout_jump_um:
        obs = replace(obs, orientation_rad=None, polar_body_um=None)
        ctx.state.observation, ctx.state.last_error_rad = obs, last_error_rad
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
    ctx.state.tip_um = (x, y, z)
    ctx.state.tip_path.append({"t_s": ctx.clock.now(), "x_um": x, "y_um": y, "z_um": z,
                         "indentation_um": indentation_um})


def decide(ctx: RunContext, step: int, expected_rad: float | None, measured_rad: float | None,
           d_um: float, d_prime_um: float, tip_um: tuple[float, ...]) -> None:
    """Tell the observers one step's decision (cycle, step, increments, e, d, d', P)."""
    if not ctx.observers:
        return
    last = getattr(ctx.controller, "last", None)
    ctx.notify("on_decision", jsonable({
        "cycle": ctx.state.cycles, "step": step, "direction": ctx.state.direction,
        "expected_increment_rad": expected_rad, "measured_increment_rad": measured_rad,
        "error_rad": None if last is None else last.lag_rad,
        "error_rate_rad_s": None if last is None else last.lag_rate_rad_s,
        "remaining_rad": ctx.state.last_error_rad,
        "d_um": d_um, "d_prime_um": d_prime_um, "P_um": list(tip_um)}))


def keep_suction(ctx: RunContext) -> None:
    """Before a cycle's first contact: the holding line topped up against its leak (orient/mechanics/suction.py)."""
    suction = ctx.state.mechanics.suction
    if suction is not None:
        suction.top_up()


def current_tip_um(ctx: RunContext) -> tuple[float, float, float]:
    if ctx.state.tip_um is None:
        ctx.state.tip_um = ctx.rig.frames["injection"].to_bench(ctx.rig.injection.position())
    return ctx.state.tip_um


def retract(ctx: RunContext) -> None:
    """Take the tip radially out of contact to the planning clearance (bench frame)."""
    tip = current_tip_um(ctx)
    obs = ctx.state.observation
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
            ctx.state.fault_cleanup.append(f"{what}: ok")
        except Exception as exc:  # noqa: BLE001 - keep going: every safety action is tried
            ctx.state.fault_cleanup.append(f"{what}: failed ({exc})")
            if what == "retract injection":
                try:
                    rig.injection.withdraw(50.0)
                    ctx.state.fault_cleanup.append("withdraw injection 50 µm along its approach axis: ok")
                except Exception as exc2:  # noqa: BLE001
                    ctx.state.fault_cleanup.append(f"withdraw injection: failed ({exc2})")


def remaining_rad(ctx: RunContext, orientation_rad: float) -> float:
    """The turn left to the target from `orientation_rad` (wrapped)."""
    return wrap(ctx.target_rad - orientation_rad)


def lose_polar_body(ctx: RunContext) -> str:
    """The polar body went out of view mid-cycle: out of contact, plan dropped, detect again ("lost")."""
    retract(ctx)
    ctx.state.plan = None
    return "lost"


def forget_frames(ctx: RunContext) -> None:
    """The estimator detects afresh on the next frame: its tracker's last frame was taken at
    another focus, and a track across a focus change carries the old plane's centre along."""
    reset = getattr(ctx.estimator, "reset", None)
    if callable(reset):
        reset()


def focus_limits(ctx: RunContext) -> tuple[float, float]:
    """The focus drive's allowed range (`[safety] focus_range_um`), ±inf when the rig has none."""
    r = getattr(getattr(ctx.rig, "limits", None), "focus_um", None)
    return (float(r.min), float(r.max)) if r is not None else (float("-inf"), float("inf"))


def look_at_plane(ctx: RunContext, z_um: float, finds: dict[float, tuple[float, tuple[float, float]]],
                  sections: list | None) -> Observation:
    """Plane z's fresh detection: its zona (its section there) appended to `sections` as (plane, bench
    ellipse), a polar body the CNN found to `finds` as {plane: (p, bench µm)}; the observation."""
    ctx.rig.stage.move_focus_to(z_um)
    forget_frames(ctx)
    o = observe(ctx)
    if o.ellipse is not None and sections is not None:
        sections.append((z_um, o.ellipse))
    if o.polar_body_um is not None and o.polar_body_p is not None:
        finds[z_um] = (float(o.polar_body_p), o.polar_body_um)
    return o

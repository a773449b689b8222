"""The settled final check: before a cycle says "reached", hold the tip, let the oocyte settle, look again.

Why: a cycle's estimate is taken right after the tip's move, while the oocyte still lags
the tip viscously (0.1–1.5° on the emulated bench) and while one frame's vision error
(~0.2° median, up to ~2° on defocused polar bodies) is in it. Saying "reached" on the
first frame within tolerance stopped runs short, or past the target on an overshoot (the
test `rest <= tolerance` also passes there). So the tip is held where it is for
`ctx.settings.settle.hold_s`, `ctx.settings.settle.frames` frames are observed, and the decision is
taken on the median rest (in the cycle's direction) of those with a polar body (lost
only when none has one: on experiment seed 1, oocyte 0 trial 0, one frame without it
sent a run 0.9° from the target back through detection, to end 1° past it the other way):

- |rest| ≤ tolerance: "reached";
- rest > tolerance (short of the target): keep turning the same way, from the settled rest;
- rest < −tolerance (past it): end the cycle ("cycle_used_up"), so the machine re-plans
  the other way (the direction comes from the sign of the rest).

On a rig with a focus drive, as many frames again are then taken with the polar body
brought into focus (its angle about the working plane's zona centre) and decide; the
focus is back in the working plane before the verdict is acted on (refocus.py). Without
one the working plane's frames decide. A reading within tolerance outside a cycle
(detect, a cycle's start) is checked the same way on such a rig (`focused_rest`).

Cost: the settle time plus a few frames (~0.2 s simulated, ~0.1 s of vision) each time a
cycle's estimate first comes within tolerance; the cycle's step budget still bounds a run.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import replace
from .context import Observation, RunContext, wrap
from .primitives import forget_frames, lose_polar_body, observe, remaining_rad
from .refocus import back_to_working_plane, can_refocus, focus_on


def _frames(ctx: RunContext, n: int | None = None, fresh: bool = False) -> list[Observation]:
    """`n` (default `ctx.settings.settle.frames`) observations, those with a zona and a polar body;
    `fresh`: each detected afresh (not tracked from the one before, whose error it would carry)."""
    seen = []
    for _ in range(max(1, ctx.settings.settle.frames if n is None else n)):
        if fresh:
            forget_frames(ctx)
        obs = observe(ctx)
        if obs.orientation_rad is not None and obs.ellipse is not None:
            seen.append(obs)
    return seen


def _in_focus(ctx: RunContext, working: list[Observation]) -> list[Observation]:
    """The polar body read with it in focus, its angle taken about the working plane's zona centre.

    Why that centre: the zona seen in another plane is the section of a (tilted) ellipsoid
    there, whose centre moves with the plane (on seed 1, oocyte 4 trial 2, 3 µm below the
    equator it put the reading 1.6–2.5° off); the working plane passes through the oocyte's
    centre. Empty when the rig cannot refocus or no frame in focus shows the polar body."""
    if not working or ctx.state.calibration is None or not can_refocus(ctx):
        return []
    cx = statistics.median(o.ellipse.centre_x_um for o in working)
    cy = statistics.median(o.ellipse.centre_y_um for o in working)
    working_um = focus_on(ctx, working[-1].polar_body_um)
    try:
        focused = _frames(ctx, ctx.settings.refocus.frames, fresh=True)
    finally:
        back_to_working_plane(ctx, working_um)
    out = []
    for o in focused:
        px, py = o.polar_body_um
        out.append(replace(working[-1], t_s=o.t_s, polar_body_um=o.polar_body_um, polar_body_p=o.polar_body_p,
                           orientation_rad=wrap(math.atan2(py - cy, px - cx))))
    return out


def settled_reading(ctx: RunContext) -> tuple[Observation | None, float]:
    """Hold still `ctx.settings.settle.hold_s`, observe `ctx.settings.settle.frames` frames, and as many again
    with the polar body in focus where the rig can (refocus.py; those decide then); (last
    observation with a polar body or None, median remaining angle to the target of the deciding
    frames, rad; nan when none had it)."""
    if ctx.settings.settle.hold_s > 0:
        ctx.clock.sleep(ctx.settings.settle.hold_s)
    frames = _frames(ctx)
    focused = _in_focus(ctx, frames)
    if focused:   # what the run saw last (no focus drive: the working plane's last frame, as observed)
        frames = focused
        ctx.state.observation = focused[-1]
        ctx.state.last_error_rad = wrap(ctx.target_rad - focused[-1].orientation_rad)
    if not frames:
        return None, float("nan")
    last = frames[-1]
    return last, statistics.median(remaining_rad(ctx, o.orientation_rad) for o in frames)


def settled_verdict(ctx: RunContext, direction: int) -> tuple[str | None, Observation | None, float]:
    """Hold the tip, let the oocyte settle, observe; (event or None to keep turning, last observation,
    settled rest in the cycle's direction, rad). The event is "reached", "cycle_used_up" (past the
    target) or the lost polar body's."""
    last, rest = settled_reading(ctx)
    if last is None:        # not one frame of them: lost (one frame without it is vision's noise)
        return lose_polar_body(ctx), None, float("nan")
    rest *= direction
    ctx.state.slip.settle_checks += 1
    if abs(rest) <= ctx.settings.cycle.tolerance_rad:
        return "reached", last, rest
    if rest < 0:
        return "cycle_used_up", last, rest
    return None, last, rest


def focused_rest(ctx: RunContext, rest_rad: float) -> float:
    """A reading within tolerance outside a cycle (detect, a cycle's start), checked in focus.

    Where the rig can refocus, the remaining angle is read again as the settled check does,
    with the polar body in focus (on experiment seed 1, oocyte 3 trial 5 the working plane's
    reading said "within tolerance" right after the in-focus one had said 1.3° past, and the
    run ended 1.7° off). Elsewhere, or when that reading loses the polar body, `rest_rad` as given.
    """
    if not can_refocus(ctx) or ctx.state.observation is None or ctx.state.observation.polar_body_um is None:
        return rest_rad
    before = ctx.state.observation
    last, rest = settled_reading(ctx)
    if last is None:
        ctx.state.observation = before
        return rest_rad
    ctx.state.observation = last
    return rest

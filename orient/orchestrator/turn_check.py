"""The turn check: on an elliptical oocyte the polar body reading must turn with the zona's long axis.

Why: when the true polar body is far out of focus, the CNN's "polar body" can be something
else (debris, an edge) that does not turn with the oocyte. The cycle then measures no turn,
takes it for slip, and plans the tip on the start contour turned by that (nil) turn, so the
tip digs in. Default experiment (seed 1) at c896d94, 130/150 LQR runs at the bar: trial
4 4 (e 0.194, polar body at 29.4° elevation) ended "the pipette slips" at true 4.17 µm,
vision's polar body at 169.8° throughout while the truth went 152° → 93°, and vision's
fitted zona axis followed the real turn (37.8° → 159.5°, true 37.6° → 158.1°); 1 4 and
12 3 alike ("slips"), 5 1 and 9 5 (not reached in 12 cycles, 9 5 at 5.71 µm true), and
7 0 "reached" 86° from the target.

The check (`false_polar_body`): for a zona with (a − b)/a ≥ `ctx.settings.turn_check.min_ellipticity`
(where vision's axis angle is measurable), once the zona's axis has turned by at least
`ctx.settings.turn_check.min_rad` since the cycle's start (mod 180°), the polar body's measured turn
must be within `ctx.settings.turn_check.share` of it. Vision's fitted axis angle was within 0.3° of the truth on
trial 4 4 (e 0.194), 0.5° on 5 1 (e 0.113), 0.8° on 9 5 (e 0.125): 8° is far above that noise.
On 10 "ok" LQR trials with e > 0.1 (10 5, 1 1, 2 6, 7 1, 2 4, 6 6, 9 9, 14 9, 1 7, 6 2) it never fired. If not, the reading is not the polar body:
its position is rejected for the rest of the run (vision's `exclude`, when it has one: neither
detected nor tracked there again, else the tracker held it at p 0.9 while the true polar body
crossed focus; and `rejected`, used by `steps.observe`: a reading within
`ctx.settings.turn_check.reject_um` of it is taken as not found), and the cycle ends
"lost", so detect sends the run to the out-of-plane search (search.py), which turns the
oocyte until the real one comes into focus. `ctx.settings.turn_check.enabled` False turns it off.
The same check adds up over the in-plane cycles between two searches (`false_across_cycles`), for a weak false
reading that ends each cycle "lost" before the zona has turned 8° in it (5 1).
"""

from __future__ import annotations

import math
from orient.model.geometry import Ellipse

from .context import Observation, RunContext


def ellipticity(el: Ellipse) -> float:
    """(a − b)/a of a fitted zona."""
    return (el.semi_major_um - el.semi_minor_um) / el.semi_major_um


def axis_turn_rad(start: Ellipse, now: Ellipse, direction: int) -> float:
    """The zona long axis's turn from `start` to `now` in the cycle's direction (mod 180°, in (−90°, 90°])."""
    return math.remainder(now.theta_rad - start.theta_rad, math.pi) * direction


def false_polar_body(ctx: RunContext, first: Observation, now: Observation, direction: int) -> bool:
    """Whether the polar body reading failed to follow the zona's turn since `first` (the cycle's start)."""
    if not ctx.settings.turn_check.enabled or first.ellipse is None or now.ellipse is None:
        return False
    if first.orientation_rad is None or now.orientation_rad is None:
        return False
    if min(ellipticity(first.ellipse), ellipticity(now.ellipse)) < ctx.settings.turn_check.min_ellipticity:
        return False
    zona = axis_turn_rad(first.ellipse, now.ellipse, direction)
    if abs(zona) < ctx.settings.turn_check.min_rad:
        return False
    pb = math.remainder(now.orientation_rad - first.orientation_rad, 2 * math.pi) * direction
    return abs(pb - zona) > ctx.settings.turn_check.share * abs(zona)


def false_across_cycles(ctx: RunContext, now: Observation) -> float | None:
    """The turn check over the in-plane cycles since the last out-of-plane search: the zona's axis turn since the
    reading was anchored (`ctx.state.turn_check.anchor`: the zona's axis angle, the reading's orientation), when the reading
    did not follow it; else None. A weak false reading that drops out every few steps ends each cycle "lost" before
    the zona has turned 8° in it (5 1: the reading held at 22-28° over 3 cycles while the oocyte turned 35°): here
    the turns add up. Its section is rounder than the in-cycle check's bound (e 0.015-0.07 on 5 1: the long axis
    out of the plane), but its axis turned with the truth within a degree or two (34.3° against 35.1°, 15.3° against
    15.2°): so from `turn_check.cycles_min_ellipticity`, once the zona turned `turn_check.cycles_min_rad`.
    The anchor moves to the reading once it has followed the zona (a real polar body) or jumped off it
    (another object); a search clears it (its out-of-plane turn moves the section's axis as well)."""
    if not ctx.settings.turn_check.enabled or now.ellipse is None or now.orientation_rad is None:
        return None
    if ellipticity(now.ellipse) < ctx.settings.turn_check.cycles_min_ellipticity:
        ctx.state.turn_check.anchor = None
        return None
    anchor = ctx.state.turn_check.anchor
    ctx.state.turn_check.anchor = (now.ellipse.theta_rad, now.orientation_rad)
    if anchor is None:
        return None
    zona = math.remainder(now.ellipse.theta_rad - anchor[0], math.pi)
    pb = math.remainder(now.orientation_rad - anchor[1], 2 * math.pi)
    off = abs(pb - zona)
    if abs(pb) > abs(zona) + ctx.settings.turn_check.jump_rad:   # moved far more than the zona turned: another object,
        return None                                    # the check starts again from it
    if abs(zona) < ctx.settings.turn_check.cycles_min_rad:
        ctx.state.turn_check.anchor = anchor           # not turned enough yet to tell: keep adding up
        return None
    return abs(zona) if off > ctx.settings.turn_check.share * abs(zona) else None


def reject(ctx: RunContext, obs: Observation, zona_turn_rad: float) -> None:
    """Remember the false reading's position (not the polar body) and say so in the context."""
    ctx.state.turn_check.false_polar_bodies += 1
    if obs.polar_body_um is not None:
        ctx.state.turn_check.rejected_polar_body_um = obs.polar_body_um
        exclude = getattr(ctx.estimator, "exclude", None)      # vision: never there again (tracking included)
        if exclude is not None and ctx.state.calibration is not None:
            x_px, y_px = ctx.state.calibration.to_image(*obs.polar_body_um)
            exclude(x_px, y_px, ctx.settings.turn_check.reject_um / ctx.um_per_px)
    ctx.state.turn_check.note = (f"cycle {ctx.state.cycles}: the zona turned {math.degrees(zona_turn_rad):.1f}° and the polar "
                           f"body reading did not follow: not the polar body")


def rejected(ctx: RunContext, polar_body_um: tuple[float, float]) -> bool:
    """Whether a reading sits where a false polar body was rejected."""
    r = ctx.state.turn_check.rejected_polar_body_um
    return r is not None and math.dist(r, polar_body_um) <= ctx.settings.turn_check.reject_um

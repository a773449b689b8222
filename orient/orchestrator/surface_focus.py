"""The zona's surface where the search's tip will press, seen with the focus at the tip's height.

Why: the out-of-plane search (search.py) cannot see the X–Z plane it works in, so it bounds the zona's
radius along the tip from the set of long-axis angles the frames allow, and goes `depth` inside the
larger bound. With the axis near the vertical (where the in-plane section cannot show a turn) the set
widens with every turn, and the tip starts short of the zona: seed 1, 1 4 (AC 50, settle 0.05) pressed
0.2–0.9 µm true at 2.85 µm commanded, gave the way up, turned back the other way, and faulted after
three second sweeps (docs/notes/out_of_focus_time.md, session 8).

With a focus drive the surface can be looked at: the zona's section in the plane at the tip's height z
crossed with the tip's line y = y_centre on the tip's side, is the X–Z surface point (x, z); its
direction and distance from the centre cut the set of axis angles (`TurnTracker.within_surface`). Only
from above: where the surface is steep (χ ≈ 50° at a cycle's start) the section seen is wider than the
true one (+0.2 to +1.5 µm on seed 1's 1 4 and 9 8, once −0.66 µm on 10 1), so it tells how far out the
zona is not (the bound the tip goes inside), within `zona_model.surface_tol_um` (1 µm). The focus is back in
the working plane before the tip moves; a look costs two focus moves and a frame (~0.3 s), only at a
cycle whose start is ambiguous (`search.ambiguity_um`).
"""

from __future__ import annotations

import math
from orient.model.geometry import Ellipse

from .context import RunContext
from .primitives import focus_limits, look_at_plane
from .refocus import back_to_working_plane, can_refocus


def x_on_line(el: Ellipse, y_um: float, side: int = 1) -> float | None:
    """Where the ellipse crosses the line y = `y_um` on `side` (+1: larger x), or None when it does not."""
    c, s = math.cos(el.theta_rad), math.sin(el.theta_rad)
    a2, b2 = el.semi_major_um ** 2, el.semi_minor_um ** 2
    dy = y_um - el.centre_y_um
    qa = c * c / a2 + s * s / b2
    qb = 2.0 * dy * c * s * (1.0 / a2 - 1.0 / b2)
    qc = dy * dy * (s * s / a2 + c * c / b2) - 1.0
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0:
        return None
    return el.centre_x_um + (-qb + side * math.sqrt(disc)) / (2.0 * qa)


def surface_point(ctx: RunContext, centre_um: tuple[float, float], chi_rad: float,
                  r_guess_um: float) -> tuple[float, float] | None:
    """(χ, r) of the zona's surface in the X–Z plane y = centre y, seen at the height r_guess·sin χ above the
    working plane (the zona's centre); None without a focus drive, outside the focus range, or no section."""
    if not can_refocus(ctx):
        return None
    stage = ctx.rig.stage
    working_um = stage.focus_um()
    z_um = r_guess_um * math.sin(chi_rad)
    lo, hi = focus_limits(ctx)
    if not lo <= working_um + z_um <= hi:
        return None
    try:
        seen = look_at_plane(ctx, working_um + z_um, {}, None)
    finally:
        back_to_working_plane(ctx, working_um)
    if seen.ellipse is None:
        return None
    side = 1 if math.cos(chi_rad) >= 0 else -1
    x = x_on_line(seen.ellipse, centre_um[1], side)
    if x is None:
        return None
    dx = x - centre_um[0]
    return math.atan2(z_um, dx), math.hypot(dx, z_um)

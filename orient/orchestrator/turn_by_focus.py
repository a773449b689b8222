"""EXPLORATORY (off by default, `RunContext.search_turn_by_focus`): judge a search cycle's turn from the polar
body's height, measured with a short focus check, where the zona's in-plane section cannot show it.

Why: the out-of-plane search (search.py) judges whether a cycle turned the oocyte from the in-plane zona
section. With the long axis near the focal plane or the vertical, or a nearly round zona, the section does not
change when the oocyte turns: such cycles are counted idle and after `search_idle_cycles` of them the way is
given up (seed 1, 9 8: the body went 52.8° → 47.2° of elevation, both ways given up as "not turning").

The focus sweep before the first search (focus_search.py) gives the polar body's place in the X–Z plane about
the zona's centre, (x_pb, z_pb), so its X–Z elevation χ = atan2(z_pb, x_pb). A turn with sense σ about y
changes χ by σ·θ. After a cycle seen idle the tip is backed off out of contact (search.py `back_off`: radially
to r_out, outside the zona) and this module looks at a few planes around the body's last known height and the
height the planned turn predicts (`CHECK_STEP_UM` steps, `CHECK_MARGIN_UM` beyond them, at most
`CHECK_MAX_PLANES`, from the last height on); the surest find a neighbouring plane confirms gives a new (x, z), so χ and the turn since
the last measurement in this cycle's sense. The focus goes back to the working plane before anything moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from .focus_search import look_planes, best_find, sweep_planes
from .context import RunContext
from .primitives import focus_limits, forget_frames

CHECK_STEP_UM = 4.0        # planes this far apart (the CNN finds a body within ~±6 µm of its plane)
CHECK_MARGIN_UM = 4.0      # ... from this far below the lower to this far above the higher expected height
CHECK_MAX_PLANES = 7       # at most this many planes a check
TURNED_MIN_RAD = math.radians(2.0)   # a change of χ this large in the cycle's sense: the oocyte turned
TURNED_SLACK_RAD = math.radians(10.0)  # ... and no more than the tip's planned turn and this (2 6: a find
                                       # 169° round from the last, another object)


@dataclass
class PolarBodyXZ:
    """The polar body's last measured place in the X–Z plane about the zona's centre (µm), and the turn
    planned (signed, rad, search.py's sense) since."""
    x_um: float
    z_um: float
    planned_rad: float = 0.0

    @property
    def chi_rad(self) -> float:
        return math.atan2(self.z_um, self.x_um)

    @property
    def r_um(self) -> float:
        return math.hypot(self.x_um, self.z_um)

    def predicted_z_um(self) -> float:
        """The height after the planned turn (χ + planned)."""
        return self.r_um * math.sin(self.chi_rad + self.planned_rad)


def from_focus_search(ctx: RunContext) -> PolarBodyXZ | None:
    """The first sweep's find (focus_search.py), or None."""
    res = ctx.focus_search_result
    if not res or not res.get("found"):
        return None
    return PolarBodyXZ(float(res["x_pb_um"]), float(res["z_pb_um"]))


def check_planes(pb: PolarBodyXZ, working_um: float, limits: tuple[float, float]) -> list[float]:
    """The planes to look at: from the lower to the higher of (last, predicted) height ± margin, bottom to top,
    at most `CHECK_MAX_PLANES` (those from the last height on when the span is wider), within the focus limit."""
    z0, z1 = pb.z_um, pb.predicted_z_um()
    lo, hi = min(z0, z1) - CHECK_MARGIN_UM, max(z0, z1) + CHECK_MARGIN_UM
    n = int(math.floor((hi - lo) / CHECK_STEP_UM)) + 1
    if n > CHECK_MAX_PLANES:   # from the last height toward the predicted one: the oocyte turns less than the
        n = CHECK_MAX_PLANES   # tip (it slips; 9 8: predicted 11.6 µm, found near 34 µm, last 36 µm)
        lo = lo if z1 >= z0 else hi - (n - 1) * CHECK_STEP_UM
    planes = [working_um + lo + k * CHECK_STEP_UM for k in range(n)]
    return [z for z in planes if limits[0] <= z <= limits[1] and abs(z - working_um) > 1e-6]


def focus_check(ctx: RunContext, pb: PolarBodyXZ, centre_x_um: float, direction: int,
                widen: bool = False) -> dict:
    """Look for the polar body around its expected height (tip out of contact); the focus back to the working
    plane; `widen`: when nothing is found there, the first search's whole sweep (focus_search.sweep_planes).
    Returns {"found", "turned_rad" (in `direction`'s sense), "left_rad" (to the focal plane this way),
    "planes", "time_s"}; updates `pb` when found."""
    stage = ctx.rig.stage
    working_um = stage.focus_um()
    obs, last_error, t0 = ctx.observation, ctx.last_error_rad, ctx.clock.now()
    planes = check_planes(pb, working_um, focus_limits(ctx))
    try:
        finds = look_planes(ctx, planes)
        if widen and finds is not None and best_find(finds, step_um=CHECK_STEP_UM) is None:
            # not where expected (a stale prediction: 2 6, 273° of planned tip turn): the first search's sweep
            wide = [z for z in sweep_planes(working_um) if all(abs(z - q) > 1e-6 for q in planes)]
            planes = planes + wide
            more = look_planes(ctx, wide)
            finds = None if more is None else {**finds, **more}
    finally:
        stage.move_focus_to(working_um)
        forget_frames(ctx)
        ctx.observation, ctx.last_error_rad = obs, last_error
    out = {"found": False, "planes": len(planes), "time_s": round(ctx.clock.now() - t0, 3),
           "predicted_z_um": round(pb.predicted_z_um(), 2), "last_z_um": round(pb.z_um, 2),
           "planned_deg": round(math.degrees(pb.planned_rad), 1)}
    best = None if not finds else best_find(finds, step_um=CHECK_STEP_UM)
    if best is None:
        return out
    z, (px, _), _p = best
    chi_old, planned = pb.chi_rad, abs(pb.planned_rad)
    d = (math.atan2(z - working_um, px - centre_x_um) - chi_old + math.pi) % (2 * math.pi) - math.pi
    if abs(d) > planned + TURNED_SLACK_RAD:    # not the body last measured: keep the last place
        out.update(implausible=True, z_um=round(z - working_um, 2), x_um=round(px - centre_x_um, 2),
                   turned_deg=round(math.degrees(d), 1))
        return out
    pb.x_um, pb.z_um, pb.planned_rad = px - centre_x_um, z - working_um, 0.0
    chi = pb.chi_rad % math.pi
    left = chi if direction < 0 else math.pi - chi
    out.update(found=True, z_um=round(pb.z_um, 2), x_um=round(pb.x_um, 2),
               turned_rad=direction * d, left_rad=left)
    return out


def can_check(ctx: RunContext) -> bool:
    """Asked for, and the rig has a focus drive and a camera."""
    return (bool(getattr(ctx, "search_turn_by_focus", False)) and getattr(ctx.rig, "camera", None) is not None
            and bool(getattr(getattr(ctx.rig, "stage", None), "has_focus", False)))

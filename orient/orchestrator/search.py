"""Out-of-plane search: turn the oocyte about the in-plane y axis until vision finds the polar body.

No polar body passes the CNN's threshold: it is above or below the focal plane. A turn
about the y axis (through the centre, in the focal plane) carries every point of the
oocyte round a circle in an X–Z plane, and that circle crosses the focal plane (z = 0)
twice unless the point lies on the axis itself, so some turn about y always brings the
polar body into focus. Which way is not known (a defocused blob looks the same above
and below), so the search turns one way first and then the other:

1. `search_turns_rad[0]` with `search_directions[0]`: the tip pushes on the 3 o'clock side
   below the equator downwards (direction −1 in the X–Z plane: the near side goes down,
   a polar body above the plane on the near half comes down to it);
2. then the other way for `search_turns_rad[1]` (covering the rest of the circle).

Each push is a cycle planned in the X–Z section (`xz_section`: the in-plane ellipse's
extent along x, its minor semi-axis along z, centred in the focal plane), with the contact-mechanics
d of eq. (6) for an out-of-plane turn (net weight included) times `search_gain` (open
loop: vision cannot measure this turn, so the slip cannot be fed back; the gain is kept
under the indentation ceiling). After every step a frame is grabbed; the search stops as
soon as the polar body is found, retracts in the X–Z plane and comes back to z = 0. The
turn is counted as planned (open loop), the search is bounded by the two budgets and by
`max_search_cycles`, and a search that never finds it faults with the reason.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from orient.model.geometry import Ellipse
from orient.planning import between_cycles_um, choose_start
from orient.planning.path import PlanningError

if TYPE_CHECKING:
    from .steps import RunContext


def xz_section(el: Ellipse) -> Ellipse:
    """The zona's X–Z section through its centre: the in-plane extent along x, and b along z (a prolate
    spheroid's axis out of the image plane is its minor one)."""
    t = el.theta_rad
    rx = 1.0 / math.sqrt((math.cos(t) / el.semi_major_um) ** 2 + (math.sin(t) / el.semi_minor_um) ** 2)
    rz = el.semi_minor_um
    if rx >= rz:
        return Ellipse(el.centre_x_um, 0.0, rx, rz, 0.0)
    return Ellipse(el.centre_x_um, 0.0, rz, rx, math.pi / 2)


def search_out_of_plane(ctx: "RunContext") -> str:
    """The search; returns "found" (the polar body is in view, tip out of contact at z = 0) or raises."""
    from .steps import OrchestratorError, command_tip, current_tip_um, observe

    obs = ctx.observation
    if obs is None or obs.ellipse is None:
        raise OrchestratorError("out-of-plane search without a zona")
    el = obs.ellipse
    cx, cy = el.centre_um
    section = xz_section(el)
    radius = section.semi_major_um
    ceiling = ctx.params.limits.ceiling_um
    done: list[str] = []
    cycles = 0

    def leave(x_z: tuple[float, float] | None = None) -> None:
        """Out of contact in the X–Z plane, then back to the focal plane."""
        tip = current_tip_um(ctx)
        r_out = radius + ctx.params.planning.clearance_um
        dx, dz = tip[0] - cx, tip[2]
        r = math.hypot(dx, dz) or 1.0
        out = (cx + dx / r * max(r, r_out), cy, dz / r * max(r, r_out))
        command_tip(ctx, out)
        command_tip(ctx, (max(out[0], cx + r_out), cy, out[2]))
        command_tip(ctx, (max(out[0], cx + r_out), cy, 0.0))

    for direction, budget in zip(ctx.search_directions, ctx.search_turns_rad):
        turned = 0.0
        while turned < budget - 1e-9:
            if cycles >= ctx.max_search_cycles:
                break
            try:
                plan = choose_start(section, ctx.params, direction, True)
            except PlanningError as exc:
                raise OrchestratorError(f"out-of-plane search: {exc}") from exc
            cycles += 1
            ctx.search_cycles += 1
            tip = current_tip_um(ctx)
            for x, z in between_cycles_um(section, (tip[0], tip[2]), plan):
                command_tip(ctx, (x, cy, z))
            steps = min(plan.max_steps, max(1, int(math.ceil((budget - turned) / plan.step_rad))))
            now = section
            for k in range(0, steps + 1):
                try:   # on the section as seen now (the in-plane extent along x, measured): contact kept
                    sp = plan.setpoint(k, ellipse=now)
                except ValueError:
                    break
                d = min(ctx.search_gain * sp.contact_indentation_um, ceiling)
                px, pz = plan.tip_position_um(k, d, ellipse=now)
                command_tip(ctx, (px, cy, pz), d)
                ctx.commanded_um.append(d)
                ctx.steps += 1
                o = observe(ctx)
                ctx.sample_truth()
                if o.ellipse is None:
                    leave()
                    raise OrchestratorError("vision: no zona in view during the out-of-plane search")
                now = xz_section(o.ellipse)
                if o.orientation_rad is not None:
                    ctx.search_turned_rad += turned + k * plan.step_rad
                    leave()
                    o = observe(ctx)
                    if o.orientation_rad is not None:
                        return "found"
                    # lost again on the way out: go on searching the same way
            turned += steps * plan.step_rad
            leave()
        ctx.search_turned_rad += turned
        done.append(f"{math.degrees(turned):.0f}° {'down' if direction < 0 else 'up'} at 3 o'clock")
    raise OrchestratorError(f"polar body not found by the out-of-plane search ({', '.join(done)}; "
                            f"{cycles} cycle(s), budget {ctx.max_search_cycles})")

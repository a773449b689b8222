"""Path planning (paper eq. 17, §V-A "cycles"), in the bench frame, in micrometres.

A cycle holds one contact point of the oocyte (γ from its major axis) and turns
the oocyte by Δθd per step, so the contact's bench polar angle ψ = θ + γ grows
by Δθd per step until the pipette would be tangent: the paper's usable range is
90° − (θ + γ), exact for a circle; on an ellipse the tip is tangent where the
normal α turns vertical, which `CyclePlan.max_steps` also respects. The tip for orientation θ sits d' inside the contour
along its outward normal (eq. 17):

    P = c + R(θ) [a cos φ, b sin φ]ᵀ − d' [cos α, sin α]ᵀ

Geometry is worked in a counter-clockwise frame: a plan with direction = −1
(clockwise, e.g. toward 6 o'clock) is planned on the oocyte mirrored across the
X axis and its points mirrored back, so every formula reads as in the paper.
ψ, γ, α and θ reported by a plan are in that frame; points and ellipses passed
in or out are in the bench frame. The holding pipette is at 9 o'clock (ψ = π);
moves between cycles never cross it.

Orchestrator, per cycle (Appendix B, lines 4–9):

    plan = choose_start(ellipse, params, direction=+1)       # or next_cycle(...)
    for k in range(1, plan.max_steps + 1):                     # step k ends at θ0 + k·Δθd
        sp = plan.setpoint(k)                                  # Fi (5), d (6), S (8)
        d_prime = controller.update(plan.step_rad, measured_increment_rad, dt_s,
                                    sp.contact_indentation_um, sp.torque_coefficient_un_per_um)
        P = plan.tip_position_um(k, d_prime)                   # eq. (17), desired curve
    waypoints = between_cycles_um(ellipse_now, tip_now, next_plan, params)

`plan.setpoint` raises ValueError where eq. (5) has no finite force (the
contact fell below the start bound on a measured ellipse): end the cycle there.
Set `params.pipettes.aspiration_pressure_pa` to the suction actually applied.
`plan.setpoint(k, ellipse=measured)` and `plan.tip_position_um(k, d', ellipse=measured)`
place the tip at the same polar angle on a measured contour instead of the
desired one (safer when the oocyte lags the desired curve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from orient.model.contact import indentation_for_force_um, torque_coefficient_un_per_um
from orient.model.force import net_weight_un, required_force_un, start_margin_rad
from orient.model.geometry import (Ellipse, centre_distance_um, contact_point_um, normal_angle_rad,
                                   outward_normal, wrap_angle_rad)
from orient.parameters import DEFAULT, Parameters

Point = tuple[float, float]


class PlanningError(ValueError):
    """No admissible start point (or path) for this oocyte and these parameters."""


def usable_range_rad(theta_rad: float, gamma_rad: float) -> float:
    """90° − (θ + γ): how far a cycle starting at this contact may turn the oocyte."""
    return math.pi / 2 - (theta_rad + gamma_rad)


def tip_position_um(ellipse: Ellipse, gamma_rad: float, indentation_um: float) -> Point:
    """Eq. (17): the tip d' inside the contour point γ along its outward normal."""
    x, y = contact_point_um(ellipse, gamma_rad)
    nx, ny = outward_normal(ellipse, gamma_rad)
    return (x - indentation_um * nx, y - indentation_um * ny)


@dataclass(frozen=True)
class StepSetpoint:
    """The model's answer for one contact geometry: Fi (5), d (6), S (8)."""

    theta_rad: float
    gamma_rad: float
    polar_angle_rad: float
    alpha_rad: float
    force_un: float
    contact_indentation_um: float
    lever_um: float
    torque_coefficient_un_per_um: float


def setpoint(ellipse: Ellipse, gamma_rad: float, params: Parameters = DEFAULT,
             out_of_plane: bool = False) -> StepSetpoint:
    """Appendix B lines 4–5 at contact γ on this (counter-clockwise frame) ellipse."""
    o, f, p = params.oocyte, params.friction, params.pipettes
    alpha = normal_angle_rad(ellipse, gamma_rad)
    weight = net_weight_un(o.radius_um, o.cell_density_kg_m3, o.medium_density_kg_m3) if out_of_plane else 0.0
    force = required_force_un(alpha, p.aspiration_force_un, f.mu_injection, f.mu_holding, weight)
    d = indentation_for_force_um(force, o.young_modulus_kpa, o.poisson_ratio, f.mu_injection,
                                 p.tip_half_apex_angle_rad)
    lever = centre_distance_um(ellipse, gamma_rad)
    s = torque_coefficient_un_per_um(lever, o.young_modulus_kpa, o.poisson_ratio, f.mu_injection,
                                     p.tip_half_apex_angle_rad)
    return StepSetpoint(ellipse.theta_rad, gamma_rad, ellipse.theta_rad + gamma_rad, alpha, force, d, lever, s)


def _ccw(ellipse: Ellipse, direction: int) -> Ellipse:
    return ellipse if direction > 0 else ellipse.mirrored_y()


def _bench(point: Point, direction: int) -> Point:
    return point if direction > 0 else (point[0], -point[1])


@dataclass(frozen=True)
class CyclePlan:
    """One cycle: the start ellipse (counter-clockwise frame), its contact γ, the step, the direction."""

    start: Ellipse
    gamma_rad: float
    direction: int
    step_rad: float
    out_of_plane: bool
    params: Parameters = DEFAULT

    @property
    def start_polar_angle_rad(self) -> float:
        """ψ0 = θ0 + γ: where, seen from the centre, the cycle starts."""
        return self.start.theta_rad + self.gamma_rad

    @property
    def range_rad(self) -> float:
        """Usable range 90° − (θ0 + γ) of this cycle."""
        return usable_range_rad(self.start.theta_rad, self.gamma_rad)

    @property
    def max_steps(self) -> int:
        """Whole Δθd steps in the usable range 90° − (θ + γ) and before the normal α turns vertical.

        On a circle both limits coincide (α = θ + γ). On an ellipse tilted toward
        the turn (θ > 0) α reaches 90° first: the pipette is tangent there already.
        """
        steps = max(int(math.floor(self.range_rad / self.step_rad + 1e-9)), 0)
        limit = self.params.planning.normal_limit_rad + 1e-12
        for k in range(1, steps + 1):
            el = self.desired_ellipse(k)
            if normal_angle_rad(el, self.gamma_rad) > limit:
                return k - 1
        return steps

    def polar_angle_rad(self, step: int) -> float:
        """ψk = ψ0 + k·Δθd (counter-clockwise frame)."""
        return self.start_polar_angle_rad + step * self.step_rad

    def desired_ellipse(self, step: int) -> Ellipse:
        """The oocyte on the desired curve after k steps (counter-clockwise frame)."""
        return self.start.rotated(step * self.step_rad)

    def _geometry(self, step: int, ellipse: Ellipse | None) -> tuple[Ellipse, float]:
        el = self.desired_ellipse(step) if ellipse is None else _ccw(ellipse, self.direction)
        return el, self.polar_angle_rad(step) - el.theta_rad

    def setpoint(self, step: int, ellipse: Ellipse | None = None) -> StepSetpoint:
        """Fi, d and S for step k, on the desired curve or on a measured (bench-frame) ellipse."""
        el, gamma = self._geometry(step, ellipse)
        return setpoint(el, gamma, self.params, self.out_of_plane)

    def tip_position_um(self, step: int, indentation_um: float, ellipse: Ellipse | None = None) -> Point:
        """Eq. (17) for step k with indentation d', in the bench frame."""
        el, gamma = self._geometry(step, ellipse)
        return _bench(tip_position_um(el, gamma, indentation_um), self.direction)

    def approach_point_um(self) -> Point:
        """Clearance outside the start contact along its normal, bench frame: where the tip comes in from."""
        return _bench(_outside_point(self.start, self.gamma_rad, self.params.planning.clearance_um),
                      self.direction)

    def path_um(self, indentations_um: list[float]) -> list[Point]:
        """The polyline of P over steps 0, 1, …, one indentation per step."""
        return [self.tip_position_um(k, d) for k, d in enumerate(indentations_um)]


def _outside_point(ellipse: Ellipse, gamma_rad: float, clearance_um: float) -> Point:
    x, y = contact_point_um(ellipse, gamma_rad)
    nx, ny = outward_normal(ellipse, gamma_rad)
    return (x + clearance_um * nx, y + clearance_um * ny)


def _admissible(ellipse: Ellipse, polar_rad: float, params: Parameters, out_of_plane: bool) -> bool:
    gamma = polar_rad - ellipse.theta_rad
    f = params.friction
    if start_margin_rad(normal_angle_rad(ellipse, gamma), f.mu_injection, f.mu_holding) \
            < params.planning.start_margin_rad:
        return False
    try:
        sp = setpoint(ellipse, gamma, params, out_of_plane)
    except ValueError:
        return False
    return sp.contact_indentation_um <= params.planning.start_indentation_max_um


def choose_start(ellipse: Ellipse, params: Parameters = DEFAULT, direction: int = +1,
                 out_of_plane: bool = False, avoid_gamma_rad: float | None = None) -> CyclePlan:
    """The start contact nearest 3 o'clock (largest range 90° − (θ + γ)) that the model admits.

    Admissible: α above the eq. (5) bound by the start margin, and d of eq. (6)
    within the start budget. `avoid_gamma_rad` (counter-clockwise frame, on the
    oocyte's own contour) excludes contact points within the start separation of
    a previous cycle's start, so consecutive cycles do not reuse the same point.
    """
    if direction not in (+1, -1):
        raise ValueError(f"direction must be +1 (counter-clockwise) or -1 (clockwise), got {direction!r}")
    el = _ccw(ellipse, direction)
    pl = params.planning
    polar = 0.0
    last = math.pi / 2 - params.step.step_rad
    while polar <= last + 1e-12:
        gamma = polar - el.theta_rad
        # modulo π: vision's θ is defined only modulo π, so γ and γ + π may be the same point
        separated = avoid_gamma_rad is None or abs(
            math.remainder(gamma - avoid_gamma_rad, math.pi)) >= pl.start_separation_rad
        if separated and _admissible(el, polar, params, out_of_plane):
            return CyclePlan(el, gamma, direction, params.step.step_rad, out_of_plane, params)
        polar += pl.start_search_step_rad
    raise PlanningError(
        f"no admissible start point between 3 and 12 o'clock for a={el.semi_major_um:.1f} µm, "
        f"b={el.semi_minor_um:.1f} µm, θ={math.degrees(el.theta_rad):.1f}° with μI={params.friction.mu_injection}, "
        f"μH={params.friction.mu_holding}, start_indentation_max_um={pl.start_indentation_max_um}")


def next_cycle(ellipse_now: Ellipse, previous: CyclePlan, params: Parameters | None = None) -> CyclePlan:
    """The next cycle's plan on the oocyte as measured now, starting at a new contact point.

    The previous start's contact point has turned with the oocyte, so its γ is
    unchanged on the oocyte's contour; the new start is kept at least the start
    separation away from it (paper: "the starting position is not the same in each cycle").
    """
    params = params if params is not None else previous.params
    return choose_start(ellipse_now, params, previous.direction, previous.out_of_plane,
                        avoid_gamma_rad=previous.gamma_rad)


def between_cycles_um(ellipse_now: Ellipse, tip_um: Point, next_plan: CyclePlan,
                      params: Parameters | None = None) -> list[Point]:
    """Retract, go round outside the oocyte, and approach the next start (bench frame, µm).

    Waypoints: out along the normal to the clearance, an arc at a + clearance from
    the centre (never through 9 o'clock, where the holding pipette is), and the
    approach point outside the next start. The next cycle's first command is then
    `next_plan.tip_position_um(0, d')`, straight in along the normal.
    """
    params = params if params is not None else next_plan.params
    clearance = params.planning.clearance_um
    cx, cy = ellipse_now.centre_um
    from_polar = math.atan2(tip_um[1] - cy, tip_um[0] - cx)
    retract = _outside_point(ellipse_now, from_polar - ellipse_now.theta_rad, clearance)
    approach = next_plan.approach_point_um()
    to_polar = math.atan2(approach[1] - cy, approach[0] - cx)
    radius = ellipse_now.semi_major_um + clearance
    start, end = wrap_angle_rad(from_polar), wrap_angle_rad(to_polar)
    if start == math.pi and end < 0:      # 9 o'clock exactly: leave it on the side of the target
        start = -math.pi
    if end == math.pi and start < 0:
        end = -math.pi
    n = max(int(math.ceil(abs(end - start) / params.planning.transfer_arc_step_rad)), 1)
    arc = [(cx + radius * math.cos(start + (end - start) * i / n),
            cy + radius * math.sin(start + (end - start) * i / n)) for i in range(n + 1)]
    return [retract, *arc, approach]

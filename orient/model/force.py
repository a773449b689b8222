"""Force model (paper eqs. 3–5): the least pipette force that turns the oocyte.

Balance on the oocyte held by the holding pipette (unfixed constraint, sliding
friction Fs = μH Fn), pushed by the injection pipette with force Fi at angle
α − β to X, β = arctan μI:

    (3) Fn − Fh − Fi cos(α − β) = 0
    (4) Fs + Fb − G − Fi sin(α − β) = 0
    (5) Fi = (μH Fh + Fb − G) / (sin(α − β) − μH cos(α − β))

In-plane rotation drops Fb and G. The denominator must be positive, which bounds
where a cycle may start: α > arctan μI + arctan μH. Forces in µN.
"""

from __future__ import annotations

import math

#: Gravity, m/s².
STANDARD_GRAVITY_M_S2 = 9.80665


def friction_angle_rad(mu: float) -> float:
    """β = arctan μ: the angle between the pipette force and the contact normal."""
    if not (math.isfinite(mu) and mu >= 0.0):
        raise ValueError(f"friction coefficient must be ≥ 0, got {mu!r}")
    return math.atan(mu)


def force_denominator(alpha_rad: float, mu_injection: float, mu_holding: float) -> float:
    """sin(α − β) − μH cos(α − β), the denominator of eq. (5)."""
    x = alpha_rad - friction_angle_rad(mu_injection)
    return math.sin(x) - mu_holding * math.cos(x)


def start_margin_rad(alpha_rad: float, mu_injection: float, mu_holding: float) -> float:
    """α − (arctan μI + arctan μH): positive where a cycle may start (for α in (0, π/2])."""
    return alpha_rad - friction_angle_rad(mu_injection) - friction_angle_rad(mu_holding)


def may_start(alpha_rad: float, mu_injection: float, mu_holding: float) -> bool:
    """True where the denominator of eq. (5) is positive, so a finite force turns the oocyte."""
    return force_denominator(alpha_rad, mu_injection, mu_holding) > 0.0


def net_weight_un(radius_um: float, cell_density_kg_m3: float, medium_density_kg_m3: float) -> float:
    """G − Fb for a sphere of the given radius, in µN."""
    if not (math.isfinite(radius_um) and radius_um > 0.0):
        raise ValueError(f"radius_um must be > 0, got {radius_um!r}")
    volume_m3 = 4.0 / 3.0 * math.pi * (radius_um * 1e-6) ** 3
    return (cell_density_kg_m3 - medium_density_kg_m3) * volume_m3 * STANDARD_GRAVITY_M_S2 * 1e6


def minimum_aspiration_force_un(net_weight_un: float, mu_holding: float) -> float:
    """Fh,min = (G − Fb)/μH: the least aspiration whose friction still holds the oocyte."""
    if not (math.isfinite(mu_holding) and mu_holding > 0.0):
        raise ValueError(f"mu_holding must be > 0, got {mu_holding!r}")
    return max(net_weight_un, 0.0) / mu_holding


def aspiration_force_un(pressure_pa: float, holding_inner_radius_um: float) -> float:
    """Fh = Δp · π r² of the holding pipette's bore (1 Pa·µm² = 1e-6 µN)."""
    return pressure_pa * math.pi * holding_inner_radius_um ** 2 * 1e-6


def aspiration_pressure_pa(force_un: float, holding_inner_radius_um: float) -> float:
    """The suction Δp that gives aspiration force Fh (inverse of `aspiration_force_un`)."""
    if not (math.isfinite(holding_inner_radius_um) and holding_inner_radius_um > 0.0):
        raise ValueError(f"holding_inner_radius_um must be > 0, got {holding_inner_radius_um!r}")
    return force_un / (math.pi * holding_inner_radius_um ** 2 * 1e-6)


def required_force_un(alpha_rad: float, aspiration_force_un: float, mu_injection: float,
                      mu_holding: float, net_weight_un: float = 0.0) -> float:
    """Fi of eq. (5): the least injection-pipette force that turns the oocyte.

    `net_weight_un` is G − Fb for out-of-plane rotation (X–Z plane) and 0 in-plane.
    ValueError where no finite force turns it (start constraint violated) or where
    the aspiration does not hold the oocyte against its weight.
    """
    if not (math.isfinite(aspiration_force_un) and aspiration_force_un > 0.0):
        raise ValueError(f"aspiration_force_un must be > 0, got {aspiration_force_un!r}")
    denominator = force_denominator(alpha_rad, mu_injection, mu_holding)
    if not denominator > 0.0:
        raise ValueError(
            f"alpha_rad = {alpha_rad:.4f} violates the start constraint α > arctan μI + arctan μH "
            f"= {friction_angle_rad(mu_injection) + friction_angle_rad(mu_holding):.4f}: "
            "no finite force turns the oocyte here")
    numerator = mu_holding * aspiration_force_un - net_weight_un
    if not numerator > 0.0:
        raise ValueError(
            f"aspiration_force_un = {aspiration_force_un} is at or below the minimum "
            f"{minimum_aspiration_force_un(net_weight_un, mu_holding):.4g} µN that holds the oocyte")
    return numerator / denominator


def in_plane_force_un(alpha_rad: float, aspiration_force_un: float, mu_injection: float,
                      mu_holding: float) -> float:
    """Fi = μH Fh / (sin(α − β) − μH cos(α − β)): eq. (5) without buoyancy and gravity."""
    return required_force_un(alpha_rad, aspiration_force_un, mu_injection, mu_holding, 0.0)


def out_of_plane_force_un(alpha_rad: float, aspiration_force_un: float, mu_injection: float,
                          mu_holding: float, net_weight_un: float) -> float:
    """Fi of eq. (5) with buoyancy and gravity (rotation in the vertical X–Z plane)."""
    return required_force_un(alpha_rad, aspiration_force_un, mu_injection, mu_holding, net_weight_un)

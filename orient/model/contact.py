"""Contact model (paper eqs. 6 and 8): indentation for a force, torque per indentation².

Hertz/Sneddon contact of a conical tip of half-apex angle λ on the zona (E, ν):

    (6) Fδ = Fi / √(1 + μI²) = (2/π) tan λ · E/(1 − ν²) · d²
    (8) Ti = (2/π) tan λ · μI E li / (1 − ν²) · d² = S d²

Units: E in kPa (1 kPa = 1e-3 µN/µm²), forces µN, lengths µm, torque µN·µm, S µN/µm.
"""

from __future__ import annotations

import math

_KPA_TO_UN_PER_UM2 = 1e-3


def _stiffness_un_per_um2(young_modulus_kpa: float, poisson_ratio: float, half_apex_rad: float) -> float:
    """(2/π) tan λ · E/(1 − ν²): normal force per d², in µN/µm²."""
    if not (math.isfinite(young_modulus_kpa) and young_modulus_kpa > 0.0):
        raise ValueError(f"young_modulus_kpa must be > 0, got {young_modulus_kpa!r}")
    if not (0.0 <= poisson_ratio <= 0.5):
        raise ValueError(f"poisson_ratio must be in [0, 0.5], got {poisson_ratio!r}")
    if not (0.0 < half_apex_rad < math.pi / 2):
        raise ValueError(f"half_apex_rad must be in (0, π/2), got {half_apex_rad!r}")
    e = young_modulus_kpa * _KPA_TO_UN_PER_UM2
    return 2.0 / math.pi * math.tan(half_apex_rad) * e / (1.0 - poisson_ratio ** 2)


def normal_force_un(force_un: float, mu_injection: float) -> float:
    """Fδ = Fi / √(1 + μI²): the normal part of the pipette force."""
    return force_un / math.sqrt(1.0 + mu_injection ** 2)


def indentation_for_force_um(force_un: float, young_modulus_kpa: float, poisson_ratio: float,
                             mu_injection: float, half_apex_rad: float) -> float:
    """d of eq. (6): the indentation at which the tip applies pipette force Fi."""
    if not (math.isfinite(force_un) and force_un >= 0.0):
        raise ValueError(f"force_un must be ≥ 0, got {force_un!r}")
    k = _stiffness_un_per_um2(young_modulus_kpa, poisson_ratio, half_apex_rad)
    return math.sqrt(normal_force_un(force_un, mu_injection) / k)


def force_for_indentation_un(indentation_um: float, young_modulus_kpa: float, poisson_ratio: float,
                             mu_injection: float, half_apex_rad: float) -> float:
    """Fi of eq. (6) for an indentation d (inverse of `indentation_for_force_um`)."""
    if not (math.isfinite(indentation_um) and indentation_um >= 0.0):
        raise ValueError(f"indentation_um must be ≥ 0, got {indentation_um!r}")
    k = _stiffness_un_per_um2(young_modulus_kpa, poisson_ratio, half_apex_rad)
    return k * indentation_um ** 2 * math.sqrt(1.0 + mu_injection ** 2)


def torque_coefficient_un_per_um(lever_um: float, young_modulus_kpa: float, poisson_ratio: float,
                                 mu_injection: float, half_apex_rad: float) -> float:
    """S of eq. (8): the pipette torque per d², Ti = S d² (lever li in µm, S in µN·µm/µm²)."""
    if not (math.isfinite(lever_um) and lever_um > 0.0):
        raise ValueError(f"lever_um must be > 0, got {lever_um!r}")
    k = _stiffness_un_per_um2(young_modulus_kpa, poisson_ratio, half_apex_rad)
    return k * mu_injection * lever_um

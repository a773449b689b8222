"""The true contact law between the injection pipette tip and the zona (hidden truth).

Not exactly the controller's Hertz/Sneddon model (method.md eq. 6): the exponent of the
indentation is drawn near 2 and a stiffening term grows with the indentation relative
to the zona thickness (the zona is a shell over a softer cytoplasm, not a half-space):

    F = (2/π) tan λ · E / (1 − ν²) · d^n · (1 + κ d / h_zona)

Units: kPa · µm² = nN, so forces are in nN. Friction has a static and a lower kinetic
coefficient (stick/slip); the grip of the cone vanishes as the surface turns tangent to
the pipette axis (the limit of one rotation cycle).
"""

from __future__ import annotations

import math


def normal_force_nn(
    indentation_um: float,
    young_modulus_kpa: float,
    poisson_ratio: float,
    half_apex_rad: float,
    exponent: float = 2.0,
    stiffening: float = 0.0,
    zona_thickness_um: float = 8.0,
) -> float:
    """Normal force (nN) of a conical tip pressed `indentation_um` into the zona."""
    if indentation_um <= 0.0:
        return 0.0
    d = indentation_um
    k = (2.0 / math.pi) * math.tan(half_apex_rad) * young_modulus_kpa / (1.0 - poisson_ratio**2)
    return k * d**exponent * (1.0 + stiffening * d / zona_thickness_um)


def sneddon_indentation_um(force_nn: float, young_modulus_kpa: float, poisson_ratio: float, half_apex_rad: float) -> float:
    """The controller-side model's inverse (pure Sneddon), for comparison in tests."""
    if force_nn <= 0:
        return 0.0
    k = (2.0 / math.pi) * math.tan(half_apex_rad) * young_modulus_kpa / (1.0 - poisson_ratio**2)
    return math.sqrt(force_nn / k)


def grip_factor(incidence_rad: float, half_apex_rad: float, soft_rad: float = math.radians(6.0)) -> float:
    """Fraction of the friction a cone tip can transmit at a given incidence.

    `incidence_rad` is the angle between the pipette axis and the inward surface normal.
    Past 90° − λ the cone's flank lies on the surface and the tip slides off: no grip.
    """
    limit = math.pi / 2 - half_apex_rad
    if incidence_rad >= limit:
        return 0.0
    if incidence_rad <= limit - soft_rad:
        return 1.0
    return (limit - incidence_rad) / soft_rad

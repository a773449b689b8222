"""The holding pipette's grip on the oocyte: held, drifting (too little suction), sucked in.

The aspiration force is the suction times the pipette's inner cross-section
(Pa · µm² = 1e-3 nN). It holds the oocyte when it beats what pulls it away; the paper's
minimum is Fh,min = (G − Fb)/μH (method.md), with the TRUE density contrast and μH.
The zona is drawn into the pipette by the micropipette-aspiration shell law
L = 3 ΔP r Φ / (2π E) (Theret et al., Φ ≈ 2.1); beyond a damage length the oocyte
is being sucked in and deformed, which counts as damage.
"""

from __future__ import annotations

import math
from enum import Enum

G_M_S2 = 9.81
PHI_WALL = 2.1


class HoldState(str, Enum):
    HELD = "held"
    DRIFTING = "drifting"
    SUCKED_IN = "sucked_in"


def aspiration_force_nn(suction_pa: float, inner_radius_um: float) -> float:
    """Force (nN) with which the suction pulls the oocyte onto the pipette opening."""
    return max(0.0, suction_pa) * math.pi * inner_radius_um**2 * 1e-3


def net_weight_nn(volume_um3: float, density_contrast_kg_m3: float) -> float:
    """Gravity minus buoyancy (nN) of the oocyte in the medium."""
    return volume_um3 * 1e-18 * density_contrast_kg_m3 * G_M_S2 * 1e9


def min_suction_pa(volume_um3: float, density_contrast_kg_m3: float, mu_holding: float, inner_radius_um: float) -> float:
    """The least suction that still holds the oocyte (true parameters)."""
    f_min = net_weight_nn(volume_um3, density_contrast_kg_m3) / mu_holding
    return f_min / (math.pi * inner_radius_um**2 * 1e-3)


def aspirated_length_um(suction_pa: float, inner_radius_um: float, young_modulus_kpa: float) -> float:
    """Length of zona drawn into the holding pipette (µm)."""
    if suction_pa <= 0:
        return 0.0
    return 3.0 * suction_pa * inner_radius_um * PHI_WALL / (2.0 * math.pi * young_modulus_kpa * 1e3)


def hold_state(suction_pa: float, minimum_pa: float, aspirated_um: float, damage_um: float) -> HoldState:
    """Classify the grip."""
    if aspirated_um > damage_um:
        return HoldState.SUCKED_IN
    if suction_pa < minimum_pa:
        return HoldState.DRIFTING
    return HoldState.HELD

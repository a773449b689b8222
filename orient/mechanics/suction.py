"""Suction as the run's second input: less of it while the tip turns the oocyte, and a watch on the hold.

Eq. (5): the force the push must beat at the holding pipette is μH·Fh (plus the push's own
share), and Fh is the suction times the bore's area, so the least deformation wants the least
suction that still holds, Fh,min = (G − Fb)/μH, with a margin. The pump knows only volumes: the
line's suction when the run starts is not known to it (the model's `aspiration_pressure_pa`
stands for it, relaxing through the line's leak), only what it pumps since (its calibration,
`volume_for_suction_ul`). So the suction is lowered by what is known to be safe below the
start (`suction.drop_pa`), never under `floor_factor` times the literature minimum, before the
first push, and raised back when the tip has left at the run's end.

Too little suction lets the oocyte drift off the pipette: `HoldWatch` sees it as the zona's back
(its edge towards the holding pipette, at 9 o'clock) leaving where it sat at the first look, and
the run ends in a `lost hold` fault, never hidden.
"""

from __future__ import annotations

import math
from typing import Any

from orient.model.force import aspiration_force_un, net_weight_un
from orient.model.geometry import Ellipse
from orient.parameters import Parameters


def literature_minimum_pa(params: Parameters) -> float:
    """(G − Fb)/μH over the holding pipette's bore: the least suction that holds (literature values)."""
    o, p = params.oocyte, params.pipettes
    weight = net_weight_un(o.radius_um, o.cell_density_kg_m3, o.medium_density_kg_m3)
    return weight / params.friction.mu_holding / (math.pi * p.holding_inner_radius_um ** 2) * 1e6


class SuctionControl:
    """The holding suction through the pump: lowered for the pushes, raised when the tip has left."""

    def __init__(self, pump: Any, params: Parameters, settings: Any, start_s: float) -> None:
        self.pump, self.params, self.settings = pump, params, settings
        self.start_pa = params.pipettes.aspiration_pressure_pa   # the line as found (the model's value)
        self.start_s = start_s
        self.pump_base_pa = pump.suction_estimate_pa()           # what the pump has pumped before
        self.lowered_by_pa = 0.0        # infused now, to be withdrawn when the tip has left
        self.dropped_pa = 0.0           # the most the run lowered it by (for the summary)
        self.topped_up_pa = 0.0         # withdrawn against the line's leak (for the summary)

    def believed_pa(self) -> float:
        """The suction as the run believes it: the start's, relaxed through the leak, plus what was pumped since."""
        tau = self.pump.calibration.leak_tau_s
        decay = 1.0 if math.isinf(tau) else math.exp(-(self.pump.clock.now() - self.start_s) / tau)
        # what the pump had pumped before relaxes through the leak in its estimate too: only the rest is new
        return self.start_pa * decay + self.pump.suction_estimate_pa() - self.pump_base_pa * decay

    def aspiration_force_un(self) -> float:
        """Fh of eq. (5) at the believed suction (µN)."""
        return aspiration_force_un(max(self.believed_pa(), 1e-6), self.params.pipettes.holding_inner_radius_um)

    def lower(self) -> float:
        """Infuse down to the working suction (once); the drop in Pa (0 when disabled or already low)."""
        if not self.settings.enabled:
            return 0.0
        return self.ease(self.settings.drop_pa)

    def drop_for(self, drop_pa: float) -> float:
        """What `ease(drop_pa)` would infuse now (Pa): `drop_pa`, never under `floor_factor` times the literature
        minimum, 0 when already lowered (or nothing is asked or left)."""
        if self.lowered_by_pa > 0 or drop_pa <= 0:
            return 0.0
        floor = self.settings.floor_factor * literature_minimum_pa(self.params)
        drop = min(drop_pa, self.believed_pa() - floor)
        return drop if drop > 1e-6 else 0.0

    def ease(self, drop_pa: float) -> float:
        """Infuse `drop_for(drop_pa)` off the suction, once; the drop in Pa. The search's last resort on an oocyte it
        cannot turn (search.py)."""
        drop = self.drop_for(drop_pa)
        if drop <= 0:
            return 0.0
        self._pump("infuse", drop)
        self.lowered_by_pa = drop
        self.dropped_pa = max(self.dropped_pa, drop)
        return drop

    def top_up(self) -> float:
        """Withdraw what the line's leak took, once it is `top_up_fraction` of the start's suction (a run slowed to
        230 s by lost replies let the line leak from 33 to 6 Pa and the oocyte drift off: campaign 9 3); the Pa
        withdrawn (0: not needed, or off)."""
        fraction = self.settings.top_up_fraction
        if fraction is None:
            return 0.0
        missing = self.start_pa - self.lowered_by_pa - self.believed_pa()
        if missing < fraction * self.start_pa:
            return 0.0
        self._pump("withdraw", missing)
        self.topped_up_pa += missing
        return missing

    def restore(self) -> None:
        """Withdraw again what `lower` infused (the tip has left the oocyte)."""
        if self.lowered_by_pa > 0:
            self._pump("withdraw", self.lowered_by_pa)
            self.lowered_by_pa = 0.0

    def _pump(self, way: str, pa: float) -> None:
        volume = self.pump.calibration.volume_for_suction_ul(pa)
        getattr(self.pump, way)(volume, self.settings.rate_ul_min)
        self.pump.wait_idle()


def back_edge_x_um(ellipse: Ellipse) -> float:
    """The zona's edge towards the holding pipette (its least x, bench frame)."""
    a, b, th = ellipse.semi_major_um, ellipse.semi_minor_um, ellipse.theta_rad
    return ellipse.centre_x_um - math.sqrt((a * math.cos(th)) ** 2 + (b * math.sin(th)) ** 2)


class HoldWatch:
    """Whether the oocyte still sits on the holding pipette: its back edge within `lost_hold_um` of the first look's
    on `FRAMES` frames in a row (one zona fit alone can be off)."""

    FRAMES = 3

    def __init__(self, lost_hold_um: float) -> None:
        self.lost_hold_um = lost_hold_um
        self.reference_um: float | None = None
        self.off = 0

    def lost(self, ellipse: Ellipse | None) -> str | None:
        """None while held; the fault's reason once the zona has left the pipette."""
        if ellipse is None:
            return None
        x = back_edge_x_um(ellipse)
        if self.reference_um is None:
            self.reference_um = x
            return None
        gap = x - self.reference_um
        self.off = self.off + 1 if abs(gap) > self.lost_hold_um else 0
        if self.off >= self.FRAMES:
            return (f"lost hold: the zona's back moved {gap:+.1f} µm off the holding pipette "
                    f"(more than {self.lost_hold_um:g} µm on {self.FRAMES} frames)")
        return None

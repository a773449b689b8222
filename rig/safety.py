"""Safety limits, checked before every command leaves the rig.

A command that would break a limit is refused with `SafetyLimitError` (naming the
limit, the value and the device) and logged; the caller brings the run to a safe state.
On the injection manipulator the rig itself applies them to every command, whoever sends
it (rig/gate.py: the whole tip in the bench frame, approach axis included, and the speed
ceiling); a controller derives its own indentation clip from `indentation_ceiling_um`
(the lower of the two wins).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Sequence

from .config import ManipulatorConfig, Range, RigConfig
from .errors import SafetyLimitError

log = logging.getLogger(__name__)


@dataclass
class SafetyLimits:
    """Indentation ceiling, workspace boxes, speed ceiling and suction range of one rig."""

    indentation_ceiling_um: float
    speed_ceiling_um_s: float
    suction_pa: Range
    workspaces_um: dict[str, tuple[Range, Range, Range]] = field(default_factory=dict)
    focus_um: Range | None = None  # the focus drive's allowed range (objective clear of the dish)
    refusals: list[str] = field(default_factory=list)

    @classmethod
    def from_config(cls, config: RigConfig) -> "SafetyLimits":
        def box(m: ManipulatorConfig) -> tuple[Range, Range, Range]:
            return (m.workspace_x_um, m.workspace_y_um, m.workspace_z_um)

        s = config.safety
        return cls(
            indentation_ceiling_um=s.indentation_ceiling_um,
            speed_ceiling_um_s=s.speed_ceiling_um_s,
            suction_pa=s.suction_pa,
            workspaces_um={"holding": box(config.holding), "injection": box(config.injection)},
            focus_um=s.focus_range_um,
        )

    def _refuse(self, device: str, message: str) -> SafetyLimitError:
        self.refusals.append(f"{device}: {message}")
        log.warning("refused on %s: %s", device, message)
        return SafetyLimitError(f"refused: {message}", port=device)

    def check_indentation(self, indentation_um: float, device: str = "injection") -> None:
        if not math.isfinite(indentation_um) or indentation_um > self.indentation_ceiling_um:
            raise self._refuse(
                device,
                f"indentation {indentation_um:.3f} µm is above the ceiling {self.indentation_ceiling_um:.3f} µm",
            )

    def check_position(self, device: str, position_um: Sequence[float]) -> None:
        box = self.workspaces_um.get(device)
        if box is None:
            return
        for axis, value, bounds in zip("xyz", position_um, box):
            if not math.isfinite(value) or not bounds.contains(value):
                raise self._refuse(
                    device,
                    f"{axis} = {value:.2f} µm is outside the workspace [{bounds.min:g}, {bounds.max:g}] µm",
                )

    def check_focus(self, device: str, z_um: float) -> None:
        """A focus target outside the allowed range (or not finite) is refused."""
        bounds = self.focus_um
        if not math.isfinite(z_um) or (bounds is not None and not bounds.contains(z_um)):
            lo, hi = (bounds.min, bounds.max) if bounds is not None else (math.nan, math.nan)
            raise self._refuse(device, f"focus {z_um:.2f} µm is outside the focus range [{lo:g}, {hi:g}] µm")

    def check_speed(self, device: str, speed_um_s: float) -> None:
        if not math.isfinite(speed_um_s) or speed_um_s < 0 or speed_um_s > self.speed_ceiling_um_s:
            raise self._refuse(
                device, f"speed {speed_um_s:.1f} µm/s is above the ceiling {self.speed_ceiling_um_s:.1f} µm/s"
            )

    def check_suction(self, suction_pa: float, device: str = "pump") -> None:
        if not math.isfinite(suction_pa) or not self.suction_pa.contains(suction_pa):
            raise self._refuse(
                device,
                f"suction {suction_pa:.1f} Pa is outside [{self.suction_pa.min:g}, {self.suction_pa.max:g}] Pa",
            )

"""PID baseline (paper eq. 19): d' = d + kP e + kI ∫e dt + kD ė.

e is the accumulated lag θd − θ in rad (see orient/control/base.py), so the
paper's gains are read as kP = 0.40 µm/rad, kI = 0.05 µm/(rad·s), kD = 0.08
µm·s/rad (docs/control.md says why). The integral is held while the output is
saturated (anti-windup in the base class).
"""

from __future__ import annotations

from orient.control.base import IndentationController
from orient.parameters import IndentationLimits, PidGains


class PidController(IndentationController):
    """Eq. (19) with an indentation ceiling and no integrator wind-up."""

    name = "pid"

    def __init__(self, gains: PidGains | None = None, limits: IndentationLimits | None = None) -> None:
        self.gains = gains if gains is not None else PidGains()
        super().__init__(limits)

    @property
    def integral_rad_s(self) -> float:
        """∫e dt so far in this cycle."""
        return self._state[1]

    def _initial_state(self) -> tuple[float, ...]:
        return (0.0, 0.0)

    def _advance(self, state, increment_error_rad, dt_s):
        lag = state[0] + increment_error_rad
        return (lag, state[1] + lag * dt_s)

    def _law(self, state, lag_rate_rad_s, contact_indentation_um, torque_coefficient_un_per_um) -> float:
        g = self.gains
        return (contact_indentation_um + g.kp_um_per_rad * state[0] + g.ki_um_per_rad_s * state[1]
                + g.kd_um_s_per_rad * lag_rate_rad_s)

"""The one small interface every indentation controller offers the orchestrator.

Once per orientation step (Appendix B, line 7) the orchestrator calls

    d_prime_um = controller.update(expected_increment_rad, measured_increment_rad,
                                   dt_s, contact_indentation_um,
                                   torque_coefficient_un_per_um=None)

with the step's expected increment Δθd (the planned 1°, in rad, signed in the
cycle's direction of rotation), the increment Δθ measured by vision over the
same step, the step's duration, the contact-mechanics indentation d of eq. (6)
for this step and, optionally, S of eq. (8) for this contact point. It returns
the indentation d' (µm) to command, always inside the limits
[floor_um, ceiling_um]. `reset()` starts a new cycle (lag and integrators to 0).
After each update `controller.last` is a `ControlDecision` (for the recorder).

Reading of e (method.md, "Reading e"): every controller here acts on the
accumulated lag behind the desired curve, e = Σ (Δθd − Δθ) = θd − θ, and on its
rate ė = (Δθd − Δθ)/dt. The per-step increment error that Fig. 8(c) plots is the
step's change of this lag. While the pipette slips the lag grows and d' rises
until the oocyte turns; then the lag holds, the increment error is 0, and d'
stays raised (Fig. 8(b), (d)). With the per-step error alone d' would fall back
to d as soon as the oocyte moved, and the pipette would slip again.

Anti-windup: when the unclipped output lies beyond a limit and this step's
state update would push it further out, the output is the limit and the state
(lag, integral) is held, so d' leaves the limit as soon as the error turns.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from orient.parameters import IndentationLimits


@dataclass(frozen=True)
class ControlDecision:
    """What one `update` saw and decided, in the code's units."""

    controller: str
    expected_increment_rad: float
    measured_increment_rad: float
    dt_s: float
    lag_rad: float
    lag_rate_rad_s: float
    contact_indentation_um: float
    raw_indentation_um: float
    indentation_um: float
    saturated: bool
    held: bool


class IndentationController(ABC):
    """Maps the step's expected and measured increment to the indentation d' (µm)."""

    name: ClassVar[str] = "base"

    def __init__(self, limits: IndentationLimits | None = None) -> None:
        self.limits = limits if limits is not None else IndentationLimits()
        self.reset()

    def reset(self) -> None:
        """Start a new cycle: lag, integrators and the last decision cleared."""
        self._state: tuple[float, ...] = self._initial_state()
        self.last: ControlDecision | None = None

    @property
    def lag_rad(self) -> float:
        """The accumulated lag θd − θ the controller currently acts on."""
        return self._state[0]

    def update(self, expected_increment_rad: float, measured_increment_rad: float, dt_s: float,
               contact_indentation_um: float, torque_coefficient_un_per_um: float | None = None) -> float:
        """One orientation step: the indentation d' to command, inside the limits."""
        for name, value in (("expected_increment_rad", expected_increment_rad),
                            ("measured_increment_rad", measured_increment_rad)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        if not (math.isfinite(contact_indentation_um) and contact_indentation_um >= 0.0):
            raise ValueError(f"contact_indentation_um must be ≥ 0, got {contact_indentation_um!r}")
        if torque_coefficient_un_per_um is not None and not (
                math.isfinite(torque_coefficient_un_per_um) and torque_coefficient_un_per_um > 0.0):
            raise ValueError(f"torque_coefficient_un_per_um must be > 0, got {torque_coefficient_un_per_um!r}")

        increment_error_rad = expected_increment_rad - measured_increment_rad
        lag_rate_rad_s = increment_error_rad / dt_s
        old = self._state
        new = self._advance(old, increment_error_rad, dt_s)
        args = (lag_rate_rad_s, contact_indentation_um, torque_coefficient_un_per_um)
        raw = self._law(new, *args)
        held = False
        if raw > self.limits.ceiling_um or raw < self.limits.floor_um:
            # the output is saturated either way; hold the state if advancing it pushes further out
            raw_hold = self._law(old, *args)
            if (raw > self.limits.ceiling_um and raw > raw_hold) or (
                    raw < self.limits.floor_um and raw < raw_hold):
                new, held = old, True
        if not math.isfinite(raw):
            raise ValueError(f"{self.name} produced a non-finite indentation from {args!r}")
        self._state = new
        command = self.limits.clip(raw)
        self.last = ControlDecision(
            controller=self.name, expected_increment_rad=expected_increment_rad,
            measured_increment_rad=measured_increment_rad, dt_s=dt_s, lag_rad=new[0],
            lag_rate_rad_s=lag_rate_rad_s, contact_indentation_um=contact_indentation_um,
            raw_indentation_um=raw, indentation_um=command, saturated=command != raw, held=held)
        return command

    # --- what each controller defines -------------------------------------------------

    def _initial_state(self) -> tuple[float, ...]:
        """State at a cycle's start; element 0 is always the lag θd − θ."""
        return (0.0,)

    def _advance(self, state: tuple[float, ...], increment_error_rad: float, dt_s: float) -> tuple[float, ...]:
        """The state after this step's increment error."""
        return (state[0] + increment_error_rad,) + state[1:]

    @abstractmethod
    def _law(self, state: tuple[float, ...], lag_rate_rad_s: float, contact_indentation_um: float,
             torque_coefficient_un_per_um: float | None) -> float:
        """The unclipped indentation d' (µm) for a state; may lie outside the limits."""

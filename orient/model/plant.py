"""The rotation plant of eq. (7) in the state-space form of eq. (12).

    (7)  I θ̈ + D θ̇ = Ti − Th = S (d'² − d²) = S u'
    (12) Ẋ = A X + B u',  X = [θ, θ̇]ᵀ,  A = [[0, 1], [0, −D/I]],  B = [[0], [S/I]]

The paper gives neither I nor D, and at this scale inertia is negligible, so the
plant is lumped: τ = I/D (a lag, s) and g = S/D (rad/s of rotation per µm² of
extra d²). S is folded into the input: u' = u/S = d'² − d² is in µm², and the
gains K = (kp, kd) come out in µm²/rad and µm²·s/rad. X is read as the lag
behind the desired curve (see orient/control/lqr.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import TYPE_CHECKING

import numpy as np

from orient.parameters import PlantParameters

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class LumpedPlant:
    """First-order lag τ with rate gain g: eq. (12) with D/I = 1/τ and S/I = g/τ."""

    lag_time_constant_s: float
    rate_gain_rad_s_per_um2: float

    @classmethod
    def from_parameters(cls, params: PlantParameters) -> "LumpedPlant":
        return cls(params.lag_time_constant_s, params.rate_gain_rad_s_per_um2)

    def __post_init__(self) -> None:
        PlantParameters(self.lag_time_constant_s, self.rate_gain_rad_s_per_um2)  # validates ranges

    @property
    def A(self) -> np.ndarray:
        return np.array([[0.0, 1.0], [0.0, -1.0 / self.lag_time_constant_s]])

    @property
    def B(self) -> np.ndarray:
        return np.array([[0.0], [self.rate_gain_rad_s_per_um2 / self.lag_time_constant_s]])

    def state_space(self) -> "control.StateSpace":
        """The plant as a python-control system (outputs: both states); python-control is imported here only,
        as it takes seconds to import and a run never needs it."""
        import control

        return control.ss(self.A, self.B, np.eye(2), np.zeros((2, 1)))

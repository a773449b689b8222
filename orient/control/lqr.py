"""Optimal (LQR) indentation controller, paper eqs. (9)–(16).

Gains: K = (kp, kd) = control.lqr(A, B, Q = w1·I₂, R = w2) (computed as python-control does) on the lumped plant of
eq. (12) (orient/model/plant.py), i.e. K = w2⁻¹ Bᵀ P with P solving eq. (16)
P A + Aᵀ P − P B w2⁻¹ Bᵀ P + w1 I₂ = 0. S is folded into the input, so kp is in
µm²/rad and kd in µm²·s/rad.

Update, eq. (11): d' = √(d² + (kp e + kd ė)·S₀/S), with e the accumulated lag
θd − θ and ė its rate (orient/control/base.py). S₀ is the torque coefficient the
gains were designed for (eq. 8 at the nominal radius); when the caller passes
this contact's S, the extra d'² is scaled by S₀/S as eq. (11) divides by S.
Without S (or without S₀) the term is used as designed. Where the bracket is
negative (the oocyte runs ahead) the result is a signed root, clipped at the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orient.control.base import IndentationController
from orient.model.contact import torque_coefficient_un_per_um
from orient.model.plant import LumpedPlant
from orient.parameters import DEFAULT, IndentationLimits, LqrWeights, Parameters

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class LqrGains:
    """K = (kp, kd) for weights (w1, w2) on a plant, with the Riccati solution and closed-loop poles."""

    kp_um2_per_rad: float
    kd_um2_s_per_rad: float
    w1: float
    w2: float
    riccati: np.ndarray
    closed_loop_poles: tuple[complex, ...]

    @property
    def kp_um2_per_deg(self) -> float:
        """kp for e in degrees, the unit the paper's 0.077 is read in."""
        return self.kp_um2_per_rad * _DEG

    @property
    def kd_um2_s_per_deg(self) -> float:
        """kd for ė in degrees per second, the unit the paper's 0.0091 is read in."""
        return self.kd_um2_s_per_rad * _DEG

    @property
    def stable(self) -> bool:
        return all(p.real < 0.0 for p in self.closed_loop_poles)


def lqr_gains(plant: LumpedPlant, w1: float, w2: float) -> LqrGains:
    """Solve eq. (16) for K with Q = w1·I₂ and R = w2 (Appendix B, lines 1–2).

    `control.lqr(A, B, Q, R)` as python-control computes it with SciPy (its method without
    slycot): P from `scipy.linalg.solve_continuous_are`, K = R⁻¹ Bᵀ P, E = eig(A − B K), the
    same calls in the same order, so the same bits (tests/test_controllers.py pins it against
    `control.lqr`). Importing python-control cost 1.5–3 s in every run (it imports
    scipy.signal and matplotlib); SciPy's solver alone, ~0.3 s."""
    LqrWeights(w1, w2)  # validates
    K, P, E = _lqr(plant.A, plant.B, w1 * np.eye(2), np.array([[w2]]))
    K = np.asarray(K, dtype=float).ravel()
    return LqrGains(kp_um2_per_rad=float(K[0]), kd_um2_s_per_rad=float(K[1]), w1=w1, w2=w2,
                    riccati=np.asarray(P, dtype=float),
                    closed_loop_poles=tuple(complex(p) for p in np.asarray(E).ravel()))


def _lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, P, E) of `control.lqr(A, B, Q, R, method="scipy")`."""
    from scipy.linalg import solve_continuous_are

    A, B, Q, R = (np.array(M, ndmin=2, dtype=float) for M in (A, B, Q, R))
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    E, _ = np.linalg.eig(A - B @ K)
    return K, P, E


def default_gains(params: Parameters = DEFAULT) -> LqrGains:
    """K for the configured plant and weights."""
    return lqr_gains(LumpedPlant.from_parameters(params.plant), params.lqr.w1, params.lqr.w2)


def nominal_torque_coefficient_un_per_um(params: Parameters = DEFAULT) -> float:
    """S₀ of eq. (8) at li = the nominal oocyte radius, with the literature E, ν, μI, λ."""
    o = params.oocyte
    return torque_coefficient_un_per_um(o.radius_um, o.young_modulus_kpa, o.poisson_ratio,
                                        params.friction.mu_injection, params.pipettes.tip_half_apex_angle_rad)


class LqrController(IndentationController):
    """Eq. (11) with LQR gains, an indentation ceiling and no wind-up of the lag."""

    name = "lqr"

    def __init__(self, gains: LqrGains, limits: IndentationLimits | None = None,
                 nominal_torque_coefficient_un_per_um: float | None = None) -> None:
        self.gains = gains
        self.nominal_torque_coefficient_un_per_um = nominal_torque_coefficient_un_per_um
        super().__init__(limits)

    @classmethod
    def from_parameters(cls, params: Parameters = DEFAULT) -> "LqrController":
        return cls(default_gains(params), params.limits, nominal_torque_coefficient_un_per_um(params))

    def extra_square_um2(self, lag_rad: float, lag_rate_rad_s: float,
                         torque_coefficient_un_per_um: float | None = None) -> float:
        """(kp e + kd ė)/S of eq. (11), in µm²."""
        u = self.gains.kp_um2_per_rad * lag_rad + self.gains.kd_um2_s_per_rad * lag_rate_rad_s
        s0 = self.nominal_torque_coefficient_un_per_um
        if s0 is not None and torque_coefficient_un_per_um is not None:
            u *= s0 / torque_coefficient_un_per_um
        return u

    def _law(self, state, lag_rate_rad_s, contact_indentation_um, torque_coefficient_un_per_um) -> float:
        square = contact_indentation_um ** 2 + self.extra_square_um2(state[0], lag_rate_rad_s,
                                                                     torque_coefficient_un_per_um)
        return math.copysign(math.sqrt(abs(square)), square)

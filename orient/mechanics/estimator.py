"""The oocyte's mechanics learnt as the run goes: Young's modulus E, μI and μH with their uncertainty.

Nothing measures a force on this bench; what the run sees is where the oocyte starts to turn. At
a push of indentation d' at normal angle α, with aspiration force Fh at the holding pipette, the
oocyte turns once d' passes eq. (6)'s d for eq. (5)'s Fi:

    d*(α) = sqrt( π (1 − ν²) Fi(α; Fh, μI, μH) / (2 tan λ · E · sqrt(1 + μI²)) )

Each cycle's first step that keeps up gives one reading of d* at that step's α: the d' commanded
there (the oocyte turned at it) and, when the step before it did not turn, the d' of that step
(it did not); their geometric mean is the reading, ln d* its measurement. A cycle that never
turned says d* lies above the largest d' it commanded: a one-sided reading, used only while the
estimate says otherwise. The state x = [ln E, μI, μH] is static; an unscented Kalman filter
(filterpy) folds each reading in, from the literature values with the prior spreads of
`MechanicsSettings`. The readings fix mainly the combination of E, μI and μH that sets d*, so the
spreads of the parts shrink less than the spread of d* itself (the summary shows both), and E
absorbs what the model lacks (the true contact law's exponent and stiffening, the tip's λ).

`least_indentation_um(α, Fh)` is what the controller is given: the predicted d* plus
`margin_sd` of its own spread, the least indentation that should still turn this oocyte.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter, unscented_transform

from orient.model.contact import indentation_for_force_um
from orient.model.force import force_denominator
from orient.parameters import Parameters

MU_MIN = 0.01           # sigma points are kept at or above this friction coefficient
DENOMINATOR_MIN = 0.02  # ... and eq. (5)'s denominator at or above this (no finite force below it)


@dataclass(frozen=True)
class MechanicsEstimate:
    """The estimate now: each value with its standard deviation, and how many readings made it."""

    young_modulus_kpa: float
    young_modulus_kpa_sd: float
    mu_injection: float
    mu_injection_sd: float
    mu_holding: float
    mu_holding_sd: float
    readings: int

    def as_summary(self) -> dict[str, float | int]:
        """The summary's and recording's fields (`estimated_*`, each with `_sd`)."""
        return {"estimated_young_modulus_kpa": self.young_modulus_kpa,
                "estimated_young_modulus_kpa_sd": self.young_modulus_kpa_sd,
                "estimated_mu_injection": self.mu_injection, "estimated_mu_injection_sd": self.mu_injection_sd,
                "estimated_mu_holding": self.mu_holding, "estimated_mu_holding_sd": self.mu_holding_sd,
                "estimated_readings": self.readings}


def threshold_um(x: np.ndarray, alpha_rad: float, aspiration_force_un: float, params: Parameters,
                 net_weight_un: float = 0.0) -> float:
    """d*(α) of eqs. (5)-(6) for state x = [ln E, μI, μH] (µm)."""
    e_kpa = math.exp(float(x[0]))
    mu_i, mu_h = max(float(x[1]), MU_MIN), max(float(x[2]), MU_MIN)
    den = max(force_denominator(alpha_rad, mu_i, mu_h), DENOMINATOR_MIN)
    force = max(mu_h * aspiration_force_un - net_weight_un, 1e-9) / den
    return indentation_for_force_um(force, e_kpa, params.oocyte.poisson_ratio, mu_i,
                                    params.pipettes.tip_half_apex_angle_rad)


class MechanicsEstimator:
    """E, μI, μH from the run's turn thresholds (module doc); `least_indentation_um` for the next push."""

    def __init__(self, params: Parameters, settings, t_s: float | None = None) -> None:
        self.params, self.settings = params, settings
        self.points = MerweScaledSigmaPoints(3, alpha=0.5, beta=2.0, kappa=0.0)
        ukf = UnscentedKalmanFilter(dim_x=3, dim_z=1, dt=1.0, hx=None, fx=lambda x, dt: x, points=self.points)
        ukf.x = np.array([math.log(params.oocyte.young_modulus_kpa), params.friction.mu_injection,
                          params.friction.mu_holding])
        ukf.P = np.diag([settings.prior_young_modulus_log_sd ** 2, settings.prior_mu_injection_sd ** 2,
                         settings.prior_mu_holding_sd ** 2])
        ukf.Q = np.zeros((3, 3))
        ukf.R = np.array([[settings.threshold_log_sd ** 2]])
        self.ukf = ukf
        self.readings = 0
        self.history: list[dict[str, float | None]] = [{"t_s": t_s, "reading_um": None, "alpha_rad": None,
                                                         **self.estimate().as_summary()}]

    def predicted_log_threshold(self, alpha_rad: float, aspiration_force_un: float,
                                net_weight_un: float = 0.0) -> tuple[float, float]:
        """ln d*(α) predicted now, and its standard deviation (the state's spread through the model)."""
        sigmas = self.points.sigma_points(self.ukf.x, self.ukf.P)
        h = np.array([[math.log(threshold_um(s, alpha_rad, aspiration_force_un, self.params, net_weight_un))]
                      for s in sigmas])
        mean, cov = unscented_transform(h, self.points.Wm, self.points.Wc)
        return float(mean[0]), math.sqrt(max(float(cov[0, 0]), 0.0))

    def least_indentation_um(self, alpha_rad: float, aspiration_force_un: float, net_weight_un: float = 0.0) -> float:
        """The least d' that should still turn the oocyte here: d* plus `margin_sd` of its spread."""
        mean, sd = self.predicted_log_threshold(alpha_rad, aspiration_force_un, net_weight_un)
        return math.exp(mean + self.settings.margin_sd * sd)

    def observe_turn(self, alpha_rad: float, aspiration_force_un: float, turned_um: float,
                     not_turned_um: float | None = None, t_s: float | None = None) -> None:
        """A reading of d*: the oocyte turned at `turned_um`, and not at `not_turned_um` (the step before)."""
        if not turned_um > 0:
            return
        low = not_turned_um if not_turned_um is not None and 0 < not_turned_um < turned_um else None
        reading = math.sqrt(turned_um * low) if low is not None else turned_um
        if low is None:    # only an upper bound: used while the estimate lies above it
            mean, _ = self.predicted_log_threshold(alpha_rad, aspiration_force_un)
            if mean <= math.log(turned_um):
                return
        self._update(math.log(reading), alpha_rad, aspiration_force_un, t_s)

    def observe_no_turn(self, alpha_rad: float, aspiration_force_un: float, peak_um: float,
                        t_s: float | None = None) -> None:
        """A cycle that never turned at d' up to `peak_um`: d* is above it (used while the estimate is below)."""
        if not peak_um > 0:
            return
        mean, _ = self.predicted_log_threshold(alpha_rad, aspiration_force_un)
        if mean < math.log(peak_um):
            self._update(math.log(peak_um), alpha_rad, aspiration_force_un, t_s)

    def _update(self, z: float, alpha_rad: float, aspiration_force_un: float, t_s: float | None) -> None:
        def hx(x: np.ndarray) -> np.ndarray:
            return np.array([math.log(threshold_um(x, alpha_rad, aspiration_force_un, self.params))])

        self.ukf.predict()
        self.ukf.update(np.array([z]), hx=hx)
        self.ukf.x[1:] = np.maximum(self.ukf.x[1:], MU_MIN)
        self.readings += 1
        est = self.estimate()
        self.history.append({"t_s": t_s, "reading_um": math.exp(z), "alpha_rad": alpha_rad,
                             **est.as_summary()})

    def estimate(self) -> MechanicsEstimate:
        """E (from ln E: its sd by the delta method), μI, μH and their standard deviations."""
        x, p = self.ukf.x, self.ukf.P
        e = math.exp(float(x[0]))
        sd = [math.sqrt(max(float(p[i, i]), 0.0)) for i in range(3)]
        return MechanicsEstimate(e, e * sd[0], float(x[1]), sd[1], float(x[2]), sd[2], self.readings)

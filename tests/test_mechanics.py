"""The online mechanics estimate (orient/mechanics/estimator.py) and the hold watch (orient/mechanics/suction.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orient.mechanics.estimator import MechanicsEstimator, threshold_um
from orient.mechanics.suction import HoldWatch, back_edge_x_um, literature_minimum_pa
from orient.model.geometry import Ellipse
from orient.orchestrator.settings import MechanicsSettings, RunSettings, SettingsError
from orient.parameters import DEFAULT

FH = DEFAULT.pipettes.aspiration_force_un


def true_threshold(alpha: float, e_kpa: float, mu_i: float, mu_h: float) -> float:
    return threshold_um(np.array([math.log(e_kpa), mu_i, mu_h]), alpha, FH, DEFAULT)


def test_the_prior_predicts_the_literature_d_of_eqs_5_and_6() -> None:
    est = MechanicsEstimator(DEFAULT, MechanicsSettings())
    alpha = math.radians(45.0)
    mean, sd = est.predicted_log_threshold(alpha, FH)
    literature = true_threshold(alpha, DEFAULT.oocyte.young_modulus_kpa, DEFAULT.friction.mu_injection,
                                DEFAULT.friction.mu_holding)
    assert math.exp(mean) == pytest.approx(literature, rel=0.05)
    assert sd > 0.1   # the prior's spread, through the model
    assert est.least_indentation_um(alpha, FH) > literature


@pytest.mark.parametrize("truth", [(9.0, 0.3, 0.13), (17.0, 0.22, 0.19)])
def test_readings_of_a_stiffer_or_softer_oocyte_move_the_threshold_to_its_own(truth) -> None:
    """Bracketed readings at several α (as cycles give them) bring the predicted d* within 5 % of the truth's
    and shrink its spread; the estimate moves E the right way from the literature's 15 kPa."""
    e_kpa, mu_i, mu_h = truth
    est = MechanicsEstimator(DEFAULT, MechanicsSettings())
    rng = np.random.default_rng(3)
    for deg in (40, 55, 45, 60, 50, 42):
        a = math.radians(deg)
        d = true_threshold(a, e_kpa, mu_i, mu_h) * math.exp(rng.normal(0.0, 0.03))
        est.observe_turn(a, FH, d * 1.05, d * 0.95)
    for deg in (43, 58):
        a = math.radians(deg)
        mean, sd = est.predicted_log_threshold(a, FH)
        assert math.exp(mean) == pytest.approx(true_threshold(a, e_kpa, mu_i, mu_h), rel=0.05)
        assert sd < 0.08
    e = est.estimate()
    assert e.readings == 6 and len(est.history) == 7   # the prior, then one entry a reading
    assert (e.young_modulus_kpa < 15.0) == (true_threshold(0.8, e_kpa, mu_i, mu_h) > true_threshold(0.8, 15, .2, .15))
    assert e.young_modulus_kpa_sd < DEFAULT.oocyte.young_modulus_kpa * MechanicsSettings().prior_young_modulus_log_sd


def test_one_sided_readings_count_only_against_the_estimate() -> None:
    """A turn at the first push (no bracket) says only d* ≤ d'; a cycle that never turned says d* > its peak:
    each is used only where the estimate says otherwise."""
    est = MechanicsEstimator(DEFAULT, MechanicsSettings())
    a = math.radians(45.0)
    mean, _ = est.predicted_log_threshold(a, FH)
    est.observe_turn(a, FH, math.exp(mean) * 1.5)       # consistent: nothing learnt
    est.observe_no_turn(a, FH, math.exp(mean) * 0.5)    # consistent: nothing learnt
    assert est.readings == 0
    est.observe_no_turn(a, FH, math.exp(mean) * 1.6)    # it did not turn above the prediction: d* is higher
    assert est.readings == 1
    assert est.predicted_log_threshold(a, FH)[0] > mean + 0.1


def test_the_hold_watch_says_lost_hold_once_the_zona_leaves_the_pipette() -> None:
    watch = HoldWatch(6.0)
    held = Ellipse(62.0, 0.0, 62.0, 55.0, 0.3)
    assert back_edge_x_um(held) == pytest.approx(62.0 - math.hypot(62 * math.cos(0.3), 55 * math.sin(0.3)))
    assert watch.lost(held) is None
    # an eccentric oocyte turning on the pipette keeps its back there (its centre moves): still held
    turned = Ellipse(back_edge_x_um(held) - back_edge_x_um(Ellipse(0.0, 0.0, 62.0, 55.0, 1.2)), 0.0, 62.0, 55.0, 1.2)
    for _ in range(5):
        assert watch.lost(turned) is None
    drifted = Ellipse(held.centre_x_um + 8.0, 3.0, 62.0, 55.0, 0.3)
    assert watch.lost(drifted) is None and watch.lost(drifted) is None   # one or two fits can be off
    reason = watch.lost(drifted)
    assert reason is not None and reason.startswith("lost hold") and "+8.0 µm" in reason


def test_the_suction_floor_is_the_literature_minimum_of_eq_5() -> None:
    assert 5.0 < literature_minimum_pa(DEFAULT) < 12.0   # (G − Fb)/μH over a 10 µm bore: ~8 Pa


def test_the_new_settings_sections_are_validated() -> None:
    s = RunSettings().with_overrides(["mechanics.margin_sd=0.5", "suction.drop_pa=4"])
    assert s.mechanics.margin_sd == 0.5 and s.suction.drop_pa == 4.0
    with pytest.raises(SettingsError, match="suction.floor_factor"):
        RunSettings().with_overrides(["suction.floor_factor=0.5"])
    with pytest.raises(SettingsError, match="mechanics.threshold_log_sd"):
        RunSettings().with_overrides(["mechanics.threshold_log_sd=-1"])


def test_the_experiment_reports_the_estimates_error_against_the_bench_s_truth() -> None:
    from orient.experiment.stats import analyse
    from orient.experiment.table import format_table

    def record(trial: int, e_est: float | None) -> dict:
        return {"controller": "lqr", "oocyte": 0, "trial": trial, "reached": True, "fault": None,
                "estimated_young_modulus_kpa": e_est, "estimated_mu_injection": 0.25, "estimated_mu_holding": 0.15,
                "truth": {"young_modulus_kpa": 10.0, "mu_injection": 0.3, "mu_holding": 0.12, "max_deformation_um": 2.0,
                          "final_error_deg": 0.2}}

    result = analyse([record(0, 11.0), record(1, 13.0), record(2, None)], ["lqr"])
    lqr = result["controllers"]["lqr"]
    assert lqr["young_modulus_error_pct"]["mean"] == pytest.approx(20.0) and lqr["young_modulus_error_pct"]["n"] == 2
    assert lqr["mu_injection_error"]["mean"] == pytest.approx(-0.05)
    assert lqr["stiffness_within"] == {"pct": 15.0, "n": 2, "within": 1}
    table = format_table(result)
    assert "stiffness estimate within 15 %" in table and "1 of 2" in table

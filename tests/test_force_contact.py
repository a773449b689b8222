"""Eqs. (3)–(6), (8): the force model, minimum aspiration, start constraint, contact model, S."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orient.model.contact import (force_for_indentation_un, indentation_for_force_um, normal_force_un,
                                  torque_coefficient_un_per_um)
from orient.model.force import (aspiration_force_un, aspiration_pressure_pa, force_denominator,
                                in_plane_force_un, may_start, minimum_aspiration_force_un, net_weight_un,
                                out_of_plane_force_un, required_force_un, start_margin_rad)
from orient.parameters import (DEFAULT, FrictionParameters, IndentationLimits, OocyteParameters,
                               Parameters, PipetteParameters)

DEG = math.pi / 180.0


def test_in_plane_force_hand_worked() -> None:
    # α = 90°, μI = 0 (β = 0), μH = 0.5, Fh = 1 µN: Fi = 0.5 / (1 − 0.5·0) = 0.5 µN
    assert in_plane_force_un(90 * DEG, 1.0, 0.0, 0.5) == pytest.approx(0.5)
    # α = 75°, β = 15°: α − β = 60°, Fi = 0.5 / (sin 60° − 0.5 cos 60°)
    mu_i = math.tan(15 * DEG)
    assert in_plane_force_un(75 * DEG, 1.0, mu_i, 0.5) == pytest.approx(0.5 / (math.sin(60 * DEG) - 0.25))


def test_circle_force_at_theta_zero_and_at_cycle_limit() -> None:
    """A circle: α = γ + θ. At θ = 0, γ = 30° and at the cycle limit θ + γ = 90°."""
    mu_i, mu_h, fh = 0.2, 0.15, 0.05
    beta = math.atan(mu_i)
    at_start = in_plane_force_un(30 * DEG, fh, mu_i, mu_h)
    at_limit = in_plane_force_un(90 * DEG, fh, mu_i, mu_h)
    assert at_start == pytest.approx(mu_h * fh / (math.sin(30 * DEG - beta) - mu_h * math.cos(30 * DEG - beta)))
    assert at_limit == pytest.approx(mu_h * fh / (math.cos(beta) - mu_h * math.sin(beta)))
    assert at_limit < at_start     # Fig. 8(d): the force, hence the deformation, falls as θ grows


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.01, 1.0), st.floats(0.001, 1.0), st.floats(0.0, 1e-3),
       st.floats(1 * DEG, 90 * DEG))
def test_eq5_satisfies_the_force_balance(mu_i: float, mu_h: float, fh: float, weight: float,
                                         alpha: float) -> None:
    """Fi of eq. (5) put back into eqs. (3)–(4) with Fs = μH Fn balances both."""
    if not may_start(alpha, mu_i, mu_h) or mu_h * fh <= weight:
        with pytest.raises(ValueError):
            required_force_un(alpha, fh, mu_i, mu_h, weight)
        return
    fi = required_force_un(alpha, fh, mu_i, mu_h, weight)
    x = alpha - math.atan(mu_i)
    fn = fh + fi * math.cos(x)                       # (3)
    fs = mu_h * fn
    assert fs - weight - fi * math.sin(x) == pytest.approx(0.0, abs=1e-9 * max(1.0, fi))   # (4)


@given(st.floats(0.0, 2.0), st.floats(0.01, 2.0), st.floats(1e-3, 90 * DEG))
def test_start_constraint_is_the_positive_denominator(mu_i: float, mu_h: float, alpha: float) -> None:
    margin = start_margin_rad(alpha, mu_i, mu_h)
    if abs(margin) > 1e-9:
        assert may_start(alpha, mu_i, mu_h) == (margin > 0)
        assert (force_denominator(alpha, mu_i, mu_h) > 0) == (margin > 0)


def test_force_at_the_start_bound_is_refused_with_a_clear_message() -> None:
    bound = math.atan(0.2) + math.atan(0.15)
    with pytest.raises(ValueError, match="start constraint"):
        in_plane_force_un(bound - 1e-6, 0.05, 0.2, 0.15)
    assert in_plane_force_un(bound + 1e-3, 0.05, 0.2, 0.15) > 1.0     # huge just above it


def test_minimum_aspiration_and_out_of_plane() -> None:
    w = net_weight_un(60.0, 1050.0, 1007.0)
    # (ρc − ρm) · 4/3 π R³ · g, in µN: 43 kg/m³ · 9.05e-13 m³ · 9.81 m/s²
    assert w == pytest.approx(43 * 4 / 3 * math.pi * (60e-6) ** 3 * 9.80665 * 1e6)
    fh_min = minimum_aspiration_force_un(w, 0.15)
    assert fh_min == pytest.approx(w / 0.15)
    with pytest.raises(ValueError, match="minimum"):
        out_of_plane_force_un(60 * DEG, fh_min, 0.2, 0.15, w)
    just_above = out_of_plane_force_un(60 * DEG, 1.01 * fh_min, 0.2, 0.15, w)
    assert 0 < just_above < 0.02 * in_plane_force_un(60 * DEG, fh_min, 0.2, 0.15)
    # out-of-plane is in-plane less the weight over the same denominator
    fh = 0.05
    assert out_of_plane_force_un(60 * DEG, fh, 0.2, 0.15, w) == pytest.approx(
        in_plane_force_un(60 * DEG, fh, 0.2, 0.15) - w / force_denominator(60 * DEG, 0.2, 0.15))


def test_aspiration_pressure_round_trip() -> None:
    assert aspiration_force_un(100.0, 10.0) == pytest.approx(100 * math.pi * 100 * 1e-6)
    assert aspiration_pressure_pa(aspiration_force_un(237.0, 12.0), 12.0) == pytest.approx(237.0)


def test_contact_hand_worked() -> None:
    # Fi = 1 µN, E = 1 kPa = 1e-3 µN/µm², ν = 0, μI = 0, λ = 45°: d² = π/(2·1e-3)
    d = indentation_for_force_um(1.0, 1.0, 0.0, 0.0, 45 * DEG)
    assert d == pytest.approx(math.sqrt(math.pi / 2e-3))
    # ν = 0.5 scales d² by 1 − ν² = 0.75; μI = 0.75 divides Fi by √(1 + μI²) = 1.25
    assert indentation_for_force_um(1.0, 1.0, 0.5, 0.75, 45 * DEG) == pytest.approx(d * math.sqrt(0.75 / 1.25))
    assert normal_force_un(1.25, 0.75) == pytest.approx(1.0)
    # S = (2/π) tan λ μI E li/(1 − ν²): λ = 45°, μI = 0.5, E = 1 kPa, ν = 0, li = 60 µm
    assert torque_coefficient_un_per_um(60.0, 1.0, 0.0, 0.5, 45 * DEG) == pytest.approx(2 / math.pi * 0.5e-3 * 60)


def test_default_model_matches_the_papers_scale() -> None:
    """Fig. 8: an oocyte of ellipticity 0.16 starts at ~2–3 µm and falls with θ (defaults)."""
    from orient.model.geometry import Ellipse, normal_angle_rad
    p = DEFAULT
    e = Ellipse(0, 0, 62.0, 62.0 * 0.84, 0.0)

    def d_at(psi_deg: float) -> float:
        f = in_plane_force_un(normal_angle_rad(e, psi_deg * DEG), p.pipettes.aspiration_force_un,
                              p.friction.mu_injection, p.friction.mu_holding)
        return indentation_for_force_um(f, p.oocyte.young_modulus_kpa, p.oocyte.poisson_ratio,
                                        p.friction.mu_injection, p.pipettes.tip_half_apex_angle_rad)
    assert 2.0 < d_at(20.0) < 3.5
    assert d_at(20.0) > d_at(45.0) > d_at(89.0) > 0.5


@given(st.floats(1e-4, 10.0), st.floats(1e-4, 10.0), st.floats(1.0, 100.0), st.floats(0.0, 0.5),
       st.floats(0.0, 1.0), st.floats(5 * DEG, 80 * DEG))
def test_d_grows_with_force_and_falls_with_e(f1: float, f2: float, e_kpa: float, nu: float, mu_i: float,
                                             lam: float) -> None:
    lo, hi = sorted((f1, f2))
    d_lo = indentation_for_force_um(lo, e_kpa, nu, mu_i, lam)
    d_hi = indentation_for_force_um(hi, e_kpa, nu, mu_i, lam)
    assert d_lo <= d_hi
    assert indentation_for_force_um(hi, 2 * e_kpa, nu, mu_i, lam) < d_hi
    assert force_for_indentation_un(d_hi, e_kpa, nu, mu_i, lam) == pytest.approx(hi)


@pytest.mark.parametrize("make, name", [
    (lambda: OocyteParameters(young_modulus_kpa=-1.0), "young_modulus_kpa"),
    (lambda: OocyteParameters(poisson_ratio=0.7), "poisson_ratio"),
    (lambda: FrictionParameters(mu_holding=0.0), "mu_holding"),
    (lambda: PipetteParameters(tip_half_apex_angle_rad=2.0), "tip_half_apex_angle_rad"),
    (lambda: IndentationLimits(ceiling_um=9.0), "ceiling_um"),
    (lambda: Parameters(oocyte=OocyteParameters(zona_thickness_um=4.0)), "zona_thickness_um"),
])
def test_bad_parameters_name_themselves(make, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        make()


def test_contact_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="young_modulus_kpa"):
        indentation_for_force_um(1.0, 0.0, 0.5, 0.2, 0.5)
    with pytest.raises(ValueError, match="force_un"):
        indentation_for_force_um(-1.0, 10.0, 0.5, 0.2, 0.5)
    assert replace(DEFAULT.oocyte, radius_um=50.0).radius_um == 50.0


def test_parameters_from_mapping_round_trip_and_refuse_unknown_names() -> None:
    params = Parameters.from_mapping({"oocyte": {"young_modulus_kpa": 12}, "limits": {"ceiling_um": 4.0}})
    assert params.oocyte.young_modulus_kpa == 12.0 and params.limits.ceiling_um == 4.0
    assert params.friction == DEFAULT.friction
    assert Parameters.from_mapping(params.to_dict()) == params
    with pytest.raises(ValueError, match="young_modulus"):
        Parameters.from_mapping({"oocyte": {"young_modulus": 12}})
    with pytest.raises(ValueError, match="section 'cell'"):
        Parameters.from_mapping({"cell": {}})
    with pytest.raises(ValueError, match="ceiling_um"):
        Parameters.from_mapping({"limits": {"ceiling_um": 12}})

"""Eq. (17) and the cycles of §V-A: tip positions, usable range, start points, moves between cycles."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from orient.model.force import start_margin_rad
from orient.model.geometry import Ellipse, contact_point_um, outward_normal, wrap_angle_rad
from orient.parameters import DEFAULT, FrictionParameters
from orient.planning.path import (PlanningError, between_cycles_um, choose_start, next_cycle, setpoint,
                                  tip_position_um, usable_range_rad)

DEG = math.pi / 180.0


def test_tip_position_hand_worked() -> None:
    circle = Ellipse.circle(60.0, centre_x_um=60.0)
    assert tip_position_um(circle, 0.0, 2.0) == pytest.approx((118.0, 0.0))
    e = Ellipse(10.0, 5.0, 62.0, 52.0, 0.0)
    assert tip_position_um(e, math.pi / 2, 2.5) == pytest.approx((10.0, 5.0 + 52.0 - 2.5))
    # eq. (17) term by term at θ = 30°: R(θ)(a cos φ, b sin φ) − d'(cos α, sin α)
    e = Ellipse(0.0, 0.0, 2.0, 1.0, 30 * DEG)
    phi, alpha = math.atan(2.0), math.atan(4.0) + 30 * DEG
    x0, y0 = 2 * math.cos(phi), math.sin(phi)
    c, s = math.cos(30 * DEG), math.sin(30 * DEG)
    expected = (c * x0 - s * y0 - 0.1 * math.cos(alpha), s * x0 + c * y0 - 0.1 * math.sin(alpha))
    assert tip_position_um(e, 45 * DEG, 0.1) == pytest.approx(expected)


def test_usable_range() -> None:
    assert usable_range_rad(0.0, 20 * DEG) == pytest.approx(70 * DEG)
    assert usable_range_rad(30 * DEG, 60 * DEG) == pytest.approx(0.0, abs=1e-12)   # cycle limit


def test_tilted_ellipse_cycle_ends_where_the_normal_turns_vertical() -> None:
    """0 < γ < 90°: the normal leans past the radius (α > θ + γ), so α reaches 90° first and the
    cycle is shorter than the paper's 90° − (θ + γ); with γ < 0 the paper's bound is the tighter."""
    from orient.model.geometry import normal_angle_rad
    e = Ellipse(62.0, 0.0, 62.0, 50.0, 0.0)
    plan = choose_start(e)
    assert plan.gamma_rad > 0
    paper_steps = math.floor(plan.range_rad / plan.step_rad + 1e-9)
    assert 0 < plan.max_steps < paper_steps
    last = plan.desired_ellipse(plan.max_steps)
    after = plan.desired_ellipse(plan.max_steps + 1)
    assert normal_angle_rad(last, plan.gamma_rad) <= math.pi / 2 < normal_angle_rad(after, plan.gamma_rad)
    for other in (Ellipse.circle(60.0), Ellipse(62.0, 0.0, 62.0, 50.0, 60 * DEG)):
        p = choose_start(other)
        assert p.max_steps == math.floor(p.range_rad / p.step_rad + 1e-9)


def test_circle_start_is_the_first_admissible_polar_angle() -> None:
    """On a circle α = θ + γ, so the start is where d ≤ budget and α clears the eq. (5) bound."""
    circle = Ellipse.circle(60.0, centre_x_um=60.0)
    plan = choose_start(circle)
    f = DEFAULT.friction
    bound = math.atan(f.mu_injection) + math.atan(f.mu_holding)
    psi = plan.start_polar_angle_rad
    assert psi >= bound + DEFAULT.planning.start_margin_rad
    assert setpoint(circle, plan.gamma_rad).contact_indentation_um <= DEFAULT.planning.start_indentation_max_um
    earlier = psi - DEFAULT.planning.start_search_step_rad
    with pytest.raises(ValueError):
        assert setpoint(circle, earlier).contact_indentation_um > DEFAULT.planning.start_indentation_max_um
        raise ValueError
    assert plan.range_rad == pytest.approx(math.pi / 2 - psi)
    assert plan.max_steps == math.floor(plan.range_rad / DEG + 1e-9)


def test_fig8_like_ellipse_gets_a_seventy_degree_cycle() -> None:
    """Ellipticity 0.16 at θ = 0 (Fig. 8 turned it 70°): one cycle of 60–75°, starting at ~2–3 µm."""
    e = Ellipse(62.0, 0.0, 62.0, 62.0 * 0.84, 0.0)
    plan = choose_start(e)
    assert 60 <= plan.max_steps <= 75
    first, last = plan.setpoint(0), plan.setpoint(plan.max_steps)
    assert 2.0 < first.contact_indentation_um <= 3.0
    assert last.contact_indentation_um < first.contact_indentation_um
    assert last.polar_angle_rad <= math.pi / 2 + 1e-12
    assert start_margin_rad(first.alpha_rad, DEFAULT.friction.mu_injection, DEFAULT.friction.mu_holding) > 0


ellipses = st.builds(
    lambda cx, cy, a, ratio, th: Ellipse(cx, cy, a, a * ratio, th),
    st.floats(0, 100), st.floats(-20, 20), st.floats(40, 80), st.floats(0.75, 1.0),
    st.floats(-math.pi / 2, math.pi / 2))


@settings(max_examples=40, deadline=None)
@given(ellipses, st.sampled_from([+1, -1]), st.lists(st.floats(0.0, 5.0), min_size=1, max_size=40))
def test_every_planned_tip_lies_d_inside_the_contour_along_its_normal(e: Ellipse, direction: int,
                                                                     indentations: list[float]) -> None:
    plan = choose_start(e, direction=direction)
    for k, d in enumerate(indentations[: plan.max_steps + 1]):
        el = plan.desired_ellipse(k)
        bench = el if direction > 0 else el.mirrored_y()
        x, y = plan.tip_position_um(k, d)
        cx, cy = contact_point_um(el, plan.polar_angle_rad(k) - el.theta_rad)
        nx, ny = outward_normal(el, plan.polar_angle_rad(k) - el.theta_rad)
        if direction < 0:
            cy, ny = -cy, -ny
        assert (x + d * nx, y + d * ny) == pytest.approx((cx, cy), abs=1e-9)
        assert bench.implicit(cx, cy) == pytest.approx(1.0, abs=1e-9)
        if d > 1e-6:
            assert bench.implicit(x, y) < 1.0
        # the contact turns with the oocyte, toward 12 (or 6) o'clock, never past it
        psi = math.atan2(cy - bench.centre_y_um, cx - bench.centre_x_um)
        assert direction * psi <= math.pi / 2 + 1e-9


@settings(max_examples=30, deadline=None)
@given(ellipses, st.floats(0.0, 5.0))
def test_measured_ellipse_places_the_tip_at_the_same_polar_angle(e: Ellipse, d: float) -> None:
    plan = choose_start(e)
    lagging = e.rotated(0.1)          # the oocyte measured behind the desired curve
    x, y = plan.tip_position_um(10, d, ellipse=lagging)
    psi = plan.polar_angle_rad(10)
    nx, ny = outward_normal(lagging, psi - lagging.theta_rad)
    assert lagging.implicit(x + d * nx, y + d * ny) == pytest.approx(1.0, abs=1e-9)
    assert plan.setpoint(10, ellipse=lagging).polar_angle_rad == pytest.approx(psi)


def test_clockwise_plan_is_the_mirror_image() -> None:
    circle = Ellipse.circle(60.0, centre_x_um=60.0)
    ccw, cw = choose_start(circle, direction=+1), choose_start(circle, direction=-1)
    for k in (0, 10, ccw.max_steps):
        x1, y1 = ccw.tip_position_um(k, 2.0)
        x2, y2 = cw.tip_position_um(k, 2.0)
        assert (x2, y2) == pytest.approx((x1, -y1))


def test_next_cycle_never_reuses_the_start_point() -> None:
    e = Ellipse(62.0, 0.0, 62.0, 55.0, 0.2)
    plan = choose_start(e)
    again = next_cycle(e, plan)                 # the oocyte did not turn at all
    assert abs(wrap_angle_rad(again.gamma_rad - plan.gamma_rad)) >= DEFAULT.planning.start_separation_rad - 1e-9
    flipped = next_cycle(e.rotated(math.pi), plan)   # same oocyte, θ reported the other way round
    assert abs(math.remainder(flipped.gamma_rad - plan.gamma_rad, math.pi)) \
        >= DEFAULT.planning.start_separation_rad - 1e-9
    turned = next_cycle(e.rotated(plan.range_rad), plan)
    assert turned.range_rad > 0 and turned.start.theta_rad == pytest.approx(e.theta_rad + plan.range_rad)


def test_no_start_point_is_a_clear_error() -> None:
    params = replace(DEFAULT, friction=FrictionParameters(mu_injection=2.0, mu_holding=2.0))
    with pytest.raises(PlanningError, match="no admissible start"):
        choose_start(Ellipse.circle(60.0), params)
    with pytest.raises(ValueError, match="direction"):
        choose_start(Ellipse.circle(60.0), direction=0)


@settings(max_examples=40, deadline=None)
@given(ellipses, st.floats(40 * DEG, 90 * DEG), st.floats(0.0, 4.0), st.sampled_from([+1, -1]))
def test_moves_between_cycles_stay_outside_and_away_from_the_holding_pipette(
        e: Ellipse, end_psi: float, d: float, direction: int) -> None:
    end_psi *= direction
    gamma = end_psi - e.theta_rad
    tip = tip_position_um(e, gamma, d)
    nxt = choose_start(e, direction=direction, avoid_gamma_rad=direction * gamma)
    waypoints = between_cycles_um(e, tip, nxt)
    assert len(waypoints) >= 3
    for p in waypoints:
        assert e.implicit(*p) > 1.0
        assert math.cos(math.atan2(p[1] - e.centre_y_um, p[0] - e.centre_x_um)) > -0.5   # right of 8–10 o'clock
    for p, q in zip(waypoints, waypoints[1:]):
        for t in (0.25, 0.5, 0.75):
            assert e.implicit(p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])) > 1.0
    assert waypoints[-1] == pytest.approx(nxt.approach_point_um())
    # from the approach point the first command goes straight in along the normal
    x0, y0 = nxt.tip_position_um(0, 0.0)
    ax, ay = waypoints[-1]
    assert math.hypot(ax - x0, ay - y0) == pytest.approx(DEFAULT.planning.clearance_um)


def test_one_cycle_as_the_orchestrator_runs_it() -> None:
    """Appendix B on a toy oocyte whose true stiffness the model overestimates: the documented
    loop (setpoint → update → tip) turns it through the whole cycle, always inside the ceiling."""
    from orient.control import make_controller

    truth_factor = 1.25                                  # the oocyte needs 25 % more d² than modelled
    e = Ellipse(62.0, 0.0, 62.0, 62.0 * 0.84, 0.0)
    plan = choose_start(e)
    controller = make_controller("lqr")
    controller.reset()
    theta, measured, tips = e.theta_rad, 0.0, []
    dt = DEFAULT.step.dt_s
    for k in range(1, plan.max_steps + 1):
        sp = plan.setpoint(k)
        d_prime = controller.update(plan.step_rad, measured, dt, sp.contact_indentation_um,
                                    sp.torque_coefficient_un_per_um)
        tips.append(plan.tip_position_um(k, d_prime))
        measured = plan.step_rad if d_prime ** 2 >= truth_factor * sp.contact_indentation_um ** 2 else 0.0
        theta += measured
        assert 0.0 <= d_prime <= DEFAULT.limits.ceiling_um
    turned = theta - e.theta_rad
    assert 0.6 * plan.range_rad < turned <= plan.range_rad + 1e-9
    assert len(tips) == plan.max_steps

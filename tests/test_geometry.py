"""Appendix A: γ, φ, α, the normal and the contact point, on hand-worked values and properties."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orient.model.geometry import (Ellipse, body_point_um, centre_distance_um, contact_point_um,
                                   normal_angle_rad, outward_normal, parametric_angle_rad,
                                   polar_angle_from_parametric_rad, wrap_angle_rad)

DEG = math.pi / 180.0


@pytest.mark.parametrize("gamma_deg", [0.0, 20.0, 45.0, 89.0, 135.0, -60.0])
@pytest.mark.parametrize("theta_deg", [0.0, 30.0, -15.0])
def test_circle_normal_is_radial_alpha_equals_gamma_plus_theta(gamma_deg: float, theta_deg: float) -> None:
    circle = Ellipse(10.0, -5.0, 60.0, 60.0, theta_deg * DEG)
    gamma = gamma_deg * DEG
    assert parametric_angle_rad(60.0, 60.0, gamma) == pytest.approx(gamma)
    assert wrap_angle_rad(normal_angle_rad(circle, gamma)) == pytest.approx(wrap_angle_rad(gamma + theta_deg * DEG))
    x, y = contact_point_um(circle, gamma)
    psi = gamma + theta_deg * DEG
    assert (x, y) == pytest.approx((10.0 + 60.0 * math.cos(psi), -5.0 + 60.0 * math.sin(psi)))
    assert centre_distance_um(circle, gamma) == pytest.approx(60.0)


def test_ellipse_at_theta_zero_hand_worked() -> None:
    e = Ellipse(0.0, 0.0, 2.0, 1.0, 0.0)
    # γ = 0: the end of the major axis, normal along +X
    assert body_point_um(e, 0.0) == pytest.approx((2.0, 0.0))
    assert normal_angle_rad(e, 0.0) == pytest.approx(0.0)
    # γ = 90°: the end of the minor axis, normal along +Y
    assert body_point_um(e, math.pi / 2) == pytest.approx((0.0, 1.0), abs=1e-12)
    assert normal_angle_rad(e, math.pi / 2) == pytest.approx(math.pi / 2)
    # γ = 45°: tan φ = (a/b) tan γ = 2, P0 on the 45° ray at 2/√5, tan α = (a²/b²) tan γ = 4
    g = math.pi / 4
    assert parametric_angle_rad(2.0, 1.0, g) == pytest.approx(math.atan(2.0))
    assert body_point_um(e, g) == pytest.approx((2 / math.sqrt(5), 2 / math.sqrt(5)))
    assert normal_angle_rad(e, g) == pytest.approx(math.atan(4.0))
    assert centre_distance_um(e, g) == pytest.approx(math.sqrt(8 / 5))


def test_ellipse_at_the_cycle_limit_hand_worked() -> None:
    """θ + γ = 90° (contact at 12 o'clock): θ = 30°, γ = 60°, a = 2b: α = arctan(4 tan 60°) + 30°."""
    e = Ellipse(0.0, 0.0, 2.0, 1.0, 30 * DEG)
    alpha = normal_angle_rad(e, 60 * DEG)
    assert alpha == pytest.approx(math.atan(4 * math.tan(60 * DEG)) + 30 * DEG)
    assert math.degrees(alpha) == pytest.approx(111.787, abs=1e-3)
    x, y = contact_point_um(e, 60 * DEG)
    assert x == pytest.approx(0.0, abs=1e-12) and y > 0      # straight above the centre


ellipses = st.builds(
    lambda cx, cy, a, ratio, th: Ellipse(cx, cy, a, a * ratio, th),
    st.floats(-200, 200), st.floats(-200, 200), st.floats(20, 100), st.floats(0.6, 1.0),
    st.floats(-math.pi, math.pi))


@settings(max_examples=60, deadline=None)
@given(ellipses, st.floats(-math.pi, math.pi))
def test_contact_point_is_on_contour_and_normal_is_outward_and_perpendicular(e: Ellipse, gamma: float) -> None:
    x, y = contact_point_um(e, gamma)
    assert e.implicit(x, y) == pytest.approx(1.0, abs=1e-9)
    # seen from the centre the point sits at polar angle θ + γ
    assert wrap_angle_rad(math.atan2(y - e.centre_y_um, x - e.centre_x_um) - (e.theta_rad + gamma)) \
        == pytest.approx(0.0, abs=1e-9)
    nx, ny = outward_normal(e, gamma)
    # perpendicular to the tangent dP/dφ, rotated into the bench frame
    phi = parametric_angle_rad(e.semi_major_um, e.semi_minor_um, gamma)
    tx, ty = -e.semi_major_um * math.sin(phi), e.semi_minor_um * math.cos(phi)
    c, s = math.cos(e.theta_rad), math.sin(e.theta_rad)
    tx, ty = c * tx - s * ty, s * tx + c * ty
    assert nx * tx + ny * ty == pytest.approx(0.0, abs=1e-9 * math.hypot(tx, ty))
    assert e.implicit(x + 0.5 * nx, y + 0.5 * ny) > 1.0 > e.implicit(x - 0.5 * nx, y - 0.5 * ny)


@given(st.floats(20, 100), st.floats(0.5, 1.0), st.floats(-math.pi, math.pi))
def test_gamma_phi_round_trip(a: float, ratio: float, gamma: float) -> None:
    b = a * ratio
    phi = parametric_angle_rad(a, b, gamma)
    assert wrap_angle_rad(polar_angle_from_parametric_rad(a, b, phi) - gamma) == pytest.approx(0.0, abs=1e-9)


def test_rotation_and_mirror() -> None:
    e = Ellipse(1.0, 2.0, 60.0, 50.0, 0.3)
    assert e.rotated(0.2).theta_rad == pytest.approx(0.5)
    m = e.mirrored_y()
    x, y = contact_point_um(e, 0.7)
    assert m.implicit(x, -y) == pytest.approx(1.0)
    assert e.ellipticity == pytest.approx(1 / 6)


@pytest.mark.parametrize("a, b", [(50.0, 60.0), (0.0, 0.0), (60.0, -1.0), (math.nan, 1.0)])
def test_bad_axes_are_refused(a: float, b: float) -> None:
    with pytest.raises(ValueError, match="semi"):
        Ellipse(0.0, 0.0, a, b, 0.0)

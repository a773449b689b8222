"""Geometry of the ellipsoidal oocyte (paper Appendix A).

Ellipse with semi-axes a ≥ b, centre c and major axis at angle θ to the X axis of
the working plane (bench frame, µm; X–Y in-plane, X–Z out-of-plane). A contour
point is named by γ, its angle from the major axis seen from the centre; its
bench polar angle is θ + γ. Angles are radians; all formulas use atan2 so they
hold in every quadrant, not only where the paper's arctan branch does:

    tan φ = (a/b) tan γ      (eq. 20: φ is the angle of the parametric equation)
    α = arctan((a²/b²) tan γ) + θ   (eq. 21: the outward normal's angle to X)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Ellipse:
    """An oocyte contour in a working plane of the bench frame (µm, rad)."""

    centre_x_um: float
    centre_y_um: float
    semi_major_um: float
    semi_minor_um: float
    theta_rad: float

    def __post_init__(self) -> None:
        a, b = self.semi_major_um, self.semi_minor_um
        if not (math.isfinite(a) and math.isfinite(b) and 0.0 < b <= a):
            raise ValueError(f"semi-axes must satisfy 0 < semi_minor_um ≤ semi_major_um, got a={a!r}, b={b!r}")
        for name in ("centre_x_um", "centre_y_um", "theta_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")

    @classmethod
    def circle(cls, radius_um: float, centre_x_um: float = 0.0, centre_y_um: float = 0.0) -> "Ellipse":
        """A circular oocyte (a = b), where α = γ + θ."""
        return cls(centre_x_um, centre_y_um, radius_um, radius_um, 0.0)

    @property
    def centre_um(self) -> tuple[float, float]:
        return (self.centre_x_um, self.centre_y_um)

    @property
    def ellipticity(self) -> float:
        """(a − b)/a, paper eq. (18)."""
        return (self.semi_major_um - self.semi_minor_um) / self.semi_major_um

    def rotated(self, delta_theta_rad: float) -> "Ellipse":
        """The same oocyte turned about its centre by Δθ."""
        return replace(self, theta_rad=self.theta_rad + delta_theta_rad)

    def mirrored_y(self) -> "Ellipse":
        """Mirror image across the X axis (y → −y): turns a clockwise problem into a counter-clockwise one."""
        return Ellipse(self.centre_x_um, -self.centre_y_um, self.semi_major_um, self.semi_minor_um,
                       -self.theta_rad)

    def implicit(self, x_um: float, y_um: float) -> float:
        """(x'/a)² + (y'/b)² in the body frame: < 1 inside, 1 on the contour, > 1 outside."""
        dx, dy = x_um - self.centre_x_um, y_um - self.centre_y_um
        c, s = math.cos(self.theta_rad), math.sin(self.theta_rad)
        xb, yb = c * dx + s * dy, -s * dx + c * dy
        return (xb / self.semi_major_um) ** 2 + (yb / self.semi_minor_um) ** 2


def parametric_angle_rad(semi_major_um: float, semi_minor_um: float, gamma_rad: float) -> float:
    """φ with tan φ = (a/b) tan γ, in γ's quadrant (eq. 20)."""
    return math.atan2(semi_major_um * math.sin(gamma_rad), semi_minor_um * math.cos(gamma_rad))


def polar_angle_from_parametric_rad(semi_major_um: float, semi_minor_um: float, phi_rad: float) -> float:
    """γ with tan γ = (b/a) tan φ, the inverse of `parametric_angle_rad`."""
    return math.atan2(semi_minor_um * math.sin(phi_rad), semi_major_um * math.cos(phi_rad))


def normal_angle_rad(ellipse: Ellipse, gamma_rad: float) -> float:
    """α: the outward normal's angle to X at the contour point γ (eq. 21 plus θ)."""
    a, b = ellipse.semi_major_um, ellipse.semi_minor_um
    phi = parametric_angle_rad(a, b, gamma_rad)
    # gradient of (x/a)² + (y/b)² at (a cos φ, b sin φ) is ∝ (cos φ / a, sin φ / b)
    return math.atan2(a * math.sin(phi), b * math.cos(phi)) + ellipse.theta_rad


def body_point_um(ellipse: Ellipse, gamma_rad: float) -> tuple[float, float]:
    """P0 = (a cos φ, b sin φ): the contour point in the body frame (centre, major axis along x)."""
    a, b = ellipse.semi_major_um, ellipse.semi_minor_um
    phi = parametric_angle_rad(a, b, gamma_rad)
    return (a * math.cos(phi), b * math.sin(phi))


def centre_distance_um(ellipse: Ellipse, gamma_rad: float) -> float:
    """li: distance from the centre to the contour point γ (the lever arm of eq. 8)."""
    x, y = body_point_um(ellipse, gamma_rad)
    return math.hypot(x, y)


def rotate(x: float, y: float, angle_rad: float) -> tuple[float, float]:
    """R(angle) · (x, y)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * x - s * y, s * x + c * y)


def contact_point_um(ellipse: Ellipse, gamma_rad: float) -> tuple[float, float]:
    """The contour point γ in the bench frame: c + R(θ) (a cos φ, b sin φ)."""
    x, y = rotate(*body_point_um(ellipse, gamma_rad), ellipse.theta_rad)
    return (ellipse.centre_x_um + x, ellipse.centre_y_um + y)


def outward_normal(ellipse: Ellipse, gamma_rad: float) -> tuple[float, float]:
    """Unit outward normal (cos α, sin α) at the contour point γ."""
    alpha = normal_angle_rad(ellipse, gamma_rad)
    return (math.cos(alpha), math.sin(alpha))


def gamma_for_polar_angle_rad(ellipse: Ellipse, polar_angle_rad: float) -> float:
    """γ of the contour point seen from the centre at bench polar angle ψ (γ = ψ − θ)."""
    return polar_angle_rad - ellipse.theta_rad


def wrap_angle_rad(angle_rad: float) -> float:
    """The angle brought into (−π, π]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def depth_inside_um(ellipse: Ellipse, x_um: float, y_um: float) -> tuple[float, tuple[float, float]]:
    """How far a point lies inside the contour, and the outward normal there (bench frame).

    The point is projected radially (from the centre) onto the contour and its depth taken
    along the contour's outward normal at that projection: the indentation of a tip at the
    point into the undeformed zona (> 0 inside, < 0 outside)."""
    rho = math.sqrt(ellipse.implicit(x_um, y_um))
    dx, dy = x_um - ellipse.centre_x_um, y_um - ellipse.centre_y_um
    if rho < 1e-9:
        dx, dy, rho = ellipse.semi_major_um * 1e-3 * math.cos(ellipse.theta_rad), \
            ellipse.semi_major_um * 1e-3 * math.sin(ellipse.theta_rad), 1e-3
    px, py = dx / rho, dy / rho                      # the contour point, from the centre
    xb, yb = rotate(px, py, -ellipse.theta_rad)      # in the body frame
    nx, ny = rotate(xb / ellipse.semi_major_um ** 2, yb / ellipse.semi_minor_um ** 2, ellipse.theta_rad)
    norm = math.hypot(nx, ny)
    nx, ny = nx / norm, ny / norm
    return (px - dx) * nx + (py - dy) * ny, (nx, ny)

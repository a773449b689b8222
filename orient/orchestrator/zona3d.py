"""The zona's 3-D shape from its in-focus sections at the focus sweep's planes (focus_search.py).

Why: the out-of-plane search (search.py) sees one section of the zona, the working plane's.
From it the long axis's elevation is known but not the sign of its u_z, nor the long semi-axis a
exactly (only bounds), so the tip goes `search.ceiling_um` inside the LARGER possible radius
along its X–Z direction; where the truth is the smaller one, whole cycles go by without contact
(seed 1, trial 5 3: three cycles, ~13 s). The in-focus outline of a thick cell is its section at
the focal plane, and the sweep already detects the zona at each plane: for an ellipsoid
(X − C)ᵀ M (X − C) = 1 the sections are ellipses whose centres shift linearly with height
(along the long axis's in-plane direction, with the sign of u_x·u_z) and whose size shrinks
as √(1 − k (z − z_c)²). So the points of the section outlines, stacked at their planes' heights,
lie on the ellipsoid: a least-squares quadric through them gives M and C, hence the long axis u
and a, b (`fit_ellipsoid`). Planes whose section is small (near the top and bottom, where the
fit of a small, blurred outline is worst) are left out (`MIN_SECTION_FRACTION`).

The fit is a measurement through vision (the controller never reads the truth); `Zona3D.usable`
says whether it is consistent enough to narrow the search's unknowns (`search.py`, `ZonaShape`,
`TurnTracker`), which keep their margins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orient.model.geometry import Ellipse

MIN_SECTION_FRACTION = 0.6   # a plane's section is used when its semi-minor is this fraction of the largest seen
MIN_PLANES = 8               # at least this many planes' sections, spanning ...
MIN_SPAN_UM = 40.0           # ... at least this much height, else no fit
POINTS_PER_SECTION = 24      # outline points taken from each section ellipse


@dataclass(frozen=True)
class Zona3D:
    """A prolate spheroid fitted to the sections: long axis u (u_x ≥ 0), semi-axes a ≥ b, centre height,
    and the fit's rms residual (µm, radial) over the outline points."""

    u: tuple[float, float, float]
    a_um: float
    b_um: float
    centre_z_um: float          # above the working plane
    rms_um: float
    planes: int

    @property
    def psi_rad(self) -> float:
        """The long axis's angle in the X–Z plane, atan2(u_z, u_x) (u_x ≥ 0: in [−π/2, π/2])."""
        return math.atan2(self.u[2], self.u[0])

    def usable(self, max_rms_um: float) -> bool:
        """A fit to narrow the search with: small residual and a prolate shape (a ≥ b > 0)."""
        return self.rms_um <= max_rms_um and self.a_um >= self.b_um > 0.0


def section_points(el: Ellipse, z_um: float, n: int = POINTS_PER_SECTION) -> np.ndarray:
    """`n` points of a section's outline at height z (bench µm), as rows (x, y, z)."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = math.cos(el.theta_rad), math.sin(el.theta_rad)
    ex, ey = el.semi_major_um * np.cos(t), el.semi_minor_um * np.sin(t)
    x = el.centre_x_um + c * ex - s * ey
    y = el.centre_y_um + s * ex + c * ey
    return np.column_stack([x, y, np.full(n, z_um)])


def usable_sections(sections: list[tuple[float, Ellipse]]) -> list[tuple[float, Ellipse]]:
    """The sections large enough to fit well (`MIN_SECTION_FRACTION` of the largest semi-minor)."""
    if not sections:
        return []
    biggest = max(el.semi_minor_um for _, el in sections)
    return [(z, el) for z, el in sections if el.semi_minor_um >= MIN_SECTION_FRACTION * biggest]


def _quadric(points: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Least-squares (X − C)ᵀ M (X − C) = 1 through the points (algebraic fit, centred at `origin`);
    None if the quadric is not an ellipsoid."""
    p = points - origin
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    design = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    w, *_ = np.linalg.lstsq(design, np.ones(len(p)), rcond=None)
    m = np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])
    g = w[6:9]
    try:
        centre = -np.linalg.solve(m, g)
    except np.linalg.LinAlgError:
        return None
    scale = 1.0 + float(g @ np.linalg.solve(m, g))
    if scale <= 0:
        return None
    m = m / scale
    if np.any(np.linalg.eigvalsh(m) <= 0):
        return None
    return m, centre + origin


def fit_ellipsoid(sections: list[tuple[float, Ellipse]]) -> Zona3D | None:
    """The spheroid through the sections [(height above the working plane, bench ellipse)]; None when
    too few large sections span too little height, or the points do not make an ellipsoid."""
    used = usable_sections(sections)
    if len(used) < MIN_PLANES or max(z for z, _ in used) - min(z for z, _ in used) < MIN_SPAN_UM:
        return None
    points = np.vstack([section_points(el, z) for z, el in used])
    fit = _quadric(points, points.mean(axis=0))
    if fit is None:
        return None
    m, centre = fit
    evals, evecs = np.linalg.eigh(m)           # ascending: the smallest is the long axis
    u = evecs[:, 0]
    if u[0] < 0:
        u = -u
    a = 1.0 / math.sqrt(evals[0])
    b = 1.0 / math.sqrt(0.5 * (evals[1] + evals[2]))
    d = points - centre
    r_pts = np.linalg.norm(d, axis=1)
    r_model = r_pts / np.sqrt(np.einsum("ij,jk,ik->i", d, m, d))
    rms = float(np.sqrt(np.mean((r_pts - r_model) ** 2)))
    return Zona3D((float(u[0]), float(u[1]), float(u[2])), a, b, float(centre[2]), rms, len(used))

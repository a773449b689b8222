"""The oocyte's geometry and pose: an ellipsoid zona, the cytoplasm, the polar body.

Bench frame (µm): origin at the holding pipette tip, x towards 3 o'clock (the injection
side), y towards 12 o'clock, z up out of the dish (the focal plane is z = const).
The image is x right, y down, so image y = -bench y.

The pose is a rotation matrix `rot` (body → bench) and a centre, so in-plane rotations
(about z) and out-of-plane rotations (about an in-plane axis) compose exactly. The body
frame has the major axis on x; the zona is a prolate spheroid (a, b, b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_emulator.bench.scenario import Scenario


def rot_axis(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    n = float(np.linalg.norm(a))
    if n == 0.0 or angle_rad == 0.0:
        return np.eye(3)
    x, y, z = a / n
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def rot_vec(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (axis × angle in rad)."""
    w = np.asarray(w, dtype=float)
    ang = float(np.linalg.norm(w))
    return np.eye(3) if ang < 1e-15 else rot_axis(w / ang, ang)


def reorthonormalise(r: np.ndarray) -> np.ndarray:
    """One Newton step towards the nearest rotation, for a matrix already within rounding of SO(3)."""
    return r @ (1.5 * np.eye(3) - 0.5 * (r.T @ r))


def orthonormalise(r: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (keeps a long integration from drifting off SO(3))."""
    u, _, vt = np.linalg.svd(r)
    out = u @ vt
    if np.linalg.det(out) < 0:
        u[:, -1] *= -1
        out = u @ vt
    return out


@dataclass(frozen=True)
class Ellipse2D:
    """A plane ellipse in the bench (x, y) plane: centre, semi-axes a ≥ b, angle of a (rad, CCW)."""

    cx: float
    cy: float
    a: float
    b: float
    angle_rad: float


def section(shape: np.ndarray, centre: np.ndarray, z: float) -> Ellipse2D | None:
    """Ellipse cut by the plane z = const through the ellipsoid (x-c)ᵀ M (x-c) = 1, or None."""
    A = shape[:2, :2]
    bvec = shape[:2, 2]
    w = z - centre[2]
    Ainv = np.linalg.inv(A)
    shift = -Ainv @ bvec * w
    rhs = 1.0 - shape[2, 2] * w * w + w * w * float(bvec @ Ainv @ bvec)
    if rhs <= 1e-9:
        return None
    evals, evecs = np.linalg.eigh(A / rhs)  # ascending: smallest eigenvalue = major axis
    a = 1.0 / math.sqrt(evals[0])
    b = 1.0 / math.sqrt(evals[1])
    v = evecs[:, 0]
    ang = math.atan2(v[1], v[0]) % math.pi
    return Ellipse2D(float(centre[0] + shift[0]), float(centre[1] + shift[1]), a, b, ang)


@dataclass(frozen=True)
class SurfacePoint:
    """The undeformed zona point under a probe and the probe's penetration along its normal."""

    point_um: np.ndarray  # contour point (bench)
    normal: np.ndarray  # outward unit normal (bench)
    indentation_um: float  # > 0 when the probe is inside the undeformed contour


class Oocyte:
    """Geometry (hidden truth) and pose of one oocyte."""

    REORTHO_SVD_EVERY = 64

    def __init__(self, scenario: Scenario) -> None:
        o, pb = scenario.oocyte, scenario.polar_body
        # a b = radius² with (a-b)/a = e  ->  a = r / sqrt(1-e)
        self.a_um = o.radius_um / math.sqrt(1.0 - o.ellipticity)
        self.b_um = self.a_um * (1.0 - o.ellipticity)
        self.semi_axes_um = np.array([self.a_um, self.b_um, self.b_um])
        self._inv2 = 1.0 / self.semi_axes_um**2
        self.zona_thickness_um = o.zona_thickness_um
        inset = o.zona_thickness_um + o.perivitelline_um
        self.cyto_semi_axes_um = np.maximum(self.semi_axes_um - inset, 5.0)
        self.zona_inner_semi_axes_um = self.semi_axes_um - o.zona_thickness_um
        self.cyto_offset_body_um = np.array([o.cytoplasm_offset_um[0], o.cytoplasm_offset_um[1], 0.0])
        # initial pose: tilt about bench y, then in-plane angle about z
        rz = rot_axis(np.array([0.0, 0.0, 1.0]), math.radians(o.major_axis_deg))
        ry = rot_axis(np.array([0.0, 1.0, 0.0]), math.radians(o.tilt_deg))
        self.rot = rz @ ry
        self.centre_um = np.zeros(3)
        # polar body: direction given in the bench frame at the start -> fixed in the body
        az, el = math.radians(pb.azimuth_deg), math.radians(pb.elevation_deg)
        u_bench = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        u_body = self.rot.T @ u_bench
        self.pb_dir_body = u_body / np.linalg.norm(u_body)
        self.pb_radius_um = pb.radius_um
        # the polar body sits in the perivitelline space, partly pressed into the cytoplasm
        r_c = 1.0 / math.sqrt(float(self.pb_dir_body @ (self.pb_dir_body / self.cyto_semi_axes_um**2)))
        r_z = 1.0 / math.sqrt(float(self.pb_dir_body @ (self.pb_dir_body / self.zona_inner_semi_axes_um**2)))
        self.pb_orbit_um = min(r_c + 0.7 * pb.radius_um, r_z - 0.6 * pb.radius_um)

    # --- shapes in the bench frame -------------------------------------------------
    def shape_matrix(self, semi_axes_um: np.ndarray | None = None) -> np.ndarray:
        """M with (x - c)ᵀ M (x - c) = 1 on the surface, in the bench frame."""
        if semi_axes_um is None:
            cached = getattr(self, "_shape_cache", None)
            if cached is not None and cached[0] is self.rot:
                return cached[1]
            m = self.rot @ np.diag(1.0 / self.semi_axes_um**2) @ self.rot.T
            self._shape_cache = (self.rot, m)
            return m
        return self.rot @ np.diag(1.0 / np.asarray(semi_axes_um) ** 2) @ self.rot.T

    def cytoplasm_centre_um(self) -> np.ndarray:
        return self.centre_um + self.rot @ self.cyto_offset_body_um

    def polar_body_um(self) -> np.ndarray:
        """Centre of the polar body (bench)."""
        return self.centre_um + self.rot @ (self.pb_dir_body * self.pb_orbit_um)

    def polar_body_angles_rad(self) -> tuple[float, float]:
        """(in-plane azimuth, elevation) of the polar body about the centre; azimuth 0 = 3 o'clock."""
        u = self.rot @ self.pb_dir_body
        return math.atan2(u[1], u[0]), math.asin(max(-1.0, min(1.0, float(u[2]))))

    def major_axis_bench(self) -> np.ndarray:
        return self.rot[:, 0].copy()

    def extent_along_um(self, direction: np.ndarray) -> float:
        """Distance from the centre to the zona surface along a unit direction."""
        d = np.asarray(direction, dtype=float)
        return 1.0 / math.sqrt(float(d @ self.shape_matrix() @ d))

    def extent_back_um(self) -> float:
        """Distance from the centre to the zona surface along bench −x (towards the holder)."""
        m = self.shape_matrix()
        return 1.0 / math.sqrt(float(m[0, 0]))

    def surface_under(self, probe_um: np.ndarray) -> SurfacePoint:
        """Radial projection of a probe onto the undeformed zona; indentation along the normal."""
        q = self.rot.T @ (np.asarray(probe_um, dtype=float) - self.centre_um)
        inv2 = self._inv2
        rho = math.sqrt(float(q @ (q * inv2)))
        if rho < 1e-9:
            q = np.array([self.a_um * 1e-3, 0.0, 0.0])
            rho = math.sqrt(float(q @ (q * inv2)))
        p0 = q / rho
        n = p0 * inv2
        n /= math.sqrt(float(n @ n))
        d = float((p0 - q) @ n)
        return SurfacePoint(self.centre_um + self.rot @ p0, self.rot @ n, d)

    def rotate(self, rotvec_rad: np.ndarray) -> None:
        """Rotate the oocyte about its centre by a bench-frame rotation vector.

        Each product is pulled back onto SO(3) by a Newton step, and by an SVD every
        `REORTHO_SVD_EVERY` rotations, so a long integration does not drift."""
        self._rotations = getattr(self, "_rotations", 0) + 1
        r = rot_vec(rotvec_rad) @ self.rot
        self.rot = orthonormalise(r) if self._rotations % self.REORTHO_SVD_EVERY == 0 else reorthonormalise(r)

    def in_plane_angle_rad(self) -> float:
        """In-plane part (yaw) of the pose: the angle the texture is turned by on screen."""
        r = self.rot
        return math.atan2(r[1, 0] - r[0, 1], r[0, 0] + r[1, 1])

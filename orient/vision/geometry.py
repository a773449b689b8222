"""Shared geometry of the vision stage: the working resolution, ellipses and circles in pixels.

Why a working resolution: every stage runs on the frame resampled to WORK_UM_PER_PX
(0.72 um/px, half the rig's 0.36 um/px), so a 1296x966 frame becomes 648x483, the CNN
sees the paper's 50x50-pixel (18 um) field of view as 25x25 pixels, and any image with a
known calibration looks the same to the detector. Results are mapped back to the
caller's pixels; micrometres come from the calibration (um_per_px).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

WORK_UM_PER_PX = 0.72
RIG_UM_PER_PX = 0.36


def work_scale(um_per_px: float) -> float:
    """Factor from the caller's pixels to working pixels (never upsamples more than 2x)."""
    if not (um_per_px > 0 and math.isfinite(um_per_px)):
        raise ValueError(f"um_per_px must be a positive number, got {um_per_px!r}")
    return min(2.0, um_per_px / WORK_UM_PER_PX)


def to_work(image: np.ndarray, scale: float) -> np.ndarray:
    """Resample a uint8 image by `scale` (area averaging when shrinking)."""
    if abs(scale - 1.0) < 1e-6:
        return image
    h, w = image.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(image, size, interpolation=interp)


def work_to_px(x: float, scale: float) -> float:
    """A working-pixel coordinate (pixel centres at integers) back to the caller's pixels."""
    return (x + 0.5) / scale - 0.5


def px_to_work(x: float, scale: float) -> float:
    """A caller's pixel coordinate to working pixels."""
    return (x + 0.5) * scale - 0.5


@dataclass(frozen=True)
class Ellipse:
    """Ellipse in image pixels: centre, semi-axes a >= b, major-axis angle (deg, from +x towards +y, in [0, 180))."""

    cx_px: float
    cy_px: float
    a_px: float
    b_px: float
    angle_deg: float

    def scaled(self, s: float) -> "Ellipse":
        """The same ellipse in pixels scaled by s (pixel centres kept consistent)."""
        return Ellipse((self.cx_px + 0.5) * s - 0.5, (self.cy_px + 0.5) * s - 0.5, self.a_px * s, self.b_px * s,
                       self.angle_deg)

    @property
    def ellipticity(self) -> float:
        """(a - b) / a, as the paper reports it."""
        return (self.a_px - self.b_px) / self.a_px if self.a_px > 0 else 0.0

    def to_dict(self) -> dict:
        return {"cx_px": self.cx_px, "cy_px": self.cy_px, "a_px": self.a_px, "b_px": self.b_px,
                "angle_deg": self.angle_deg}

    def to_um_dict(self, um_per_px: float) -> dict:
        return {"cx_um": self.cx_px * um_per_px, "cy_um": self.cy_px * um_per_px, "a_um": self.a_px * um_per_px,
                "b_um": self.b_px * um_per_px, "angle_deg": self.angle_deg}

    def radial(self, pts: np.ndarray) -> np.ndarray:
        """Normalised radius of points (N,2): 1 on the ellipse, <1 inside."""
        t = math.radians(self.angle_deg)
        c, s = math.cos(t), math.sin(t)
        dx, dy = pts[:, 0] - self.cx_px, pts[:, 1] - self.cy_px
        u, v = c * dx + s * dy, -s * dx + c * dy
        return np.sqrt((u / self.a_px) ** 2 + (v / self.b_px) ** 2)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Approximate unsigned distance (px) of points (N,2) to the ellipse (radial approximation)."""
        r = self.radial(pts)
        rho = np.hypot(pts[:, 0] - self.cx_px, pts[:, 1] - self.cy_px)
        return np.abs(r - 1.0) * rho / np.maximum(r, 1e-9)

    def mask(self, shape: tuple[int, int], grow_px: float = 0.0) -> np.ndarray:
        """Boolean mask of the ellipse with semi-axes grown by grow_px (negative shrinks)."""
        m = np.zeros(shape, np.uint8)
        a, b = self.a_px + grow_px, self.b_px + grow_px
        if a > 0 and b > 0:
            cv2.ellipse(m, ((self.cx_px, self.cy_px), (2 * a, 2 * b), self.angle_deg), 1, -1)
        return m.astype(bool)

    def point_at(self, phi_rad: float) -> tuple[float, float]:
        """Contour point at body-frame parameter phi."""
        t = math.radians(self.angle_deg)
        u, v = self.a_px * math.cos(phi_rad), self.b_px * math.sin(phi_rad)
        return (self.cx_px + u * math.cos(t) - v * math.sin(t), self.cy_px + u * math.sin(t) + v * math.cos(t))


def ellipse_from_cv(box: tuple) -> Ellipse:
    """Convert cv2.fitEllipse's ((cx, cy), (w, h), angle) to an Ellipse with a >= b."""
    (cx, cy), (w, h), ang = box
    if w >= h:
        a, b, angle = w / 2, h / 2, ang
    else:
        a, b, angle = h / 2, w / 2, ang + 90.0
    return Ellipse(float(cx), float(cy), float(a), float(b), float(angle % 180.0))


@dataclass(frozen=True)
class Circle:
    """Circle in image pixels."""

    cx_px: float
    cy_px: float
    r_px: float

    def scaled(self, s: float) -> "Circle":
        return Circle((self.cx_px + 0.5) * s - 0.5, (self.cy_px + 0.5) * s - 0.5, self.r_px * s)

    def to_dict(self) -> dict:
        return {"cx_px": self.cx_px, "cy_px": self.cy_px, "r_px": self.r_px}


@dataclass(frozen=True)
class ZonaRays:
    """Rays from a zona's centre in a box cut around it: the box's corner, the centre in the box, each ray's
    unit vector and the zona's outer radius along it (working px); for profiles taken in the zona's polar frame."""

    x0: int
    y0: int
    x1: int
    y1: int
    cx: float
    cy: float
    cos: np.ndarray
    sin: np.ndarray
    r_zona: np.ndarray


def zona_rays(zona: Ellipse, shape: tuple[int, ...], rays: int, reach: float = 1.0) -> ZonaRays | None:
    """`rays` rays round `zona`, in the box out to `reach` × its semi-major axis (+4 px) clipped to an image of
    `shape`; None when that box is under 16 px a side (the zona mostly out of the frame)."""
    r_box = zona.a_px * reach + 4
    x0, y0 = max(0, int(zona.cx_px - r_box)), max(0, int(zona.cy_px - r_box))
    x1, y1 = min(shape[1], int(zona.cx_px + r_box) + 2), min(shape[0], int(zona.cy_px + r_box) + 2)
    if x1 - x0 < 16 or y1 - y0 < 16:
        return None
    th = np.linspace(0, 2 * math.pi, rays, endpoint=False)
    c, s = np.cos(th), np.sin(th)
    t = math.radians(zona.angle_deg)
    u, v = c * math.cos(t) + s * math.sin(t), -c * math.sin(t) + s * math.cos(t)
    r_zona = 1.0 / np.sqrt((u / zona.a_px) ** 2 + (v / zona.b_px) ** 2)
    return ZonaRays(x0, y0, x1, y1, zona.cx_px - x0, zona.cy_px - y0, c, s, r_zona)

"""Simple drawn oocyte scenes (not the camera emulator): known ellipses for unit tests of the fit.

A grey ring (the zona) of a given ellipse, a granular disc (the cytoplasm), an optional
small granular disc (a polar body), and optional disturbances: a holding pipette touching
the zona, a dent, debris, vignetting. Deterministic from the seed.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from orient.vision.geometry import Ellipse


def polar_body_centre(z: Ellipse, thickness_px: float, polar_body: tuple[float, float]) -> tuple[float, float]:
    """Where draw_oocyte puts a polar body (angle_deg ccw from 3 o'clock, radius): against the cytoplasm's rim."""
    ang, r_pb = math.radians(polar_body[0]), polar_body[1]
    gap = thickness_px + 5.0
    cyto = Ellipse(z.cx_px, z.cy_px, z.a_px - gap, z.b_px - gap, z.angle_deg)
    # the rim point of the cytoplasm in that direction, then out by 0.9 of the body's radius
    t = math.radians(z.angle_deg)
    dx, dy = math.cos(ang), -math.sin(ang)
    u, v = math.cos(t) * dx + math.sin(t) * dy, -math.sin(t) * dx + math.cos(t) * dy
    rho = 1.0 / math.sqrt((u / cyto.a_px) ** 2 + (v / cyto.b_px) ** 2) + 0.9 * r_pb
    return z.cx_px + rho * dx, z.cy_px + rho * dy


def draw_oocyte(seed: int = 0, shape: tuple[int, int] = (483, 648), zona: Ellipse | None = None,
                thickness_px: float = 11.0, polar_body: tuple[float, float, float] | None = None,
                pipette: bool = False, dent: bool = False, debris: int = 0, vignetting: float = 0.0,
                noise: float = 3.0) -> tuple[np.ndarray, Ellipse]:
    """A uint8 scene and the zona's outer ellipse; polar_body = (angle_deg ccw from 3 o'clock, r_px, or None)."""
    rng = np.random.default_rng(seed)
    h, w = shape
    z = zona or Ellipse(w / 2 + 7.3, h / 2 - 4.1, 100.0, 88.0, 23.0)
    img = np.full(shape, 140.0, np.float32)
    outer = np.zeros(shape, np.uint8)
    cv2.ellipse(outer, ((z.cx_px, z.cy_px), (2 * z.a_px, 2 * z.b_px), z.angle_deg), 1, -1)
    inner = np.zeros(shape, np.uint8)
    cv2.ellipse(inner, ((z.cx_px, z.cy_px), (2 * (z.a_px - thickness_px), 2 * (z.b_px - thickness_px)), z.angle_deg), 1, -1)
    ring = (outer > 0) & (inner == 0)
    img[ring] = 118.0
    edge = cv2.morphologyEx(outer, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    img[edge] = 80.0
    edge_in = cv2.morphologyEx(inner, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    img[edge_in] = 175.0
    gap = thickness_px + 5.0
    rc = z.b_px - gap
    gran = cv2.GaussianBlur(rng.normal(0, 70, shape).astype(np.float32), (0, 0), 1.0)
    cyt = np.zeros(shape, np.uint8)
    cv2.ellipse(cyt, ((z.cx_px, z.cy_px), (2 * (z.a_px - gap), 2 * (z.b_px - gap)), z.angle_deg), 1, -1)
    img[cyt > 0] = 105.0 + gran[cyt > 0]
    if polar_body is not None:
        px, py = polar_body_centre(z, thickness_px, polar_body)
        r_pb = polar_body[1]
        pbm = np.zeros(shape, np.uint8)
        cv2.circle(pbm, (round(px), round(py)), round(r_pb), 1, -1)
        img[pbm > 0] = 120.0 + 0.8 * gran[pbm > 0]
        cv2.circle(img, (round(px), round(py)), round(r_pb), 70.0, 1)
    if pipette:  # holding pipette from the left edge, touching the zona at 9 o'clock
        y0 = int(z.cy_px)
        x_tip = int(z.cx_px - z.a_px * 0.98)
        cv2.rectangle(img, (0, y0 - 40), (x_tip, y0 + 40), 95.0, -1)
        cv2.rectangle(img, (0, y0 - 30), (x_tip, y0 + 30), 150.0, -1)
        cv2.rectangle(img, (0, y0 - 8), (x_tip, y0 + 8), 140.0, -1)
    if dent:  # an injection pipette pressing into the zona at 3 o'clock
        x0 = int(z.cx_px + z.a_px * 0.93)
        pts = np.array([[w, int(z.cy_px) - 12], [x0, int(z.cy_px) - 3], [x0, int(z.cy_px) + 3], [w, int(z.cy_px) + 12]])
        cv2.fillPoly(img, [pts], 90.0)
    for _ in range(debris):
        a = rng.uniform(0, 2 * math.pi)
        rr = rng.uniform(1.0, 1.15)
        x, y = z.point_at(a)
        x, y = z.cx_px + (x - z.cx_px) * rr, z.cy_px + (y - z.cy_px) * rr
        cv2.circle(img, (round(x), round(y)), int(rng.integers(3, 8)), float(rng.uniform(60, 100)), -1)
    if vignetting:
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
        img *= (1 - vignetting * r2).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, noise, shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), z

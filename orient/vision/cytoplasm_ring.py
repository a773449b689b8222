"""The cytoplasm's edge as the dark ring around it, traced all round by dynamic programming.

In transmitted light the oolemma (against the perivitelline space and the zona's inner face)
is a dark line all round the cytoplasm: in bright field and in processed crops alike (both
reference images), where the texture inside the cytoplasm is patchy (a nucleus, clear
patches, a bright granule cluster) and the zona itself can be as textured as the cytoplasm,
so neither a texture threshold nor a texture step finds the edge there. The ring is traced in
the zona's polar frame: along RAYS rays from the zona's centre, each pixel scores its
darkness against its DARK_WINDOW_UM neighbourhood (in units of the zona box's contrast), and
the closed path of greatest darkness that moves at most one pixel in radius from ray to ray
(dynamic programming, the ray sequence unrolled three times so the path closes) is the
ring. It is searched between RING_FROM of the zona's radius and just inside the zona's
outer contour. A robust ellipse through the path's points (zona.robust_ellipse) ignores the
stretch where the path detours round a polar body or along a granule cluster.

The ring is accepted only if it is a ring: dark on average (MIN_DARKNESS), supported by
MIN_INLIERS of the rays, centred in the zona and inside it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from orient.vision.geometry import WORK_UM_PER_PX, Ellipse, zona_rays
from orient.vision.zona import MAX_AXIS_RATIO, robust_ellipse

RAYS = 128
DARK_WINDOW_UM = 15.0       # the local mean the darkness is taken against
LINE_UM = 2.2               # the dark line's width: darkness averaged over it, along the ray
RING_FROM = 0.3             # of the zona's radius: the ring is searched beyond this ...
RING_TO = 1.02              # ... and inside this
MIN_DARKNESS = 0.35         # mean darkness along the ring (zona box std units)
MIN_INLIERS = 0.55          # fraction of rays on the fitted ellipse
FIT_TOL_UM = 2.2
MIN_SIZE = 0.4              # the ring's geometric-mean radius, of the zona's
ZONA_MIN_THICKNESS_UM = 5.0  # a zona is >= 6.5 um thick (emulator; real 7-15 um): see ring_ellipse's inside_um


def closed_path(score: np.ndarray) -> np.ndarray:
    """Column per row (rays x radii) of the closed path of greatest total score, moving <= 1 column a row
    (dynamic programming over the rows unrolled three times; the middle copy's path closes on itself)."""
    n, m = score.shape
    s = np.vstack([score, score, score]).astype(np.float64)
    back = np.zeros((3 * n, m), np.int8)
    acc = s[0].copy()
    cand = np.full((3, m), -np.inf)
    for i in range(1, 3 * n):
        cand[0, 1:] = acc[:-1]          # from column j - 1
        cand[1] = acc                   # from column j
        cand[2, :-1] = acc[1:]          # from column j + 1
        k = np.argmax(cand, axis=0)
        acc = cand[k, np.arange(m)] + s[i]
        back[i] = k
    j = int(np.argmax(acc))
    path = np.zeros(3 * n, np.int64)
    path[-1] = j
    for i in range(3 * n - 1, 0, -1):
        j += int(back[i, j]) - 1
        path[i - 1] = j
    return path[n:2 * n]


def ring_ellipse(work: np.ndarray, zona: Ellipse, inside_um: float = 0.0,
                 within_um: float | None = None) -> Ellipse | None:
    """The cytoplasm's dark ring (working px) inside `zona`, or None where no ring is seen (module docstring);
    `inside_um`: searched at least that far inside the zona's fit (a zona known to be its outer contour);
    `within_um`: and at most that far inside it (deeper lies a nucleus's ring, not the oolemma)."""
    um = 1.0 / WORK_UM_PER_PX
    frame = zona_rays(zona, work.shape, RAYS, RING_TO)
    if frame is None:
        return None
    x0, y0, x1, y1 = frame.x0, frame.y0, frame.x1, frame.y1
    w = work[y0:y1, x0:x1].astype(np.float32)
    k = max(3, round(DARK_WINDOW_UM * um)) | 1
    spread = float(w.std()) or 1.0
    dark = (cv2.blur(w, (k, k), borderType=cv2.BORDER_REFLECT) - w) / spread
    cx, cy, c, s, r_zona = frame.cx, frame.cy, frame.cos, frame.sin, frame.r_zona
    rr = np.arange(0.0, float(r_zona.max()) * RING_TO + 1, 1.0)
    xs = (cx + c[:, None] * rr[None, :]).astype(np.float32)
    ys = (cy + s[:, None] * rr[None, :]).astype(np.float32)
    prof = cv2.remap(dark, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    prof = np.nan_to_num(prof, nan=-1.0)
    lw = max(1, round(LINE_UM * um))
    line = cv2.blur(prof, (lw, 1), borderType=cv2.BORDER_REPLICATE)   # along the ray only
    r_to = RING_TO * r_zona if inside_um <= 0 else r_zona - inside_um * um
    r_from = RING_FROM * r_zona if within_um is None else np.maximum(RING_FROM * r_zona, r_zona - within_um * um)
    searched = (rr[None, :] >= r_from[:, None]) & (rr[None, :] <= r_to[:, None])
    score = np.where(searched, line, -10.0)
    path = closed_path(score)
    if float(line[np.arange(RAYS), path].mean()) < MIN_DARKNESS:
        return None
    re = rr[path]
    pts = np.stack([zona.cx_px + c * re, zona.cy_px + s * re], 1)
    res = robust_ellipse(pts, FIT_TOL_UM * um, chunks=16, lengths=(6, 8, 10))
    if res is None:
        return None
    e, inl = res
    if inl.sum() < MIN_INLIERS * RAYS or e.a_px > MAX_AXIS_RATIO * e.b_px \
            or zona.radial(np.array([[e.cx_px, e.cy_px]]))[0] > 0.3 \
            or math.sqrt(e.a_px * e.b_px) < MIN_SIZE * math.sqrt(zona.a_px * zona.b_px):
        return None
    return e

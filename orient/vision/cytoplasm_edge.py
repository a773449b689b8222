"""The cytoplasm's edge found along rays, for real oocytes whose texture is patchy.

On real frames the granular texture inside the cytoplasm is uneven (a nucleus, clear
patches, a granule cluster), so a thresholded texture map breaks into pieces and the
segmentation in cytoplasm.py keeps a fraction of the cytoplasm. The edge, though, is
clear: going out from the oocyte's middle, the texture (local std, lightly smoothed) stops
at the cytoplasm's membrane and the perivitelline space is smooth. Along RAYS rays from the
zona's centre, starting RAY_START of the way to the zona's inner contour, the edge is the last place before the zona's inner contour where the
smoothed std falls from above EDGE_LEVEL of the interior's median to below it and stays there
for QUIET_UM (a smooth nucleus, deeper in, is passed over); rays that run into the zona without such a stretch give
nothing. A robust least-squares ellipse through those points (zona.robust_ellipse) ignores
the rays a polar body or a clear patch spoils.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from orient.vision.geometry import WORK_UM_PER_PX, Ellipse, zona_rays
from orient.vision.zona import MAX_AXIS_RATIO, robust_ellipse

RAYS = 96
RAY_START = 0.45           # fraction of the way from the centre to the zona's inner contour
SMOOTH_UM = 2.9            # box blur of the std map (4 working px)
EDGE_LEVEL = 0.45          # of the interior's median smoothed std
QUIET_UM = 2.2             # the smooth stretch that marks the perivitelline space (3 working px)
EDGE_BIAS_UM = 3.1         # the std map's half window + blur (1.4 um) + the 1.7 um median overshoot on
                           # 27 emulator frames (seeds 500-539: edge fit vs the truth's cytoplasm)
MIN_RAYS = 0.35            # fraction of rays that must find an edge
MIN_INLIERS = 0.25         # fraction of rays on the fitted edge
FIT_TOL_UM = 2.2


def edge_ellipse(std: np.ndarray, zona: Ellipse, zona_thickness_um: float) -> Ellipse | None:
    """The cytoplasm's edge (working px) inside `zona`, or None where no clear edge is seen on enough rays."""
    um = 1.0 / WORK_UM_PER_PX
    k = max(3, round(SMOOTH_UM * um)) | 1
    frame = zona_rays(zona, std.shape, RAYS)
    if frame is None:
        return None
    x0, y0 = frame.x0, frame.y0
    sm = cv2.blur(std[y0:frame.y1, x0:frame.x1], (k, k))
    cx, cy, c, s, r_zona = frame.cx, frame.cy, frame.cos, frame.sin, frame.r_zona
    # the zona's inner contour along each ray (the zona's radius there, less its thickness)
    r_inner = r_zona - zona_thickness_um * um
    rr = np.arange(0.0, float(r_zona.max()), 1.0)
    xs = (cx + c[:, None] * rr[None, :]).astype(np.float32)
    ys = (cy + s[:, None] * rr[None, :]).astype(np.float32)
    prof = cv2.remap(sm, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    start = RAY_START * r_inner
    interior = np.where(rr[None, :] < start[:, None], prof, np.nan)
    p_in = float(np.nanmedian(interior))
    if not (p_in > 0):
        return None
    low = prof < EDGE_LEVEL * p_in
    q = max(1, round(QUIET_UM * um))
    # quiet[i, j]: low over j .. j+q-1
    quiet = np.ones_like(low)
    for d in range(q):
        quiet[:, : low.shape[1] - d] &= low[:, d:]
        quiet[:, low.shape[1] - d:] = False
    # the edge: the last step from texture into a quiet stretch before the zona (a smooth nucleus, deeper, is passed)
    textured_before = np.zeros_like(low)
    textured_before[:, 1:] = ~low[:, :-1]
    ok_pos = quiet & textured_before & (rr[None, :] >= start[:, None]) & (rr[None, :] < r_inner[:, None])
    has = ok_pos.any(axis=1)
    if has.sum() < MIN_RAYS * RAYS:
        return None
    j = (ok_pos.shape[1] - 1 - np.argmax(ok_pos[:, ::-1], axis=1)).astype(float)
    re = j - EDGE_BIAS_UM * um
    pts = np.stack([zona.cx_px + c * re, zona.cy_px + s * re], 1)[has]
    res = robust_ellipse(pts, FIT_TOL_UM * um, chunks=12, lengths=(4, 6, 8))
    if res is None:
        return None
    e, inl = res
    if inl.sum() < MIN_INLIERS * RAYS or e.a_px > MAX_AXIS_RATIO * e.b_px or zona.radial(np.array([[e.cx_px, e.cy_px]]))[0] > 0.3:
        return None
    inner = Ellipse(zona.cx_px, zona.cy_px, zona.a_px - zona_thickness_um * um, zona.b_px - zona_thickness_um * um,
                    zona.angle_deg)
    rim = np.array([e.point_at(phi) for phi in np.linspace(0, 2 * math.pi, 16, endpoint=False)])
    if (inner.radial(rim) > 1.0).any():
        return None   # reaches into the zona: not the cytoplasm's edge
    return e

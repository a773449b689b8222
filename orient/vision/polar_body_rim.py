"""Polar body centre from its outline: the dark rim traced around the CNN's centre, and an ellipse fitted to it.

Why: a large, elongated polar body (the emulator draws 5-7.5 um bodies with aspect up to 1.35,
i.e. semi-axes up to ~10 um = 14 working px) does not fit the CNN's 25-px (18 um) patch, and
the CNN's centre slides along the long axis: on experiment seed 1's oocyte 4 (6.95 um, aspect
1.35, its long axis along the zona) the refined CNN centre is 2.1 px (full res) off tangentially
at the median and 6 px at the 90th percentile, in focus (benchmarks/bench_pb_centre.py); 5 of
the 9 LQR runs that missed the 1-degree bar in the default experiment are that oocyte's. Its
outline, a dark membrane line with a bright halo inside, is sharp when the body is in focus.

How (caller's pixels, sizes in micrometres through um_per_px):
1. a dark-line map: the image blurred by DOG_WIDE_UM minus blurred by DOG_NARROW_UM (> 0 on
   lines darker than their surroundings);
2. sampled along N_RAYS rays from the CNN's centre, RHO_MIN_UM..RHO_MAX_UM out;
3. the closed path of largest summed response with at most MAX_JUMP steps between neighbouring
   rays (dynamic programming on the polar map, closed by running it over three turns);
4. an ellipse fitted to the path (cv2.fitEllipse), the points farther than a few px from it
   dropped and the ellipse refitted.
The fit is kept only when it is clearly a body's outline (accept): a strong path (its mean
response over the polar map's spread, MIN_SCORE), close to an ellipse (median residual below
MAX_RESIDUAL_UM), with most points on it, of a polar body's size and too large for the CNN's patch
(MIN_SEMI_MAJOR_UM), and near the CNN's centre. Otherwise, e.g. a defocused body whose rim has blurred away, the CNN's centre stands.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

N_RAYS = 64
RHO_MIN_UM = 3.5
RHO_MAX_UM = 12.0
STEP_UM = 0.18               # radial sampling (half a rig pixel)
DOG_NARROW_UM = 0.6
DOG_WIDE_UM = 1.5
MAX_JUMP = 2                 # radial steps between neighbouring rays
OUTLIER_PX_AT_036 = 1.0      # at least this far (in 0.36-um px) from the ellipse is an outlier
# acceptance (measured on benchmarks/bench_pb_centre.py frames: above these the outline's
# centre beats the CNN's; below, mostly defocused or cluttered bodies, it does not)
MIN_SCORE = 1.2
MAX_RESIDUAL_UM = 0.3           # lobed bodies (emulator lobes 0.15) fit an ellipse to 0.13-0.33 um
MIN_INLIERS = 0.75
SEMI_AXES_UM = (3.5, 11.5)
# Only a body too large for the CNN's patch (18 um, half 9 um) is refined: with the outline's
# semi-major axis >= 8 um the CNN's centre was 1.4 px (median |tangential|) off and the
# outline's 0.3-0.4 px; on smaller bodies the two are alike (0.2-0.5 px) and the CNN's,
# smoother from frame to frame, stands.
MIN_SEMI_MAJOR_UM = 8.0
MAX_ASPECT = 1.7
MAX_SHIFT_UM = 6.0 * 0.36


@dataclass(frozen=True)
class RimFit:
    """An ellipse fitted to a polar body's traced outline (caller's px) and how well it fits."""

    cx_px: float
    cy_px: float
    a_um: float
    b_um: float
    score: float            # mean dark-line response on the path over the polar map's std
    residual_um: float      # median |distance| of the kept path points from the ellipse
    inliers: float          # fraction of rays kept

    def accept(self, x_px: float, y_px: float, um_per_px: float) -> bool:
        """A clear outline of a polar body near the CNN's centre (x, y)."""
        shift_um = math.hypot(self.cx_px - x_px, self.cy_px - y_px) * um_per_px
        return (self.score > MIN_SCORE and self.residual_um < MAX_RESIDUAL_UM and self.inliers >= MIN_INLIERS
                and SEMI_AXES_UM[0] <= self.b_um <= self.a_um <= SEMI_AXES_UM[1] and self.a_um >= MIN_SEMI_MAJOR_UM
                and self.a_um <= MAX_ASPECT * self.b_um and shift_um < MAX_SHIFT_UM)


def fit_rim(image: np.ndarray, x_px: float, y_px: float, um_per_px: float) -> RimFit | None:
    """The polar body's outline traced around (x, y) and fitted by an ellipse; None near the border."""
    s = float(um_per_px)
    half = int(math.ceil((RHO_MAX_UM + 3 * DOG_WIDE_UM) / s)) + 2
    x0, y0 = int(round(x_px)) - half, int(round(y_px)) - half
    h, w = image.shape[:2]
    if x0 < 0 or y0 < 0 or x0 + 2 * half + 1 > w or y0 + 2 * half + 1 > h:
        return None
    crop = image[y0:y0 + 2 * half + 1, x0:x0 + 2 * half + 1].astype(np.float32)
    line = cv2.GaussianBlur(crop, (0, 0), DOG_WIDE_UM / s) - cv2.GaussianBlur(crop, (0, 0), DOG_NARROW_UM / s)
    rhos = np.arange(RHO_MIN_UM / s, RHO_MAX_UM / s, STEP_UM / s, dtype=np.float32)
    phis = np.arange(N_RAYS) * (2.0 * math.pi / N_RAYS)
    cx, cy = x_px - x0, y_px - y0
    mx = (cx + np.cos(phis)[:, None] * rhos[None]).astype(np.float32)
    my = (cy + np.sin(phis)[:, None] * rhos[None]).astype(np.float32)
    polar = cv2.remap(line, mx, my, cv2.INTER_LINEAR)          # N_RAYS x len(rhos)
    path = closed_path(polar, MAX_JUMP)
    r = rhos[path]
    pts = np.stack([cx + np.cos(phis) * r, cy + np.sin(phis) * r], 1).astype(np.float32)
    keep = np.ones(N_RAYS, bool)
    floor_px = OUTLIER_PX_AT_036 * 0.36 / s
    for _ in range(2):
        if keep.sum() < 6:
            return None
        (ex, ey), (d1, d2), ang = cv2.fitEllipse(pts[keep])
        if not (d1 > 0 and d2 > 0):
            return None
        res = np.abs(_residual_px(pts, ex, ey, d1 / 2, d2 / 2, ang))
        keep = res < max(floor_px, 2.5 * float(np.median(res[keep])))
    score = float(polar[np.arange(N_RAYS), path].mean() / (polar.std() + 1e-6))
    return RimFit(ex + x0, ey + y0, max(d1, d2) / 2 * s, min(d1, d2) / 2 * s, score,
                  float(np.median(res[keep])) * s if keep.any() else math.inf, float(keep.mean()))


def refine_centre(image: np.ndarray, x_px: float, y_px: float, um_per_px: float) -> tuple[float, float]:
    """The outline's centre if the outline is clear (RimFit.accept), else (x, y) itself."""
    fit = fit_rim(image, x_px, y_px, um_per_px)
    if fit is None or not fit.accept(x_px, y_px, um_per_px):
        return x_px, y_px
    return fit.cx_px, fit.cy_px


def closed_path(polar: np.ndarray, max_jump: int) -> np.ndarray:
    """Per ray, the radius index of the closed path of largest summed response (|step| <= max_jump).

    Dynamic programming over three turns of the rays; the middle turn is the closed path (its
    ends agree with their neighbours on the turns before and after). The recursion runs as one
    compiled loop (_best_path: 1.45 ms a call as 192 NumPy steps, the rim's largest cost)."""
    k, n = polar.shape
    rows = np.ascontiguousarray(np.concatenate([polar, polar, polar]).astype(np.float32))
    return _path_kernel()(rows, int(max_jump))[k:2 * k]


@functools.lru_cache(maxsize=1)
def _path_kernel():
    """_best_path compiled by Numba (imported on first use, cached on disk)."""
    from numba import njit

    return njit(cache=True, nogil=True)(_best_path)


def _best_path(rows: np.ndarray, max_jump: int) -> np.ndarray:
    """The best path's index per row: score_i(j) = max over |d| <= max_jump of score_(i-1)(j + d), the first
    such d on a tie (numpy's argmax), + rows[i, j]; then back from the best last score."""
    m, n = rows.shape
    score = rows[0].copy()
    new = np.empty(n, np.float32)
    back = np.zeros((m, n), np.int64)
    for i in range(1, m):
        for j in range(n):
            best = np.float32(-np.inf)
            arg = j
            for jj in range(j - max_jump, j + max_jump + 1):
                if 0 <= jj < n and score[jj] > best:
                    best = score[jj]
                    arg = jj
            new[j] = best + rows[i, j]
            back[i, j] = arg
        score[:] = new
    j = 0
    for jj in range(n):
        if score[jj] > score[j]:
            j = jj
    path = np.empty(m, np.int64)
    for i in range(m - 1, -1, -1):
        path[i] = j
        j = back[i, j]
    return path


def _residual_px(pts: np.ndarray, ex: float, ey: float, a: float, b: float, angle_deg: float) -> np.ndarray:
    """Signed radial distance (px) of points from an ellipse (cv2.fitEllipse's centre, semi-axes, angle)."""
    t = math.radians(angle_deg)
    c, s = math.cos(t), math.sin(t)
    dx, dy = pts[:, 0] - ex, pts[:, 1] - ey
    u, v = c * dx + s * dy, -s * dx + c * dy
    rho = np.hypot(u, v) + 1e-9
    return rho - 1.0 / np.sqrt((u / rho / a) ** 2 + (v / rho / b) ** 2)

"""Sub-pixel zona outer contour: the dark outer line located along rays on the full-resolution frame.

Why: the coarse fit (zona.find_zonae) takes the end of the thresholded local-std ring at
the working resolution (0.72 um/px), corrected by a fixed offset; its contour is off by
0.2-1 um depending on the zona's look, and the dents of the two pipettes pull it. The
contact model turns every 0.1 um of contour into 0.1 um of indentation, so here the
contour is measured where it is: in bright field the outer zona edge is a thin dark line.
Along N_RAYS rays from the guess's centre, within +-band of the guess's contour, the
minimum of the intensity (averaged over three parallel rays ~0.7 um apart) is refined to
sub-pixel by a least-squares parabola over +-PEAK_HALF_UM. The ellipse is then refitted on
these points with a shrinking inlier tolerance (down to FINAL_TOL_UM), which drops the
stretches a pipette's dent, the holding pipette's mouth or debris displace by more than
that, so the result is the undeformed contour the contact model wants. A fit is kept only
if most rays agree with it, all round, with a line's small scatter (not noise minima in
the medium); otherwise the caller keeps the coarse fit (e.g. images whose outer edge is
not a dark line).

Works in the caller's (frame) pixels, so it runs on the frame as grabbed; pixel centres
at integer coordinates (the convention of cv2.remap and of the emulator's truth).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from orient.vision.geometry import Ellipse, ellipse_from_cv

N_RAYS = 180
STEP_PX = 0.5                # sampling step along a ray (caller's px)
ACROSS_UM = 0.7              # the two side rays, this far either side of the central one
PEAK_HALF_UM = 0.6           # the parabola is fitted over +-this around the minimum
SEARCH_BAND_UM = 3.5         # first pass: +-this around the guess (the inner edge is >= 6.5 um in)
TRACK_BAND_UM = 1.5          # second pass, around the first refit
TOLERANCES_UM = (1.5, 0.8, 0.5, 0.4)
FINAL_TOL_UM = 0.4
MIN_INLIER_FRACTION = 0.6
MIN_COVERAGE = 0.7
# a real line's points scatter ~0.05-0.08 um about the fit; minima of noise in smooth medium,
# uniform within the tolerance, scatter ~FINAL_TOL_UM / sqrt(3) = 0.23 um
MAX_RMS_UM = 0.15


@dataclass(frozen=True)
class RefinedZona:
    """The refined outer contour in the caller's pixels, with its support."""

    ellipse: Ellipse
    inlier_fraction: float    # of the rays that found a minimum, those within FINAL_TOL_UM
    coverage: float           # fraction of 10-degree sectors with inliers
    rays_found: float         # fraction of rays that found a minimum inside the image
    rms_um: float             # scatter of the inliers about the ellipse


def _ray_radius(e: Ellipse, th: np.ndarray) -> np.ndarray:
    """Distance from e's centre to its contour along directions th (rad, image frame)."""
    t = math.radians(e.angle_deg)
    c, s = math.cos(t), math.sin(t)
    dx, dy = np.cos(th), np.sin(th)
    du, dv = c * dx + s * dy, -s * dx + c * dy
    return 1.0 / np.sqrt((du / e.a_px) ** 2 + (dv / e.b_px) ** 2)


@functools.lru_cache(maxsize=8)
def _parabola_weights(hw: int) -> np.ndarray:
    """Rows giving (a, b) of a least-squares parabola a x^2 + b x + c over x = -hw..hw (unit steps).

    Computed once per width (a pseudo-inverse was ~0.4 ms of every refinement); read-only."""
    x = np.arange(-hw, hw + 1, dtype=np.float64)
    A = np.stack([x * x, x, np.ones_like(x)], 1)
    w = np.linalg.pinv(A)[:2]
    w.flags.writeable = False
    return w


def _float_window(image: np.ndarray, maps: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, int, int]:
    """The image as float32 over the box every sample (and its bilinear neighbours) falls in, and its origin.

    Converting only that box, not the whole frame, samples the same values (a sample outside it is
    outside the image too): the zona's band is a tenth of a 1296 × 966 frame."""
    h, w = image.shape[:2]
    xs = [m[0] for m in maps]
    ys = [m[1] for m in maps]
    lo_x, hi_x = min(float(np.nanmin(x)) for x in xs), max(float(np.nanmax(x)) for x in xs)
    lo_y, hi_y = min(float(np.nanmin(y)) for y in ys), max(float(np.nanmax(y)) for y in ys)
    if not all(map(math.isfinite, (lo_x, hi_x, lo_y, hi_y))):
        return (image if image.dtype == np.float32 else image.astype(np.float32)), 0, 0
    x0, y0 = max(0, int(math.floor(lo_x)) - 1), max(0, int(math.floor(lo_y)) - 1)
    x1, y1 = min(w, int(math.ceil(hi_x)) + 2), min(h, int(math.ceil(hi_y)) + 2)
    if x1 <= x0 or y1 <= y0:
        x0, y0, x1, y1 = 0, 0, w, h
    return image[y0:y1, x0:x1].astype(np.float32), x0, y0


def edge_points(image: np.ndarray, guess: Ellipse, um_per_px: float, band_um: float,
                n_rays: int = N_RAYS) -> np.ndarray:
    """Sub-pixel outer-line points (n_rays, 2) near guess's contour, NaN where a ray found none."""
    th = np.linspace(0, 2 * math.pi, n_rays, endpoint=False)
    r0 = _ray_radius(guess, th)
    band = band_um / um_per_px
    t = np.arange(-band, band + 1e-9, STEP_PX, dtype=np.float64)
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    r = r0[:, None] + t[None, :]
    offsets = (-ACROSS_UM / um_per_px, 0.0, ACROSS_UM / um_per_px)
    maps = [((guess.cx_px + c * r - s * o).astype(np.float32), (guess.cy_px + s * r + c * o).astype(np.float32))
            for o in offsets]
    f, x0, y0 = _float_window(image, maps)
    prof = None
    for xs, ys in maps:
        p = cv2.remap(f, xs - np.float32(x0), ys - np.float32(y0), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
        prof = p if prof is None else prof + p
    hw = max(1, round(PEAK_HALF_UM / um_per_px / STEP_PX))
    i = np.argmin(prof, axis=1)
    ok = (prof.min(axis=1) >= 0) & (i >= hw) & (i < len(t) - hw)
    idx = np.clip(i[:, None] + np.arange(-hw, hw + 1)[None, :], 0, len(t) - 1)
    seg = np.take_along_axis(prof, idx, axis=1).astype(np.float64)
    ab = seg @ _parabola_weights(hw).T
    a, b = ab[:, 0], ab[:, 1]
    off = np.where(a > 0, -b / np.where(a > 0, 2 * a, 1.0), 0.0)
    off = np.clip(off, -hw, hw) * STEP_PX
    rr = np.where(ok, r0 + t[i] + off, np.nan)
    return np.stack([guess.cx_px + np.cos(th) * rr, guess.cy_px + np.sin(th) * rr], 1)


def _fit(points: np.ndarray) -> Ellipse | None:
    if len(points) < 12:
        return None
    try:
        e = ellipse_from_cv(cv2.fitEllipseDirect(points.astype(np.float32)))
    except cv2.error:
        return None
    return e if np.isfinite([e.cx_px, e.cy_px, e.a_px, e.b_px]).all() and e.b_px > 1 else None


def _refit(points: np.ndarray, e: Ellipse, tols_px: tuple[float, ...]) -> tuple[Ellipse, np.ndarray] | None:
    """Least squares on the points within each tolerance in turn (shrinking), starting from e."""
    inl = np.zeros(len(points), bool)
    for tol in tols_px:
        inl = e.distance(points) < tol
        e2 = _fit(points[inl])
        if e2 is None:
            return None
        e = e2
    return e, e.distance(points) < tols_px[-1]


def _coverage(e: Ellipse, pts: np.ndarray, bins: int = 36) -> float:
    phi = np.arctan2(pts[:, 1] - e.cy_px, pts[:, 0] - e.cx_px)
    hit = np.zeros(bins, bool)
    hit[((phi + math.pi) * (bins / (2 * math.pi))).astype(int) % bins] = True
    return float(hit.sum()) / bins


def refine_zona(image: np.ndarray, guess: Ellipse, um_per_px: float,
                band_um: float = SEARCH_BAND_UM) -> RefinedZona | None:
    """The zona's outer contour near `guess` (caller's px), sub-pixel; None if the line is not there."""
    s = um_per_px
    pts = edge_points(image, guess, s, band_um)
    found = np.isfinite(pts[:, 0])
    if found.sum() < MIN_INLIER_FRACTION * N_RAYS:
        return None
    res = _refit(pts[found], guess, tuple(x / s for x in TOLERANCES_UM if x < band_um + 0.5))
    if res is None:
        return None
    e = res[0]
    pts = edge_points(image, e, s, TRACK_BAND_UM)
    found = np.isfinite(pts[:, 0])
    if found.sum() < MIN_INLIER_FRACTION * N_RAYS:
        return None
    res = _refit(pts[found], e, (0.5 / s, FINAL_TOL_UM / s))
    if res is None:
        return None
    e, inl = res
    frac = float(inl.sum()) / max(int(found.sum()), 1)
    cov = _coverage(e, pts[found][inl])
    rms_um = float(np.sqrt(np.mean(e.distance(pts[found][inl]) ** 2))) * s
    if frac < MIN_INLIER_FRACTION or cov < MIN_COVERAGE or rms_um > MAX_RMS_UM:
        return None
    # the refit must stay on the guess's contour: a jump means it locked onto another line
    if abs(e.a_px - guess.a_px) * s > band_um or abs(e.b_px - guess.b_px) * s > band_um \
            or math.hypot(e.cx_px - guess.cx_px, e.cy_px - guess.cy_px) * s > band_um:
        return None
    return RefinedZona(e, frac, cov, float(found.sum()) / N_RAYS, rms_um)

"""Zona pellucida: local standard deviation, threshold, contours, robust least-squares ellipse fit.

The method (design/method.md, Vision): the zona is a low-contrast ring, but its local
standard deviation is high, so thresholding the std map lifts it. Each contour of the
thresholded map is fitted with an ellipse by a deterministic RANSAC over cv2.fitEllipseDirect
(least squares on contiguous stretches of the contour, MSAC-scored) and refined on its inliers, so the points a pipette touching the zona, a
dent or a clump of debris add to the contour are outliers and do not bend the fit.
Vignetting changes brightness slowly, which the local std ignores. All of this runs in
working pixels (geometry.WORK_UM_PER_PX); callers get their own pixels back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from orient.vision.geometry import WORK_UM_PER_PX, Ellipse, ellipse_from_cv

STD_WINDOW_UM = 3.6          # local-std window (5 working px)
ZONA_A_RANGE_UM = (25.0, 150.0)  # plausible outer semi-major axis of a mouse zona
MAX_AXIS_RATIO = 1.6
INLIER_TOL_UM = 1.8


def local_std(work: np.ndarray, window_px: int) -> np.ndarray:
    """Local standard deviation (float32) over a window_px box, via two box filters."""
    f = work.astype(np.float32)
    k = (window_px, window_px)
    m = cv2.boxFilter(f, -1, k, borderType=cv2.BORDER_REFLECT)
    m2 = cv2.boxFilter(f * f, -1, k, borderType=cv2.BORDER_REFLECT)
    return np.sqrt(np.maximum(m2 - m * m, 0.0))


def std_masks(std: np.ndarray) -> list[np.ndarray]:
    """Threshold the std map at Otsu's level and at a noise-relative level, each closed over small gaps.

    Otsu separates a sharp ring from a smooth background; the lower, noise-relative level
    (a few times the median std) fills an oocyte whose zona is faint (vignetted, defocused).
    """
    sub = std[::4, ::4]
    hi = float(np.percentile(sub, 99.5)) or 1.0
    s8 = np.clip(std * (255.0 / hi), 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(s8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    low = 2.5 * float(np.median(sub)) * 255.0 / hi
    levels = [otsu] + ([low] if 4 < low < 0.8 * otsu else [])
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    return [cv2.morphologyEx((s8 > t).astype(np.uint8), cv2.MORPH_CLOSE, kernel) for t in levels]


@dataclass(frozen=True)
class ZonaFit:
    """A fitted zona in working pixels, with how well the contour supports it."""

    ellipse: Ellipse
    inliers: int
    inlier_fraction: float
    coverage: float           # fraction of 10-degree sectors with inlier support
    in_view: bool             # the whole ellipse lies inside the image

    @property
    def score(self) -> float:
        return self.inliers * self.coverage


def _fit(points: np.ndarray) -> Ellipse | None:
    if len(points) < 6:
        return None
    try:
        e = ellipse_from_cv(cv2.fitEllipseDirect(points if points.dtype == np.float32 else points.astype(np.float32)))
    except cv2.error:
        return None
    if not (np.isfinite([e.cx_px, e.cy_px, e.a_px, e.b_px]).all() and e.b_px > 1):
        return None
    return e


def _coverage(e: Ellipse, pts: np.ndarray, bins: int = 36) -> float:
    t = math.radians(e.angle_deg)
    dx, dy = pts[:, 0] - e.cx_px, pts[:, 1] - e.cy_px
    u, v = math.cos(t) * dx + math.sin(t) * dy, -math.sin(t) * dx + math.cos(t) * dy
    phi = np.arctan2(v / e.b_px, u / e.a_px)
    hit = np.zeros(bins, bool)
    hit[((phi + math.pi) * (bins / (2 * math.pi))).astype(int) % bins] = True
    return float(hit.sum()) / bins


def robust_ellipse(points: np.ndarray, tol_px: float, chunks: int = 12, random_subsets: int = 40,
                   lengths: tuple[int, ...] = (3, 4, 6, 8), a_range_px: tuple[float, float] = (0.0, math.inf)) -> tuple[Ellipse, np.ndarray] | None:
    """Robust least-squares ellipse of an ordered contour: best MSAC consensus of fits to contiguous stretches.

    The contour is cut into `chunks` equal stretches and an ellipse fitted to every run of
    `lengths` (3, 4, 6, 8) or all of them, and to `random_subsets` random 6-point subsets (seeded, so
    the result is deterministic). A pipette, a dent or a clump of debris spoils a contiguous
    stretch of the contour, so some run holds zona points only; it wins on MSAC score
    (points near the ellipse, precision-weighted) times angular coverage, and is refitted
    on its inliers. Deterministic.
    """
    n = len(points)
    if n < 12:
        return None
    bounds = np.linspace(0, n, chunks + 1).astype(int)
    subsets = []
    for length in tuple(lengths) + (chunks,):
        for start in range(chunks if length < chunks else 1):
            end = start + length
            span = bounds[end % chunks] + (n if end >= chunks else 0) - bounds[start] if length < chunks else n
            idx = np.arange(bounds[start], bounds[start] + span) % n   # the run of chunks, wrapping
            if len(idx) > 80:
                idx = idx[:: int(math.ceil(len(idx) / 80))]
            subsets.append(idx)
    rng = np.random.default_rng(0)  # fixed: the fit is a deterministic function of the points
    subsets += [rng.choice(n, 6, replace=False) for _ in range(random_subsets)]
    cands = []
    pts32 = points.astype(np.float32)
    for idx in subsets:
        e = _fit(pts32[idx])
        if e is None or not (a_range_px[0] <= e.a_px <= a_range_px[1]) or e.a_px > MAX_AXIS_RATIO * e.b_px:
            continue
        cands.append(e)
    if not cands:
        return None
    e = cands[int(np.argmax(_support_many(cands, points, tol_px)))]
    for _ in range(3):
        inl = e.distance(points) < 0.7 * tol_px
        e2 = _fit(points[inl]) if inl.sum() >= 6 else None
        if e2 is None or _support(e2, points, tol_px) < _support(e, points, tol_px):
            break
        e = e2
    inl = e.distance(points) < tol_px
    return e, inl


def refit_ellipse(points: np.ndarray, tol_px: float, rounds: int = 2) -> Ellipse | None:
    """Least-squares ellipse of a mostly clean contour, refitted on the points within tol_px."""
    e = _fit(points)
    for _ in range(rounds):
        if e is None:
            return None
        inl = e.distance(points) < tol_px
        if inl.sum() < 0.5 * len(points):
            break
        e2 = _fit(points[inl])
        if e2 is None:
            break
        e = e2
    return e


def _find_zonae_contours(work: np.ndarray, std: np.ndarray) -> list[ZonaFit]:
    """Fallback: fit every long contour of the thresholded std map (when no granular core is found)."""
    h, w = work.shape
    a_lo, a_hi = (x / WORK_UM_PER_PX for x in ZONA_A_RANGE_UM)
    tol = INLIER_TOL_UM / WORK_UM_PER_PX
    fits: list[ZonaFit] = []
    for mask in std_masks(std):
        contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        contours = [c for c in contours if len(c) >= 0.25 * math.pi * a_lo]
        if not contours:
            continue
        every = np.concatenate([c[:, 0, :] for c in contours]).astype(np.float64)
        every_step = max(1, int(math.ceil(len(every) / 6000)))
        every = every[::every_step]
        for c in contours:
            x, y, bw, bh = cv2.boundingRect(c)
            if max(bw, bh) < 0.6 * a_lo:
                continue
            pts = c[:, 0, :].astype(np.float64)
            if len(pts) > 600:
                pts = pts[:: int(math.ceil(len(pts) / 600))]
            res = robust_ellipse(pts, tol, a_range_px=(0.5 * a_lo, 1.5 * a_hi))
            if res is None:
                continue
            e = res[0]
            # consensus over every contour: joins a ring broken into arcs; kept only if it gains support
            if _coverage(e, pts[res[1]], bins=72) < 0.8:
                n_in = _support(e, every, tol)
                for _ in range(2):
                    near = every[e.distance(every) < tol]
                    e2 = _fit(near) if len(near) >= 12 else None
                    if e2 is None:
                        break
                    n2 = _support(e2, every, tol)
                    if n2 <= n_in:
                        break
                    e, n_in = e2, n2
            if not (a_lo <= e.a_px <= a_hi) or e.a_px > MAX_AXIS_RATIO * e.b_px:
                continue
            inl_pts = every[e.distance(every) < tol]
            cov = _coverage(e, inl_pts)
            if cov < 0.6 or len(inl_pts) * every_step < 0.5 * _perimeter(e):
                continue
            fits.append(ZonaFit(e, len(inl_pts), len(inl_pts) / max(len(every), 1), cov, _inside(e, w, h)))
    return fits


CORE_BLUR_UM = 8.0        # the granular core: std averaged over 11 working px
CORE_OPEN_UM = 8.0        # opening radius: removes pipettes, debris, the polar body; keeps the cytoplasm
N_RAYS = 128
RAY_BACK_UM = 4.5         # rays start this far inside the core's edge
RAY_LEN_UM = 45.0
RAY_REACH_UM = 24.0       # back-off + perivitelline space + zona (<= 15 um), with a margin
EDGE_BIAS_PX = 3.0        # the std of a step stays high for about half a window past it


CORE_FACTOR = 4           # cores are found on the std map shrunk 4x (2.9 um/px): fast, and enough


def granular_cores(std: np.ndarray, thorough: bool = False) -> list[tuple[float, float, float, np.ndarray]]:
    """Large granular blobs (cytoplasm, or a whole oocyte), largest first:
    (cx, cy, equivalent radius) in working px and the blob's mask at 1/CORE_FACTOR scale.
    Thresholded at Otsu's level; `thorough` adds a lower, noise-relative level (for still
    images where one oocyte is far more granular than another)."""
    f = CORE_FACTOR
    h, w = std.shape
    small = cv2.resize(std, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    k = max(1, round(CORE_BLUR_UM / WORK_UM_PER_PX / f)) | 1
    s = cv2.blur(small, (k, k)) if k > 1 else small
    hi = float(np.percentile(s, 99.5)) or 1.0
    s8 = np.clip(s * (255.0 / hi), 0, 255).astype(np.uint8)
    otsu, _ = cv2.threshold(s8, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    levels = [otsu]
    if thorough:
        low = 3.0 * float(np.median(s)) * 255.0 / hi
        if low < 0.8 * otsu:
            levels.append(max(low, 0.4 * otsu))
    r = max(1, round(CORE_OPEN_UM / WORK_UM_PER_PX / f))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    min_area = math.pi * (20.0 / WORK_UM_PER_PX / f) ** 2
    out: list = []
    for level in levels:
        mask = cv2.morphologyEx((s8 > level).astype(np.uint8), cv2.MORPH_OPEN, disc)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        for j in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1:
            area = stats[j, cv2.CC_STAT_AREA]
            if area < min_area:
                break
            cx, cy = (cents[j][0] + 0.5) * f - 0.5, (cents[j][1] + 0.5) * f - 0.5
            req = math.sqrt(area / math.pi) * f
            if any(math.hypot(cx - o[0], cy - o[1]) < 0.3 * o[2] and abs(req - o[2]) < 0.3 * o[2] for o in out):
                continue  # the same blob at the other level
            out.append((float(cx), float(cy), req, labels == j))
    return sorted(out, key=lambda o: -o[2])


def ray_edges(std: np.ndarray, core_mask: np.ndarray, cx: float, cy: float, r_eq: float, level: float) -> np.ndarray:
    """Outer zona edge along N_RAYS rays from a core's centre: the end of the last above-level run
    that starts within RAY_REACH_UM (cytoplasm rim, perivitelline space, zona; beyond lies the
    medium). Rows (x, y) in ray order, NaN where a ray found none. core_mask is at 1/CORE_FACTOR."""
    f = CORE_FACTOR
    th = np.linspace(0, 2 * math.pi, N_RAYS, endpoint=False)
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    # extent of the core along each ray (sampled on the small mask)
    rr = np.arange(0, 2.0 * r_eq, 1.0)[None, :]
    mx = np.clip(((cx + c * rr + 0.5) / f).astype(int), 0, core_mask.shape[1] - 1)
    my = np.clip(((cy + s * rr + 0.5) / f).astype(int), 0, core_mask.shape[0] - 1)
    inside = core_mask[my, mx]
    extent = np.where(inside.any(1), inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1), 0).astype(float)
    back, length = RAY_BACK_UM / WORK_UM_PER_PX, RAY_LEN_UM / WORK_UM_PER_PX
    t = np.arange(0, length, 1.0)[None, :]
    r = np.maximum(extent[:, None] - back, 0) + t
    xs, ys = (cx + c * r).astype(np.float32), (cy + s * r).astype(np.float32)
    prof = cv2.remap(std, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0)
    high = prof > level
    n, L = high.shape
    idx = np.broadcast_to(np.arange(L), (n, L))
    prev = np.zeros_like(high)
    prev[:, 1:] = high[:, :-1]
    nxt = np.zeros_like(high)
    nxt[:, :-1] = high[:, 1:]
    starts, ends = high & ~prev, high & ~nxt
    reach = RAY_REACH_UM / WORK_UM_PER_PX
    s_last = np.where(starts & (idx < reach), idx, -1).max(axis=1)     # last run starting within reach
    e = np.where(ends & (idx >= s_last[:, None]), idx, L).min(axis=1)  # ... and where it ends
    ok = (s_last >= 0) & (e < L - 1) & ~(prof < 0).any(axis=1)         # ends before the ray does, in the image
    re = r[np.arange(n), np.minimum(e, L - 1)] + 0.5 - EDGE_BIAS_PX
    out = np.full((n, 2), np.nan)
    out[ok, 0] = cx + c[ok, 0] * re[ok]
    out[ok, 1] = cy + s[ok, 0] * re[ok]
    return out


def find_zonae(work: np.ndarray, std: np.ndarray | None = None, thorough: bool = False) -> list[ZonaFit]:
    """All plausible zona ellipses in a working-resolution image, best first (wholly in view, best supported).

    For each large granular core (the cytoplasm, or the oocyte), rays from its centre find
    where the thresholded local std ends before the smooth medium: the zona's outer
    contour. A robust least-squares ellipse through those contour points (robust_ellipse)
    ignores the rays a pipette, a dent or debris spoils. Without any core, every long
    contour of the thresholded std map is fitted instead.
    `thorough` (for still images, not the 30 frames/s loop) also tries a lower threshold
    for cores and always adds the contour fits.
    """
    h, w = work.shape
    if std is None:
        std = local_std(work, max(3, round(STD_WINDOW_UM / WORK_UM_PER_PX) | 1))
    a_lo, a_hi = (x / WORK_UM_PER_PX for x in ZONA_A_RANGE_UM)
    tol = INLIER_TOL_UM / WORK_UM_PER_PX
    level = 3.0 * float(np.median(std[::4, ::4]))
    fits: list[ZonaFit] = []
    for cx, cy, r_eq, cmask in granular_cores(std, thorough)[:8]:
        pts = ray_edges(std, cmask, cx, cy, r_eq, level)
        ok = np.isfinite(pts[:, 0])
        if ok.sum() < N_RAYS // 3:
            continue
        res = robust_ellipse(pts[ok], tol, chunks=16, lengths=(4, 6, 8), a_range_px=(a_lo, a_hi))
        if res is None:
            continue
        e, inl = res
        if e.a_px > MAX_AXIS_RATIO * e.b_px or not (a_lo <= e.a_px <= a_hi):
            continue
        cov = _coverage(e, pts[ok][inl])
        if cov < 0.5 or inl.sum() < 0.4 * N_RAYS:
            continue
        fits.append(ZonaFit(e, int(inl.sum()), float(inl.sum()) / N_RAYS, cov, _inside(e, w, h)))
    if thorough or not fits:
        fits += _find_zonae_contours(work, std)
    return _merge(fits)



def _support(e: Ellipse, pts: np.ndarray, tol: float) -> float:
    d = e.distance(pts)
    inl = d < tol
    if not inl.any():
        return 0.0
    return float(np.sum(1.0 - np.minimum(d / tol, 1.0) ** 2)) * _coverage(e, pts[inl], bins=72)


def _support_many(es: list[Ellipse], pts: np.ndarray, tol: float, bins: int = 72) -> np.ndarray:
    """_support of each ellipse in es, in one vectorised pass (the RANSAC's scoring)."""
    par = np.array([[e.cx_px, e.cy_px, e.a_px, e.b_px, math.radians(e.angle_deg)] for e in es])
    cx, cy, a, b, t = (par[:, i:i + 1] for i in range(5))
    dx, dy = pts[None, :, 0] - cx, pts[None, :, 1] - cy
    c, s_ = np.cos(t), np.sin(t)
    u, v = c * dx + s_ * dy, -s_ * dx + c * dy
    r = np.sqrt((u / a) ** 2 + (v / b) ** 2)
    d = np.abs(r - 1.0) * np.hypot(dx, dy) / np.maximum(r, 1e-9)
    inl = d < tol
    w = np.where(inl, 1.0 - np.minimum(d / tol, 1.0) ** 2, 0.0).sum(axis=1)
    # coverage of the inliers over `bins` sectors of the ellipse's own parameter angle, as _coverage
    phi = np.arctan2(v / b, u / a)
    k = ((phi + math.pi) * (bins / (2 * math.pi))).astype(int) % bins
    hit = np.zeros((len(es), bins), bool)
    rows = np.broadcast_to(np.arange(len(es))[:, None], k.shape)
    hit[rows[inl], k[inl]] = True
    return w * (hit.sum(axis=1) / bins)


def _perimeter(e: Ellipse) -> float:
    a, b = e.a_px, e.b_px
    return math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))


def _is_outer_boundary(mask: np.ndarray, e: Ellipse) -> bool:
    """True if the mask lies inside the contour (an outer edge), judged just inside the ellipse."""
    pts = np.array([e.point_at(p) for p in np.linspace(0, 2 * math.pi, 24, endpoint=False)])
    c = np.array([e.cx_px, e.cy_px])
    inner = c + (pts - c) * (1 - 3.0 / max(e.b_px, 3.0))
    outer = c + (pts - c) * (1 + 3.0 / max(e.b_px, 3.0))
    h, w = mask.shape

    def sample(q: np.ndarray) -> float:
        xi = np.clip(np.round(q[:, 0]).astype(int), 0, w - 1)
        yi = np.clip(np.round(q[:, 1]).astype(int), 0, h - 1)
        return float(mask[yi, xi].mean())

    return sample(inner) >= sample(outer)


def _inside(e: Ellipse, w: int, h: int) -> bool:
    t = math.radians(e.angle_deg)
    hx = math.hypot(e.a_px * math.cos(t), e.b_px * math.sin(t))
    hy = math.hypot(e.a_px * math.sin(t), e.b_px * math.cos(t))
    return e.cx_px - hx >= -1 and e.cx_px + hx <= w and e.cy_px - hy >= -1 and e.cy_px + hy <= h


def _merge(fits: list[ZonaFit]) -> list[ZonaFit]:
    """One fit per oocyte: of concentric fits, the outermost well-supported one (the outer edge)."""
    fits = sorted(fits, key=lambda f: -f.score)
    groups: list[list[ZonaFit]] = []
    for f in fits:
        for g in groups:
            k = g[0].ellipse
            if math.hypot(f.ellipse.cx_px - k.cx_px, f.ellipse.cy_px - k.cy_px) < 0.25 * min(k.b_px, f.ellipse.b_px):
                g.append(f)
                break
        else:
            groups.append([f])
    chosen = []
    for g in groups:
        good = [f for f in g if f.score >= 0.5 * g[0].score and f.coverage >= 0.75]
        chosen.append(max(good or g[:1], key=lambda f: f.ellipse.a_px + f.ellipse.b_px))
    # oocytes do not overlap much: a fit centred well inside a better one is a part of it
    kept: list[ZonaFit] = []
    for f in sorted(chosen, key=lambda f: -f.score):
        c = np.array([[f.ellipse.cx_px, f.ellipse.cy_px]])
        if any(k.ellipse.radial(c)[0] < 0.8 for k in kept):
            continue
        kept.append(f)
    return sorted(kept, key=lambda f: (not f.in_view, -f.score))

"""The renderer's per-pixel layers as compiled loops (Numba): the oocyte's region and the injection pipette.

`render.Renderer._oocyte_roi` and `_injection` wrote each layer as some forty whole-array NumPy
passes over a region of ~370 × 370 px (a pass per term: distances, bumps, clips), 6–13 ms a
frame, the renderer's largest cost. Here each is one pass in which every pixel computes the
same float32 terms in the same order, and skips those that are zero there (a zona bump
beyond its width, the cytoplasm's terms outside it). Compiled once and cached on disk
(`cache=True`), so a fresh process loads it in well under a second.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

F32 = np.float32


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _tri(x, w):
    """Compact bump 1 at 0, 0 beyond |x| ≥ w (render._tri, one value; branch-free, so loops vectorise)."""
    t = min(max(F32(1.0) - abs(x) * (F32(1.0) / w), F32(0.0)), F32(1.0))
    return t * t


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _clip01(x):
    return min(max(x, F32(0.0)), F32(1.0))


@njit(cache=True, nogil=True, fastmath=True, inline="always")
def _contour_distance(s, X, Y, qxx, qxy2, qyy):
    """Radial signed distance (px) of each (X, Y) to the ellipse q = 1 (< 0 inside), into s."""
    for j in range(s.shape[0]):
        x, y = X[j], Y
        rho = math.sqrt(qxx * x * x + qxy2 * x * y + qyy * y * y) + F32(1e-6)
        r = math.sqrt(x * x + y * y)
        s[j] = r - r / rho


@njit(cache=True, nogil=True, fastmath=True)
def oocyte_roi(T, ox, oy, zona, cyto, dents, tex, ztex, k):
    """Zona ring, perivitelline space, granular cytoplasm into T (float32, origin (ox, oy) in the frame).

    zona = (cx, cy, qxx, 2 qxy, qyy); cyto = (cx - zona cx, cy - zona cy, cxx, 2 cxy, cyy) or an
    empty array; dents rows (x, y, depth, -0.5 / width², bx0, by0, bx1, by1) in frame px (the box
    is where the dent is drawn); tex, ztex: the turned textures over T; k = (zona thickness px,
    k_band, k_edge_out, k_halo, k_edge_in, k_cyto_grain, k_cyto_dark, k_cyto_edge, 0.6 k_halo).
    Row by row: the distances to both contours, the dents added in their boxes, then the terms."""
    h, w = T.shape
    zcx, zcy = zona[0], zona[1]
    has_cyto = cyto.shape[0] == 5
    t_px, k_band, k_eo, k_halo, k_ei, k_grain, k_dark, k_cedge, k_halo_in = (
        k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8])
    X = np.empty(w, F32)
    Xc = np.empty(w, F32)
    s = np.empty(w, F32)
    sc = np.zeros(w, F32)
    for j in range(w):
        X[j] = F32(ox + j) - zcx
        Xc[j] = X[j] - cyto[0] if has_cyto else F32(0.0)
    for i in range(h):
        fy = F32(oy + i)
        Y = fy - zcy
        _contour_distance(s, X, Y, zona[2], zona[3], zona[4])
        if has_cyto:
            _contour_distance(sc, Xc, Y - cyto[1], cyto[2], cyto[3], cyto[4])
        for n in range(dents.shape[0]):
            if not dents[n, 5] <= fy < dents[n, 7]:
                continue
            dy = fy - dents[n, 1]
            for j in range(max(0, int(dents[n, 4]) - ox), min(w, int(dents[n, 6]) - ox)):
                dx = F32(ox + j) - dents[n, 0]
                D = dents[n, 2] * F32(math.exp((dx * dx + dy * dy) * dents[n, 3]))
                s[j] += D
                if has_cyto and dents[n, 2] > F32(0.0):
                    sc[j] += F32(0.6) * D
        row, trow, zrow = T[i], tex[i], ztex[i]
        for j in range(w):
            sj = s[j]
            t = row[j]
            band = _clip01(F32(0.5) - sj) * _clip01(F32(0.5) + (sj + t_px))
            t += band * (k_band + F32(0.045) * zrow[j])
            t -= k_eo * _tri(sj, F32(3.2))
            t += k_halo * _tri(sj - F32(5.0), F32(4.5))
            t -= k_ei * _tri(sj + t_px, F32(2.6))
            t += k_halo_in * _tri(sj + t_px + F32(3.5), F32(3.0))
            row[j] = t
        if has_cyto:
            for j in range(w):
                inside = _clip01(F32(0.5) - sc[j] * F32(0.6))
                row[j] += inside * (k_grain * trow[j] - k_dark) - k_cedge * _tri(sc[j], F32(2.5))


@njit(cache=True, nogil=True, fastmath=True)
def injection(t, x0, y0, tip, axis, geom):
    """The tapered injection pipette's transmittance into t (float32 ones, origin (x0, y0) in the frame).

    tip = (x, y); axis = (ux, uy), from the tip towards the shaft; geom = (tip radius px, shaft
    radius px, tan of the half apex angle, wall floor px)."""
    h, w = t.shape
    tx, ty, ux, uy = tip[0], tip[1], axis[0], axis[1]
    r_tip, r_shaft, tan_a, wall_min = geom[0], geom[1], geom[2], geom[3]
    lumen_from = F32(3.0) * r_tip
    for i in range(h):
        Y = F32(y0 + i) - ty
        for j in range(w):
            X = F32(x0 + j) - tx
            l = X * ux + Y * uy
            r = abs(Y * ux - X * uy)
            Rl = min(r_tip + max(l, F32(0.0)) * tan_a, r_shaft)
            if l >= F32(0.0):
                d = r - Rl
            else:
                d = F32(math.sqrt(l * l + r * r)) - r_tip
            if d >= F32(2.2):
                continue   # clear medium: every term below is zero
            wall = max(F32(0.28) * Rl, wall_min)
            v = F32(1.0) + _clip01(F32(0.5) - d) * F32(0.10)
            v -= F32(0.42) * _tri(d, F32(2.2))
            if l > lumen_from:
                v -= F32(0.22) * _tri(d + wall, F32(1.6))
            t[i, j] = v

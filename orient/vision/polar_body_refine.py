"""Polar body centre to better than the CNN's peak: a rotation-averaged map around it, and its centroid.

Why: the CNN's peak (detector.pick_maximum) is off the body's centre by ~0.5 um (median) and
more on some bodies, with a bias that depends on how the body's outline and texture lie
on the 0.72 um pixel grid; 0.5 um at the ~50 um from the zona centre is 0.6 deg of
orientation. Averaging the CNN's map over the 8 rotations/reflections of a small crop
(the classifier is not exactly equivariant, the body is roughly point-symmetric) and
taking the centroid of the map's top half (instead of its one maximum) halves that:
measured on run frames 0.45 -> 0.29 um median (benchmarks/bench_vision_accuracy.py).
Costs one CNN pass on 8 crops of (2 * HALF_CELLS + 1) stride-2 cells a side (~3 ms).
Working pixels throughout.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from orient.vision import detector as det

HALF_CELLS = 3          # +-3 stride-2 cells = +-6 working px (4.3 um) around the peak
TOP_FRACTION = 0.5      # centroid of the map above this fraction of its maximum
CENTROID_RADIUS_PX = 5.0
MAX_SHIFT_PX = 3.0      # farther than this from the CNN's peak: keep the peak


@torch.inference_mode()
def dihedral_map(model: det.PolarBodyNet, work: np.ndarray, x: float, y: float,
                 stats: tuple[float, float]) -> tuple[np.ndarray, int, int] | None:
    """Smoothed P(centre) around (x, y), averaged over the crop's 8 rotations/reflections, and its origin."""
    r = 2 * HALF_CELLS
    n = 2 * r + det.PATCH_PX
    cx, cy = int(round(x)), int(round(y))
    x0, y0 = cx - r - det.HALF, cy - r - det.HALF
    h, w = work.shape
    if x0 < 0 or y0 < 0 or x0 + n > w or y0 + n > h:
        return None
    crop = torch.from_numpy((work[y0:y0 + n, x0:x0 + n].astype(np.float32) - stats[0]) / stats[1])[None, None]
    views = [torch.rot90(crop, k, (2, 3)) for k in range(4)]
    views += [torch.flip(v, (3,)) for v in views]
    out = torch.sigmoid(model(torch.cat(views)))
    back = [torch.rot90(out[k:k + 1], -k, (2, 3)) for k in range(4)]
    back += [torch.rot90(torch.flip(out[4 + k:5 + k], (3,)), -k, (2, 3)) for k in range(4)]
    prob = torch.cat(back).mean(0)[0].numpy()          # cell (i, j) is the patch at (x0+HALF+2j, y0+HALF+2i)
    dense = cv2.GaussianBlur(det.upsample2(prob), (5, 5), 0)
    return dense, x0 + det.HALF, y0 + det.HALF


def refine_centre(model: det.PolarBodyNet, work: np.ndarray, x: float, y: float,
                  stats: tuple[float, float]) -> tuple[float, float]:
    """The polar body centre near the CNN's peak (x, y), working px; (x, y) itself if the refinement fails."""
    got = dihedral_map(model, work, x, y, stats)
    if got is None:
        return x, y
    dense, ox, oy = got
    _, pmax, _, (mx, my) = cv2.minMaxLoc(dense)
    if pmax <= 0:
        return x, y
    ys, xs = np.mgrid[oy:oy + dense.shape[0], ox:ox + dense.shape[1]].astype(np.float64)
    wgt = np.clip(dense - TOP_FRACTION * pmax, 0.0, None).astype(np.float64)
    wgt[(xs - (mx + ox)) ** 2 + (ys - (my + oy)) ** 2 > CENTROID_RADIUS_PX ** 2] = 0.0
    total = wgt.sum()
    if total <= 0:
        return x, y
    rx, ry = float((wgt * xs).sum() / total), float((wgt * ys).sum() / total)
    if math.hypot(rx - x, ry - y) > MAX_SHIFT_PX:
        return x, y
    return rx, ry

"""Polar body tracking between frames: pyramidal Lucas-Kanade on a small window, with a loss check.

Why: detection over the zona's region costs a CNN pass; between frames the polar body
moves a few pixels, so pyramidal LK (cv2.calcOpticalFlowPyrLK, least squares over a
small window, R d = T) follows it cheaply. A track is accepted only if LK converged,
the backward track returns within FB_TOL_PX of the start, and the caller's check (the
CNN's probability at the new position) agrees; otherwise it is lost and the caller
falls back to detection. Works in working pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

WINDOW_PX = 9          # 6.5 um at 0.72 um/px (paper: a 5x5 window at its scale)
PYRAMID_LEVELS = 3
FB_TOL_PX = 1.0
_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)


@dataclass(frozen=True)
class Track:
    """Result of tracking one point: new position, and whether the track held."""

    x_px: float
    y_px: float
    ok: bool
    fb_error_px: float


def _points_around(x: float, y: float, spread: float) -> np.ndarray:
    offs = np.array([[0, 0], [-spread, 0], [spread, 0], [0, -spread], [0, spread]], np.float32)
    return (offs + np.array([x, y], np.float32)).reshape(-1, 1, 2)


def track_point(prev: np.ndarray, curr: np.ndarray, x: float, y: float, spread_px: float = 4.0) -> Track:
    """Track (x, y) from prev to curr (uint8, same shape): median flow of 5 points around it, FB-checked."""
    h, w = prev.shape
    if not (0 <= x < w and 0 <= y < h) or prev.shape != curr.shape:
        return Track(x, y, False, float("inf"))
    p0 = _points_around(x, y, spread_px)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, curr, p0, None, winSize=(WINDOW_PX, WINDOW_PX),
                                         maxLevel=PYRAMID_LEVELS, criteria=_CRITERIA)
    if p1 is None:
        return Track(x, y, False, float("inf"))
    p0b, st2, _ = cv2.calcOpticalFlowPyrLK(curr, prev, p1, None, winSize=(WINDOW_PX, WINDOW_PX),
                                           maxLevel=PYRAMID_LEVELS, criteria=_CRITERIA)
    good = (st.reshape(-1) == 1) & (st2.reshape(-1) == 1)
    fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
    good &= fb < FB_TOL_PX
    if good.sum() < 3:
        return Track(x, y, False, float(np.median(fb)))
    d = np.median((p1 - p0).reshape(-1, 2)[good], axis=0)
    nx, ny = x + float(d[0]), y + float(d[1])
    inside = 0 <= nx < w and 0 <= ny < h
    return Track(nx, ny, bool(inside), float(np.median(fb[good])))

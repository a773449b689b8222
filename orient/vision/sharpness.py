"""Focus measure: how sharp a small window of a frame is (variance of the Laplacian).

Used to bring the polar body into focus with the microscope's focus drive before the
final check (orient/orchestrator/refocus.py). On rendered frames (experiment seed 1,
oocyte 4 trial 2, polar body 3 µm below the working plane) the variance of the
Laplacian of a 9 µm window around the polar body peaks where the polar body is in
focus (34 against 17–25 one or more µm either side), while the CNN's p does not
(0.85 in focus, 0.96 2 µm off), so the Laplacian is the measure within a micrometre of the body's plane.

Which plane holds the body is another matter: farther off, other structure in the window
(the cytoplasm's texture, debris, a pipette coming into focus) dominates the variance of
the Laplacian. On seed 1, oocyte 9 trial 7 (body 7.3 µm below the working plane) the 9 µm
window scored 24 at +6 µm (body 13 µm out, invisible) against 26 in focus, and 14 at 0.
The traced outline's score (polar_body_rim.fit_rim: the dark membrane line around the body,
over the polar map's spread) is the body's own: in focus 1.27–1.57, elsewhere ≤ 1.17 on
oocytes 3 5, 4 2, 7 0, 9 7 (±11 µm swept in 1 µm steps). So `outline_sharpness` finds the
plane (coarse) and `window_sharpness` refines it (fine).
"""

from __future__ import annotations

import cv2
import numpy as np

from orient.vision.polar_body_rim import fit_rim


def outline_sharpness(image: np.ndarray, x_px: float, y_px: float, um_per_px: float) -> float:
    """How sharp the polar body's outline around (x_px, y_px) is: the traced rim's score
    (polar_body_rim.fit_rim), 0 where none can be traced (near the image border)."""
    img = image if image.ndim == 2 else image[..., 0]
    fit = fit_rim(img, x_px, y_px, um_per_px)
    return 0.0 if fit is None or not np.isfinite(fit.score) else float(fit.score)


def window_sharpness(image: np.ndarray, x_px: float, y_px: float, half_size_px: float,
                     smooth_px: float = 1.0) -> float:
    """Variance of the Laplacian of the (lightly smoothed) square window centred at (x_px, y_px).

    The smoothing (Gaussian, `smooth_px`) keeps pixel noise from dominating the measure;
    a window cut by the image border is measured on what lies inside; an empty one gives 0.
    """
    img = image if image.ndim == 2 else image[..., 0]
    h, w = img.shape[:2]
    r = max(2.0, float(half_size_px))
    x0, x1 = max(0, int(round(x_px - r))), min(w, int(round(x_px + r)) + 1)
    y0, y1 = max(0, int(round(y_px - r))), min(h, int(round(y_px + r)) + 1)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return 0.0
    win = img[y0:y1, x0:x1].astype(np.float32)
    if smooth_px > 0:
        win = cv2.GaussianBlur(win, (0, 0), float(smooth_px))
    return float(cv2.Laplacian(win, cv2.CV_32F).var())

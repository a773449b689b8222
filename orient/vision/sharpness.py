"""Focus measure: how sharp a small window of a frame is (variance of the Laplacian).

Used to bring the polar body into focus with the microscope's focus drive before the
final check (orient/orchestrator/refocus.py). On rendered frames (experiment seed 1,
oocyte 4 trial 2, polar body 3 µm below the working plane) the variance of the
Laplacian of a 9 µm window around the polar body peaks where the polar body is in
focus (34 against 17–25 one or more µm either side), while the CNN's p does not
(0.85 in focus, 0.96 2 µm off), so the Laplacian is the measure.
"""

from __future__ import annotations

import cv2
import numpy as np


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

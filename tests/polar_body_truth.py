"""Vision's polar body against the camera's truth, for the vision tests."""

from __future__ import annotations

import math


def tangential_px(x: float, y: float, truth: dict) -> float:
    """(x, y) - the true polar body centre across the zona's radius through it (what turns into orientation error),
    signed, full-resolution px."""
    (tx, ty), z = truth["polar_body_px"], truth["zona"]
    ux, uy = tx - z["cx_px"], ty - z["cy_px"]
    return ((y - ty) * ux - (x - tx) * uy) / math.hypot(ux, uy)

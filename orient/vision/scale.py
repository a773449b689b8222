"""An image's scale estimated from its oocytes' zonae, for images whose calibration is not known.

A mouse oocyte's zona is about ZONA_DIAMETER_UM across (the paper's oocytes, and the emulator's:
radius 54-66 um). The zonae are found at a provisional scale (the zona search accepts semi-axes
of 25-150 um, so a true 0.3-0.7 um/px image is found at 0.5), then the scale is the one that makes
the median zona (a + b, over the oocytes with a cytoplasm inside, else all) that wide, and it is
refined once at that scale.
"""

from __future__ import annotations

import numpy as np

ZONA_DIAMETER_UM = 120.0
PROVISIONAL_UM_PER_PX = 0.3
ROUNDS = 1


def zona_scale(estimates: list, um_per_px: float) -> float | None:
    """um/px making the median zona of `estimates` (pipeline.Estimate, in px) ZONA_DIAMETER_UM across."""
    with_cyto = [e for e in estimates if e.zona is not None and e.cytoplasm is not None]
    use = with_cyto or [e for e in estimates if e.zona is not None]
    if not use:
        return None
    diameter_px = float(np.median([e.zona.a_px + e.zona.b_px for e in use]))
    return ZONA_DIAMETER_UM / diameter_px if diameter_px > 0 else None


def estimate_um_per_px(pipe, image: np.ndarray) -> tuple[float | None, list]:
    """(estimated um/px or None when no zona is found, and the estimates at that scale)."""
    s, ests = PROVISIONAL_UM_PER_PX, []
    for _ in range(ROUNDS):
        ests = pipe.analyze_all(image, s)
        s_new = zona_scale(ests, s)
        if s_new is None:
            return None, ests
        s = s_new
    return s, pipe.analyze_all(image, s)

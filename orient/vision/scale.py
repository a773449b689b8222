"""An image's scale estimated from its oocytes' zonae, for images whose calibration is not known.

A mouse oocyte's zona is about ZONA_DIAMETER_UM across (the paper's oocytes, and the emulator's:
radius 54-66 um). The zonae are found at a provisional scale, then the scale is the one that makes the median zona
(a + b, over the oocytes with a cytoplasm inside, those wholly in view if any, else all) that wide, and the image is analysed at
it. The provisional scale is the first of PROVISIONAL_UM_PER_PX at which a zona with a cytoplasm is
found: the zona fit shrinks towards the cytoplasm when the scale given is too large (seed 0's frame:
right at 0.33-0.38 um/px, 13 % small at 0.42), so the smallest comes first; a small image (crops
~170 px across) shows no zona at 0.3 (its zonae under the search's 25 um semi-axis), hence the others.
"""

from __future__ import annotations

import numpy as np

ZONA_DIAMETER_UM = 120.0
PROVISIONAL_UM_PER_PX = (0.3, 0.5, 0.7)


def zona_scale(estimates: list, um_per_px: float) -> float | None:
    """um/px making the median zona of `estimates` (pipeline.Estimate, in px) ZONA_DIAMETER_UM across."""
    with_cyto = [e for e in estimates if e.zona is not None and e.cytoplasm is not None]
    whole = [e for e in with_cyto if e.zona_in_view]   # a zona cut by the image's edge (or a vignette) fits badly
    use = whole or with_cyto or [e for e in estimates if e.zona is not None]
    if not use:
        return None
    diameter_px = float(np.median([e.zona.a_px + e.zona.b_px for e in use]))
    return ZONA_DIAMETER_UM / diameter_px if diameter_px > 0 else None


def estimate_um_per_px(pipe, image: np.ndarray) -> tuple[float | None, list]:
    """(estimated um/px or None when no zona is found, and the estimates at that scale)."""
    best: tuple[float | None, list] = (None, [])
    for s in PROVISIONAL_UM_PER_PX:
        ests = pipe.analyze_all(image, s)
        s_new = zona_scale(ests, s)
        if s_new is None:
            continue
        if any(e.cytoplasm is not None for e in ests):
            return s_new, pipe.analyze_all(image, s_new)
        if best[0] is None:
            best = (s_new, ests)
    return (best[0], pipe.analyze_all(image, best[0])) if best[0] is not None else (None, [])

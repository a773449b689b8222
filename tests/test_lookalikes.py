"""tests/lookalikes.py (used by studies/lookalike_study.py) reads the world's look-alikes where the renderer draws them."""

from __future__ import annotations

import numpy as np

from lookalikes import lookalikes_px
from rig.emulated import render_frame


def test_lookalikes_are_where_the_frame_shows_them() -> None:
    """Each listed look-alike changes the frame at its position (against the same frame drawn without look-alikes)."""
    seed = next(s for s in range(1_500_000, 1_500_100) if any(
        40 < x < 1256 and 40 < y < 926 for x, y, _ in lookalikes_px(s)))
    with_, _ = render_frame(seed)
    without, _ = render_frame(seed, debris={"lookalikes": 0})
    diff = np.abs(with_.astype(np.int16) - without.astype(np.int16))
    for x, y, _ in lookalikes_px(seed):
        if 40 < x < 1256 and 40 < y < 926:
            ix, iy = int(round(x)), int(round(y))
            assert diff[iy - 3:iy + 4, ix - 3:ix + 4].mean() > 5, (seed, x, y)
            assert diff[iy - 3:iy + 4, ix + 60:ix + 67].mean() < diff[iy - 3:iy + 4, ix - 3:ix + 4].mean()

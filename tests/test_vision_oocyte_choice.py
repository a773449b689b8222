"""The closed loop's zona: of a frame's fits, the first with a cytoplasm inside (a pipette tip never wins)."""

from __future__ import annotations

import math

from orient.vision import zona as zn
from orient.vision.geometry import to_work, work_scale
from orient.vision.pipeline import _oocyte_first


def test_the_oocyte_wins_over_the_pipette_tip_put_first() -> None:
    from rig.emulated import render_frame

    frame, truth = render_frame(0)     # the holding pipette's rounded tip is in view: a zona-like ring
    scale = work_scale(float(truth["um_per_px"]))
    work = to_work(frame, scale)
    std = zn.local_std(work, max(3, round(zn.STD_WINDOW_UM / 0.72) | 1))
    fits = zn.find_zonae(work, std, thorough=True)
    tz = truth["zona"]

    def is_oocyte(f: zn.ZonaFit) -> bool:
        return math.hypot(f.ellipse.cx_px / scale - tz["cx_px"], f.ellipse.cy_px / scale - tz["cy_px"]) < 10

    others = [f for f in fits if not is_oocyte(f)]
    oocyte = [f for f in fits if is_oocyte(f)]
    assert oocyte and others, [f.ellipse for f in fits]
    chosen, is_outer = _oocyte_first(others + oocyte, std)
    assert is_oocyte(chosen) and not is_outer
    assert _oocyte_first(others, std) == (others[0], False)   # none has a cytoplasm: the first, as before

"""The held-zona calibration: the holding pipette tip where the line through the zona's centre meets its contour."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from orient.calibration import ImageCalibration


@pytest.mark.parametrize("angle_deg", [0.0, 40.0, 90.0, 135.0])
def test_holding_tip_is_on_the_contour_level_with_the_centre(angle_deg: float) -> None:
    zona = SimpleNamespace(cx_px=600.0, cy_px=480.0, a_px=192.4, b_px=154.1, angle_deg=angle_deg)
    cal = ImageCalibration.from_held_zona(zona, 0.36)
    el = cal.ellipse_to_bench(zona)
    assert el.implicit(0.0, 0.0) == pytest.approx(1.0, abs=1e-9)   # the bench origin lies on the contour
    assert el.centre_y_um == pytest.approx(0.0, abs=1e-9)
    if angle_deg % 90.0:
        # on a tilted ellipse the leftmost point lies further out than the contour on the centre's line
        half_width = math.hypot(zona.a_px * math.cos(math.radians(angle_deg)), zona.b_px * math.sin(math.radians(angle_deg)))
        assert el.centre_x_um < half_width * 0.36 - 1.0

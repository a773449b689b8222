"""surface_focus: the zona's surface at the search tip's height, and the cut it makes in the axis angles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_emulator.bench.oocyte import rot_axis
from orient.model.geometry import Ellipse
from orient.orchestrator.zona_model import TurnTracker, ZonaShape
from orient.orchestrator.surface_focus import x_on_line
from tests.test_search import Y, in_plane, spheroid, true_radius_um


def test_x_on_line_is_where_the_ellipse_crosses_it() -> None:
    el = Ellipse(10.0, -5.0, 60.0, 50.0, math.radians(35.0))
    for y in (-5.0, 12.0, -40.0):
        for side in (1, -1):
            x = x_on_line(el, y, side)
            c, s = math.cos(el.theta_rad), math.sin(el.theta_rad)
            u, v = (x - 10.0) * c + (y + 5.0) * s, -(x - 10.0) * s + (y + 5.0) * c
            assert (u / 60.0) ** 2 + (v / 50.0) ** 2 == pytest.approx(1.0, abs=1e-9)
            assert (x > x_on_line(el, y, -side)) == (side == 1)
    assert x_on_line(Ellipse.circle(30.0), 0.0) == pytest.approx(30.0)
    assert x_on_line(Ellipse.circle(30.0), 31.0) is None          # the line misses it


@pytest.mark.parametrize("tilt_deg", [70.0, 80.0, 88.0])
@pytest.mark.parametrize("chi_deg", [-50.0, 40.0])
def test_a_surface_seen_a_little_wide_cuts_the_far_radii_and_keeps_the_true_one(tilt_deg: float, chi_deg: float) -> None:
    """The long axis near the vertical (1 4 of seed 1): the set allows every angle a' does, and the bound along
    the tip is wide. A section seen 0.7 µm narrower to 0.8 µm wider than the truth keeps the true radius inside."""
    a, b = 64.6, 54.3
    rot = rot_axis(np.array([0.0, 0.0, 1.0]), math.radians(20.0)) @ rot_axis(Y, math.radians(-tilt_deg))
    shape_m = spheroid(a, b, rot)
    el = in_plane(shape_m)
    zona = ZonaShape(a - 0.5, a + 0.5, el.semi_minor_um)     # a known from the first search (its sweep's fit)
    chi = math.radians(chi_deg)
    r_true = true_radius_um(shape_m, chi)
    for seen_off_um in (-0.7, 0.0, 0.8):
        tracker = TurnTracker(el, zona, 0.25, math.pi / 2)
        lo0, hi0 = tracker.bounds(el, zona, chi, None)
        assert lo0 - 0.2 <= r_true <= hi0 + 1e-6
        tracker.within_surface(zona, chi, r_true + seen_off_um, 1.0)
        lo1, hi1 = tracker.bounds(el, zona, chi, None)
        assert r_true <= hi1 + 1e-6, (seen_off_um, lo1, r_true, hi1)    # safety: never deeper than planned
        assert hi1 <= hi0 + 1e-9
        if seen_off_um <= 0.0:      # the tip now at most the tolerance and a's range short (6.6 µm before at 70°)
            assert hi1 - r_true <= 2.0, (seen_off_um, hi0 - r_true, hi1 - r_true)
    tracker = TurnTracker(el, zona, 0.25, math.pi / 2)
    alive = tracker.alive.copy()
    assert not tracker.within_surface(zona, chi, 10.0, 1.0)      # nothing agrees: the set is left as it was
    assert (tracker.alive == alive).all()

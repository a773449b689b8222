"""Orientation about the zona centre: degrees counter-clockwise from 3 o'clock, and o'clock."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from orient.vision.orientation import deg_to_oclock, oclock_to_deg, orientation_rad


@pytest.mark.parametrize("dx,dy,deg,oclock", [(10, 0, 0, 3), (0, -10, 90, 12), (-10, 0, 180, 9), (0, 10, 270, 6)])
def test_cardinal_directions(dx: float, dy: float, deg: float, oclock: float) -> None:
    a = math.degrees(orientation_rad(100 + dx, 50 + dy, 100, 50))
    assert a == pytest.approx(deg)
    assert deg_to_oclock(a) == pytest.approx(oclock)


@given(st.floats(0.0, 359.999))
def test_oclock_round_trip(deg: float) -> None:
    assert oclock_to_deg(deg_to_oclock(deg)) == pytest.approx(deg, abs=1e-6)


def test_matches_the_emulator_convention() -> None:
    from rig.emulated import render_frame

    for seed in range(4):
        _, truth = render_frame(seed, polar_body={"elevation_deg": 0.0})
        x, y = truth["polar_body_px"]
        z = truth["zona"]
        ours = math.degrees(orientation_rad(x, y, z["cx_px"], z["cy_px"]))
        diff = (ours - truth["orientation_deg"] + 180) % 360 - 180
        assert abs(diff) < 1.0

"""In-plane orientation: the polar body's angle about the zona centre, in radians, degrees and o'clock.

Convention: the image's y axis points down, angles here are the usual mathematical ones
with y up, measured counter-clockwise from 3 o'clock: 0 deg = 3 o'clock, 90 deg = 12
o'clock, 180 deg = 9 o'clock (the holding pipette), 270 deg = 6 o'clock.
"""

from __future__ import annotations

import math


def orientation_rad(pb_x_px: float, pb_y_px: float, cx_px: float, cy_px: float) -> float:
    """Angle of the polar body about the centre, counter-clockwise from 3 o'clock, in [0, 2 pi)."""
    return math.atan2(-(pb_y_px - cy_px), pb_x_px - cx_px) % (2 * math.pi)


def deg_to_oclock(angle_deg: float) -> float:
    """Degrees (counter-clockwise from 3 o'clock) to o'clock in (0, 12]: 90 deg -> 12, 0 deg -> 3."""
    h = (3.0 - angle_deg / 30.0) % 12.0
    return 12.0 if h < 1e-9 else h


def oclock_to_deg(oclock: float) -> float:
    """O'clock to degrees counter-clockwise from 3 o'clock, in [0, 360)."""
    return ((3.0 - oclock) * 30.0) % 360.0

"""Between cycles: straight moves clear of the zona in place of the arc's waypoints (cycle.shortcut_path_um)."""

from __future__ import annotations

import math

from orient.model.geometry import Ellipse, depth_inside_um
from orient.orchestrator.cycle import clear_segment, shortcut_path_um

ZONA = Ellipse(100.0, 0.0, 45.0, 40.0, 0.0)


def _arc(r_um: float, from_deg: float, to_deg: float, step_deg: float = 10.0) -> list[tuple[float, float]]:
    n = max(1, int(math.ceil(abs(to_deg - from_deg) / step_deg)))
    return [(100.0 + r_um * math.cos(math.radians(from_deg + (to_deg - from_deg) * i / n)),
             r_um * math.sin(math.radians(from_deg + (to_deg - from_deg) * i / n))) for i in range(n + 1)]


def test_a_segment_is_clear_only_outside_the_margin_and_off_the_holding_side() -> None:
    assert clear_segment(ZONA, (160.0, 0.0), (151.96, 30.0), 10.0)       # a 30° chord at r 60: 13 µm clear
    assert not clear_segment(ZONA, (160.0, 0.0), (100.0, 60.0), 10.0)    # a quarter's chord cuts in
    assert not clear_segment(ZONA, (160.0, 0.0), (100.0, 48.0), 10.0)    # ends 8 µm off b
    assert not clear_segment(ZONA, (142.0, 0.0), (160.0, 0.0), 10.0)    # starts in contact
    assert not clear_segment(ZONA, (100.0, 60.0), (40.0, 0.0), 10.0)     # to 9 o'clock: the holding pipette's side


def test_the_path_keeps_the_retract_and_the_approach_and_stays_clear() -> None:
    tip = (144.0, -5.0)                                   # in contact, 3 o'clock
    waypoints = [(160.0, -5.0)] + _arc(60.0, -5.0, -75.0) + [(112.0, -52.0)]
    path = shortcut_path_um(ZONA, tip, waypoints, 10.0)
    assert path[0] == waypoints[0] and path[-1] == waypoints[-1]
    assert len(path) < len(waypoints)
    here = path[0]
    for p in path[1:]:
        assert clear_segment(ZONA, here, p, 10.0)
        here = p
    assert all(depth_inside_um(ZONA, *p)[0] < -10.0 for p in path)


def test_from_outside_the_retract_is_left_out_and_nothing_clear_keeps_the_plan() -> None:
    out = (175.0, 0.0)                                    # the search's hand-over: already well outside
    waypoints = [(160.0, -1.0)] + _arc(60.0, -1.0, -40.0) + [(140.0, -40.0)]
    path = shortcut_path_um(ZONA, out, waypoints, 10.0)
    assert path[0] != waypoints[0] and path[-1] == waypoints[-1]
    # a margin no chord can keep: every waypoint as planned
    assert shortcut_path_um(ZONA, (144.0, -5.0), waypoints, 100.0) == waypoints

"""The turn check (orient/orchestrator/turn_check.py): a polar body reading that does not turn with the zona."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

from orient.model.geometry import Ellipse
from orient.orchestrator.api import run_emulated
from orient.orchestrator.context import Observation, RunContext
from orient.orchestrator.turn_check import axis_turn_rad, false_across_cycles, false_polar_body
from orient.orchestrator.settings import RunSettings
from rig.emulated import TruthVision

ROOT = Path(__file__).resolve().parents[1]
EDGE_UM = 7.0
# an elliptical oocyte (e 0.2) whose polar body starts far out of focus (35° elevation)
SCENARIO = {"oocyte": {"ellipticity": 0.2, "major_axis_deg": 40.0},
            "polar_body": {"azimuth_deg": -120.0, "elevation_deg": 35.0}}


class StaticFalseVision(TruthVision):
    """The bench's truth (the polar body seen out to `EDGE_UM` of defocus, as tests/test_search.py's EdgeVision),
    but while the true polar body is out of sight a static "polar body" (debris, p 0.9) inside the zona at `angle_deg` (image frame, ccw from 3 o'clock), fixed where the first frame's zona put it."""

    def __init__(self, bench, angle_deg: float = 170.0) -> None:
        super().__init__(bench)
        self.angle_rad = math.radians(angle_deg)
        self.false_px: tuple[float, float] | None = None
        self.false_frames = 0

    def estimate(self, image, um_per_px):
        est = super().estimate(image, um_per_px)
        t = self.last or {}
        pb = t.get("polar_body_px")
        dz = abs(float(t.get("polar_body_defocus_um", 99.0)))
        seen = pb is not None and dz <= EDGE_UM          # the CNN sees a blurred polar body out to ~7 µm
        p = 0.33 + 0.67 * (1.0 - dz / EDGE_UM)
        est.polar_body = SimpleNamespace(x_px=pb[0], y_px=pb[1], p=p) if seen else None
        est.best_p = p if seen else 0.9
        z = est.zona
        if z is not None and self.false_px is None:
            r = 0.6 * z.b_px
            self.false_px = (z.cx_px + r * math.cos(self.angle_rad), z.cy_px - r * math.sin(self.angle_rad))
        if z is not None and est.polar_body is None:
            est.polar_body = SimpleNamespace(x_px=self.false_px[0], y_px=self.false_px[1], p=0.9)
            self.false_frames += 1
        return est


def obs(theta_deg: float, orientation_deg: float, e: float = 0.2) -> Observation:
    el = Ellipse(0.0, 0.0, 50.0, 50.0 * (1.0 - e), math.radians(theta_deg))
    return Observation(0.0, el, math.radians(orientation_deg), (0.0, 0.0))


def test_the_zona_axis_turn_is_taken_mod_180_in_the_cycles_direction() -> None:
    a, b = obs(170.0, 0.0).ellipse, obs(-175.0, 0.0).ellipse
    assert math.degrees(axis_turn_rad(a, b, +1)) == pytest_approx(15.0)
    assert math.degrees(axis_turn_rad(a, b, -1)) == pytest_approx(-15.0)


def pytest_approx(x: float):
    import pytest

    return pytest.approx(x, abs=1e-9)


def test_a_reading_that_does_not_follow_the_zona_is_false_only_past_the_thresholds() -> None:
    ctx = RunContext(None, None, None, 0.0)
    start = obs(30.0, 170.0)
    assert false_polar_body(ctx, start, obs(40.0, 170.0), +1)          # zona 10°, reading 0°
    assert false_polar_body(ctx, start, obs(40.0, 165.0), +1)          # ... or the other way
    assert not false_polar_body(ctx, start, obs(40.0, 179.0), +1)      # it follows (within half the turn)
    assert not false_polar_body(ctx, start, obs(35.0, 170.0), +1)      # the zona turned less than 8°
    assert not false_polar_body(ctx, obs(30.0, 170.0, e=0.05), obs(40.0, 170.0, e=0.05), +1)  # nearly round
    ctx.settings = ctx.settings.merged({"turn_check": {"enabled": False}})
    assert not false_polar_body(ctx, start, obs(40.0, 170.0), +1)


def test_the_check_across_cycles_adds_the_zona_turn_up_while_the_reading_stays() -> None:
    ctx = RunContext(None, None, None, 0.0)
    assert false_across_cycles(ctx, obs(30.0, 25.0, e=0.03)) is None       # anchored here
    assert false_across_cycles(ctx, obs(40.0, 26.0, e=0.03)) is None       # 10°: not yet enough to tell
    turn = false_across_cycles(ctx, obs(55.0, 24.0, e=0.03))               # 25° on a reading that stayed
    assert turn is not None and math.degrees(turn) == pytest_approx(25.0)


def test_the_check_across_cycles_passes_a_reading_that_follows_and_starts_again_from_it() -> None:
    ctx = RunContext(None, None, None, 0.0)
    false_across_cycles(ctx, obs(30.0, 100.0))
    assert false_across_cycles(ctx, obs(55.0, 124.0)) is None              # it followed: a polar body
    assert false_across_cycles(ctx, obs(60.0, 129.0)) is None              # anchored again there: 5°
    assert false_across_cycles(ctx, obs(70.0, 129.0 + 40.0)) is None       # turned 40° on 10°: another object
    assert false_across_cycles(ctx, obs(30.0, 25.0, e=0.01)) is None       # round: the check cannot tell
    assert ctx.state.turn_check.anchor is None
    ctx.settings = ctx.settings.merged({"turn_check": {"enabled": False}})
    false_across_cycles(ctx, obs(30.0, 25.0))
    assert false_across_cycles(ctx, obs(60.0, 25.0)) is None


def test_a_static_false_polar_body_on_an_elliptical_oocyte_is_not_taken_for_slip() -> None:
    """While the true polar body is out of focus, vision reports a static one: the cycle measured no turn and
    ended "the pipette slips" (experiment trials 4 4, 1 4, 12 3), the tip digging in on a contour the oocyte had
    left. With the check the reading is rejected once the zona has turned 8°, and the out-of-plane search finds
    the real one."""
    runs = {on: run_emulated(3, scenario=SCENARIO, estimator=StaticFalseVision,
                             settings=RunSettings.from_dict({"turn_check": {"enabled": on}})) for on in (True, False)}
    on, off = runs[True], runs[False]
    assert on["false_polar_bodies"]["count"] >= 1
    assert "out_of_plane_search" in on["states"]
    assert on["reached"] and on["fault"] is None and on["truth"]["final_error_deg"] < 1.0
    assert off["false_polar_bodies"]["count"] == 0
    assert not off["reached"] and "the pipette slips" in off["not_reached_reason"]

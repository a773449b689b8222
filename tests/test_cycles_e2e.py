"""In-plane cycles on the hard scenarios (issue 6), with the bench's truth standing in for vision.

soft_slippery.toml: E 6 kPa, μI 0.17, μH 0.21 against the literature's 15 kPa, 0.2, 0.15 and a
holding bore of 11.9 µm (the model: 10): the turn needs ~3–3.5 µm true indentation, so it turns
only in the window α ≈ 50–75° of each cycle. high_ellipticity.toml: e = 0.2, major axis at 40°.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from orient.orchestrator import run_emulated
from orient.orchestrator.cycle import grip_limit_rad, learnt_parameters
from orient.orchestrator.tuning import RUN_PARAMETERS
from orient.orchestrator.settings import RunSettings
from rig.emulated import TruthVision

SCENARIOS = Path(__file__).resolve().parents[1] / "firmware_emulator" / "scenarios"


@pytest.mark.parametrize("scenario", ["soft_slippery.toml", "high_ellipticity.toml"])
def test_lqr_turns_a_hard_oocyte_within_1_degree_and_4_um(scenario: str) -> None:
    s = run_emulated(5, scenario=str(SCENARIOS / scenario), controller="lqr", estimator=TruthVision)
    assert s["fault"] is None and s["reached"], s["not_reached_reason"]
    assert s["truth"]["final_error_deg"] < 1.0
    assert s["truth"]["max_deformation_um"] < 4.0
    assert s["safety_refusals"] == []
    # 16 s: with the mechanics estimate (issue 19) soft_slippery takes 15.7 s (10 cycles, true max 3.61 µm), without
    # it 13.5 s (9 cycles, 3.78 µm): the estimate's first pushes sit under the ceiling the learnt gain pushed at
    assert s["sim_time_s"] < 16.0


def test_the_cycle_ends_before_the_cone_lies_flat_on_the_zona() -> None:
    lam = RUN_PARAMETERS.pipettes.tip_half_apex_angle_rad
    assert grip_limit_rad(RUN_PARAMETERS) == pytest.approx(1.5707963267948966 - lam - 0.08726646259971647)


def test_a_learnt_gain_cuts_the_start_budget_to_what_fits_under_the_ceiling() -> None:
    from orient.orchestrator.context import RunContext

    ctx = RunContext(None, None, None, 0.0, params=RUN_PARAMETERS, controller_kind="lqr")
    ctx.state.slip.indentation_gain = 2.5
    p = learnt_parameters(ctx)
    assert p.planning.start_indentation_max_um == pytest.approx(RUN_PARAMETERS.limits.ceiling_um / 2.5)
    ctx.controller_kind = "none"
    assert learnt_parameters(ctx) is RUN_PARAMETERS


class StuckPolarBody:
    """The truth's zona, but the polar body held where it was first seen: a false or stuck detection
    (experiment trial 4 4: the CNN reported a polar body that was out of view and did not move)."""

    def __init__(self, bench) -> None:
        self.inner = TruthVision(bench)
        self.pb = None

    def estimate(self, image, um_per_px: float):
        est = self.inner.estimate(image, um_per_px)
        if self.pb is None:
            self.pb = est.polar_body
        est.polar_body = self.pb
        return est


def test_a_polar_body_that_does_not_follow_the_zona_does_not_drive_the_tip_into_it() -> None:
    """The tip is planned on the start contour turned by the polar body's turn: with the reading stuck,
    that contour stays while the oocyte (e = 0.2) turns under the tip. Bounded by the zona as seen, the
    true indentation stays near the commanded d' (without the bound: 7.3 µm true at d' ≤ 3.5 µm; with it 3.9).
    The bound alone is tested with the turn check off; with it on (turn_check.py) the stuck reading is
    rejected once the zona has turned 8°, and as this double never shows another polar body the
    out-of-plane search cannot find one (a fault, with the tip within the same bound)."""
    path = str(SCENARIOS / "high_ellipticity.toml")
    s = run_emulated(5, scenario=path, controller="lqr", estimator=StuckPolarBody,
                     settings=RunSettings.from_dict({"turn_check": {"enabled": False}}))
    assert s["fault"] is None and s["safety_refusals"] == []
    assert s["depth_bounded"]["steps"] > 0
    assert s["truth"]["max_deformation_um"] < RUN_PARAMETERS.limits.ceiling_um + 0.5
    checked = run_emulated(5, scenario=path, controller="lqr", estimator=StuckPolarBody)
    assert checked["false_polar_bodies"]["count"] == 1 and checked["safety_refusals"] == []
    assert checked["truth"]["max_deformation_um"] < RUN_PARAMETERS.limits.ceiling_um + 0.5


def test_the_tip_is_pulled_out_to_d_prime_inside_the_zona_as_seen_and_left_where_the_plan_agrees() -> None:
    from orient.model.geometry import Ellipse, depth_inside_um
    from orient.orchestrator.cycle import within_seen_zona
    from orient.planning.path import tip_position_um

    seen = Ellipse(10.0, -4.0, 70.0, 56.0, 0.6)
    deep = tip_position_um(seen, 0.9, 7.0)
    p, pulled = within_seen_zona(deep, seen, 3.5, 0.15)
    assert pulled == pytest.approx(7.0 - 3.65, abs=0.05)
    assert depth_inside_um(seen, *p)[0] == pytest.approx(3.65, abs=0.05)
    near = tip_position_um(seen, 0.9, 3.6)
    assert within_seen_zona(near, seen, 3.5, 0.15) == (near, 0.0)


class BackGlitches:
    """The truth, but every `EVERY`th frame while the oocyte turns shows the polar body `BACK_DEG` behind
    the last frame's reading (about the zona's centre): a fresh detection that lands off the polar body
    for one frame (experiment 020e9d3, trial 4 4: 12 px off, 3.7° behind, d' up to 3.47 µm, 4.03 µm true)."""

    EVERY, BACK_DEG = 9, 3.0

    def __init__(self, bench) -> None:
        self.inner = TruthVision(bench)
        self.n = 0
        self.last: tuple[float, float] | None = None      # the last frame's (angle, turn since the one before)
        self.glitches = 0

    def estimate(self, image, um_per_px: float):
        import math

        est = self.inner.estimate(image, um_per_px)
        if est.zona is None or est.polar_body is None:
            self.last = None
            return est
        cx, cy = est.zona.cx_px, est.zona.cy_px
        dx, dy = est.polar_body.x_px - cx, est.polar_body.y_px - cy
        angle = math.atan2(dy, dx)
        self.n += 1
        if self.last is not None and abs(self.last[1]) > math.radians(0.3) and self.n % self.EVERY == 0:
            back = angle - math.copysign(math.radians(self.BACK_DEG), self.last[1]) - (angle - self.last[0])
            r = math.hypot(dx, dy)
            est.polar_body.x_px, est.polar_body.y_px = cx + r * math.cos(back), cy + r * math.sin(back)
            self.glitches += 1
            return est              # the glitch is not remembered: the next frame is the truth again
        turn = 0.0 if self.last is None else math.remainder(angle - self.last[0], 2 * math.pi)
        self.last = (angle, turn)
        return est


def test_a_frame_that_jumps_back_is_not_taken_for_lag() -> None:
    """A frame whose polar body sits a few degrees behind the last one while the tip pushes on is a glitch
    of vision: held (`glitch_back_rad`), it leaves d' where it was; given to the LQR (None: as before),
    the lag it implies drives d' up."""
    held, seen = [], []
    for glitch_back_rad, doubles in ((math.radians(1.5), held), (None, seen)):
        def factory(bench):
            doubles.append(BackGlitches(bench))
            return doubles[-1]
        s = run_emulated(5, controller="lqr", estimator=factory,
                         settings=RunSettings.from_dict({"cycle": {"glitch_back_rad": glitch_back_rad}}))
        assert s["fault"] is None and s["reached"], s["not_reached_reason"]
        assert doubles[0].glitches >= 2
        assert s["glitch_frames"] == (doubles[0].glitches if glitch_back_rad is not None else 0)
        doubles.append(s)
    assert held[1]["max_deformation_um"] < seen[1]["max_deformation_um"]
    assert held[1]["truth"]["max_deformation_um"] < 4.0

"""The settled final check (orient/orchestrator/settle.py) on the emulated rig, with the truth stand-in for vision."""

from __future__ import annotations

import math

import pytest

from orient.control import make_controller
from orient.orchestrator import RunContext
from orient.orchestrator import steps as st
from orient.orchestrator.settle import settled_verdict
from rig.emulated import TruthVision, open_emulated_rig

SEED = 6  # polar body in focus at the start


@pytest.fixture(scope="module")
def held():
    with open_emulated_rig(SEED) as bench:
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), 0.0)
        st.step_idle(ctx)
        theta = st.observe(ctx).orientation_rad
        assert theta is not None
        yield ctx, theta


@pytest.mark.parametrize("offset_deg,direction,event", [
    (0.3, +1, "reached"),            # within tolerance once settled
    (-0.3, -1, "reached"),
    (5.0, +1, None),                 # short of the target: keep turning the same way
    (-5.0, -1, None),
    (-5.0, +1, "cycle_used_up"),     # past the target: end the cycle, the next turns back
    (5.0, -1, "cycle_used_up"),
])
def test_decides_on_the_settled_rest(held, offset_deg: float, direction: int, event: str | None) -> None:
    ctx, theta = held
    ctx.target_rad = st.wrap(theta + math.radians(offset_deg))
    t0, checks = ctx.clock.now(), ctx.settle_checks
    got, obs, rest = settled_verdict(ctx, direction)
    assert got == event
    assert obs is not None and obs.orientation_rad is not None
    assert math.degrees(rest) == pytest.approx(offset_deg * direction, abs=0.1)
    assert ctx.settle_checks == checks + 1
    # costs the settle time and a few frames (30 frames/s), not seconds
    assert ctx.clock.now() - t0 <= ctx.final_settle_s + (ctx.final_settle_frames + 1) / 30.0 + 1e-6


class DropsOneFrame:
    """The truth stand-in for vision, without the polar body on its `drop`-th estimate from now (vision's noise)."""

    def __init__(self, inner: TruthVision, drop: int) -> None:
        self.inner, self.calls, self.drop = inner, 0, drop

    def estimate(self, image, um_per_px):
        est = self.inner.estimate(image, um_per_px)
        self.calls += 1
        if self.calls == self.drop:
            est.polar_body = None
        return est


@pytest.mark.parametrize("drop", [1, 2, 3])
def test_one_frame_without_the_polar_body_is_not_a_lost_one(held, drop: int) -> None:
    ctx, theta = held
    truth_vision = ctx.estimator
    ctx.estimator = DropsOneFrame(truth_vision, drop)
    try:
        ctx.target_rad = theta
        got, obs, rest = settled_verdict(ctx, +1)
    finally:
        ctx.estimator = truth_vision
    assert got == "reached" and obs is not None and abs(math.degrees(rest)) < 0.1


def test_no_frame_with_the_polar_body_is_lost(held) -> None:
    ctx, theta = held

    class Blind:
        def estimate(self, image, um_per_px):
            est = truth_vision.estimate(image, um_per_px)
            est.polar_body = None
            return est

    truth_vision = ctx.estimator
    ctx.estimator = Blind()
    try:
        got, obs, _ = settled_verdict(ctx, +1)
    finally:
        ctx.estimator = truth_vision
    assert got == "lost" and obs is None

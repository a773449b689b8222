"""The settled final check (orient/orchestrator/settle.py) on the emulated rig, with the truth stand-in for vision."""

from __future__ import annotations

import math

import pytest

from orient.control import make_controller
from orient.orchestrator import RunContext
from orient.orchestrator import primitives as pr
from orient.orchestrator import steps as st
from orient.orchestrator.context import OrchestratorError, wrap
from orient.orchestrator.settle import settled_verdict
from rig.emulated import TruthVision, open_emulated_rig

SEED = 6  # polar body in focus at the start


@pytest.fixture(scope="module")
def held():
    """A bench without a focus drive: the check in the working plane (the refocused one below)."""
    with open_emulated_rig(SEED, device_options={"stage": {"focus_fitted": False}}) as bench:
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), 0.0)
        st.step_idle(ctx)
        theta = pr.observe(ctx).orientation_rad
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
    ctx.target_rad = wrap(theta + math.radians(offset_deg))
    t0, checks = ctx.clock.now(), ctx.state.slip.settle_checks
    got, obs, rest = settled_verdict(ctx, direction)
    assert got == event
    assert obs is not None and obs.orientation_rad is not None
    assert math.degrees(rest) == pytest.approx(offset_deg * direction, abs=0.1)
    assert ctx.state.slip.settle_checks == checks + 1
    # costs the settle time and a few frames (30 frames/s), not seconds
    assert ctx.clock.now() - t0 <= ctx.settings.settle.hold_s + (ctx.settings.settle.frames + 1) / 30.0 + 1e-6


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


# ------------------------------------------------------------ with a focus drive (refocus.py)

ELEVATED = {"polar_body": {"elevation_deg": 4.0}, "camera": {"focus_offset_um": 0.0}}


@pytest.fixture(scope="module")
def held_focus():
    with open_emulated_rig(SEED, ELEVATED) as bench:
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), 0.0)
        st.step_idle(ctx)
        obs = pr.observe(ctx)
        assert obs.orientation_rad is not None and ctx.rig.stage.has_focus
        yield ctx, obs.orientation_rad, bench


@pytest.mark.parametrize("offset_deg,direction,event", [(0.3, +1, "reached"), (5.0, +1, None),
                                                        (-5.0, +1, "cycle_used_up")])
def test_with_a_focus_drive_the_check_is_read_in_focus_and_the_focus_comes_back(
        held_focus, offset_deg: float, direction: int, event: str | None) -> None:
    ctx, theta, bench = held_focus
    working_um = ctx.rig.stage.focus_um()
    dz_um = bench.truth()["polar_body_defocus_um"]
    ctx.target_rad = wrap(theta + math.radians(offset_deg))
    t0, n = ctx.clock.now(), len(ctx.state.refocus_offsets_um)
    got, obs, rest = settled_verdict(ctx, direction)
    assert got == event and obs is not None
    assert math.degrees(rest) == pytest.approx(offset_deg * direction, abs=0.1)
    # the sweep found the polar body's plane, and the focus is back in the working plane
    assert len(ctx.state.refocus_offsets_um) == n + 1
    assert ctx.state.refocus_offsets_um[-1] == pytest.approx(dz_um, abs=0.5)   # the measure peaks within ~0.4 µm
    assert ctx.rig.stage.focus_um() == pytest.approx(working_um)
    assert bench.truth()["polar_body_defocus_um"] == pytest.approx(dz_um, abs=0.01)   # the oocyte settles a little
    # the sweep's cost: some 20 frames and focus moves of 1 µm, about a second of bench time
    assert ctx.clock.now() - t0 < 2.0


def test_refocus_can_be_turned_off(held_focus) -> None:
    ctx, theta, bench = held_focus
    ctx.target_rad = theta
    ctx.settings = ctx.settings.merged({"refocus": {"enabled": False}})
    try:
        n = len(ctx.state.refocus_offsets_um)
        got, _, _ = settled_verdict(ctx, +1)
    finally:
        ctx.settings = ctx.settings.merged({"refocus": {"enabled": True}})
    assert got == "reached" and len(ctx.state.refocus_offsets_um) == n


# a polar body farther off the working plane than the coarse sweep's ±refocus_span_um
FAR = {"polar_body": {"elevation_deg": 7.5}, "camera": {"focus_offset_um": 0.0}}


@pytest.mark.parametrize("reach_um", [10.0, 5.0])
def test_a_body_beyond_the_span_is_followed_outward_until_its_sharpness_peaks(reach_um: float) -> None:
    """Seed 1's oocytes 7 0 and 9 7 (bodies 5.9 and 7.3 µm below): the ±5 µm sweep's best was its
    edge and the check stayed in the working plane. Following the edge outward finds the body's
    plane (its outline's score peaks there); without it (reach = span) the focus stays. Vision is
    the real pipeline: the truth stand-in shows no body that far out of focus."""
    from orient.vision.pipeline import VisionPipeline

    with open_emulated_rig(SEED, FAR) as bench:
        ctx = RunContext(bench.rig, VisionPipeline(), make_controller("lqr"), 0.0)
        ctx.settings = ctx.settings.merged({"refocus": {"reach_um": reach_um}})
        st.step_idle(ctx)
        theta = pr.observe(ctx).orientation_rad
        working_um = ctx.rig.stage.focus_um()
        dz_um = bench.truth()["polar_body_defocus_um"]
        assert abs(dz_um) > ctx.settings.refocus.span_um + 0.5          # beyond the coarse sweep
        assert theta is not None
        ctx.target_rad = wrap(theta + math.radians(0.3))
        _, obs, _ = settled_verdict(ctx, +1)
        assert obs is not None
        assert ctx.rig.stage.focus_um() == pytest.approx(working_um)
        if reach_um > abs(dz_um):
            assert ctx.state.refocus_offsets_um == [pytest.approx(dz_um, abs=0.5)]
        else:
            assert ctx.state.refocus_offsets_um == [0.0]

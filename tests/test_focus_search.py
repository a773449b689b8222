"""The focus sweep before the out-of-plane search (orient/orchestrator/focus_search.py): which way is short."""

from __future__ import annotations

import math

import pytest

from orient.control import make_controller
from orient.orchestrator import RunContext
from orient.orchestrator import primitives as pr
from orient.orchestrator import steps as st
from orient.orchestrator.context import OrchestratorError, wrap
from orient.orchestrator.focus_search import (best_find, first_way, order_search_directions, short_way_first,
                                              turn_to_plane_rad)
from orient.orchestrator.settings import RunSettings


@pytest.mark.parametrize("x_um,z_um,way", [
    (20.0, 10.0, -1),    # 3 o'clock side above: −1 (the tip moves down there) brings it down to the plane
    (20.0, -10.0, +1),   # below: +1 brings it up
    (-20.0, 10.0, +1),   # 9 o'clock side above: +1 turns that side down
    (-20.0, -10.0, -1),
    (5.0, 40.0, -1),     # near the top: a little to the 3 o'clock side, −1 (83° against 97°)
    (-5.0, 40.0, +1),
])
def test_the_short_way_about_y(x_um: float, z_um: float, way: int) -> None:
    assert short_way_first(x_um, z_um) == way
    # the turn each way to the focal plane (χ → 0 or π; −1 turns χ down): the chosen one is the smaller
    chi = math.atan2(z_um, x_um)
    turn = {-1: chi % math.pi, +1: (-chi) % math.pi}
    assert turn[way] <= turn[-way]
    assert turn_to_plane_rad(x_um, z_um) == pytest.approx(turn)


def test_the_order_changes_only_for_a_clear_gain() -> None:
    """A body near the vertical is ~90° either way: the default (−1) stays first (seed 1, trials 10 1 and
    10 2, x_pb −7 and −0.3 µm: +1 first, the search stalled both ways or the run ended 92° off)."""
    assert first_way(23.7, -12.0, -1) == +1      # trial 3 2: 27° against 153°
    assert first_way(-7.1, 44.0, -1) == -1       # trial 10 1: 99° against 81°
    assert first_way(-0.3, 48.0, -1) == -1
    assert first_way(17.0, 36.0, -1) == -1       # the short way is the default anyway
    assert first_way(17.0, 36.0, +1) == -1


def test_a_find_needs_a_neighbouring_plane_to_agree() -> None:
    lone = {8.0: (0.99, (10.0, 5.0)), -20.0: (0.7, (40.0, 0.0))}
    assert best_find(lone) is None
    finds = {8.0: (0.9, (10.0, 5.0)), 12.0: (0.95, (11.0, 5.5)), -20.0: (0.99, (40.0, 0.0)),
             -24.0: (0.6, (60.0, 30.0))}   # the surest plane's neighbour found something else
    z, at, p = best_find(finds)
    assert (z, at, p) == (12.0, (11.0, 5.5), 0.95)


def _pipeline():
    try:
        from orient.vision.pipeline import VisionPipeline

        return VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})")


def _trial(oocyte: int, trial: int):
    from orient.experiment.design import draw_design

    design = draw_design(1)
    return design, next(t for t in design.trials if (t.oocyte, t.trial) == (oocyte, trial))


def _true_short_way(truth: dict) -> tuple[int, float, float]:
    pb, c = truth["polar_body_um"], truth["oocyte_centre_um"]
    dx, dz = pb[0] - c[0], pb[2] - c[2]
    return short_way_first(dx, dz), dx, dz


def test_the_sweep_finds_the_body_below_and_puts_the_short_way_first() -> None:
    """Experiment seed 1, oocyte 3 trial 2: the polar body 13° below the equator on the 3 o'clock side;
    the search's default first way (−1) turned ~150° the long way round (28 s). The sweep finds it
    below (as the truth has it, ~11 µm), puts +1 first, leaves the focus and the view as they were."""
    from rig.emulated import open_emulated_rig

    estimator = _pipeline()
    _, trial = _trial(3, 2)
    with open_emulated_rig(trial.seed, trial.scenario) as bench:
        ctx = RunContext(bench.rig, estimator, make_controller("lqr"), math.pi / 2)
        st.step_idle(ctx)
        obs = pr.observe(ctx)
        assert obs.ellipse is not None and obs.orientation_rad is None    # out of focus: a search is due
        working_um = ctx.rig.stage.focus_um()
        way, dx, dz = _true_short_way(bench.truth())
        assert way == +1 and dz < -8.0 and dx > 15.0
        order_search_directions(ctx)
        got = ctx.state.search.focus_sweep_result
        assert got is not None and got["found"]
        assert got["z_pb_um"] == pytest.approx(dz, abs=4.0) and got["x_pb_um"] == pytest.approx(dx, abs=3.0)
        assert ctx.state.search.directions == (+1, -1)
        assert ctx.rig.stage.focus_um() == pytest.approx(working_um)
        assert ctx.state.observation is obs
        assert bench.truth()["polar_body_defocus_um"] == pytest.approx(dz, abs=0.5)   # nothing moved


def test_the_run_turns_the_short_way_and_is_done_in_time() -> None:
    """The whole run of that trial: the search goes +1 first and takes ~8 s (sweep included), not 28 s."""
    from orient.orchestrator import run_emulated

    _pipeline()
    design, trial = _trial(3, 2)

    class Searches:
        def __init__(self) -> None:
            self.events: list[tuple[float, str]] = []

        def on_state(self, t_s: float, state: str, reason: str | None = None) -> None:
            self.events.append((t_s, state))

    seen = Searches()
    s = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad,
                     observers=[seen])
    assert s["focus_search"]["found"] and s["focus_search"]["first_way"] == +1
    events = seen.events + [(s["sim_time_s"], "end")]
    search_s = sum(t1 - t0 for (t0, a), (t1, _) in zip(events, events[1:]) if a == "out_of_plane_search")
    assert search_s < 12.0
    assert s["reached"] and s["fault"] is None and s["sim_time_s"] < 20.0
    assert s["truth"]["final_error_deg"] < 1.0 and s["truth"]["max_deformation_um"] < 4.0


def test_a_rig_without_a_focus_drive_keeps_the_order() -> None:
    """No focus drive: no sweep, no frame, the search's default order (−1 first)."""
    from rig.emulated import open_emulated_rig

    estimator = _pipeline()
    _, trial = _trial(3, 2)
    with open_emulated_rig(trial.seed, trial.scenario, device_options={"stage": {"focus_fitted": False}}) as bench:
        ctx = RunContext(bench.rig, estimator, make_controller("lqr"), math.pi / 2)
        st.step_idle(ctx)
        obs = pr.observe(ctx)
        assert not ctx.rig.stage.has_focus and obs.orientation_rad is None
        t0 = ctx.clock.now()
        order_search_directions(ctx)
        assert ctx.state.search.directions == (-1, +1) and ctx.state.search.focus_sweep_result is None
        assert ctx.clock.now() == t0


def test_the_coarse_pass_covers_the_fine_grid_within_half_a_step() -> None:
    """8 µm apart, next to the working plane first: every 4 µm plane of the sweep is within 4 µm of one."""
    from orient.orchestrator.focus_search import STEP_UM, coarse_planes, sweep_planes

    fine = sweep_planes(100.0)
    coarse = coarse_planes(100.0, 8.0)
    assert coarse == sorted(coarse) and set(coarse) <= set(fine) and len(coarse) == 12
    assert 96.0 in coarse and 104.0 in coarse and 100.0 not in coarse
    assert all(min(abs(z - c) for c in coarse) <= STEP_UM + 1e-9 for z in fine)
    assert coarse_planes(100.0, 4.0) == fine           # no coarser than the grid: every plane
    wide = coarse_planes(0.0, 12.0)                    # the outermost planes added when the pass falls short
    assert wide[0] == -48.0 and wide[-1] == 48.0


def test_the_coarse_sweep_finds_the_same_body_sooner() -> None:
    """Oocyte 3 trial 2 (body ~11 µm below): the coarse pass with a find's neighbours finds it where the
    every-plane sweep does, puts +1 first, fits the zona alike, and takes less bench time."""
    from rig.emulated import open_emulated_rig

    estimator = _pipeline()
    _, trial = _trial(3, 2)
    got = {}
    for coarse_um in (4.0, 8.0):
        with open_emulated_rig(trial.seed, trial.scenario) as bench:
            ctx = RunContext(bench.rig, estimator, make_controller("lqr"), math.pi / 2,
                             settings=RunSettings.from_dict({"focus_sweep": {"coarse_um": coarse_um}}))
            st.step_idle(ctx)
            pr.observe(ctx)
            order_search_directions(ctx)
            got[coarse_um] = ctx.state.search.focus_sweep_result
            assert ctx.state.search.directions == (+1, -1)
    fine, coarse = got[4.0], got[8.0]
    assert coarse["found"] and coarse["z_pb_um"] == pytest.approx(fine["z_pb_um"], abs=4.0)
    assert coarse["time_s"] < fine["time_s"] - 0.3
    assert coarse["zona3d"] is not None and fine["zona3d"] is not None
    assert coarse["zona3d"]["a_um"] == pytest.approx(fine["zona3d"]["a_um"], abs=0.5)
    assert math.copysign(1, coarse["zona3d"]["u"][2]) == math.copysign(1, fine["zona3d"]["u"][2])

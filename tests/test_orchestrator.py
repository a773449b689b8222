"""Orchestrator (issue 6): sequencing of the state machine, and fault from every state on the emulated rig."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from orient.orchestrator.settings import RunSettings
from orient.commands.run import _tell
from orient.control import make_controller
from orient.orchestrator import RunContext, run, run_emulated, summarise
from orient.orchestrator import primitives as pr
from orient.orchestrator import steps as st
from orient.orchestrator.context import OrchestratorError, wrap
from orient.orchestrator import machine as machine_module
from orient.orchestrator.machine import STEPS, OrientationMachine
from orient.orchestrator.settings import RunSettings
from rig.errors import RunInterrupted
from firmware_emulator.clock import SimClock
from rig.emulated import TruthVision, open_emulated_rig

SEED = 6  # polar body in focus at the start


def scripted(events: dict[str, list[str]]):
    queues = {k: list(v) for k, v in events.items()}
    return {state: (lambda ctx, s=state: queues[s].pop(0)) for state in queues}


def fake_ctx() -> RunContext:
    injection = SimpleNamespace(stop=lambda: None, withdraw=lambda d: None, accel_ac=25, accelerations=[])

    def set_acceleration(ac: int) -> None:
        injection.accel_ac = ac
        injection.accelerations.append(ac)
    injection.set_acceleration = set_acceleration
    rig = SimpleNamespace(injection=injection, pump=SimpleNamespace(stop=lambda: None))
    ctx = RunContext(rig, estimator=None, controller=None, target_rad=0.0)
    ctx.state.tip_um = (100.0, 0.0, 0.0)
    return ctx


def test_machine_sequences_states_by_the_events_the_steps_return(monkeypatch) -> None:
    monkeypatch.setattr(st, "leave_contact", lambda ctx: None)
    steps = scripted({"idle": ["start"], "aspirate": ["held"], "detect": ["search", "found"],
                      "out_of_plane_search": ["search_again", "found"],
                      "in_plane_cycle": ["cycle_used_up", "lost", "cycle_used_up", "reached"],
                      "reset_cycle": ["next_cycle", "next_cycle"]})
    ctx = run(fake_ctx(), steps=steps)
    assert ctx.state.states == ["idle", "aspirate", "detect", "out_of_plane_search", "out_of_plane_search",
                          "in_plane_cycle", "reset_cycle", "in_plane_cycle", "detect", "in_plane_cycle",
                          "reset_cycle", "in_plane_cycle", "done"]
    assert ctx.state.reached and ctx.state.fault is None


def test_an_event_the_state_does_not_take_ends_in_fault_not_a_hang() -> None:
    ctx = run(fake_ctx(), steps=scripted({"idle": ["start"], "aspirate": ["reached"]}))
    assert ctx.state.states[-1] == "fault" and ctx.state.fault.startswith("aspirate:")


def test_a_looping_run_is_stopped_by_the_transition_budget() -> None:
    steps = scripted({"idle": ["start"], "aspirate": ["held"], "detect": ["found"] * 50,
                      "in_plane_cycle": ["lost"] * 50})
    ctx = run(fake_ctx(), steps=steps, max_transitions=20)
    assert ctx.state.states[-1] == "fault" and "budget" in ctx.state.fault


NON_FINAL = [s.id for s in OrientationMachine.states if not s.final]


@pytest.mark.parametrize("failing", NON_FINAL)
def test_fault_from_every_state_retracts_holds_and_says_why(failing: str) -> None:
    # idle and aspirate do their real work; later states are scripted (no motion) up to the failing one
    script = {"detect": ["search"], "out_of_plane_search": ["found"], "in_plane_cycle": ["cycle_used_up"]}
    order = ["idle", "aspirate", "detect", "out_of_plane_search", "in_plane_cycle", "reset_cycle"]
    with open_emulated_rig(SEED) as bench:
        steps = {s: STEPS[s] for s in ("idle", "aspirate")} | scripted(script)

        def boom(ctx):
            raise RuntimeError(f"injected failure in {failing}")

        steps[failing] = boom
        for later in order[order.index(failing) + 1:]:
            steps.pop(later, None)
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), math.radians(90))
        run(ctx, steps=steps)
        truth = bench.truth()
    assert ctx.state.states[-1] == "fault"
    assert ctx.state.states[-2] == failing
    assert ctx.state.fault == f"{failing}: RuntimeError: injected failure in {failing}"
    assert any(c.startswith("hold suction") for c in ctx.state.fault_cleanup)
    if failing != "idle":  # before initialise the devices are not enabled: cleanup is tried, and fails, but ends
        assert "hold suction (pump stop): ok" in ctx.state.fault_cleanup
        assert "retract injection: ok" in ctx.state.fault_cleanup
    assert truth["indentation_um"] == 0.0


def _counting_safe_state(monkeypatch) -> list[RunContext]:
    calls: list[RunContext] = []
    monkeypatch.setattr(machine_module, "safe_state", lambda ctx: calls.append(ctx))
    return calls


def test_a_failure_of_the_work_that_ends_the_run_is_a_fault_of_that_state_not_a_half_recorded_done(monkeypatch) -> None:
    """Leaving contact is the deciding state's work: the machine never sits in `done` with a fault."""
    def stuck(ctx):
        raise RuntimeError("injection: no reply")

    monkeypatch.setattr(st, "leave_contact", stuck)
    calls = _counting_safe_state(monkeypatch)
    ctx = run(fake_ctx(), steps=scripted({"idle": ["start"], "aspirate": ["held"], "detect": ["found"],
                                          "in_plane_cycle": ["reached"]}))
    assert ctx.state.states == ["idle", "aspirate", "detect", "in_plane_cycle", "fault"]
    assert ctx.state.fault == "in_plane_cycle: RuntimeError: injection: no reply" and not ctx.state.reached
    assert len(calls) == 1


@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_an_interrupt_inside_a_state_s_work_ends_in_fault_with_one_safe_stop_and_returns(monkeypatch, signal_name) -> None:
    def interrupted(ctx):
        raise RunInterrupted(signal_name)

    calls = _counting_safe_state(monkeypatch)
    steps = scripted({"idle": ["start"], "aspirate": ["held"], "detect": ["found"]}) | {"in_plane_cycle": interrupted}
    ctx = run(fake_ctx(), steps=steps)
    assert ctx.state.states[-2:] == ["in_plane_cycle", "fault"]
    assert ctx.state.fault == f"interrupted by {signal_name}"
    assert len(calls) == 1


def test_an_interrupt_during_the_safe_stop_itself_propagates(monkeypatch) -> None:
    """A second Ctrl-C while the rig is brought to its safe state aborts at once."""
    def interrupted(ctx):
        raise RunInterrupted("SIGINT")

    def stop_interrupted(ctx):
        raise RunInterrupted("SIGINT")

    monkeypatch.setattr(machine_module, "safe_state", stop_interrupted)
    with pytest.raises(RunInterrupted):
        run(fake_ctx(), steps=scripted({"idle": ["start"]}) | {"aspirate": interrupted})


def test_an_interrupt_on_the_emulated_rig_retracts_and_holds(monkeypatch) -> None:
    with open_emulated_rig(SEED) as bench:
        steps = {s: STEPS[s] for s in ("idle", "aspirate", "detect")}

        def cycle_then_interrupt(ctx):
            if ctx.state.cycles >= 1:
                raise RunInterrupted("SIGINT")
            return STEPS["in_plane_cycle"](ctx)

        steps["in_plane_cycle"] = cycle_then_interrupt
        steps["reset_cycle"] = STEPS["reset_cycle"]
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), math.radians(90))
        run(ctx, steps=steps)
        truth = bench.truth()
    assert ctx.state.states[-1] == "fault" and ctx.state.fault == "interrupted by SIGINT"
    assert "retract injection: ok" in ctx.state.fault_cleanup and "hold suction (pump stop): ok" in ctx.state.fault_cleanup
    assert truth["indentation_um"] == 0.0


def test_a_device_fault_on_the_injection_manipulator_ends_in_fault_with_the_device_named() -> None:
    with open_emulated_rig(SEED, faults={"injection": {"error_replies": 5}}) as bench:
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), math.radians(90))
        run(ctx)
    assert ctx.state.states[-1] == "fault"
    assert "injection" in ctx.state.fault
    assert len(ctx.state.fault_cleanup) >= 3


def test_a_refused_command_ends_in_fault_with_the_refusal_and_the_tip_out_of_contact() -> None:
    with open_emulated_rig(SEED) as bench:
        bench.rig.limits.indentation_ceiling_um = 0.5   # below what contact mechanics asks for
        ctx = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), math.radians(90),
                         truth_probe=bench.truth)
        run(ctx)
        truth = bench.truth()
        summary = summarise(ctx, seed=SEED, controller="lqr", sim_time_s=bench.clock.now(), wall_time_s=0.0,
                            final_truth=truth)
    assert ctx.state.states[-1] == "fault"
    assert "SafetyLimitError" in ctx.state.fault and "ceiling" in ctx.state.fault
    assert bench.rig.limits.refusals
    assert truth["indentation_um"] == 0.0
    assert summary["reached"] is False and summary["fault"] == ctx.state.fault
    for key in ("final_error_deg", "max_deformation_um", "total_deformation_um", "cycles", "sim_time_s",
                "wall_time_s", "seed", "controller", "tip_path"):
        assert key in summary
    assert set(summary["truth"]) >= {"final_error_deg", "max_deformation_um", "total_deformation_um"}


class Recorder:
    """A RunObserver keeping every call, as JSON (the payloads must be JSON-serialisable)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, float, str]] = []

    def on_state(self, t_s, state, reason):
        self.calls.append(("state", t_s, json.dumps([state, reason])))

    def on_estimate(self, t_s, estimate):
        self.calls.append(("estimate", t_s, json.dumps(estimate)))

    def on_decision(self, t_s, decision):
        self.calls.append(("decision", t_s, json.dumps(decision)))

    def on_truth(self, t_s, truth):
        self.calls.append(("truth", t_s, json.dumps(truth)))


class Broken:
    def on_state(self, t_s, state, reason):
        raise RuntimeError("observer bug")


def test_run_emulated_tells_observers_everything_in_clock_order_and_a_broken_one_does_not_stop_it(capsys) -> None:
    rec = Recorder()
    summary = run_emulated(SEED, controller="lqr", observers=[rec, Broken()], estimator=TruthVision)
    kinds = {k for k, _, _ in rec.calls}
    assert kinds == {"state", "estimate", "decision", "truth"}
    times = [t for _, t, _ in rec.calls]
    assert times == sorted(times)
    states = [json.loads(p)[0] for k, _, p in rec.calls if k == "state"]
    assert states == summary["states"]
    decision = json.loads(next(p for k, _, p in rec.calls if k == "decision"))
    assert {"cycle", "step", "expected_increment_rad", "measured_increment_rad", "error_rad", "d_um",
            "d_prime_um", "P_um"} <= set(decision)
    assert summary["observer_errors"] and "observer bug" in summary["observer_errors"][0]
    assert summary["realtime_factor"] == pytest.approx(summary["sim_time_s"] / summary["wall_time_s"])
    by_state = summary["bench_time_by_state_s"]      # where the bench time went: every state entered, all of it
    assert set(by_state) == set(summary["states"])
    assert sum(by_state.values()) == pytest.approx(summary["sim_time_s"]) and by_state["in_plane_cycle"] > 0
    _tell(summary)                                      # `orient run`'s text says it too
    assert f"bench time by state: in_plane_cycle {by_state['in_plane_cycle']:.1f} s" in capsys.readouterr().err
    json.dumps(summary)


class Results:
    """A RunObserver of the run's results only (the live view's and the recorder's use of them)."""

    def __init__(self) -> None:
        self.cycles: list[dict] = []
        self.searches: list[dict] = []
        self.results: list[tuple[float, dict]] = []

    def on_cycle(self, t_s, result):
        self.cycles.append(json.loads(json.dumps(result)))

    def on_search(self, t_s, result):
        self.searches.append(json.loads(json.dumps(result)))

    def on_result(self, t_s, summary):
        self.results.append((t_s, json.loads(json.dumps(summary))))


def test_observers_get_each_cycle_s_result_and_the_run_s_summary_once() -> None:
    obs = Results()
    summary = run_emulated(SEED, controller="lqr", observers=[obs], estimator=TruthVision)
    assert [c["cycle"] for c in obs.cycles] == list(range(1, summary["cycles"] + 1))
    assert obs.cycles[-1]["event"] == "reached" and all(c["event"] != "reached" for c in obs.cycles[:-1])
    assert sum(c["total_d_prime_um"] for c in obs.cycles) == pytest.approx(summary["total_deformation_um"])
    assert max(c["max_d_prime_um"] for c in obs.cycles) == pytest.approx(summary["max_deformation_um"])
    assert obs.searches == []                           # in focus from the start: no search
    assert len(obs.results) == 1
    t_s, result = obs.results[0]
    assert t_s == pytest.approx(summary["sim_time_s"], abs=1.0) and "tip_path" not in result
    assert {k: v for k, v in json.loads(json.dumps(summary)).items() if k != "tip_path"} == result


def test_a_search_that_fails_tells_the_observers_and_counts_its_time(monkeypatch) -> None:
    ctx = fake_ctx()
    clock = SimClock()
    ctx.rig.clock = clock
    obs = Results()
    ctx.observers.append(obs)
    monkeypatch.setattr(st, "order_search_directions", lambda ctx: None)

    def search(ctx, max_s):
        clock.sleep(2.5)
        raise OrchestratorError("polar body not found by the out-of-plane search")
    monkeypatch.setattr(st, "search_out_of_plane", search)
    with pytest.raises(OrchestratorError):
        st.step_out_of_plane_search(ctx)
    assert ctx.state.search.time_s == pytest.approx(2.5)
    assert len(obs.searches) == 1 and obs.searches[0]["event"] is None
    assert "not found" in obs.searches[0]["fault"] and obs.searches[0]["duration_s"] == pytest.approx(2.5)


def test_the_cycle_budget_holds_when_the_run_comes_back_through_detect(monkeypatch) -> None:
    """A polar body lost and found again re-enters in_plane_cycle from detect, not reset_cycle: the
    budget must hold there too (it let a run go to 29 cycles, or to the transition budget)."""
    monkeypatch.setattr(st, "retract", lambda ctx: None)
    ctx = fake_ctx()
    ctx.state.cycles = ctx.settings.cycle.max_cycles
    assert st.step_in_plane_cycle(ctx) == "give_up"
    assert f"within {ctx.settings.cycle.max_cycles} cycles" in ctx.state.not_reached_reason


def test_the_run_s_out_of_plane_searches_share_one_time_budget(monkeypatch) -> None:
    budgets = []

    def search(ctx, max_s=None):
        budgets.append(max_s)
        ctx.clock.sleep(90.0)
        return "found"

    monkeypatch.setattr(st, "search_out_of_plane", search)
    ctx = fake_ctx()
    ctx.rig.clock = SimClock()
    assert st.step_out_of_plane_search(ctx) == "found"
    assert st.step_out_of_plane_search(ctx) == "found"
    assert st.step_out_of_plane_search(ctx) == "found"     # 20 s were left
    with pytest.raises(OrchestratorError, match="searches used their 200 s"):
        st.step_out_of_plane_search(ctx)
    assert budgets == [ctx.settings.search.max_s, pytest.approx(110.0), pytest.approx(20.0)]
    assert ctx.rig.injection.accelerations == [50, 25] * 3     # each search at its AC, the rig's back after it


class FlickeringVision(TruthVision):
    """The bench's truth, missing the polar body on every `every`-th frame (as the CNN does near the edge
    of focus, where its probability sits at the threshold), or on every frame from `gone_after` on."""

    def __init__(self, bench, every: int = 5, gone_after: int | None = None) -> None:
        super().__init__(bench)
        self.every, self.gone_after, self.frames = every, gone_after, 0

    def estimate(self, image, um_per_px):
        est = super().estimate(image, um_per_px)
        self.frames += 1
        if self.frames % self.every == 0 or (self.gone_after is not None and self.frames > self.gone_after):
            est.polar_body = None
        return est


def test_a_polar_body_missed_on_single_frames_does_not_end_the_cycle() -> None:
    """One frame in 5 without the polar body: with the frames grabbed again the run goes as with full sight;
    taking each miss as lost ended a cycle each time (the default experiment: 229 of the 240 cycles of its
    20 "not reached within 12 cycles" LQR runs ended so)."""
    steady = run_emulated(SEED, controller="lqr", estimator=TruthVision)
    flicker = run_emulated(SEED, controller="lqr", estimator=lambda b: FlickeringVision(b, every=5))
    assert flicker["reached"] and flicker["fault"] is None
    assert flicker["polar_body_dropouts"] > 0
    assert "detect" not in flicker["states"][3:]            # never lost after the first detect
    assert flicker["cycles"] <= steady["cycles"] + 1
    assert flicker["truth"]["final_error_deg"] < 1.0
    # without the frames grabbed again, the same misses end cycles as "lost"
    lossy = run_emulated(SEED, controller="lqr", estimator=lambda b: FlickeringVision(b, every=5),
                         settings=RunSettings.from_dict({"cycle": {"dropout_frames": 0}}))
    assert lossy["states"][3:].count("detect") >= 3
    assert lossy["polar_body_dropouts"] == 0


def test_a_polar_body_gone_for_good_is_lost_after_a_bounded_number_of_frames() -> None:
    with open_emulated_rig(SEED) as bench:
        vision = FlickeringVision(bench, every=10 ** 9, gone_after=0)
        ctx = RunContext(bench.rig, vision, make_controller("lqr"), math.radians(90))
        obs = pr.observe_polar_body(ctx)
    assert obs.ellipse is not None and obs.orientation_rad is None
    assert vision.frames == ctx.settings.cycle.dropout_frames + 1 and ctx.state.slip.dropouts == ctx.settings.cycle.dropout_frames


class JumpingVision(TruthVision):
    """The bench's truth; frames 2–3 miss the polar body and from frame 4 on it is `shift_px` away."""

    def __init__(self, bench, shift_px: float) -> None:
        super().__init__(bench)
        self.shift_px, self.frames = shift_px, 0

    def estimate(self, image, um_per_px):
        est = super().estimate(image, um_per_px)
        self.frames += 1
        if self.frames in (2, 3):
            est.polar_body = None
        elif self.frames >= 4 and est.polar_body is not None:
            est.polar_body.x_px += self.shift_px
        return est


@pytest.mark.parametrize("shift_px, kept", [(0.0, True), (40.0, False)])
def test_a_polar_body_found_again_elsewhere_after_a_miss_is_another_object(shift_px: float, kept: bool) -> None:
    """After a miss vision detects afresh over the whole zona and may find another object: lost, not a
    turn of the oocyte for the tip to follow."""
    with open_emulated_rig(SEED) as bench:
        vision = JumpingVision(bench, shift_px)
        ctx = RunContext(bench.rig, vision, make_controller("lqr"), math.radians(90))
        first = pr.observe_polar_body(ctx)
        again = pr.observe_polar_body(ctx)
    assert first.orientation_rad is not None and vision.frames == 4 and ctx.state.slip.dropouts == 2
    assert (again.orientation_rad is not None) is kept
    if not kept:     # the run's error stays the last one seen of the polar body it had
        assert ctx.state.last_error_rad == wrap(ctx.target_rad - first.orientation_rad)


class SwitchingVision(TruthVision):
    """The bench's truth, with the polar body turned `turn_deg` about the zona centre from frame `at_frame` on
    (vision gone over to another object, without a frame that missed it)."""

    def __init__(self, bench, at_frame: int, turn_deg: float) -> None:
        super().__init__(bench)
        self.at_frame, self.turn_rad, self.frames = at_frame, math.radians(turn_deg), 0

    def estimate(self, image, um_per_px):
        est = super().estimate(image, um_per_px)
        self.frames += 1
        if self.frames >= self.at_frame and est.polar_body is not None:
            z, pb = est.zona, est.polar_body
            dx, dy = pb.x_px - z.cx_px, pb.y_px - z.cy_px
            c, s = math.cos(self.turn_rad), math.sin(self.turn_rad)
            pb.x_px, pb.y_px = z.cx_px + c * dx - s * dy, z.cy_px + s * dx + c * dy
        return est


@pytest.mark.parametrize("turn_deg", [-40.0, 40.0])
def test_a_turn_the_tip_cannot_have_made_ends_the_cycle_as_lost(turn_deg: float) -> None:
    s = run_emulated(SEED, controller="lqr", estimator=lambda b: SwitchingVision(b, 12, turn_deg))
    states = s["states"]
    first = states.index("in_plane_cycle")
    assert states[first + 1] == "detect", states       # the first cycle ends lost at the jump
    assert s["steps"] > 3


class _FirstFitPoor:
    """TruthVision whose first zona is 7 µm too small and off centre (the fit that put a run's tip 13 µm deep)."""

    def __init__(self, bench) -> None:
        self.truth, self.calls = TruthVision(bench), 0

    def estimate(self, image, um_per_px):
        est = self.truth.estimate(image, um_per_px)
        self.calls += 1
        if self.calls == 1 and est.zona is not None:
            z = est.zona
            est.zona = type(z)(cx_px=z.cx_px + 17.0, cy_px=z.cy_px, a_px=z.a_px - 20.0, b_px=z.b_px - 20.0,
                               angle_deg=z.angle_deg)
        return est


def test_the_image_map_is_the_median_of_the_first_frames_so_one_poor_zona_fit_does_not_move_every_push() -> None:
    with open_emulated_rig(SEED) as bench:
        vision = _FirstFitPoor(bench)
        ctx = RunContext(bench.rig, vision, make_controller("lqr"), math.radians(90))
        pr.calibrate_on_held_zona(ctx)
        truth = RunContext(bench.rig, TruthVision(bench), make_controller("lqr"), math.radians(90))
        pr.calibrate_on_held_zona(truth)
        one = RunContext(bench.rig, _FirstFitPoor(bench), make_controller("lqr"), math.radians(90),
                         settings=RunSettings().merged({"calibration": {"held_zona_frames": 1}}))
        pr.calibrate_on_held_zona(one)
    assert vision.calls == ctx.settings.calibration.held_zona_frames == 5
    good, poor = truth.state.calibration, one.state.calibration
    assert ctx.state.calibration.x0_px == pytest.approx(good.x0_px, abs=0.5)   # the poor first fit outvoted
    assert ctx.state.calibration.y0_px == pytest.approx(good.y0_px, abs=0.5)
    assert abs(poor.x0_px - good.x0_px) > 30.0                                  # alone, it is 37 px (13 µm) off

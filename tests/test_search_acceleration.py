"""`search_acceleration_ac`: the injection manipulator accelerates faster during the out-of-plane search only.

A search step is 1–3 µm, which never reaches the profile speed: its time is the acceleration's. The
in-plane cycles keep the rig's AC (a faster tip there lags the oocyte more and moved the final
readings, docs/notes/out_of_focus_time.md). Experiment seed 1, oocyte 9 trial 6 (polar body 17° up).
"""

from __future__ import annotations

import pytest

from orient.orchestrator import run_emulated
from orient.orchestrator.settings import RunSettings


def _cnn() -> None:
    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})")


class StateTimes:
    """The run's state now and the simulated time spent in each."""

    def __init__(self) -> None:
        self.state, self.since, self.spent = "?", 0.0, {}

    def on_state(self, t_s: float, name: str, reason: str | None) -> None:
        self.spent[self.state] = self.spent.get(self.state, 0.0) + t_s - self.since
        self.state, self.since = name, t_s


def test_the_search_runs_at_its_own_acceleration_and_the_cycles_at_the_rigs() -> None:
    _cnn()
    from orient.experiment.design import draw_design

    design = draw_design(1)
    trial = next(t for t in design.trials if (t.oocyte, t.trial) == (9, 6))
    seen: list[tuple[int, str]] = []
    fast_states, plain_states = StateTimes(), StateTimes()

    def hook(bench) -> None:
        injection = bench.rig.injection
        set_acceleration = injection.set_acceleration

        def recorded(ac: int) -> None:
            seen.append((ac, fast_states.state))
            set_acceleration(ac)
        injection.set_acceleration = recorded

    fast = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad,
                        settings=RunSettings.from_dict({"search": {"acceleration_ac": 50}}), bench_hook=hook, observers=[fast_states])
    assert seen == [(50, "out_of_plane_search"), (25, "out_of_plane_search")]   # set, then back before the cycles
    assert fast["reached"] and fast["fault"] is None
    assert fast["truth"]["final_error_deg"] < 1.0 and fast["truth"]["max_deformation_um"] < 4.0
    plain = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad,
                         settings=RunSettings.from_dict({"search": {"acceleration_ac": None}}),
                         observers=[plain_states])
    assert plain["reached"]
    search_fast, search_plain = (s.spent["out_of_plane_search"] for s in (fast_states, plain_states))
    assert search_fast < search_plain      # measured 7.0 s against 7.6 s (each move: test_manipulator_driver.py)

"""The out-of-plane search sweeps the focus again when both ways stall where the zona's radius is ambiguous.

Experiment seed 1, oocyte 9 trial 8 (polar body 53° up): the search's cycles did not turn the oocyte
either way, each given up as "zona radius ambiguous", and the run faulted "polar body not found" in
every experiment since session 4. A second sweep of the focus at that pose fits the zona's spheroid
again (its long axis's X–Z angle, so the radius along the tip) and finds the body's height: the search
goes on from there and the run reaches the target within the bar.
"""

from __future__ import annotations

import pytest

from orient.orchestrator import run_emulated
from orient.orchestrator.settings import RunSettings


def _trial(oocyte: int, trial: int):
    from orient.experiment.design import draw_design

    design = draw_design(1)
    return design, next(t for t in design.trials if (t.oocyte, t.trial) == (oocyte, trial))


def _cnn() -> None:
    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})")


def test_a_stalled_search_sweeps_again_and_finds_the_body() -> None:
    _cnn()
    design, trial = _trial(9, 8)
    s = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad)
    assert 1 <= len(s["search_resweeps"]) <= 2   # two since session 8's faster search (AC 50, settle 0.05): 48 s
    again = s["search_resweeps"][0]
    assert again["found"] and again["zona3d"] is not None and again["ways"][0] == -1
    assert again["z_pb_um"] > 20.0             # still well above the focal plane: the stalled cycles turned it little
    assert s["reached"] and s["fault"] is None
    assert s["truth"]["final_error_deg"] < 1.0 and s["truth"]["max_deformation_um"] < 4.0


def test_without_it_the_same_search_faults_with_the_reason() -> None:
    _cnn()
    design, trial = _trial(9, 8)
    s = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad,
                     settings=RunSettings.from_dict({"search": {"resweeps": 0}}))
    assert s["search_resweeps"] == [] and not s["reached"]
    assert "polar body not found" in s["fault"] and "zona radius ambiguous" in s["fault"]

"""In-plane cycles on the hard scenarios (issue 6), with the bench's truth standing in for vision.

soft_slippery.toml: E 6 kPa, μI 0.17, μH 0.21 against the literature's 15 kPa, 0.2, 0.15 and a
holding bore of 11.9 µm (the model: 10): the turn needs ~3–3.5 µm true indentation, so it turns
only in the window α ≈ 50–75° of each cycle. high_ellipticity.toml: e = 0.2, major axis at 40°.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from orient.orchestrator import run_emulated
from orient.orchestrator.cycle import grip_limit_rad, learnt_parameters
from orient.orchestrator.tuning import RUN_PARAMETERS
from rig.emulated import TruthVision

SCENARIOS = Path(__file__).resolve().parents[1] / "firmware_emulator" / "scenarios"


@pytest.mark.parametrize("scenario", ["soft_slippery.toml", "high_ellipticity.toml"])
def test_lqr_turns_a_hard_oocyte_within_1_degree_and_4_um(scenario: str) -> None:
    s = run_emulated(5, scenario=str(SCENARIOS / scenario), controller="lqr", estimator=TruthVision)
    assert s["fault"] is None and s["reached"], s["not_reached_reason"]
    assert s["truth"]["final_error_deg"] < 1.0
    assert s["truth"]["max_deformation_um"] < 4.0
    assert s["safety_refusals"] == []
    assert s["sim_time_s"] < 15.0


def test_the_cycle_ends_before_the_cone_lies_flat_on_the_zona() -> None:
    lam = RUN_PARAMETERS.pipettes.tip_half_apex_angle_rad
    assert grip_limit_rad(RUN_PARAMETERS) == pytest.approx(1.5707963267948966 - lam - 0.08726646259971647)


def test_a_learnt_gain_cuts_the_start_budget_to_what_fits_under_the_ceiling() -> None:
    from orient.orchestrator.steps import RunContext

    ctx = RunContext(None, None, None, 0.0, params=RUN_PARAMETERS, controller_kind="lqr", indentation_gain=2.5)
    p = learnt_parameters(ctx)
    assert p.planning.start_indentation_max_um == pytest.approx(RUN_PARAMETERS.limits.ceiling_um / 2.5)
    ctx.controller_kind = "none"
    assert learnt_parameters(ctx) is RUN_PARAMETERS

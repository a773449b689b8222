"""A run the 1,000-run sweep of session 18 found pressing 17.4 µm deep: fixed in part, the rest a known bug.

firmware_emulator/scenarios/search_deep_push.toml (point 22 of `orient sweep --draws 1000 ... --seed 40`, written out
whole): the polar body starts 59.5° above the equator. The image ↔ bench map used to come from the first zona fit
alone, which here was 7 µm too small and off centre: the holding tip was placed 13 µm off and every push of the run
went that much deeper than commanded (true maximum 17.4 µm, the tip 8.9 µm inside the zona at the end). The map is
now the median over the first frames (primitives.calibrate_on_held_zona): true maximum 4.65 µm, the tip out at the
end. What is left (strict xfail, so that its fix shows): the out-of-plane search still presses 1.75 µm past its
ceiling (its zona model at the tip's height), and the in-plane cycles 1.2 µm past what they command.
"""

from __future__ import annotations

import math

import pytest

from orient.orchestrator import run_emulated

SEED = 226073943


@pytest.fixture(scope="module")
def summary() -> dict:
    return run_emulated(SEED, scenario="search_deep_push", controller="lqr", target_rad=math.pi / 2)


def test_a_poor_first_zona_fit_no_longer_sends_the_tip_past_the_safety_ceiling(summary) -> None:
    assert summary["outcome"] == "reached"
    assert summary["truth"]["max_deformation_um"] < 5.0          # the rig's ceiling; 17.4 µm before
    assert summary["truth"]["final_indentation_um"] < 0.5        # the tip out at the end; 8.9 µm inside before


@pytest.mark.xfail(strict=True, reason="known bug: the search presses 1.75 µm past its ceiling (true 4.65 µm "
                                       "against 2.9 µm commanded)")
def test_the_true_indentation_stays_near_what_the_run_commands(summary) -> None:
    assert summary["truth"]["max_deformation_um"] < summary["max_deformation_um"] + 1.5

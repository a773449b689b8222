"""A known bug, kept as a test that must fail until it is fixed (strict xfail): found by session 18's 1,000-run sweep.

firmware_emulator/scenarios/search_deep_push.toml (point 22 of `orient sweep --draws 1000 ... --seed 40`, written out
whole): the polar body starts 59.5° above the equator. The out-of-plane search turns the oocyte into the plane, but
its pushes go up to 10.6 µm into the zona while it commands at most `search.ceiling_um` (2.9 µm), and the in-plane
cycles after it push against a zona contour that is ~9-11 µm inside the true one (about the zona's thickness, 8.7 µm:
as if the inner edge were taken for the outer): the run reaches the target with a true maximum deformation of
17.4 µm and the tip ends 8.9 µm inside the zona. When this passes, the fix has landed: drop the xfail.
"""

from __future__ import annotations

import math

import pytest

from orient.orchestrator import run_emulated

SEED = 226073943


@pytest.mark.xfail(strict=True, reason="known bug: after the search turns this oocyte the tip presses ~10 µm deeper "
                                       "than it commands (true max 17.4 µm against 2.9 µm commanded)")
def test_the_true_indentation_stays_near_what_the_run_commands_after_a_search_turned_the_oocyte() -> None:
    s = run_emulated(SEED, scenario="search_deep_push", controller="lqr", target_rad=math.pi / 2)
    assert s["outcome"] == "reached"
    assert s["truth"]["max_deformation_um"] < s["max_deformation_um"] + 1.5
    assert s["truth"]["final_indentation_um"] < 0.5

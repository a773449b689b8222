"""The mechanics estimate and the suction input on the emulated bench, end to end (truth standing in for vision)."""

from __future__ import annotations

from pathlib import Path

import tomllib

from orient.orchestrator import run_emulated
from orient.orchestrator.settings import RunSettings
from rig.emulated import TruthVision

SCENARIOS = Path(__file__).resolve().parents[1] / "firmware_emulator" / "scenarios"


def test_a_run_learns_the_mechanics_lowers_the_suction_and_reports_both() -> None:
    settings = RunSettings().with_overrides(["suction.enabled=true"])
    s = run_emulated(5, scenario=str(SCENARIOS / "default.toml"), controller="lqr", estimator=TruthVision,
                     settings=settings)
    assert s["fault"] is None and s["reached"], s["not_reached_reason"]
    assert s["suction_lowered_by_pa"] == 8.0 and s["truth"]["hold"] == "held"
    assert s["estimated_readings"] >= 1
    for key in ("young_modulus_kpa", "mu_injection", "mu_holding"):
        assert s[f"estimated_{key}"] > 0 and s[f"estimated_{key}_sd"] > 0
    history = s["mechanics_history"]
    assert len(history) == s["estimated_readings"] + 1 and history[0]["reading_um"] is None
    assert s["truth"]["young_modulus_kpa"] == 14.0 and s["truth"]["mu_holding"] == 0.16


def test_a_suction_too_low_to_hold_ends_in_a_lost_hold_fault_never_a_hidden_one() -> None:
    raw = tomllib.loads((SCENARIOS / "default.toml").read_text())
    raw["faults"] = [{"kind": "suction_drop", "at_s": 0.5, "factor": 0.02}]   # a leak: 40 Pa -> 0.8 Pa
    s = run_emulated(5, scenario=raw, controller="lqr", estimator=TruthVision)
    assert s["truth"]["hold"] == "drifting"
    assert s["fault"] is not None and "lost hold: the zona's back moved" in s["fault"], s["fault"]
    assert not s["reached"]

"""`orient run` end to end on the emulated bench, through real ptys and rendered frames, with the real VisionPipeline.

The closed-loop tests skip, with the reason, while the shipped polar body CNN cannot be
loaded. Each run takes a few wall seconds; the set is kept small for CI.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orient.orchestrator.settings import RunSettings

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "firmware_emulator" / "scenarios"
KEYS = {"reached", "fault", "final_error_deg", "max_deformation_um", "total_deformation_um", "cycles",
        "sim_time_s", "wall_time_s", "realtime_factor", "seed", "controller", "truth", "tip_path",
        "time_to_zero_error_s", "total_deformation_to_zero_error_um", "slipping", "outcome"}


def orient(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orient", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def model_missing() -> str | None:
    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        return f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})"
    return None


@pytest.fixture(scope="module")
def vision():
    why = model_missing()
    if why:
        pytest.skip(why)
    import torch

    torch.set_num_threads(1)
    from orient.vision.pipeline import VisionPipeline

    return VisionPipeline()


def test_run_json_is_one_document_with_every_summary_key_and_an_honest_exit_status() -> None:
    p = orient("run", "--seed", "6", "--target", "12", "--no-record", "--json")
    summary = json.loads(p.stdout)
    assert KEYS <= set(summary)
    assert {"final_error_deg", "max_deformation_um", "total_deformation_um"} <= set(summary["truth"])
    assert summary["seed"] == 6 and summary["controller"] == "lqr"
    assert "seed 6" in p.stderr
    if summary["fault"] is not None:
        assert p.returncode == 3
    else:
        assert p.returncode == (0 if summary["reached"] else 1)


@pytest.mark.parametrize("target", ["13h", "north", "nan"])
def test_a_bad_target_is_exit_2(target: str) -> None:
    p = orient("run", "--seed", "6", "--target", target, "--json")
    assert p.returncode == 2, p.stderr
    assert "--target" in p.stderr


# (seed, scenario): across the paper's ranges. seed 6: E 10.6 kPa, ellipticity 0.10, true μI 0.31 (the
# literature's 0.2 under-estimates it); default.toml: E 14 kPa, ellipticity 0.12; seed 5: E 16.7 kPa,
# ellipticity 0.18, suction 57 Pa where the model assumes 40.
CASES = [(6, None), (6, "default.toml"), (5, None)]


@pytest.mark.parametrize(("seed", "scenario"), CASES)
def test_lqr_reaches_the_target_within_1_degree_and_4_um_without_a_safety_refusal(vision, seed, scenario) -> None:
    from orient.orchestrator import run_emulated

    s = run_emulated(seed, scenario=None if scenario is None else str(SCENARIOS / scenario), controller="lqr",
                     estimator=vision)
    assert s["fault"] is None, s["fault"]
    assert s["reached"] and s["outcome"] == "reached", s["not_reached_reason"]
    assert s["truth"]["final_error_deg"] < 1.0
    assert s["truth"]["max_deformation_um"] < 4.0
    assert s["safety_refusals"] == []
    assert s["truth"]["hold"] == "held" and not s["truth"]["damaged"]
    assert s["sim_time_s"] < 15.0                      # the paper: 10–15 s per oocyte
    assert s["time_to_zero_error_s"] is not None and s["total_deformation_to_zero_error_um"]["truth"] > 0


def test_with_no_update_a_soft_slippery_oocyte_slips_and_the_run_says_so(vision) -> None:
    from orient.orchestrator import run_emulated

    s = run_emulated(6, scenario=str(SCENARIOS / "soft_slippery.toml"), controller="none", estimator=vision)
    assert s["fault"] is None
    assert s["reached"] is False and s["outcome"] == "not_reached"
    assert "slips" in s["not_reached_reason"]
    assert s["slipping"]["slipped"] and s["slipping"]["cycles_without_turn"] >= 1
    assert s["truth"]["final_error_deg"] > 10.0


def tapped(record: dict[str, bytearray]):
    def hook(bench) -> None:
        for name, transport in bench.rig.transports.items():
            buf = record.setdefault(name, bytearray())
            write = transport.write

            def tap(data: bytes, _write=write, _buf=buf) -> None:
                _buf.extend(data)
                _write(data)

            transport.write = tap

    return hook


def test_the_same_seed_sends_the_same_bytes_on_every_port(vision) -> None:
    from orient.orchestrator import run_emulated

    runs = []
    for _ in range(2):
        record: dict[str, bytearray] = {}
        s = run_emulated(6, controller="lqr", estimator=vision, bench_hook=tapped(record))
        runs.append((record, s))
    (a, sa), (b, sb) = runs
    assert set(a) == {"stage", "holding", "injection", "pump"}
    for name in a:
        assert bytes(a[name]) == bytes(b[name]), name
    assert len(a["injection"]) > 1000
    assert sa["tip_path"] == sb["tip_path"] and sa["sim_time_s"] == sb["sim_time_s"]


FAULTS = {
    "stalled stage move": ({"stage": {"stall_moves": True}}, None, {}),
    "error replies": ({"injection": {"error_replies": 3}}, None, {}),
    "dropped replies": ({"injection": {"drop_prob": 0.3}}, None, {}),
    "pump alarm": ({"pump": {"stall_moves": True}}, None, {"aspirate": {"pressure_pa": 60.0}}),
    "lost polar body": (None, {"faults": [{"kind": "focus_drift", "at_s": 1.5, "rate_um_s": 40.0}]}, {}),
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_an_injected_fault_ends_in_fault_or_is_recovered_never_a_hang(vision, name) -> None:
    from orient.orchestrator import run_emulated

    faults, scenario, settings = FAULTS[name]
    s = run_emulated(6, scenario=scenario, controller="lqr", faults=faults, estimator=vision,
                     settings=RunSettings.from_dict(settings))
    assert s["outcome"] in {"reached", "not_reached", "fault"}
    if s["outcome"] == "fault":
        assert s["fault"] and s["states"][-1] == "fault"
        assert any(c.startswith("hold suction") for c in s["fault_cleanup"])
    elif s["outcome"] == "not_reached":
        assert s["not_reached_reason"]
    assert s["truth"]["final_indentation_um"] == 0.0      # the tip is out of contact whatever happened
    json.dumps(s)
    print(name, s["outcome"], s["fault"] or s["not_reached_reason"])

"""`orient run` end to end on the emulated bench: the summary's keys, exit statuses, and (with the CNN) the target."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KEYS = {"reached", "fault", "final_error_deg", "max_deformation_um", "total_deformation_um", "cycles",
        "sim_time_s", "wall_time_s", "seed", "controller", "truth", "tip_path"}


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


def test_run_json_is_one_document_with_every_summary_key_and_an_honest_exit_status() -> None:
    p = orient("run", "--seed", "6", "--target", "12", "--json")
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


def test_run_with_vision_reaches_the_target_on_a_default_seed() -> None:
    why = model_missing()
    if why:
        pytest.skip(why)
    p = orient("run", "--seed", "6", "--target", "12", "--json", timeout=300)
    summary = json.loads(p.stdout)
    assert summary["fault"] is None, summary["fault"]
    assert summary["reached"], summary
    assert p.returncode == 0
    assert summary["truth"]["final_error_deg"] < 2.0
    assert summary["truth"]["max_deformation_um"] < 5.0

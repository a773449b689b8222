"""`orient run --faults FILE` (issue 24): the fault tables of `orient emulate`, checked before the bench starts
and recorded in the session; bad input (a negative seed, a bad scenario or fault file) named as such."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rig.replay import metadata_json, read_recording


def _run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orient", "run", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_a_faulted_session_is_recorded_with_its_faults_and_replays(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text("[injection]\nerror_replies = 5\n")
    path = tmp_path / "faulted.mcap"
    proc = _run(tmp_path, "--seed", "5", "--faults", str(faults), "--record", str(path), "--json")
    assert proc.returncode == 3, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["fault"] and "injection" in summary["fault"]
    session = metadata_json(read_recording(path), "session")
    assert session["faults"] == {"injection": {"error_replies": 5}}
    replayed = subprocess.run([sys.executable, "-m", "orient", "replay", str(path), "--json"], capture_output=True,
                              text=True)
    assert replayed.returncode == 0 and json.loads(replayed.stdout)["identical"], replayed.stderr


@pytest.mark.parametrize("args, named", [
    (["--seed", "-1"], "--seed -1: a seed is a whole number >= 0"),
    (["--seed", "1", "--faults", "missing.toml"], "--faults missing.toml: cannot read"),
    (["--seed", "1", "--faults", "bad.toml"], "--faults bad.toml: not valid TOML"),
    (["--seed", "1", "--faults", "unknown.toml"], "--faults unknown.toml: no emulated device named 'camera'"),
    (["--seed", "1", "--faults", "setting.toml"], "--faults setting.toml: [pump]: unknown fault setting(s): lag_s"),
    (["--seed", "1", "--scenario", "nothere.toml"], "--scenario nothere.toml: "),
])
def test_bad_input_is_exit_2_naming_the_option(tmp_path: Path, args: list[str], named: str) -> None:
    (tmp_path / "bad.toml").write_text("[pump\n")
    (tmp_path / "unknown.toml").write_text("[camera]\nlatency_s = 0.1\n")
    (tmp_path / "setting.toml").write_text("[pump]\nlag_s = 0.1\n")
    proc = _run(tmp_path, "--no-record", *args)
    assert proc.returncode == 2, proc.stderr
    assert named in proc.stderr and "--scenario None" not in proc.stderr

"""Replay (issue 7): reference recordings replay identical; a changed gain diverges where it first acts;
a truncated recording replays up to its end and says so; `orient replay` speaks the CLI conventions."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from orient.parameters import Parameters
from orient.recording import replay
from recording_cases import CASES, record_case
from rig.errors import DeviceTimeout
from rig.recorder import Recorder
from rig.replay import ReplayDivergence, ReplaySession, metadata_json, read_recording

ROOT = Path(__file__).resolve().parents[1]
RECORDINGS = ROOT / "recordings"
RERECORD = "an intentional change of what the controller sends re-records them: python tests/recording_cases.py"


def listed_references() -> list[str]:
    """The .mcap files named in recordings/README.md (one line each)."""
    text = (RECORDINGS / "README.md").read_text()
    return re.findall(r"`([\w.-]+\.mcap)`", text)


@pytest.mark.parametrize("name", listed_references() or ["(none listed)"])
def test_each_reference_recording_replays_identical(name: str) -> None:
    path = RECORDINGS / name
    assert path.is_file(), f"recordings/README.md lists {name}, which is missing"
    assert path.stat().st_size < 600_000, f"{name} is {path.stat().st_size} bytes: keep references small"
    verdict = replay(path)
    assert verdict["complete"] and not verdict["truncated"]
    assert verdict["identical"], f"{name} diverged: {json.dumps(verdict['first_divergence'])} ({RERECORD})"
    assert verdict["messages"] == verdict["recorded_messages"] > 0
    assert verdict["states_match"]


def test_every_reference_case_is_committed_and_described() -> None:
    listed = set(listed_references())
    assert {f"{name}.mcap" for name in CASES} <= listed
    assert {p.name for p in RECORDINGS.glob("*.mcap")} == listed


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("replay")
    paths = {}
    for name in ("pid_seed5", "lqr_seed5"):
        paths[name] = out / f"{name}.mcap"
        record_case(name, paths[name])
    return paths


@pytest.mark.parametrize("name, change", [("pid_seed5", ("pid", "kp_um_per_rad", 0.8)),
                                          ("lqr_seed5", ("lqr", "w1", 80.0))])
def test_a_changed_gain_diverges_at_the_first_step_it_changes(fresh, name: str, change: tuple) -> None:
    path = fresh[name]
    assert replay(path)["identical"]
    rec = read_recording(path)
    section, field, value = change
    params = Parameters.from_mapping(metadata_json(rec, "session")["params"])   # as recorded
    params = replace(params, **{section: replace(getattr(params, section), **{field: value})})
    verdict = replay(path, params=params)
    assert not verdict["identical"]
    d = verdict["first_divergence"]
    assert d["port"] == "injection" and d["action"] == "write" and d["expected"]["direction"] == "tx"
    assert d["state"] == "in_plane_cycle" and d["last_estimate"] is not None
    assert d["expected"]["data"] != d["actual"]["data"]
    # the gain changes d' by the first step whose lag e is not 0, or the step just before it: the command
    # that follows a decision leaves at the decision's own clock time (replay's clock is where the run's grab
    # left it), and PID's first pushes already differ there (kp 0.8 on pid_seed5: `2 la -16885` for -16888)
    decisions = rec.json("/control/decision")
    k = next(i for i, (_, p) in enumerate(decisions) if p["error_rad"] not in (None, 0.0))
    assert decisions[k - 1][0] - 1e-9 <= d["t_s"] <= decisions[k][0] + 1e-9, (d, decisions[k - 1], decisions[k])


def test_a_truncated_recording_replays_up_to_where_it_ends_and_says_so(fresh, tmp_path: Path) -> None:
    data = fresh["pid_seed5"].read_bytes()
    cut = tmp_path / "crashed.mcap"
    cut.write_bytes(data[: len(data) // 2])   # mid-chunk, as a crash leaves it
    full = replay(fresh["pid_seed5"])
    verdict = replay(cut)
    assert verdict["truncated"] and not verdict["complete"]
    assert verdict["identical"] and verdict["first_divergence"] is None
    assert "ends at" in verdict["ended"] and "cut" in verdict["ended"]
    assert 0 < verdict["messages"] < full["messages"]


def test_replay_ports_check_what_is_sent_and_time_out_where_the_session_did(tmp_path: Path) -> None:
    path = tmp_path / "wire.mcap"
    with Recorder(path) as r:
        r.tap("stage", "tx", b"P\r", 0.0)
        r.tap("stage", "rx", b"1,2,0\r", 0.01)
        r.tap("stage", "tx", b"P\r", 0.5)
        r.tap("stage", "tx", b"G,5,5\r", 1.5)
    session = ReplaySession(read_recording(path))
    port = session.transports(["stage"])["stage"]
    port.write(b"P\r")
    assert port.read_until(b"\r") == b"1,2,0\r" and session.clock.now() == 0.01
    port.write(b"P\r")
    with pytest.raises(DeviceTimeout):
        port.read_until(b"\r", timeout_s=1.0)   # no reply was recorded: the session timed out here
    assert session.clock.now() == pytest.approx(0.5 + 1.0)   # the request at 0.5 s, then the timeout
    with pytest.raises(ReplayDivergence):
        port.write(b"G,6,5\r")
    d = session.finish()["first_divergence"]
    assert d["expected"]["data"] == "G,5,5\r" and d["actual"]["data"] == "G,6,5\r" and d["port"] == "stage"


def orient(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orient", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_orient_replay_cli_json_and_exit_statuses(fresh, tmp_path: Path) -> None:
    p = orient("replay", str(fresh["pid_seed5"]), "--json")
    verdict = json.loads(p.stdout)
    assert p.returncode == 0 and verdict["identical"] is True and verdict["first_divergence"] is None
    assert {"identical", "messages", "first_divergence"} <= set(verdict)
    p = orient("replay", str(fresh["pid_seed5"]), "--json", "--param", "pid.kp_um_per_rad=0.8")
    assert p.returncode == 1 and json.loads(p.stdout)["first_divergence"]["port"] == "injection"
    assert "DIVERGED" in p.stderr
    bad = tmp_path / "notes.mcap"
    bad.write_text("not an mcap file")
    p = orient("replay", str(bad), "--json")
    assert p.returncode == 2 and str(bad) in p.stderr and p.stdout == ""

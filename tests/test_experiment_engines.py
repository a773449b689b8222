"""Issue 20: records stream to runs.jsonl, `--resume` after a real kill runs only the rest, and `--engine ray`
(a local Ray of 2 CPUs) gives the same records as the local pool, wall times aside."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orient.errors import InputError
from orient.experiment.harness import labelled
from orient.experiment.runlog import RunLog, pending, read_records, run_key

# one oocyte, two trials, LQR: the smallest design with a run to lose and a run to keep
DESIGN = ["--oocytes", "1", "--trials", "2", "--controllers", "lqr", "--seed", "3"]
WALL = ("wall_time_s", "worker_wall_s")


def _orient(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orient", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


def _comparable(records: list[dict]) -> list[str]:
    """Each record as canonical JSON without its wall times, in key order."""
    out = [{k: v for k, v in r.items() if k not in WALL} for r in records]
    return [json.dumps(r, sort_keys=True) for r in sorted(out, key=lambda r: str(run_key(r)))]


@pytest.fixture(scope="module")
def resumed(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Start an experiment, SIGKILL it once its first record is written, cut a line in half as a kill mid-write
    would, then `--resume` it."""
    out = tmp_path_factory.mktemp("resume") / "exp"
    first = _orient("experiment", *DESIGN, "--workers", "1", "--out", str(out))
    log = out / "runs.jsonl"
    deadline = time.monotonic() + 240
    while not _lines(log) and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    os.kill(first.pid, signal.SIGKILL)
    first.communicate()
    kept = _lines(log)
    with open(log, "a") as f:
        f.write('{"oocyte": 0, "trial": 1, "contr')     # what a kill in the middle of a write leaves
    again = _orient("experiment", *DESIGN, "--workers", "1", "--out", str(out), "--resume", "--json")
    stdout, stderr = again.communicate(timeout=900)
    return {"out": out, "kept": kept, "rc": again.returncode, "doc": json.loads(stdout) if stdout else None,
            "stderr": stderr}


@pytest.mark.slow
def test_resume_after_a_kill_runs_only_the_runs_not_recorded(resumed: dict) -> None:
    assert resumed["rc"] == 0, resumed["stderr"][-2000:]
    assert len(resumed["kept"]) == 1                        # killed with one of its two runs recorded
    assert "resuming: 1 of 2 runs already in" in resumed["stderr"] and "1 to run" in resumed["stderr"]
    lines = _lines(resumed["out"] / "runs.jsonl")
    assert lines[0] == resumed["kept"][0]                   # the recorded run kept as it was, not run again
    records = [json.loads(line) for line in lines]          # the cut line is gone: every line whole
    assert sorted((r["oocyte"], r["trial"]) for r in records) == [(0, 0), (0, 1)]
    assert resumed["doc"]["runs"] == 2 and resumed["doc"]["planned_runs"] == 2
    assert resumed["doc"]["controllers"]["lqr"]["runs"] == 2


@pytest.mark.slow
def test_ray_gives_the_records_of_the_local_pool(resumed: dict, tmp_path: Path) -> None:
    """The same design on a local Ray of 2 CPUs (started and stopped by the call): the same records, byte for
    byte but the wall times, as the local pool's (here: the resumed one's, so also as an unbroken run's)."""
    pytest.importorskip("ray")
    p = _orient("experiment", *DESIGN, "--workers", "2", "--engine", "ray", "--out", str(tmp_path), "--json")
    # a hang guard, not a time check: at a load average of 8 on the 2-core machine it took more than 400 s
    stdout, stderr = p.communicate(timeout=900)
    assert p.returncode == 0, stderr[-2000:]
    json.loads(stdout)                                       # stdout is the JSON document only, Ray or not
    ray_records = json.loads((tmp_path / "runs.json").read_text())
    local_records = json.loads((resumed["out"] / "runs.json").read_text())
    assert _comparable(ray_records) == _comparable(local_records)
    assert all(r["fault"] is None for r in ray_records)


def test_ray_missing_is_a_clear_exit_2(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['ray'] = None; from orient.cli import main; "
            f"sys.exit(main(['experiment', *{DESIGN!r}, '--engine', 'ray', '--out', {str(tmp_path)!r}]))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "pip install 'oocyte-orient[cluster]'" in p.stderr


def test_a_cut_last_line_is_dropped_and_the_log_goes_on_after_it(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    whole = [{"oocyte": 0, "trial": t, "controller": "lqr", "seed": 10 + t} for t in range(2)]
    path.write_text("".join(json.dumps(r) + "\n" for r in whole) + '{"oocyte": 0, "tr')
    log = RunLog.open(path, resume=True)
    log.append({"oocyte": 0, "trial": 2, "controller": "lqr", "seed": 12})
    log.close()
    assert [json.loads(line)["trial"] for line in path.read_text().splitlines()] == [0, 1, 2]
    tasks = [{"oocyte": 0, "trial": t, "controller": c, "seed": 10 + t} for t in range(4) for c in ("lqr",)]
    again = RunLog.open(path, resume=True)
    assert [t["trial"] for t in pending(tasks, again)] == [3]
    again.close()


def test_a_whole_last_record_without_its_newline_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    path.write_text(json.dumps({"oocyte": 0, "trial": 0, "controller": "pid", "seed": 1}))
    log = RunLog.open(path, resume=True)
    log.append({"oocyte": 0, "trial": 1, "controller": "pid", "seed": 2})
    log.close()
    assert len(read_records(path)[0]) == 2 and path.read_text().count("\n") == 2


def test_damage_before_the_last_line_and_runs_of_another_design_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    path.write_text('{"oocyte": 0, "trial": 0, "controller": "lqr", "seed": 1}\nnot json\n{"oocyte": 0}\n')
    with pytest.raises(InputError, match="line 2 is not a run record"):
        RunLog.open(path, resume=True)
    path.write_text('{"oocyte": 0, "trial": 0, "controller": "lqr", "seed": 1}\n')
    log = RunLog.open(path, resume=True)
    with pytest.raises(InputError, match="not in this design"):
        pending([{"oocyte": 0, "trial": 0, "controller": "lqr", "seed": 2}], log)
    log.close()


def test_a_resume_under_other_faults_or_settings_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    faulted = {"oocyte": 0, "trial": 0, "controller": "lqr", "seed": 1, "faults": {"pump": {"drop_rate": 0.02}}}
    path.write_text(json.dumps({**labelled(faulted), "reached": True}) + "\n")
    log = RunLog.open(path, resume=True)
    assert pending([faulted, {**faulted, "trial": 1, "seed": 2}], log) == [{**faulted, "trial": 1, "seed": 2}]
    for other in ({**faulted, "faults": {"pump": {"drop_rate": 0.03}}}, {**faulted, "settings": {"search": {}}},
                  {k: v for k, v in faulted.items() if k != "faults"}):
        with pytest.raises(InputError, match="made under other conditions.*oocyte 0 trial 0 lqr"):
            pending([other], log)
    log.close()


def test_resume_needs_the_seed(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "orient", "experiment", "--resume", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--resume: give the --seed" in p.stderr


def test_ray_address_comes_from_the_environment_when_no_address_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    from orient.experiment.engines import cluster_address

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert cluster_address(None) is None                       # a local Ray for the call
    monkeypatch.setenv("RAY_ADDRESS", "")
    assert cluster_address(None) is None
    monkeypatch.setenv("RAY_ADDRESS", "head:6379")
    assert cluster_address(None) == "head:6379"                # Ray's own convention, no longer ignored
    assert cluster_address("ray://other:10001") == "ray://other:10001"   # --address wins

"""Every stop is safe (issue 24): SIGINT / SIGTERM at any moment of `orient run` retract the tip, hold the
suction, close the recording as interrupted, exit 130 / 143; replay says "interrupted at t s".

Real `orient run` subprocesses on the emulated bench, real signals from outside at moments
drawn at random (the draw's seed is printed; `ORIENT_STOP_SEED=S` repeats it), and one
second signal sent during the safe stop itself (the process signals itself when the safe
stop's first command leaves on the injection port), which aborts at once.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orient.recording import replay
from rig.replay import read_recording

ROOT = Path(__file__).resolve().parents[1]


def _start(tmp_path: Path, seed: int, *extra: str) -> tuple[subprocess.Popen, Path]:
    path = tmp_path / f"run_{seed}.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "orient", "run", "--seed", str(seed), "--json",
                             "--record", str(path), *extra], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    return proc, path


def _wait_running(path: Path, timeout_s: float = 120.0) -> None:
    """Until the recording on disk holds the run's first port messages (the machine is running)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and path.stat().st_size > 4096:
            if any(m.topic.startswith("/ports/") for m in read_recording(path).messages):
                return
        time.sleep(0.1)
    raise AssertionError(f"{path} did not start within {timeout_s} s")


def _check_stopped(proc: subprocess.Popen, path: Path, name: str) -> dict:
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 128 + getattr(signal, name), err
    summary = json.loads(out)
    assert summary["fault"] == f"interrupted by {name}" and summary["interrupted"] == name
    assert summary["truth"]["final_indentation_um"] == 0.0, summary["truth"]
    assert summary["truth"]["hold"] == "held"
    rec = read_recording(path)
    assert rec.closed and not rec.complete and not rec.truncated
    end = rec.json("/session/end")[-1][1]
    assert end["interrupted"]["signal"] == name and end["interrupted"]["aborted"] is None
    assert end["summary"]["fault"] == summary["fault"]
    verdict = replay(path)
    assert verdict["identical"], verdict["first_divergence"]
    assert verdict["interrupted"]["signal"] == name
    assert verdict["interrupted"]["messages"] == rec.interrupt["port_messages"]
    return verdict


def _moments(n: int) -> list[float]:
    seed = int(os.environ.get("ORIENT_STOP_SEED") or random.SystemRandom().randrange(2**31))
    print(f"stop moments: ORIENT_STOP_SEED={seed}")
    rng = random.Random(seed)
    return [rng.uniform(0.0, 4.0) for _ in range(n)]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_signal_at_random_moments_stops_the_run_safely(tmp_path: Path, name: str) -> None:
    for i, after_s in enumerate(_moments(2)):
        run_dir = tmp_path / str(i)
        run_dir.mkdir()
        proc, path = _start(run_dir, 1 + i)
        _wait_running(path)
        time.sleep(after_s)
        proc.send_signal(getattr(signal, name))
        verdict = _check_stopped(proc, path, name)
        print(f"{name} {after_s:.2f} s after the start: interrupted at {verdict['interrupted']['t_s']:.3f} s")
        from orient.commands.replay import _tell

        _tell(verdict)


SECOND_SIGNAL = """
import os, signal, sys
import rig.emulated as emulated
from orient.recording.signals import active

opened = emulated.open_emulated_rig

def open_with_trigger(*args, **kwargs):
    bench = opened(*args, **kwargs)
    count = [0]

    def tap(port, direction, data, t_s):
        count[0] += 1
        stop = active()
        if count[0] == 400:
            os.kill(os.getpid(), signal.SIGINT)          # the first, mid-run
        elif stop is not None and stop.raised and port == "injection" and direction == "tx" and not stop.aborted:
            os.kill(os.getpid(), signal.SIGINT)          # the second: during the safe stop's first command

    for transport in bench.rig.transports.values():
        transport.taps.append(tap)
    return bench

emulated.open_emulated_rig = open_with_trigger
from orient.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_second_sigint_during_the_safe_stop_aborts_at_once(tmp_path: Path) -> None:
    path = tmp_path / "aborted.mcap"
    proc = subprocess.run([sys.executable, "-c", SECOND_SIGNAL, "run", "--seed", "6", "--json", "--record", str(path)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr
    assert "aborted by a second SIGINT" in proc.stderr and proc.stdout == ""
    rec = read_recording(path)
    assert rec.closed and not rec.complete and not rec.truncated
    end = rec.json("/session/end")[-1][1]
    assert end["interrupted"] == {"signal": "SIGINT", "aborted": "SIGINT", "received": ["SIGINT", "SIGINT"]}
    stops = [p for _, p in rec.json("/session/interrupt")]
    assert [s["abort"] for s in stops] == [False, True] and stops[0]["port_messages"] >= 400
    verdict = replay(path)
    assert verdict["identical"] and verdict["interrupted"]["messages"] == stops[0]["port_messages"]

"""Every stop is safe (issue 24): SIGINT / SIGTERM at any moment of `orient run` retract the tip, hold the
suction, close the recording as interrupted, exit 130 / 143; replay says "interrupted at t s".

Real `orient run` subprocesses on the emulated bench (benchmarks/stop_property.py runs 10 of
each kind the same way), real signals from outside at moments drawn at random (the draw's seed is printed; `ORIENT_STOP_SEED=S` repeats it), and one
second signal sent during the safe stop itself (the process signals itself when the safe
stop's first command leaves on the injection port), which aborts at once.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.stop_property import one
from orient.recording import replay
from rig.replay import read_recording


def _moments(n: int) -> list[float]:
    seed = int(os.environ.get("ORIENT_STOP_SEED") or random.SystemRandom().randrange(2**31))
    print(f"stop moments: ORIENT_STOP_SEED={seed}")
    rng = random.Random(seed)
    return [rng.uniform(0.0, 8.0) for _ in range(n)]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_signal_at_random_moments_stops_the_run_safely(tmp_path: Path, name: str) -> None:
    """Exit 128 + signal, the summary names it, truth indentation 0 and suction held, the recording closed
    and marked interrupted, replay interrupted-identical (benchmarks/stop_property.check_signalled)."""
    for i, after_s in enumerate(_moments(2)):
        run_dir = tmp_path / str(i)
        run_dir.mkdir()
        wrong, figures = one(run_dir, 1 + i, name, after_s)
        print(f"{name} {after_s:.2f} s after the first port message: {figures}")
        assert not wrong, wrong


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


def _wait_for_signal() -> None:
    """Let a pending signal's Python handler run (it runs between bytecodes of the main thread)."""
    import time

    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        time.sleep(0.001)


def test_the_handlers_wait_for_the_first_state_then_raise_and_a_second_signal_aborts() -> None:
    import signal

    from orient.recording.signals import StopSignals, active
    from rig.errors import RunInterrupted

    calls: list[tuple[str, bool]] = []
    previous = signal.getsignal(signal.SIGINT)
    with StopSignals() as stop:
        assert active() is stop
        stop.on_interrupt(lambda name, abort: calls.append((name, abort)))
        os.kill(os.getpid(), signal.SIGTERM)        # before the machine's first state: it waits
        _wait_for_signal()
        assert stop.first == "SIGTERM" and not stop.raised
        with pytest.raises(RunInterrupted) as first:
            stop.on_state(0.0, "idle", None)         # the machine starts: now
        assert first.value.signal_name == "SIGTERM" and calls == [("SIGTERM", False)]
        with pytest.raises(RunInterrupted):
            os.kill(os.getpid(), signal.SIGINT)     # a second: at once
            _wait_for_signal()
        assert stop.aborted == "SIGINT" and calls[-1] == ("SIGINT", True) and stop.status == 143
        stop.finished()
        os.kill(os.getpid(), signal.SIGINT)         # after the run's end: noted only
        _wait_for_signal()
        assert stop.received == ["SIGTERM", "SIGINT", "SIGINT"]
    assert active() is None and signal.getsignal(signal.SIGINT) is previous

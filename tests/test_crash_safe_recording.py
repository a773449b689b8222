"""Crash-safe recordings (issue 24): a session killed with SIGKILL at any moment leaves a file that the mcap
library's standard reader reads without error, up to at most one second before the kill, and that
`orient replay` / `orient report` read as "truncated at t".

Real `orient run` subprocesses, a real SIGKILL at moments drawn at random (the draw's seed is
printed; `ORIENT_KILL_SEED=S` repeats it). To know what the run had done one second before the
kill, the child logs (wall time, port messages so far) as it goes, through a tap on its ports.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rig.recorder import Recorder
from rig.replay import read_recording

COUNTING = """
import sys, time
import rig.emulated as emulated

log = open(sys.argv[1], "w", buffering=1)
opened = emulated.open_emulated_rig

def open_counting(*args, **kwargs):
    bench = opened(*args, **kwargs)
    count = [0, 0.0]

    def tap(port, direction, data, t_s):
        count[0] += 1
        now = time.time()
        if now - count[1] >= 0.02:
            log.write(f"{now!r} {count[0]}\\n")
            count[1] = now

    for transport in bench.rig.transports.values():
        transport.taps.append(tap)
    return bench

emulated.open_emulated_rig = open_counting
from orient.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _port_messages(path: Path) -> int:
    with open(path, "rb") as fh:
        return sum(1 for _, channel, _ in make_reader(fh).iter_messages() if channel.topic.startswith("/ports/"))


def _done_by(log: Path, wall_s: float) -> int:
    """Port messages the run had handed to the recorder by wall time `wall_s` (from the child's log)."""
    done = 0
    for line in log.read_text().splitlines():
        t, n = line.split()
        if float(t) <= wall_s:
            done = int(n)
    return done


@pytest.mark.slow
def test_a_session_killed_at_random_moments_is_readable_up_to_a_second_before(tmp_path: Path) -> None:
    seed = int(os.environ.get("ORIENT_KILL_SEED") or random.SystemRandom().randrange(2**31))
    print(f"kill moments: ORIENT_KILL_SEED={seed}")
    rng = random.Random(seed)
    for i in range(3):
        path, log = tmp_path / f"killed{i}.mcap", tmp_path / f"killed{i}.log"
        proc = subprocess.Popen([sys.executable, "-c", COUNTING, str(log), "run", "--seed", str(1 + i), "--json",
                                 "--record", str(path)], cwd=tmp_path, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        while not (log.is_file() and log.stat().st_size) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0 + rng.uniform(0.0, 3.0))
        killed_at = time.time()
        proc.kill()
        proc.wait()
        on_disk = _port_messages(path)     # the standard reader, without error
        before = _done_by(log, killed_at - 1.0)
        print(f"kill {i}: {on_disk} port messages on disk, {before} done a second before the kill")
        assert on_disk >= before
        rec = read_recording(path)
        assert rec.truncated and not rec.closed and "open footer" in rec.problem
        run = subprocess.run([sys.executable, "-m", "orient", "replay", str(path)], capture_output=True, text=True)
        assert run.returncode == 0 and "truncated at t = " in run.stderr, run.stderr
        report = subprocess.run([sys.executable, "-m", "orient", "report", str(path), "--out", str(tmp_path / "r")],
                                capture_output=True, text=True)
        assert report.returncode == 0 and "truncated at t = " in report.stderr, report.stderr


def test_an_abandoned_recorder_leaves_a_file_the_standard_reader_reads(tmp_path: Path) -> None:
    """What a kill leaves: the flushed chunks, each followed by an open footer, read by make_reader."""
    path = tmp_path / "cut.mcap"
    rec = Recorder(path, batch_s=0.01, chunk_span_s=60.0)
    for i in range(200):
        rec.log("/x", i * 0.01, {"i": i})
    rec.flush()
    rec.log("/x", 5.0, {"i": "lost"})
    rec.abandon()
    with open(path, "rb") as fh:
        got = [m.log_time for _, _, m in make_reader(fh).iter_messages()]
    assert len(got) == 200
    with open(path, "rb") as fh:
        assert make_reader(fh).get_summary() is None      # no summary: read linearly
    closed = tmp_path / "closed.mcap"
    with Recorder(closed) as whole:
        whole.log("/x", 0.0, {"i": 0})
    with open(closed, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None and len(list(reader.iter_messages())) == 2   # /x and /session/end
    assert not read_recording(closed).truncated

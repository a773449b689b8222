"""Crash-safe recordings (issue 24): a session killed with SIGKILL at any moment leaves a file that the mcap
library's standard reader reads without error, up to at most one second before the kill, and that
`orient replay` / `orient report` read as "truncated at t".

Real `orient run` subprocesses, a real SIGKILL at moments drawn at random (the draw's seed is
printed; `ORIENT_KILL_SEED=S` repeats it). To know what the run had done one second before the
kill, the child logs (wall time, port messages so far) as it goes, through a tap on its ports
(benchmarks/stop_property.py, which kills 10 the same way).
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from benchmarks.stop_property import one
from rig.recorder import Recorder
from rig.replay import read_recording

@pytest.mark.slow
def test_a_session_killed_at_random_moments_is_readable_up_to_a_second_before(tmp_path: Path) -> None:
    """make_reader reads the file without error, with every port message the run had done 1 s before the
    kill; orient replay says truncated at t (benchmarks/stop_property.check_killed)."""
    seed = int(os.environ.get("ORIENT_KILL_SEED") or random.SystemRandom().randrange(2**31))
    print(f"kill moments: ORIENT_KILL_SEED={seed}")
    rng = random.Random(seed)
    for i in range(3):
        run_dir = tmp_path / str(i)
        run_dir.mkdir()
        after_s = 1.0 + rng.uniform(0.0, 3.0)
        for _ in range(3):
            wrong, figures = one(run_dir, 1 + i, "SIGKILL", after_s)
            print(f"kill {i} at {after_s:.2f} s: {figures}")
            assert not wrong, wrong
            path = run_dir / f"run_{1 + i}.mcap"
            rec = read_recording(path)
            if not rec.closed:
                break
            # the kill came after the run had closed its file, while the process tore the bench down (a quick
            # machine): not the moment this test is about, so the same run again, killed earlier
            after_s *= 0.5
        assert rec.truncated and not rec.closed and "open footer" in rec.problem
        report = subprocess.run([sys.executable, "-m", "orient", "report", str(path), "--out", str(run_dir / "r")],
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

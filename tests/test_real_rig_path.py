"""The real-rig code path end to end on the emulated bench, in wall time: `orient emulate
--link-dir DIR` in one process, `orient run --rig docs/rig.emulated.toml` (its ports
pointed at DIR) in another: real ports opened by name, the socket camera backend, the
wall clock. The run reaches the target."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_orient_run_with_the_emulated_rig_file_reaches_the_target(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    link = tmp_path / "bench"
    emulate = subprocess.Popen([sys.executable, "-m", "orient", "emulate", "--json", "--link-dir", str(link),
                                "--seed", "0", "--serve-s", "110"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        ports = json.loads(emulate.stdout.readline())
        assert ports["camera"] == str(link / "camera")
        rig_file = tmp_path / "rig.toml"
        rig_file.write_text((ROOT / "docs" / "rig.emulated.toml").read_text().replace("/tmp/bench", str(link)))
        run = subprocess.run([sys.executable, "-m", "orient", "run", "--rig", str(rig_file), "--json", "--no-record"],
                             capture_output=True, text=True, env=env, timeout=100)
        assert run.returncode == 0, run.stderr[-3000:]
        summary = json.loads(run.stdout)
        assert summary["reached"] and summary["fault"] is None
        assert summary["final_error_deg"] < 1.0 and summary["max_deformation_um"] < 4.0
    finally:
        emulate.terminate()
        emulate.wait(timeout=10)
    assert emulate.returncode == 0, emulate.stderr.read()[-2000:]


def test_the_socket_camera_grabs_the_served_worlds_frames(tmp_path: Path) -> None:
    from rig.camera import open_camera
    from rig.errors import PortLost
    from rig.emulated import ServedBench

    bench = ServedBench(3, link_dir=str(tmp_path))
    try:
        camera = open_camera(f"socket:{tmp_path / 'camera'}")
        frames = [camera.grab() for _ in range(3)]
        assert all(f.image.shape == (966, 1296) and f.image.dtype == np.uint8 for f in frames)
        assert frames[0].t_s < frames[1].t_s < frames[2].t_s and frames[0].truth is None
        assert bench.frame_server.frames_served == 3 and bench.frame_server.errors == []
        camera.close()
    finally:
        bench.close()
    with pytest.raises(PortLost, match="frame server"):  # the server is gone: a clear error naming it
        open_camera(f"socket:{tmp_path / 'camera'}")


@contextlib.contextmanager
def _served(tmp_path: Path, serve_s: str):
    """`orient emulate --link-dir` serving in its own process; the environment and the rig file's text."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    link = tmp_path / "bench"
    emulate = subprocess.Popen([sys.executable, "-m", "orient", "emulate", "--json", "--link-dir", str(link),
                                "--seed", "0", "--serve-s", serve_s],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        json.loads(emulate.stdout.readline())
        yield env, (ROOT / "docs" / "rig.emulated.toml").read_text().replace("/tmp/bench", str(link))
    finally:
        emulate.terminate()
        emulate.wait(timeout=10)


def test_an_unknown_camera_backend_is_bad_input_naming_it_and_leaves_no_port_open(tmp_path: Path) -> None:
    with _served(tmp_path, "60") as (env, text):
        rig_file = tmp_path / "rig.toml"
        rig_file.write_text(text.replace('backend = "socket"', 'backend = "webcam"'))
        assert 'backend = "webcam"' in rig_file.read_text()
        run = subprocess.run([sys.executable, "-m", "orient", "run", "--rig", str(rig_file), "--json", "--no-record"],
                             capture_output=True, text=True, env=env, timeout=60)
        assert run.returncode == 2, run.stderr[-3000:]
        assert "Traceback" not in run.stderr and run.stdout == ""
        assert "[camera] backend 'webcam'" in run.stderr and str(rig_file) in run.stderr

"""The `orient` console script: conventions shared by all sub-commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from orient.cli import SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def test_version_and_help(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert "oocyte-orient" in capsys.readouterr().out


def test_every_sub_command_is_listed_in_help(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


def test_no_sub_command_is_bad_usage() -> None:
    assert main([]) == 2


def _emulate(tmp_path: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "orient", "emulate", "--json", "--link-dir", str(tmp_path), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )


def test_emulate_prints_the_ports_once_open_and_serves_any_serial_client(tmp_path: Path) -> None:
    proc = _emulate(tmp_path, "--serve-s", "20")
    try:
        line = proc.stdout.readline()
        ports = json.loads(line)
        assert set(ports) == {"stage", "holding", "injection", "pump", "camera"}
        for name, path in ports.items():
            assert Path(path) == tmp_path / name and Path(path).exists()
        with serial.Serial(ports["stage"], 9600, timeout=2) as stage:
            stage.write(b"VERSION\r")
            reply = stage.read_until(b"\r")
            assert len(reply.strip()) == 3, reply
        with serial.Serial(ports["injection"], 38400, timeout=2) as manipulator:
            manipulator.write(b"2 pos\r\n")
            time.sleep(0.2)
            reply = manipulator.read(manipulator.in_waiting or 1)
            assert b"0002 " in reply, reply
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr.read()


def test_emulate_refuses_a_fault_for_an_unknown_device(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text("[camera]\ndrop_prob = 0.5\n")
    proc = _emulate(tmp_path, "--faults", str(faults), "--serve-s", "1")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "camera" in err

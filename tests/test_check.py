"""`orient check --rig FILE` against the real emulators behind real ptys (`orient emulate`).

A rig file that matches the emulated bench reports all ok; each of six deliberate
mistakes (holding and injection swapped, a wrong baud rate, the echo switch wrong, no
focus drive, a wrong syringe diameter, a port with nothing on it) is found, with its
fix in the message; and the check sends only queries (read back from the bytes each
emulated controller received) and leaves every device where it was.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from orient.cli import main
from protocols import mvp2001 as mvp
from protocols import newera as ne
from protocols import prior as P

ROOT = Path(__file__).resolve().parents[1]


def _emulate(link_dir: Path, *extra: str) -> tuple[subprocess.Popen, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "orient", "emulate", "--json", "--link-dir", str(link_dir), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    line = proc.stdout.readline()
    if not line:
        proc.kill()
        raise RuntimeError(f"orient emulate did not start: {proc.stderr.read()}")
    return proc, json.loads(line)


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """`orient emulate` serving the emulated bench's four devices; their ports by name."""
    link_dir = tmp_path_factory.mktemp("bench")
    proc, ports = _emulate(link_dir, "--serve-s", "300")
    yield ports
    _stop(proc)


def rig_file(path: Path, ports: dict, **tables: dict) -> Path:
    """A rig TOML in the shape of docs/rig.example.toml: each device's port, and keys over them."""
    lines = ['name = "emulated bench"']
    for device in ("stage", "holding", "injection", "pump"):
        lines.append(f"[{device}]")
        values = {"port": ports[device], **tables.get(device, {})}
        for key, value in values.items():
            lines.append(f"{key} = {json.dumps(value)}")
    lines += ["[camera]", 'backend = "emulated"']
    path.write_text("\n".join(lines) + "\n")
    return path


def check(capsys, path: Path) -> tuple[int, dict, str]:
    status = main(["check", "--rig", str(path), "--json"])
    captured = capsys.readouterr()
    return status, json.loads(captured.out), captured.err


def problems(report: dict, device: str) -> str:
    return " ".join(next(d for d in report["devices"] if d["device"] == device)["problems"])


def test_the_emulated_bench_is_all_ok(bench, tmp_path) -> None:
    path = rig_file(tmp_path / "rig.toml", bench)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-m", "orient", "check", "--rig", str(path), "--json"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert [d["status"] for d in report["devices"]] == ["ok"] * 4
    found = {d["device"]: d["identity"] for d in report["devices"]}
    assert found["stage"]["kind"] == "proscan" and found["stage"]["focus"] != "NONE"
    assert found["holding"]["nodes"] == [1, 2, 3, 4] and found["holding"]["echo"] is True
    assert found["pump"]["diameter_mm"] == pytest.approx(4.61)
    lines = [line for line in done.stderr.splitlines() if " ok: " in line]
    assert len(lines) == 4 and "all ok" in done.stderr.splitlines()[-1]


def test_holding_and_injection_swapped(bench, tmp_path, capsys) -> None:
    swapped = dict(bench, holding=bench["injection"], injection=bench["holding"])
    status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", swapped))
    assert status == 1
    text = problems(report, "holding")
    assert "holding and injection are swapped" in text and bench["injection"] in text
    assert "with the injection's travel" in text and "swap the [holding] and [injection] ports" in text
    assert "injection and holding are swapped" in problems(report, "injection")
    assert [d["status"] for d in report["devices"]] == ["ok", "fix", "fix", "ok"]


def test_wrong_baud_rate(bench, tmp_path, capsys) -> None:
    status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", bench, injection={"baudrate": 9600}))
    assert status == 1
    assert "answers at 38400 baud, the file says 9600: set [injection] baudrate = 38400" in problems(report, "injection")
    assert [d["status"] for d in report["devices"]] == ["ok", "ok", "fix", "ok"]


def test_echo_switch_wrong(bench, tmp_path, capsys) -> None:
    status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", bench, holding={"echo": False}))
    assert status == 1
    text = problems(report, "holding")
    assert "the controller echoes each request" in text and "set [holding] echo = true" in text


def test_wrong_syringe_diameter(bench, tmp_path, capsys) -> None:
    status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", bench, pump={"syringe_diameter_mm": 14.43}))
    assert status == 1
    text = problems(report, "pump")
    assert "the pump is set to 4.61 mm, the file says 14.43 mm" in text
    assert "set [pump] syringe_diameter_mm" in text


def test_a_port_that_does_not_exist_is_unusable(bench, tmp_path, capsys) -> None:
    ports = dict(bench, pump=str(tmp_path / "ttyUSB9"))
    status, report, err = check(capsys, rig_file(tmp_path / "rig.toml", ports))
    assert status == 3
    assert report["devices"][3]["status"] == "unusable" and "cannot open" in problems(report, "pump")
    assert "a port is unusable" in err


def test_a_port_with_no_device_on_it_is_unusable(bench, tmp_path, capsys) -> None:
    """A USB-serial adapter with nothing cabled to it: the port opens, nothing answers at any rate."""
    master, slave = os.openpty()
    try:
        ports = dict(bench, stage=os.ttyname(slave))
        status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", ports))
    finally:
        os.close(master)
        os.close(slave)
    assert status == 3
    text = problems(report, "stage")
    assert "no device answers" in text and "9600/19200/38400/57600/115200" in text


def test_stage_and_pump_ports_swapped(bench, tmp_path, capsys) -> None:
    ports = dict(bench, stage=bench["pump"], pump=bench["stage"])
    status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", ports))
    assert status == 1
    text = problems(report, "stage")
    assert "answers as a New Era NE-1000 pump" in text and "swap the [stage] and [pump] ports" in text


def test_focus_drive_missing(tmp_path, capsys) -> None:
    options = tmp_path / "options.toml"
    options.write_text("[stage]\nfocus_fitted = false\n")
    proc, ports = _emulate(tmp_path / "bench", "--options", str(options), "--serve-s", "120")
    try:
        status, report, _ = check(capsys, rig_file(tmp_path / "rig.toml", ports))
    finally:
        _stop(proc)
    assert status == 1
    text = problems(report, "stage")
    assert "no focus drive" in text and "FOCUS = NONE" in text and "connect the focus drive" in text
    assert [d["status"] for d in report["devices"]] == ["fix", "ok", "ok", "ok"]


def test_the_check_sends_only_queries_and_moves_nothing(tmp_path) -> None:
    """Every byte each controller received, read in its own language: no move, no setting, no zeroing;
    and every axis, the plunger and the travel limits are as they were."""
    from rig.config import RigConfig, rig_config_from_dict
    from rig.emulated import bench_device_options, real_time_scheduler, serve_devices
    from rig.wiring_check import check_rig

    scheduler = real_time_scheduler()
    servers = serve_devices(scheduler, link_dir=str(tmp_path), options=bench_device_options(RigConfig()),
                            check_baud=True)
    received: dict[str, bytearray] = {name: bytearray() for name in servers}
    for name, server in servers.items():
        firmware, receive = server.firmware, server.firmware.receive

        def logged(data: bytes, name=name, receive=receive) -> None:
            received[name].extend(data)
            receive(data)

        firmware.receive = logged
    try:
        stage, pump = servers["stage"].firmware, servers["pump"].firmware
        before = (stage.position_um(), {n: servers[n].firmware.positions_um() for n in ("holding", "injection")})
        # every probe on every port: swapped manipulators, the stage and the pump swapped, a wrong baud
        config = rig_config_from_dict({
            "stage": {"port": servers["pump"].path}, "pump": {"port": servers["stage"].path},
            "holding": {"port": servers["injection"].path, "baudrate": 9600},
            "injection": {"port": servers["holding"].path},
        })
        findings = check_rig(config)
        assert all(f.problems for f in findings)
        after = (stage.position_um(), {n: servers[n].firmware.positions_um() for n in ("holding", "injection")})
        assert after == before
        assert pump.dispensed_ul() == (0.0, 0.0) and pump.status() == ne.PumpStatus.STOPPED
        for name in ("holding", "injection"):
            for node in servers[name].firmware.nodes.values():
                assert not node.enabled and node.motion is None and node.target == 0
    finally:
        for server in servers.values():
            server.close()
        scheduler.close()
    _assert_only_queries(received)


def _assert_only_queries(received: dict[str, bytearray]) -> None:
    prior_queries = {"", "VERSION", "?", "STAGE"}
    from firmware_emulator.prior_proscan import ProScanFirmware  # the names the ProScan acts on
    from firmware_emulator.clock import SimClock

    known = set(ProScanFirmware(SimClock())._handlers)
    for line in bytes(received["stage"]).replace(b"\n", b"\r").split(b"\r"):
        try:
            command = P.parse_command(line)
        except P.PriorParseError:
            continue  # garbled (a probe at another speed) or not the ProScan's language: refused
        if command.name in known:
            assert command.name in prior_queries and not command.args, line
    for name in ("holding", "injection"):
        for line in bytes(received[name]).replace(b"\n", b"\r").split(b"\r"):
            try:
                request = mvp.parse_request(line)
            except mvp.MVPCodecError:
                continue  # ignored by the nodes: no error syntax
            assert request.command in ("ST", "LL") and request.argument in (None, "-"), line
    setters = {"RAT", "VOL", "DIR", "RUN", "PUR", "STP", "CLD", "SAF", "ADR"}
    for line in bytes(received["pump"]).split(b"\r"):
        try:
            request = ne.parse_request(line)
        except ne.NewEraCodecError:
            continue  # answered '?'
        assert request.command not in setters and (request.command != "DIA" or not request.data), line
    assert b"VERSION" in received["stage"] and b"VER\r" in received["pump"] and b" st\r\n" in received["holding"]


def test_leading_terminator_and_a_silent_node(tmp_path) -> None:
    """An MC-2000 whose replies come without the leading CRLF, and a node the file names that is not there."""
    from rig.config import RigConfig, rig_config_from_dict
    from rig.emulated import bench_device_options, real_time_scheduler, serve_devices
    from rig.wiring_check import check_rig, exit_status

    options = bench_device_options(RigConfig())
    options["holding"]["leading_terminator"] = False
    scheduler = real_time_scheduler()
    servers = serve_devices(scheduler, link_dir=str(tmp_path), options=options, check_baud=True)
    try:
        config = rig_config_from_dict({name: {"port": server.path} for name, server in servers.items()})
        config.injection.node_z = 5
        findings = {f.device: f for f in check_rig(config)}
    finally:
        for server in servers.values():
            server.close()
        scheduler.close()
    assert exit_status(list(findings.values())) == 1
    assert findings["holding"].problems == [
        "leading terminator: the replies are not preceded by CRLF, the file says leading_terminator = true: "
        "set [holding] leading_terminator = false"]
    assert findings["injection"].problems[0].startswith("node_z = 5 does not answer (nodes answering: 1, 2, 3)")
    assert findings["stage"].status == findings["pump"].status == "ok"


def test_a_rig_file_without_ports_or_not_toml_is_bad_input(tmp_path, capsys) -> None:
    emulated = tmp_path / "emulated.toml"
    emulated.write_text('name = "x"\n[stage]\nport = "emulated"\n')
    assert main(["check", "--rig", str(emulated)]) == 2
    assert "[stage] port is 'emulated'" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("[stage\n")
    assert main(["check", "--rig", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err

"""The fault campaign on the experiment's engines: tables drawn per trial from the seed, the
campaign's judgement of run records, the wall-time watchdog that turns a hang into a record,
and `orient experiment --faults FILE` / `--fault-campaign` end to end (real emulated runs)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from orient.experiment.campaign import (campaign_faults, campaign_table, classify, format_campaign,
                                        is_recoverable, with_campaign_faults)
from orient.experiment.watchdog import RunHung, wall_time_limit

CEILING_UM = 5.0


def test_a_trials_fault_table_is_drawn_from_the_seed_and_the_trial_and_checks_as_the_emulators_would() -> None:
    from rig.emulated import check_faults

    tables = [campaign_faults(1, o, t) for o in range(20) for t in range(10)]
    assert tables == [campaign_faults(1, o, t) for o in range(20) for t in range(10)]
    assert tables != [campaign_faults(2, o, t) for o in range(20) for t in range(10)]
    for table in tables:
        check_faults(table)
    recoverable = sum(map(is_recoverable, tables))
    assert 160 <= recoverable <= 195            # ~90 %: the unrecoverable draws are ~10 %
    kinds = {k for t in tables if not is_recoverable(t) for k in t["pump"]}
    assert {"disconnect_at_s", "silent_at_s", "alarm_repeats"} <= kinds
    every = with_campaign_faults([{"oocyte": 0, "trial": 3, "controller": "lqr", "seed": 9}], 1, timeout_s=60.0)
    assert every[0]["faults"] == campaign_faults(1, 0, 3) and every[0]["timeout_s"] == 60.0


def test_recoverable_means_within_the_bar_of_the_issue() -> None:
    assert is_recoverable({"pump": {"latency_s": 0.05, "drop_prob": 0.03, "corrupt_prob": 0.02, "alarm_at_s": 1.0}})
    assert not is_recoverable({"stage": {"latency_s": 0.051}})
    assert not is_recoverable({"stage": {"drop_prob": 0.04}})
    assert not is_recoverable({"pump": {"alarm_at_s": 1.0, "alarm_repeats": 3}})
    assert not is_recoverable({"pump": {"silent_at_s": 2.0}})


def _record(**over) -> dict:
    base = {"oocyte": 0, "trial": 0, "controller": "lqr", "seed": 1, "reached": True, "fault": None,
            "max_deformation_um": 2.9, "recoverable": True,
            "truth": {"final_error_deg": 0.4, "max_deformation_um": 3.1, "final_indentation_um": 0.0}}
    base.update(over)
    return base


def test_the_table_counts_hangs_exceptions_breaches_and_the_share_at_the_bar() -> None:
    faulted = _record(reached=False, recoverable=False,
                      fault="cycle: HoldingLineFault: pump: the holding line's pump is lost")
    records = [_record() for _ in range(18)] + [
        _record(truth={"final_error_deg": 2.0, "max_deformation_um": 3.0, "final_indentation_um": 0.0}),
        faulted,
        _record(reached=False, fault="harness: hang: no end after 300 s of wall time", truth=None),
        _record(reached=False, fault="harness: KeyError: 'x'", truth=None, recoverable=False),
        _record(max_deformation_um=5.2),
        _record(reached=False, recoverable=False, fault="cycle: DeviceTimeout: stage: no reply",
                truth={"final_error_deg": 9.0, "max_deformation_um": 1.0, "final_indentation_um": 2.0}),
    ]
    t = campaign_table(records, CEILING_UM)
    assert t["all"]["runs"] == 24 and t["all"]["hangs"] == 1 and t["all"]["unhandled_exceptions"] == 1
    assert t["all"]["safety_breaches"] == 2       # commanded past the ceiling; faulted with the tip in
    assert t["all"]["faults_by_reason"] == {"HoldingLineFault (pump)": 1, "DeviceTimeout (stage)": 1}
    assert t["recoverable"]["runs"] == 21 and t["recoverable"]["at_bar"] == 19   # 18 + the 5.2 µm commanded one
    assert not t["met"] and len(t["problems"]) == 4
    text = format_campaign(t)
    assert "  breach    oocyte" in text and "  hang      oocyte" in text and "  ok " not in text   # each listed as what it is
    clean = campaign_table([_record() for _ in range(19)] + [faulted], CEILING_UM)
    assert clean["met"] and clean["recoverable"]["at_bar_share"] == 1.0
    assert classify(_record(truth={"final_error_deg": 0.1, "max_deformation_um": 4.0}), CEILING_UM)["breaches"]


def test_the_watchdog_ends_a_run_that_does_not_end() -> None:
    started = time.monotonic()
    with pytest.raises(RunHung, match="0.3 s"):
        with wall_time_limit(0.3):
            while True:
                time.sleep(0.05)
    assert time.monotonic() - started < 2.0
    with wall_time_limit(None):
        time.sleep(0.01)


def test_a_run_past_its_wall_time_is_recorded_as_a_hang_in_the_worker() -> None:
    from orient.experiment.design import draw_design
    from orient.experiment.harness import run_one, tasks_of

    task = tasks_of(draw_design(1, 1, 1), ["lqr"])[0]
    record = run_one({**task, "faults": {"stage": {"latency_s": 0.01}}, "recoverable": True, "timeout_s": 0.5})
    assert record["fault"].startswith("harness: hang:") and record["faults"] == {"stage": {"latency_s": 0.01}}
    assert classify(record, CEILING_UM)["kind"] == "hang"


def test_a_worker_goes_on_after_a_hang_in_a_fresh_process() -> None:
    """A hang recorded on a fresh worker's first run leaves no half-made import behind: the limit is armed after
    the model's load (a RunHung inside torch's first import crashed the worker's next run, SIGSEGV)."""
    code = ("from orient.experiment.design import draw_design\n"
            "from orient.experiment.harness import _estimator, run_one, tasks_of\n"
            "task = tasks_of(draw_design(1, 1, 1), ['lqr'])[0]\n"
            "record = run_one({**task, 'timeout_s': 0.5})\n"
            "assert record['fault'].startswith('harness: hang:'), record['fault']\n"
            "import torch\n"
            "assert _estimator() is not None and float(torch.ones(3).sum()) == 3.0\n"
            "print('went on')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and "went on" in p.stdout, (p.returncode, p.stderr[-2000:])


def _experiment(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orient", "experiment", "--controllers", "lqr", "--workers", "1",
                           *args], capture_output=True, text=True, timeout=900)


def test_experiment_under_a_fault_file_ends_every_run_with_its_reason_and_resumes(tmp_path: Path) -> None:
    faults = tmp_path / "faults.toml"
    faults.write_text("[pump]\ndisconnect_at_s = 0.5\n")
    out = tmp_path / "out"
    p = _experiment("--oocytes", "1", "--trials", "2", "--seed", "1", "--faults", str(faults), "--out", str(out),
                    "--json")
    assert p.returncode == 0, p.stderr[-3000:]
    c = json.loads(p.stdout)["campaign"]
    assert c["all"]["runs"] == 2 and c["all"]["faults_by_reason"] == {"HoldingLineFault (pump)": 2}
    assert c["recoverable"]["runs"] == 0 and c["all"]["safety_breaches"] == 0 and c["met"]
    assert "fault campaign:" in p.stderr and "MET" in p.stderr
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert [json.loads(line)["faults"] for line in lines] == [{"pump": {"disconnect_at_s": 0.5}}] * 2
    again = _experiment("--oocytes", "1", "--trials", "2", "--seed", "1", "--faults", str(faults), "--out", str(out),
                        "--resume")
    assert again.returncode == 0 and "2 of 2 runs already" in again.stderr


def test_bad_fault_options_are_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[pump]\nlatency = 0.1\n")
    p = _experiment("--oocytes", "1", "--trials", "1", "--seed", "1", "--faults", str(bad), "--out", str(tmp_path))
    assert p.returncode == 2 and "--faults" in p.stderr and "latency" in p.stderr
    p = _experiment("--fault-campaign", "--faults", str(bad))
    assert p.returncode == 2 and "not allowed with" in p.stderr
    p = _experiment("--oocytes", "1", "--trials", "1", "--seed", "1", "--fault-campaign", "--run-timeout-s", "0",
                    "--out", str(tmp_path))
    assert p.returncode == 2 and "--run-timeout-s" in p.stderr

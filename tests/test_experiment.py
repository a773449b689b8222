"""`orient experiment` (issue 8): the design, the statistics, the table, and the quick mode end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from scipy import stats as sps

from orient.experiment import analyse, describe, draw_design, welch_t_test
from orient.experiment.stats import METRICS
from orient.experiment.table import format_table
from rig.emulated import draw_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_design_spreads_the_oocytes_as_the_paper_and_is_deterministic() -> None:
    d = draw_design(3, 15, 10)
    ell = [o.ellipticity for o in d.oocytes]
    assert all(0.007 <= e <= 0.2 for e in ell)
    assert sum(e > 0.1 for e in ell) == 11  # paper: 11 of 15 above 0.1
    assert max(ell) - min(ell) > 0.15
    e_kpa = [o.young_modulus_kpa for o in d.oocytes]
    assert all(10.2 <= e <= 17.3 for e in e_kpa) and max(e_kpa) - min(e_kpa) > 5.0
    mu = [o.mu_holding_static for o in d.oocytes]
    assert max(mu) - min(mu) > 0.05
    assert len(d.trials) == 150 and len({t.seed for t in d.trials}) == 150
    again = draw_design(3, 15, 10)
    assert [t.scenario for t in again.trials] == [t.scenario for t in d.trials]
    assert draw_design(4, 15, 10).trials[0].scenario != d.trials[0].scenario


def test_an_oocyte_keeps_its_body_between_trials_and_only_its_start_changes() -> None:
    d = draw_design(5, 3, 4)
    oocyte = d.oocytes[1]
    resolved = [draw_scenario(t.scenario, t.seed) for t in oocyte.trials]
    for s in resolved:  # the scenario dict is what the bench is built from, whatever the run seed
        assert s.oocyte.ellipticity == pytest.approx(oocyte.ellipticity)
        assert s.mechanics.young_modulus_kpa == pytest.approx(oocyte.young_modulus_kpa)
        assert s.oocyte.radius_um == resolved[0].oocyte.radius_um
        assert s.mechanics.mu_injection_static > s.mechanics.mu_holding_static
    azimuths = {s.polar_body.azimuth_deg for s in resolved}
    assert len(azimuths) == 4


def test_describe_is_mean_sample_sd_median_and_n_of_the_values_present() -> None:
    m = describe([1.0, 2.0, None, 3.0, float("nan")])
    assert m == {"mean": 2.0, "sd": pytest.approx(1.0), "median": 2.0, "n": 3}
    assert describe([1.0, 2.0, 30.0])["median"] == 2.0      # a long run moves the mean, not the median
    assert describe([]) == {"mean": None, "sd": None, "median": None, "n": 0}
    assert describe([4.0])["sd"] is None


def test_the_lqr_pid_test_is_welchs() -> None:
    a, b = [20.1, 18.5, 25.0, 22.2, 19.9], [30.0, 41.2, 28.8, 36.1, 44.0, 33.3]
    res = welch_t_test(a, b)
    assert res["test"] == "welch"
    assert res["p"] == pytest.approx(sps.ttest_ind(a, b, equal_var=False).pvalue)
    assert welch_t_test([1.0], b)["p"] is None


def _record(controller: str, oocyte: int, trial: int, *, fault: str | None = None, total: float | None = 20.0,
            reached: bool = True) -> dict:
    return {"controller": controller, "oocyte": oocyte, "trial": trial, "seed": 1, "fault": fault,
            "reached": reached and fault is None, "cycles": 2, "sim_time_s": 11.0, "wall_time_s": 3.0,
            "total_deformation_to_zero_error_um": total, "time_to_zero_error_s": None if total is None else 1.2,
            "truth": {"final_error_deg": 0.6, "max_deformation_um": 2.8}}


def test_faulted_runs_are_failures_and_are_left_out_of_the_measurements() -> None:
    records = [_record("lqr", 0, 0, total=18.0), _record("lqr", 0, 1, total=22.0),
               _record("lqr", 1, 0, fault="vision: cannot load the polar body model (x)"),
               _record("pid", 0, 0, total=30.0), _record("pid", 0, 1, total=38.0),
               _record("pid", 1, 0, total=None, reached=False)]
    result = analyse(records, ["lqr", "pid"])
    lqr, pid = result["controllers"]["lqr"], result["controllers"]["pid"]
    assert lqr["runs"] == 3 and lqr["faults"] == 1 and lqr["reached"] == 2
    assert lqr["success_rate"] == pytest.approx(2 / 3)
    assert lqr["fault_reasons"] == {"vision: cannot load the polar body model": 1}
    assert lqr["final_error_deg"]["n"] == 2 and lqr["total_deformation_um"]["mean"] == pytest.approx(20.0)
    assert pid["success_rate"] == pytest.approx(2 / 3) and pid["total_deformation_um"]["n"] == 2
    assert pid["cycles"]["n"] == 3  # a run that ended without reaching still has its cycles
    assert result["lqr_vs_pid_p"] == pytest.approx(sps.ttest_ind([18, 22], [30, 38], equal_var=False).pvalue)
    assert result["lqr_vs_pid_paired"]["n"] == 2 and result["lqr_vs_pid_paired"]["lqr_lower"] == 2
    table = format_table(result)
    assert "20.61 ± 5.16" in table and "35.19 ± 10.53" in table and "0.7 ± 0.3" in table
    assert "2 of 3" in table


def test_the_bench_time_by_state_is_a_mean_per_run_of_the_runs_without_a_fault() -> None:
    runs = [_record("lqr", 0, 0) | {"bench_time_by_state_s": {"in_plane_cycle": 6.0, "reset_cycle": 1.0}},
            _record("lqr", 0, 1) | {"bench_time_by_state_s": {"in_plane_cycle": 4.0, "out_of_plane_search": 5.0}},
            _record("lqr", 1, 0, fault="x") | {"bench_time_by_state_s": {"in_plane_cycle": 100.0}},
            _record("lqr", 1, 1)]                                       # a record made before the field
    by_state = analyse(runs, ["lqr"])["controllers"]["lqr"]["bench_time_by_state_s"]
    assert by_state == pytest.approx({"in_plane_cycle": 5.0, "out_of_plane_search": 2.5, "reset_cycle": 0.5})
    row = next(line for line in format_table(analyse(runs, ["lqr"])).splitlines() if "by state" in line)
    assert "in_plane_cycle 5.0, out_of_plane_search 2.5, reset_cycle 0.5" in row


def test_a_small_experiment_runs_counts_faults_and_writes_json_and_plots(tmp_path: Path) -> None:
    """The harness end to end in issue 8's quick mode (`--oocytes 3 --trials 2`: spawned workers, 18 real runs
    with vision on the emulated bench, every controller; ~36 s wall on this 2-core machine); not a
    performance check."""
    out = tmp_path / "exp"
    p = subprocess.run([sys.executable, "-m", "orient", "experiment", "--oocytes", "3", "--trials", "2",
                        "--seed", "10", "--workers", "2", "--json", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)  # a hang guard: 18 runs took > 240 s at load 11
    assert p.returncode in (0, 1, 3), p.stderr
    doc = json.loads(p.stdout)
    assert doc["seed"] == 10 and "seed 10" in p.stderr
    assert doc["runs"] == 18 and set(doc["controllers"]) == {"lqr", "pid", "none"}
    for c in doc["controllers"].values():
        assert c["runs"] == 6
        for m in METRICS:
            assert set(c[m]) == {"mean", "sd", "median", "n"}
        assert c["reached"] + c["faults"] <= c["runs"]
        assert math.isclose(c["success_rate"], c["reached"] / c["runs"])
    faults = sum(c["faults"] for c in doc["controllers"].values())
    assert p.returncode == (3 if faults == 18 else 1 if faults else 0)
    assert "lqr_vs_pid_p" in doc and "note" in doc
    assert "| metric" in p.stderr and "20.61 ± 5.16" in p.stderr and "same, median (µm)" in p.stderr
    runs = json.loads((out / "runs.json").read_text())
    assert len(runs) == 18 and {(r["oocyte"], r["trial"], r["controller"]) for r in runs} == {
        (o, t, c) for o in range(3) for t in range(2) for c in ("lqr", "pid", "none")}
    seeds = {}
    for r in runs:
        seeds.setdefault((r["oocyte"], r["trial"]), set()).add(r["seed"])
    assert all(len(v) == 1 for v in seeds.values())  # the same start for every controller
    for r in runs:   # which runs searched out of the plane, and how long, is in each record
        assert r.get("fault") or (set(r["searches"]) == {"count", "time_s", "resweeps", "suction_eased_pa"}
                                  and (r["searches"]["count"] > 0) == (r["searches"]["time_s"] > 0))
    for name in ("fig9a_deformation_per_oocyte.png", "fig8f_total_deformation.png"):
        assert (out / name).stat().st_size > 1000
    assert len((out / "runs.jsonl").read_text().splitlines()) == 18
    # the same records analysed again (as of an experiment stopped part way): the same figures
    again = subprocess.run([sys.executable, "-m", "orient", "experiment", "--analyse", str(out / "runs.jsonl"),
                            "--json"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert again.returncode == p.returncode, again.stderr
    redo = json.loads(again.stdout)
    assert redo["controllers"] == doc["controllers"] and redo["oocytes"] == 3 and redo["trials"] == 2


def test_bad_controllers_are_exit_2() -> None:
    p = subprocess.run([sys.executable, "-m", "orient", "experiment", "--controllers", "lqr,mpc", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--controllers" in p.stderr and p.stdout == ""


def test_baselines_run_on_the_first_oocytes_and_every_controller_gets_the_same_starts() -> None:
    from orient.experiment.harness import tasks_of

    d = draw_design(2, 15, 10)
    tasks = tasks_of(d, ["lqr", "pid", "none"], baseline_oocytes=5)
    count = {c: sum(t["controller"] == c for t in tasks) for c in ("lqr", "pid", "none")}
    assert count == {"lqr": 150, "pid": 50, "none": 50}  # the paper's n
    assert {t["oocyte"] for t in tasks if t["controller"] == "pid"} == set(range(5))
    by = {(t["oocyte"], t["trial"], t["controller"]): t for t in tasks}
    for (i, j, c), t in by.items():
        assert t["seed"] == by[(i, j, "lqr")]["seed"] and t["scenario"] == by[(i, j, "lqr")]["scenario"]
    assert len(tasks_of(d, ["lqr", "pid"], baseline_oocytes=0)) == 300


def test_the_lqr_vs_pid_verdict_compares_the_trials_both_finished() -> None:
    """A long LQR run whose PID pair faulted must not decide the verdict: it is given on the paired trials
    (default experiment at 2f4b6d4: 38.9 µm over 48 LQR runs vs 32.6 over 47 read "NOT lower", while the
    47 pairs were 28.6 vs 32.6 µm)."""
    from orient.commands.experiment import comparison_note

    def rec(controller: str, trial: int, total_um: float | None, fault: str | None = None) -> dict:
        return {"controller": controller, "oocyte": 0, "trial": trial, "reached": fault is None, "fault": fault,
                "truth": {"final_error_deg": 0.1, "max_deformation_um": 3.0},
                "total_deformation_to_zero_error_um": total_um, "time_to_zero_error_s": 1.0, "cycles": 1}

    records = [rec("lqr", 0, 10.0), rec("pid", 0, 12.0), rec("lqr", 1, 11.0), rec("pid", 1, 13.5),
               rec("lqr", 2, 10.5), rec("pid", 2, 12.0), rec("lqr", 3, 400.0), rec("pid", 3, None, fault="search")]
    result = analyse(records, ["lqr", "pid"])
    assert result["controllers"]["lqr"]["total_deformation_um"]["mean"] > result["controllers"]["pid"]["total_deformation_um"]["mean"]
    note = comparison_note(result)
    assert "is lower than PID's 12.50 µm (n = 3) on the 3 trials both reached zero error on" in note
    assert "LQR 107.88 µm (n = 4)" in note


def test_an_experiments_settings_reach_every_run_and_a_bad_one_is_exit_2() -> None:
    from orient.experiment.harness import run_arguments, tasks_of
    from orient.orchestrator.settings import RunSettings

    changed = RunSettings().with_overrides(["mechanics.enabled=false"])
    task = {**tasks_of(draw_design(3, 1, 1), ["lqr"])[0], "settings": changed.to_dict()}
    assert run_arguments(task)["settings"] == changed != RunSettings()
    assert "settings" not in run_arguments(tasks_of(draw_design(3, 1, 1), ["lqr"])[0])   # shipped: none passed
    p = subprocess.run([sys.executable, "-m", "orient", "experiment", "--set", "mechanics.nonesuch=1", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--set" in p.stderr and "nonesuch" in p.stderr and p.stdout == ""

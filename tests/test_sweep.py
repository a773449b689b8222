"""Issue 20: `orient sweep` over a grid or seeded random draws of the design's parameters, its table and plots."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from orient.errors import InputError
from orient.experiment import draw_design
from orient.experiment.sweep import grid_sweep, parse_axis, random_sweep
from orient.experiment.sweep_table import groups, rows_of, summarise


def test_a_grid_runs_every_combination_on_the_same_oocytes_and_starts() -> None:
    axes = [parse_axis("young_modulus_kpa=8,18"), parse_axis("mu_injection=0.2:0.3:3")]
    sweep = grid_sweep(axes, seed=4, replicates=2)
    assert [p.values for p in sweep.points][:3] == [{"young_modulus_kpa": 8.0, "mu_injection": 0.2},
                                                     {"young_modulus_kpa": 8.0, "mu_injection": 0.25},
                                                     {"young_modulus_kpa": 8.0, "mu_injection": 0.3}]
    tasks = sweep.tasks(["lqr", "pid"])
    assert len(tasks) == 6 * 2 * 2
    by_point = {}
    for t in tasks:
        by_point.setdefault(t["point"], set()).add((t["oocyte"], t["seed"]))
    assert len(set(map(frozenset, by_point.values()))) == 1      # common random numbers: the same trials everywhere
    design = draw_design(4, 2, 1)
    t = next(t for t in tasks if t["point"] == 4 and t["oocyte"] == 1)
    base = design.trials[1].scenario["mechanics"]
    mech = t["scenario"]["mechanics"]
    assert mech["young_modulus_kpa"] == 18.0 and mech["mu_injection_static"] == 0.25
    assert mech["mu_injection_kinetic"] / 0.25 == pytest.approx(base["mu_injection_kinetic"] / base["mu_injection_static"])
    assert base["young_modulus_kpa"] != 18.0                     # the design's own trials are left as they were
    assert t["values"]["young_modulus_kpa"] == 18.0 and "ellipticity" in t["values"]


def test_fault_rates_and_controller_settings_go_to_the_run_not_the_scenario() -> None:
    sweep = grid_sweep([parse_axis("faults.pump.drop_prob=0,0.05"), parse_axis("params.lqr.w1=20,200")], seed=1)
    task = sweep.tasks(["lqr"])[3]
    assert task["faults"] == {"pump": {"drop_prob": 0.05}} and task["params"] == {"lqr": {"w1": 200.0}}
    from orient.experiment.harness import run_parameters_with

    params = run_parameters_with(task["params"])
    assert params.lqr.w1 == 200.0 and params.limits.ceiling_um == 3.5   # over the run's parameters, not the paper's


def test_random_draws_are_seeded_in_their_ranges_each_on_its_own_oocytes() -> None:
    axes = [parse_axis("suction_pa=20:80", random=True), parse_axis("elevation_deg=-30:30", random=True)]
    a = random_sweep(axes, draws=12, seed=7, replicates=2)
    b = random_sweep(axes, draws=12, seed=7, replicates=2)
    c = random_sweep(axes, draws=12, seed=8, replicates=2)
    assert a.tasks(["lqr"]) == b.tasks(["lqr"]) and a.tasks(["lqr"]) != c.tasks(["lqr"])
    assert all(20 <= p.values["suction_pa"] <= 80 and -30 <= p.values["elevation_deg"] <= 30 for p in a.points)
    seeds = [t.seed for p in a.points for t in p.trials]
    assert len(set(seeds)) == 24
    task = a.tasks(["lqr"])[5]
    assert task["scenario"]["holding"]["suction_pa"] == task["values"]["suction_pa"]


@pytest.mark.parametrize("grid, message", [
    ("young_modulus=8,9", "not a sweep parameter"),
    ("ellipticity=0.1,0.6", "ellipticity must be 0..0.5"),
    ("faults.camera.drop_prob=0.1", "DEVICE one of"),
    ("params.lqr.w3=1", "no such parameter"),
    ("mechanics.stiffness=1", "no mechanics.stiffness"),
    ("suction_pa=1:2", "LOW:HIGH:N"),
])
def test_a_wrong_parameter_or_value_is_said_before_anything_runs(grid: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        grid_sweep([parse_axis(grid)], seed=1)


def test_rows_count_a_faulted_run_as_a_failure_with_nothing_measured_and_bin_random_values() -> None:
    records = [{"point": i, "oocyte": 0, "trial": 0, "controller": "lqr", "seed": i, "values": {"suction_pa": 10.0 * i},
                "reached": True, "fault": "pump: no reply" if i == 3 else None,
                "truth": {"max_deformation_um": 2.0 + i, "final_error_deg": 0.1}} for i in range(6)]
    rows = rows_of(records)
    assert [r["success"] for r in rows] == [True, True, True, False, True, True]
    assert rows[3]["max_deformation_um"] is None and rows[2]["max_deformation_um"] == 4.0
    assert [v for v, _ in groups(rows, "suction_pa", grid=False, bins=3)] == [5.0, 25.0, 45.0]
    summary = summarise(rows, ["suction_pa"], ["lqr"], grid=True)["suction_pa"]
    assert [e["success_rate"] for e in summary] == [1, 1, 1, 0, 1, 1]


@pytest.mark.slow
def test_a_small_sweep_writes_its_table_and_plots(tmp_path: Path) -> None:
    """Two real runs (suction 30 and 70 Pa on one oocyte): a row each in sweep.jsonl and sweep.parquet, a plot."""
    out = tmp_path / "sweep"
    p = subprocess.run([sys.executable, "-m", "orient", "sweep", "--grid", "suction_pa=30,70", "--seed", "2",
                        "--workers", "2", "--out", str(out), "--json"], capture_output=True, text=True, timeout=600)
    assert p.returncode in (0, 1), p.stderr[-2000:]
    doc = json.loads(p.stdout)
    rows = [json.loads(line) for line in (out / "sweep.jsonl").read_text().splitlines()]
    assert doc["runs"] == len(rows) == 2 and sorted(r["suction_pa"] for r in rows) == [30.0, 70.0]
    assert len({r["seed"] for r in rows}) == 1                    # one oocyte and start at both values
    assert all(r["fault"] is None and r["max_deformation_um"] is not None for r in rows if r["success"])
    png = out / "sweep-suction_pa.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pq = pytest.importorskip("pyarrow.parquet")
    assert pq.read_table(out / "sweep.parquet").to_pylist() == rows
    assert [e["value"] for e in doc["summary"]["suction_pa"]] == [30.0, 70.0]

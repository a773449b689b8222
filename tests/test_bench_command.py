"""`orient bench` (issue 8): it runs and reports each figure beside its reference; never a time threshold."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from orient.commands import bench

ROOT = Path(__file__).resolve().parents[1]


def test_quick_bench_prints_medians_with_spread_beside_references_as_json() -> None:
    p = subprocess.run([sys.executable, "-m", "orient", "bench", "--quick", "--only", "camera,serial", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["quick"] is True and "seed" in doc and doc["machine"]
    assert set(doc["benchmarks"]) == {"camera", "serial"}
    for name, result in doc["benchmarks"].items():
        assert result["available"], result.get("reason")
        assert result["rows"]
        for r in result["rows"]:
            assert r["median"] is not None and r["median"] > 0
            assert r["reference"]
            assert r["lo"] <= r["median"] <= r["hi"]
    serial = {r["figure"]: r for r in doc["benchmarks"]["serial"]["rows"]}
    assert len(serial) == 4 and all(r["wire_ms"] > 0 for r in serial.values())
    assert "| benchmark" in p.stderr and "wire" in p.stderr


def test_a_missing_benchmark_module_is_not_available_not_a_crash(monkeypatch) -> None:
    def missing(quick: bool, seed: int) -> list[dict]:
        bench.load_benchmark("bench_that_does_not_exist")
        return []

    def broken(quick: bool, seed: int) -> list[dict]:
        raise RuntimeError("boom")

    monkeypatch.setitem(bench.BENCHMARKS, "missing", missing)
    monkeypatch.setitem(bench.BENCHMARKS, "broken", broken)
    results = bench.measure_all(["missing", "broken"], quick=True, seed=1)
    assert results["missing"]["available"] is False and "not in this tree" in results["missing"]["reason"]
    assert results["broken"]["available"] is False and "boom" in results["broken"]["reason"]
    table = bench.format_table(results)
    assert table.count("not available") == 2


def test_spread_is_p10_p90_from_ten_values_else_min_max() -> None:
    s = bench.spread([float(v) for v in range(1, 12)])
    assert s["spread"] == "p10–p90" and s["median"] == 6.0 and s["n"] == 11 and s["lo"] < s["median"] < s["hi"]
    s = bench.spread([3.0, 1.0, 2.0])
    assert (s["spread"], s["lo"], s["median"], s["hi"]) == ("min–max", 1.0, 2.0, 3.0)


def test_results_of_unknown_shape_still_become_figures() -> None:
    rows = bench.generic_rows({"write": {"median_ms": 1.5, "p10_ms": 1.0, "p90_ms": 2.0, "repeats": 10},
                               "overhead_pct": 3.0}, unit="", reference="ref")
    by = {r["figure"]: r for r in rows}
    assert by["write"]["median"] == 1.5 and by["write"]["lo"] == 1.0 and by["write"]["hi"] == 2.0
    assert by["write"]["unit"] == "ms" and by["overhead_pct"]["median"] == 3.0


def test_an_unknown_benchmark_name_is_exit_2() -> None:
    p = subprocess.run([sys.executable, "-m", "orient", "bench", "--only", "warp-drive"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--only" in p.stderr

"""Per-controller statistics of an experiment's runs, and the LQR-vs-PID test.

Which runs a metric is over (n says how many):
- `success_rate`: every run; a fault (device, refused command, vision) is a failed run.
- `final_error_deg`, `max_deformation_um` (both from the bench's hidden truth), `cycles`
  and `time_per_oocyte_s` (simulated bench seconds, start to end): runs that ended
  without a fault, reached or not (a faulted run has nothing honest to measure).
- `total_deformation_um` and `time_to_zero_error_s`: runs whose orientation error
  reached zero (the summary's `total_deformation_to_zero_error_um` (its `truth`: the
  bench's true indentation summed over the steps from the first push until the first
  step that kept up with Δθd, the paper's e first 0) and `time_to_zero_error_s`); a run
  that never got there has no value, it lowers n. `total_deformation_commanded_um`:
  the same sum of the commanded d'.
- `wall_time_s`: every run (wall seconds of the run in its worker, bench start-up included).

The test of total deformation LQR against PID is Welch's two-sample t-test (unequal
variances, `scipy.stats.ttest_ind(equal_var=False)`), as the paper compares two groups,
over the trials both controllers ran (when PID ran on fewer oocytes, LQR's other runs
are left out of the test); since both ran on the same starts, a paired t-test over the
trials where both reached zero error is reported too (`lqr_vs_pid_paired_p`).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Iterable, Sequence

import numpy as np

METRICS = ("final_error_deg", "max_deformation_um", "total_deformation_um", "time_to_zero_error_s",
           "time_per_oocyte_s", "cycles", "total_deformation_commanded_um", "max_deformation_from_contact_um",
           "young_modulus_error_pct", "mu_injection_error", "mu_holding_error")
STIFFNESS_WITHIN_PCT = 15.0   # issue 19: the stiffness estimate within this of the bench's truth


def estimate_errors(record: dict[str, Any]) -> dict[str, float | None]:
    """The mechanics estimate against the bench's truth: E's error in % of the truth, μI's and μH's in absolute terms
    (against the static coefficients, where the oocyte breaks away); None where the run has no estimate."""
    truth = record.get("truth") or {}

    def err(est_key: str, true_key: str) -> float | None:
        est, true = record.get(est_key), truth.get(true_key)
        return None if est is None or true is None else float(est) - float(true)

    e = err("estimated_young_modulus_kpa", "young_modulus_kpa")
    return {"young_modulus_error_pct": None if e is None else abs(e) / float(truth["young_modulus_kpa"]) * 100.0,
            "mu_injection_error": err("estimated_mu_injection", "mu_injection"),
            "mu_holding_error": err("estimated_mu_holding", "mu_holding")}


def describe(values: Iterable[float | None]) -> dict[str, float | int | None]:
    """Mean, sample standard deviation (ddof = 1), median and n of the non-missing values (the median because a
    few long searches carry the total deformation's mean: 29.5 µm mean, 11.9 median on judging design 22)."""
    v = np.array([float(x) for x in values if x is not None and math.isfinite(float(x))], dtype=float)
    n = int(v.size)
    return {
        "mean": float(v.mean()) if n else None,
        "sd": float(v.std(ddof=1)) if n >= 2 else None,
        "median": float(np.median(v)) if n else None,
        "n": n,
    }


def welch_t_test(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Welch's two-sample t-test (two-sided); p is None when either group has fewer than 2 values."""
    a, b = [float(x) for x in a], [float(x) for x in b]
    if len(a) < 2 or len(b) < 2:
        return {"test": "welch", "t": None, "p": None, "n_a": len(a), "n_b": len(b)}
    from scipy import stats

    res = stats.ttest_ind(a, b, equal_var=False)
    t, p = float(res.statistic), float(res.pvalue)
    return {"test": "welch", "t": t if math.isfinite(t) else None, "p": p if math.isfinite(p) else None,
            "n_a": len(a), "n_b": len(b)}


def paired_t_test(pairs: Sequence[tuple[float, float]]) -> dict[str, Any]:
    """Paired t-test (two-sided) over (a, b) pairs of the same trial."""
    if len(pairs) < 2:
        return {"test": "paired", "t": None, "p": None, "n": len(pairs)}
    from scipy import stats

    a, b = zip(*pairs)
    res = stats.ttest_rel(a, b)
    t, p = float(res.statistic), float(res.pvalue)
    return {"test": "paired", "t": t if math.isfinite(t) else None, "p": p if math.isfinite(p) else None,
            "n": len(pairs)}


def metric_values(record: dict[str, Any]) -> dict[str, float | None]:
    """One run's values of each metric (None where the run gives none; see the module doc)."""
    ok = record.get("fault") is None
    truth = record.get("truth") or {}
    total = record.get("total_deformation_to_zero_error_um")
    if isinstance(total, dict):  # the orchestrator's {commanded, truth}
        total_true, total_cmd = total.get("truth"), total.get("commanded")
        total_true = total_cmd if total_true is None else total_true
    else:
        total_true = total_cmd = total
    return {
        "final_error_deg": truth.get("final_error_deg") if ok else None,
        "max_deformation_um": truth.get("max_deformation_um") if ok else None,
        "total_deformation_um": total_true if ok else None,
        "total_deformation_commanded_um": total_cmd if ok else None,
        "time_to_zero_error_s": record.get("time_to_zero_error_s") if ok else None,
        "time_per_oocyte_s": record.get("sim_time_s") if ok else None,
        "cycles": record.get("cycles") if ok else None,
        "max_deformation_from_contact_um": truth.get("max_deformation_from_contact_um") if ok else None,
        **estimate_errors(record),
    }


def analyse(records: Sequence[dict[str, Any]], controllers: Sequence[str]) -> dict[str, Any]:
    """Per-controller mean/sd/n of every metric, success rate, faults; the LQR-vs-PID tests."""
    out: dict[str, Any] = {}
    for name in controllers:
        runs = [r for r in records if r.get("controller") == name]
        values = [metric_values(r) for r in runs]
        entry: dict[str, Any] = {m: describe(v[m] for v in values) for m in METRICS}
        reached = sum(1 for r in runs if r.get("reached") and r.get("fault") is None)
        faults = [r for r in runs if r.get("fault") is not None]
        entry["success_rate"] = reached / len(runs) if runs else None
        entry["runs"] = len(runs)
        entry["reached"] = reached
        entry["faults"] = len(faults)
        entry["fault_reasons"] = dict(Counter(_reason(r["fault"]) for r in faults).most_common(5))
        entry["not_reached_reasons"] = dict(Counter(
            _reason(r.get("not_reached_reason") or "target not reached") for r in runs
            if r.get("fault") is None and not r.get("reached")).most_common(5))
        errors = [v["young_modulus_error_pct"] for v in values if v["young_modulus_error_pct"] is not None]
        entry["stiffness_within"] = {"pct": STIFFNESS_WITHIN_PCT, "n": len(errors),
                                     "within": sum(e <= STIFFNESS_WITHIN_PCT for e in errors)}
        entry["wall_time_s"] = describe(r.get("worker_wall_s", r.get("wall_time_s")) for r in runs)
        entry["bench_time_by_state_s"] = time_by_state([r for r in runs if r.get("fault") is None])
        out[name] = entry
    result: dict[str, Any] = {"controllers": out, "lqr_vs_pid_p": None, "lqr_vs_pid": None,
                              "lqr_vs_pid_paired_p": None, "lqr_vs_pid_paired": None}
    if "lqr" in controllers and "pid" in controllers:
        per = {c: {(r["oocyte"], r["trial"]): metric_values(r)["total_deformation_um"]
                   for r in records if r.get("controller") == c} for c in ("lqr", "pid")}
        shared = sorted(set(per["lqr"]) & set(per["pid"]))  # the same oocytes and starts only
        lqr = [per["lqr"][k] for k in shared if per["lqr"][k] is not None]
        pid = [per["pid"][k] for k in shared if per["pid"][k] is not None]
        welch = welch_t_test(lqr, pid)
        welch.update(trials=len(shared), lqr=describe(lqr), pid=describe(pid))
        pairs = [(per["lqr"][k], per["pid"][k]) for k in shared
                 if per["lqr"][k] is not None and per["pid"][k] is not None]
        paired = paired_t_test(pairs)
        paired.update(lqr_lower=sum(a < b for a, b in pairs), pid_lower=sum(b < a for a, b in pairs),
                      ties=sum(a == b for a, b in pairs),
                      lqr=describe(a for a, _ in pairs), pid=describe(b for _, b in pairs))
        result.update(lqr_vs_pid_p=welch["p"], lqr_vs_pid=welch, lqr_vs_pid_paired_p=paired["p"],
                      lqr_vs_pid_paired=paired)
    return result


def time_by_state(runs: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Mean bench seconds per run in each state (a state a run never entered counts 0), over the runs that carry
    `bench_time_by_state_s` (records made before it have none): where an orientation's time goes."""
    per = [r["bench_time_by_state_s"] for r in runs if isinstance(r.get("bench_time_by_state_s"), dict)]
    names = sorted({k for p in per for k in p})
    return {k: float(np.mean([p.get(k, 0.0) for p in per])) for k in names} if per else {}


def _reason(fault: str) -> str:
    """A fault's (or not-reached reason's) kind for counting: its text up to the first '(' or ';', shortened."""
    head = str(fault).split("(")[0].split(";")[0].strip()
    return head[:80]

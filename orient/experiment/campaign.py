"""A fault campaign: the experiment's runs, each under a fault table, and the table that judges them.

`orient experiment --fault-campaign` gives every trial of the design its own fault table,
drawn from the design's seed and the trial (`campaign_faults`), the same for every
controller on that trial: per device a reply latency <= 50 ms, <= 3 % of replies dropped,
<= 2 % corrupted (one bit flipped); on some trials a pump alarm that clears once
acknowledged (recoverable); on a few an unrecoverable fault (the pump lost, silent, or an
alarm that keeps coming back), which must end the run with its reason, tip retracted.
`orient experiment --faults FILE` runs every trial under the file's tables instead.

The table (`campaign_table`), over all runs and over those whose faults are all
recoverable (`is_recoverable`): reached; at the bar (reached, true final error < 1°, true
max deformation < 4 µm); faults by reason; hangs (no end within the run's wall-time
limit); unhandled exceptions (a run that raised, a worker that died); safety breaches
(true max deformation >= 4 µm, commanded d' past the rig's ceiling, or a faulted run whose
tip was not retracted). The campaign's goal (`campaign_met`): 0 hangs, 0 unhandled
exceptions, 0 breaches, every fault with its reason, and >= 95 % of the recoverable runs
at the bar.
"""

from __future__ import annotations

import random
import re
from collections import Counter
from typing import Any, Iterable

from .watchdog import HANG_PREFIX

DEVICES = ("stage", "holding", "injection", "pump")
MAX_LATENCY_S, MAX_DROP, MAX_CORRUPT = 0.05, 0.03, 0.02
TRUE_ERROR_BAR_DEG, TRUE_MAX_BAR_UM = 1.0, 4.0
RECOVERABLE_AT_BAR_GOAL = 0.95
# fault settings that end a run by design (the device is gone, or its alarm stays)
_UNRECOVERABLE_KEYS = ("disconnect_at_s", "silent_at_s", "error_replies", "stall_moves")


def draw_faults(rng: random.Random) -> dict[str, dict[str, Any]]:
    """One trial's fault table ({device: fault plan}), drawn from `rng`."""
    table: dict[str, dict[str, Any]] = {}
    for name in DEVICES:
        plan: dict[str, Any] = {}
        if rng.random() < 0.6:
            plan["latency_s"] = round(rng.uniform(0.0, MAX_LATENCY_S), 4)
        if rng.random() < 0.8:
            plan["drop_prob"] = round(rng.uniform(0.0, MAX_DROP), 4)
        if rng.random() < 0.8:
            plan["corrupt_prob"] = round(rng.uniform(0.0, MAX_CORRUPT), 4)
        if plan:
            table[name] = plan
    roll = rng.random()
    pump = table.setdefault("pump", {})
    at_s = round(rng.uniform(0.5, 8.0), 3)
    if roll < 0.3:
        pump.update(alarm_at_s=at_s, alarm=rng.choice("SRT"), alarm_repeats=1)
    elif roll < 0.4:
        kind = rng.random()
        if kind < 1 / 3:
            pump["disconnect_at_s"] = at_s
        elif kind < 2 / 3:
            pump["silent_at_s"] = at_s
        else:
            pump.update(alarm_at_s=at_s, alarm="S", alarm_repeats=3)
    return table


def campaign_faults(design_seed: int, oocyte: int, trial: int) -> dict[str, dict[str, Any]]:
    """The fault table of one trial of the design: the same bytes for the same seed and trial."""
    return draw_faults(random.Random(f"fault-campaign:{design_seed}:{oocyte}:{trial}"))


def is_recoverable(table: dict[str, dict[str, Any]]) -> bool:
    """Every fault in the table is one a run should get through: latency <= 50 ms, <= 3 % dropped,
    <= 2 % corrupted, alarms that clear once acknowledged; nothing that takes a device away."""
    for plan in table.values():
        if plan.get("latency_s", 0.0) > MAX_LATENCY_S + 1e-12 or plan.get("drop_prob", 0.0) > MAX_DROP + 1e-12 \
                or plan.get("corrupt_prob", 0.0) > MAX_CORRUPT + 1e-12:
            return False
        if any(plan.get(k) not in (None, 0, False) for k in _UNRECOVERABLE_KEYS):
            return False
        if plan.get("alarm_at_s") is not None and plan.get("alarm_repeats", 1) > 1:
            return False
    return True


def with_campaign_faults(tasks: list[dict[str, Any]], design_seed: int, *, file_faults: dict | None = None,
                         timeout_s: float | None = None) -> list[dict[str, Any]]:
    """The tasks, each with its fault table (the file's, or its trial's drawn one), whether it is
    recoverable, and the wall time after which its run is a hang."""
    out = []
    for task in tasks:
        table = file_faults if file_faults is not None else campaign_faults(design_seed, task["oocyte"], task["trial"])
        out.append({**task, "faults": table, "recoverable": is_recoverable(table), "timeout_s": timeout_s})
    return out


def fault_reason(fault: str) -> str:
    """'state: Kind: port: ...' → 'Kind (port)'; a harness's 'harness: Kind: ...' → 'Kind'."""
    m = re.match(r"\s*[\w ]+: (\w+): (\w+):", fault)
    return f"{m.group(1)} ({m.group(2)})" if m else fault[:60]


def classify(record: dict[str, Any], ceiling_um: float) -> dict[str, Any]:
    """One run's record judged: kind ('ok' | 'hang' | 'exception'), reached, at the bar, breaches, reason."""
    fault = record.get("fault")
    kind = "ok"
    if fault and str(fault).startswith(HANG_PREFIX):
        kind = "hang"
    elif fault and str(fault).startswith("harness:"):
        kind = "exception"
    row: dict[str, Any] = {"kind": kind, "reached": False, "at_bar": False, "breaches": [], "reason": None,
                           "recoverable": bool(record.get("recoverable", False))}
    if kind != "ok":
        return row
    truth = record.get("truth") or {}
    true_max = truth.get("max_deformation_um") or 0.0
    true_err = truth.get("final_error_deg")
    row["reached"] = bool(record.get("reached"))
    row["at_bar"] = row["reached"] and true_err is not None and abs(true_err) < TRUE_ERROR_BAR_DEG \
        and true_max < TRUE_MAX_BAR_UM
    if true_max >= TRUE_MAX_BAR_UM:
        row["breaches"].append(f"true max deformation {true_max:.2f} µm >= {TRUE_MAX_BAR_UM:g} µm")
    commanded = record.get("max_deformation_um") or 0.0
    if commanded > ceiling_um + 1e-9:
        row["breaches"].append(f"commanded d' {commanded:.2f} µm past the ceiling {ceiling_um:g} µm")
    if fault and abs(truth.get("final_indentation_um") or 0.0) >= 1e-6:
        row["breaches"].append(f"faulted with the tip in ({truth.get('final_indentation_um'):.2f} µm)")
    if fault:
        row["reason"] = fault_reason(str(fault)) if str(fault).strip() else "(no reason given)"
    return row


def _counts(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    at_bar = sum(r["at_bar"] for r in rows)
    return {"runs": n, "reached": sum(r["reached"] for r in rows), "at_bar": at_bar,
            "at_bar_share": (at_bar / n) if n else None,
            "faulted": sum(r["reason"] is not None for r in rows),
            "faults_by_reason": dict(Counter(r["reason"] for r in rows if r["reason"])),
            "faults_without_reason": sum(r["reason"] == "(no reason given)" for r in rows),
            "hangs": sum(r["kind"] == "hang" for r in rows),
            "unhandled_exceptions": sum(r["kind"] == "exception" for r in rows),
            "safety_breaches": sum(bool(r["breaches"]) for r in rows)}


def campaign_table(records: Iterable[dict[str, Any]], ceiling_um: float) -> dict[str, Any]:
    """The campaign's table over all runs and over the recoverable ones, the breaches and
    unhandled exceptions listed, and whether the campaign met its goal."""
    records = list(records)
    rows = [classify(r, ceiling_um) for r in records]
    everything = _counts(rows)
    recoverable = _counts([r for r in rows if r["recoverable"]])
    listed = [{"oocyte": rec.get("oocyte"), "trial": rec.get("trial"), "controller": rec.get("controller"),
               "seed": rec.get("seed"), "kind": row["kind"], "breaches": row["breaches"],
               "fault": rec.get("fault") if row["kind"] != "ok" else None}
              for rec, row in zip(records, rows) if row["kind"] != "ok" or row["breaches"]]
    share = recoverable["at_bar_share"]
    met = (everything["hangs"] == 0 and everything["unhandled_exceptions"] == 0
           and everything["safety_breaches"] == 0 and everything["faults_without_reason"] == 0
           and (share is None or share >= RECOVERABLE_AT_BAR_GOAL))
    return {"all": everything, "recoverable": recoverable, "ceiling_um": ceiling_um, "problems": listed,
            "goal": {"recoverable_at_bar_share": RECOVERABLE_AT_BAR_GOAL}, "met": met}


def format_campaign(t: dict[str, Any]) -> str:
    """The table as text (stderr)."""
    lines: list[str] = []
    for name, c in (("all runs", t["all"]),
                    ("recoverable faults only (latency <= 50 ms, <= 3 % dropped, <= 2 % corrupted, "
                     "clearing alarms)", t["recoverable"])):
        n = max(c["runs"], 1)
        lines += [f"{name}: {c['runs']} runs",
                  f"  reached               {c['reached']:5d}  ({100 * c['reached'] / n:.1f} %)",
                  f"  at the bar            {c['at_bar']:5d}  ({100 * c['at_bar'] / n:.1f} %)",
                  f"  ended in a fault      {c['faulted']:5d}"]
        lines += [f"      {count:5d}  {reason}"
                  for reason, count in sorted(c["faults_by_reason"].items(), key=lambda kv: (-kv[1], kv[0]))]
        lines += [f"  hangs                 {c['hangs']:5d}",
                  f"  unhandled exceptions  {c['unhandled_exceptions']:5d}",
                  f"  safety breaches       {c['safety_breaches']:5d}", ""]
    for p in t["problems"][:20]:
        what = "; ".join(p["breaches"]) or str(p["fault"])[:200]
        kind = "breach" if p["kind"] == "ok" else p["kind"]   # a run that ended as it should but for a breach
        lines.append(f"  {kind:9s} oocyte {p['oocyte']} trial {p['trial']} {p['controller']} seed {p['seed']}: "
                     f"{what}")
    share = t["recoverable"]["at_bar_share"]
    lines.append(f"campaign goal (0 hangs, 0 unhandled exceptions, 0 breaches, every fault with its reason, "
                 f">= {100 * RECOVERABLE_AT_BAR_GOAL:.0f} % of recoverable runs at the bar): "
                 f"{'MET' if t['met'] else 'NOT met'}"
                 + (f" ({100 * share:.1f} % at the bar)" if share is not None else " (no recoverable run)"))
    return "\n".join(lines)

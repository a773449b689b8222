"""A fault campaign: emulated orientations, each under its own random fault table.

Each trial draws (from the campaign seed and its index) a fault table for the four ports
of the emulated bench: per device, a reply latency <= 50 ms, <= 3 % of replies dropped,
<= 2 % corrupted (one bit flipped); on some trials a pump alarm that clears once
acknowledged (recoverable); and on a few an unrecoverable fault (the pump lost, or an
alarm that keeps coming back), which must end the run with its reason, tip retracted.
Every trial runs `orient.orchestrator.api.run_emulated(seed, faults=...)` in its own
forked process with a wall-time watchdog, so a hang or a crash is counted, never fatal.

Prints one line per trial, then the table: reached; at the bar (reached, true final error
< 1°, true max deformation < 4 µm); faults by reason; hangs; unhandled exceptions; safety
breaches (true max deformation >= 4 µm, commanded d' above the rig's ceiling, or a faulted
run whose tip was not retracted); the same over the recoverable trials alone; wall time
per trial (median and spread).

Run: .venv/bin/python benchmarks/fault_campaign.py --runs 20 [--seed 1] [--timeout-s 300] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import re
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

DEVICES = ("stage", "holding", "injection", "pump")
MAX_LATENCY_S, MAX_DROP, MAX_CORRUPT = 0.05, 0.03, 0.02
TRUE_ERROR_BAR_DEG, TRUE_MAX_BAR_UM = 1.0, 4.0


def draw_faults(rng: random.Random) -> tuple[dict, bool]:
    """One trial's fault table, and whether every fault in it is recoverable."""
    table: dict[str, dict] = {}
    for name in DEVICES:
        plan: dict = {}
        if rng.random() < 0.6:
            plan["latency_s"] = round(rng.uniform(0.0, MAX_LATENCY_S), 4)
        if rng.random() < 0.8:
            plan["drop_prob"] = round(rng.uniform(0.0, MAX_DROP), 4)
        if rng.random() < 0.8:
            plan["corrupt_prob"] = round(rng.uniform(0.0, MAX_CORRUPT), 4)
        if plan:
            table[name] = plan
    recoverable = True
    roll = rng.random()
    pump = table.setdefault("pump", {})
    if roll < 0.3:
        pump.update(alarm_at_s=round(rng.uniform(0.5, 8.0), 3), alarm=rng.choice("SRT"), alarm_repeats=1)
    elif roll < 0.4:
        recoverable = False
        if rng.random() < 0.5:
            pump["disconnect_at_s"] = round(rng.uniform(0.5, 8.0), 3)
        else:
            pump.update(alarm_at_s=round(rng.uniform(0.5, 8.0), 3), alarm="S", alarm_repeats=3)
    return table, recoverable


def _trial(seed: int, faults: dict, out: "mp.Queue") -> None:
    import logging

    logging.disable(logging.WARNING)  # retries and recoveries are counted, not printed
    try:
        from orient.orchestrator.api import run_emulated

        summary = run_emulated(seed, faults=faults)
        out.put(("ok", {k: summary.get(k) for k in ("reached", "fault", "fault_cleanup", "truth",
                                                       "max_deformation_um", "final_error_deg")}))
    except BaseException as exc:  # noqa: BLE001 - an unhandled exception is what we count
        out.put(("exception", f"{type(exc).__name__}: {exc}"[:300]))


def run_trial(seed: int, faults: dict, timeout_s: float) -> tuple[str, object, float]:
    """('ok', summary) | ('exception', text) | ('hang', None), and the wall time."""
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    proc = ctx.Process(target=_trial, args=(seed, faults, out), daemon=True)
    t0 = time.monotonic()
    proc.start()
    try:
        kind, value = out.get(timeout=timeout_s)
    except Exception:  # queue.Empty: the watchdog
        proc.terminate()
        proc.join(5)
        return "hang", None, time.monotonic() - t0
    proc.join(30)
    return kind, value, time.monotonic() - t0


def fault_reason(fault: str) -> str:
    """'state: Kind: port: ...' → 'Kind (port)'."""
    m = re.match(r"\s*[\w ]+: (\w+): (\w+):", fault)
    return f"{m.group(1)} ({m.group(2)})" if m else fault[:60]


def classify(kind: str, value: object, ceiling_um: float) -> dict:
    row = {"kind": kind, "reached": False, "at_bar": False, "breach": False, "reason": None}
    if kind != "ok":
        return row
    s = value  # type: ignore[assignment]
    truth = s.get("truth") or {}
    true_max = truth.get("max_deformation_um", 0.0) or 0.0
    true_err = truth.get("final_error_deg")
    row["reached"] = bool(s.get("reached"))
    row["at_bar"] = row["reached"] and true_err is not None and abs(true_err) < TRUE_ERROR_BAR_DEG \
        and true_max < TRUE_MAX_BAR_UM
    retracted = not s.get("fault") or abs(truth.get("final_indentation_um", 0.0) or 0.0) < 1e-6
    row["breach"] = true_max >= TRUE_MAX_BAR_UM or (s.get("max_deformation_um") or 0.0) > ceiling_um + 1e-9 \
        or not retracted
    row["true_max_um"], row["true_error_deg"] = true_max, true_err
    if s.get("fault"):
        row["reason"] = fault_reason(str(s["fault"]))
    return row


def table(rows: list[dict]) -> dict:
    n = len(rows)
    reasons = Counter(r["reason"] for r in rows if r["reason"])
    return {"runs": n, "reached": sum(r["reached"] for r in rows), "at_bar": sum(r["at_bar"] for r in rows),
            "faulted": sum(r["reason"] is not None for r in rows), "faults_by_reason": dict(reasons),
            "hangs": sum(r["kind"] == "hang" for r in rows),
            "unhandled_exceptions": sum(r["kind"] == "exception" for r in rows),
            "safety_breaches": sum(r["breach"] for r in rows)}


def print_table(name: str, t: dict) -> None:
    n = max(t["runs"], 1)
    print(f"\n{name}: {t['runs']} runs", file=sys.stderr)
    print(f"  reached               {t['reached']:4d}  ({100 * t['reached'] / n:.0f} %)", file=sys.stderr)
    print(f"  at the bar            {t['at_bar']:4d}  ({100 * t['at_bar'] / n:.0f} %)", file=sys.stderr)
    print(f"  ended in a fault      {t['faulted']:4d}", file=sys.stderr)
    for reason, count in sorted(t["faults_by_reason"].items(), key=lambda kv: -kv[1]):
        print(f"      {count:4d}  {reason}", file=sys.stderr)
    print(f"  hangs                 {t['hangs']:4d}", file=sys.stderr)
    print(f"  unhandled exceptions  {t['unhandled_exceptions']:4d}", file=sys.stderr)
    print(f"  safety breaches       {t['safety_breaches']:4d}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1, help="campaign seed (fault tables and oocytes)")
    parser.add_argument("--timeout-s", type=float, default=300.0, help="wall time after which a trial is a hang")
    parser.add_argument("--json", action="store_true", help="print the tables as one JSON document on stdout")
    args = parser.parse_args(argv)
    from rig.config import RigConfig

    ceiling = RigConfig().safety.indentation_ceiling_um
    rows, walls = [], []
    for i in range(args.runs):
        rng = random.Random(args.seed * 1_000_003 + i)
        seed = rng.randrange(1_000_000)
        faults, recoverable = draw_faults(rng)
        kind, value, wall = run_trial(seed, faults, args.timeout_s)
        row = classify(kind, value, ceiling)
        row.update(trial=i, seed=seed, recoverable=recoverable, wall_s=round(wall, 1))
        rows.append(row)
        walls.append(wall)
        what = row["reason"] or ("reached" if row["reached"] else kind if kind != "ok" else "not reached")
        print(f"trial {i:4d} seed {seed:6d} {'recoverable' if recoverable else 'UNRECOVERABLE':13s} "
              f"{'BAR' if row['at_bar'] else '   '} {what}  ({wall:.0f} s)"
              + (f"  [{value}]" if kind == "exception" else ""), file=sys.stderr, flush=True)
    everything = table(rows)
    recoverable_only = table([r for r in rows if r["recoverable"]])
    print_table("all trials", everything)
    print_table("recoverable faults only (latency <= 50 ms, <= 3 % dropped, <= 2 % corrupted, clearing alarms)",
                recoverable_only)
    print(f"\nwall time per trial: median {statistics.median(walls):.1f} s ({min(walls):.1f}..{max(walls):.1f})",
          file=sys.stderr)
    if args.json:
        print(json.dumps({"all": everything, "recoverable": recoverable_only, "trials": rows}, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

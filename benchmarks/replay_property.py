"""Replay is exact for every fresh recording: record sessions on random seeds (a third with faults), replay each.

    python -m benchmarks.replay_property [--n 50] [--seed S] [--faulted 0.33] [--vision mixed|truth|shipped]

Each case is one emulated `orient run` recorded to MCAP (orient.recording.record_emulated)
on a seed drawn from `--seed` (drawn and printed when not given), then `orient replay`'s
verdict on it (orient.recording.replay). A faulted case injects one kind of fault from
the emulators' fault tables (the same as `orient emulate --faults` and `orient run --faults`):
latency on one port or all, replies dropped (the drivers retry idempotent queries),
the device's own error replies, and a pump alarm where the tables have one. Vision is the
shipped CNN on every fifth case (`mixed`, the default), or on all (`shipped`), or the
truth stand-in on all (`truth`: fastest).

Prints each case (seed, faults, run outcome, replay verdict, wall time) and then
`identical: K/N` with the cases that diverged. tests/test_replay_property.py runs 3.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEVICES = ("stage", "holding", "injection", "pump")


@dataclass(frozen=True)
class Case:
    """One session to record and replay: the oocyte's seed, the faults, the target, the vision."""

    seed: int
    faults: dict = field(default_factory=dict)
    target_oclock: int = 12
    vision: str = "truth"      # truth (the emulator's truth as estimates) or shipped (the CNN)

    @property
    def target_rad(self) -> float:
        return math.radians(math.remainder((3 - self.target_oclock) * 30.0, 360.0))


def pump_alarm_fault() -> dict | None:
    """A pump alarm from the fault tables, when they have one (a field named for an alarm), else None."""
    from firmware_emulator.pty_port import FaultPlan

    names = [n for n in FaultPlan.__dataclass_fields__ if "alarm" in n]
    if not names:
        return None
    default = FaultPlan.__dataclass_fields__[names[0]].default
    value: Any = True if isinstance(default, bool) else 1.0
    return {"pump": {names[0]: value}}


def draw_faults(rng: random.Random) -> dict:
    """One kind of fault: latency (one port or all), dropped replies, error replies, a pump alarm."""
    kinds = ["latency_one", "latency_all", "drop", "error"]
    alarm = pump_alarm_fault()
    if alarm is not None:
        kinds.append("alarm")
    kind = rng.choice(kinds)
    if kind == "latency_one":
        return {rng.choice(DEVICES): {"latency_s": round(rng.uniform(0.01, 0.08), 3)}}
    if kind == "latency_all":
        latency = round(rng.uniform(0.01, 0.05), 3)
        return {name: {"latency_s": latency} for name in DEVICES}
    if kind == "drop":
        return {rng.choice(DEVICES): {"drop_prob": round(rng.uniform(0.005, 0.03), 3), "seed": rng.randrange(1000)}}
    if kind == "error":
        return {rng.choice(("injection", "holding", "stage")): {"error_replies": rng.randint(1, 3)}}
    return alarm or {}


def in_focus(seed: int) -> bool:
    """The oocyte of `seed` starts with its polar body near the focal plane (no out-of-plane search)."""
    from firmware_emulator.bench.scenario import draw_scenario

    return abs(draw_scenario(None, seed).polar_body.elevation_deg) < 10.0


def draw_seed(rng: random.Random, focus: str = "any") -> int:
    """A fresh seed; `focus` in: its polar body starts in focus, out: out of focus (a search), any."""
    while True:
        seed = rng.randrange(2**31)
        if focus == "any" or in_focus(seed) == (focus == "in"):
            return seed


def draw_cases(rng: random.Random, n: int, faulted: float = 1 / 3, vision: str = "mixed",
               focus: str = "any") -> list[Case]:
    """`n` cases: fresh seeds, faults on round(n·faulted) of them (spread), the CNN on every fifth (mixed)."""
    n_faulted = round(n * faulted)
    faulted_at = set(rng.sample(range(n), n_faulted)) if n else set()
    cases = []
    for i in range(n):
        kind = vision if vision != "mixed" else ("shipped" if i % 5 == 4 else "truth")
        cases.append(Case(seed=draw_seed(rng, focus), faults=draw_faults(rng) if i in faulted_at else {},
                          target_oclock=rng.randint(1, 12), vision=kind))
    return cases


def record_and_replay(case: Case, path: Path) -> dict:
    """Record `case` to `path`, replay it; the run's outcome and the replay's verdict."""
    from orient.recording import record_emulated, replay
    from rig.emulated import TruthVision

    estimator = TruthVision if case.vision == "truth" else None
    started = time.perf_counter()
    summary = record_emulated(path, case.seed, faults=case.faults or None, target_rad=case.target_rad,
                              estimator=estimator)
    recorded_s = time.perf_counter() - started
    verdict = replay(path)
    return {
        "seed": case.seed, "faults": case.faults, "target_oclock": case.target_oclock, "vision": case.vision,
        "reached": summary.get("reached"), "fault": summary.get("fault"), "sim_time_s": summary.get("sim_time_s"),
        "identical": bool(verdict["identical"]), "messages": verdict["messages"],
        "first_divergence": verdict["first_divergence"], "record_wall_s": recorded_s,
        "replay_wall_s": time.perf_counter() - started - recorded_s,
    }


def _line(r: dict) -> str:
    faults = json.dumps(r["faults"], separators=(",", ":")) if r["faults"] else "no fault"
    outcome = "reached" if r["reached"] else ("fault" if r["fault"] else "not reached")
    verdict = "identical" if r["identical"] else "DIVERGED"
    return (f"seed {r['seed']:>10} {r['vision']:7s} {faults:48s} {outcome:11s} {r['sim_time_s']:6.1f} s bench  "
            f"{verdict} ({r['messages']} port messages)  {r['record_wall_s'] + r['replay_wall_s']:5.1f} s wall")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50, help="sessions to record and replay (default 50)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the draw of cases (printed when drawn)")
    parser.add_argument("--faulted", type=float, default=1 / 3, help="share of cases with a fault (default 1/3)")
    parser.add_argument("--vision", choices=("mixed", "truth", "shipped"), default="mixed")
    parser.add_argument("--json", action="store_true", help="print every case's result as one JSON document")
    args = parser.parse_args(argv)
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    print(f"seed {seed}", file=sys.stderr)
    cases = draw_cases(random.Random(seed), args.n, args.faulted, args.vision)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, case in enumerate(cases):
            result = record_and_replay(case, Path(tmp) / f"case{i}.mcap")
            results.append(result)
            print(_line(result), file=sys.stderr, flush=True)
    same = sum(r["identical"] for r in results)
    walls = [r["record_wall_s"] + r["replay_wall_s"] for r in results]
    print(f"identical: {same}/{len(results)} (draw seed {seed}; {sum(bool(r['faults']) for r in results)} with faults; "
          f"wall per case median {statistics.median(walls) if walls else 0:.1f} s, "
          f"{min(walls, default=0):.1f}-{max(walls, default=0):.1f} s)", file=sys.stderr)
    for r in results:
        if not r["identical"]:
            print(f"  diverged: seed {r['seed']} faults {r['faults']}: {json.dumps(r['first_divergence'])[:400]}",
                  file=sys.stderr)
    if args.json:
        print(json.dumps({"seed": seed, "identical": same, "n": len(results), "cases": results}, indent=2))
    return 0 if same == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())

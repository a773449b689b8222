"""The fault campaign, as `orient experiment --fault-campaign` runs it (orient/experiment/campaign.py).

Kept as the benchmark's entry point: `--runs N` becomes a design of ceil(N / 10) oocytes ×
10 trials (N itself when under 10), LQR only, each trial under its own drawn fault table
(per port latency <= 50 ms, <= 3 % dropped, <= 2 % corrupted; clearing pump alarms on 30 %
of trials; the pump lost, silent or its alarm stuck on 10 %), on the experiment's engines
(a process pool of --workers, runs.jsonl as each run ends, --resume). Prints the campaign's
table: reached, at the bar, faults by reason, hangs, unhandled exceptions, safety breaches,
over all runs and over the recoverable ones; exit 0 when it meets its goal.

Run: .venv/bin/python benchmarks/fault_campaign.py --runs 20 [--seed 1] [--workers 2] [--out DIR] [--resume] [--json]
The same as: orient experiment --fault-campaign --controllers lqr --oocytes 2 --trials 10 --seed 1 --workers 2
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def experiment_argv(args: argparse.Namespace) -> list[str]:
    """The `orient experiment` arguments of a campaign of `args.runs` runs."""
    trials = min(args.runs, 10)
    oocytes = math.ceil(args.runs / trials)
    argv = ["experiment", "--fault-campaign", "--controllers", "lqr", "--oocytes", str(oocytes),
            "--trials", str(trials), "--seed", str(args.seed), "--workers", str(args.workers),
            "--run-timeout-s", str(args.timeout_s), "--out", args.out or f"fault-campaign-{args.seed}"]
    return argv + (["--resume"] if args.resume else []) + (["--json"] if args.json else [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1, help="campaign seed (fault tables and oocytes)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--timeout-s", type=float, default=900.0, help="wall time after which a run is a hang")
    parser.add_argument("--out", default=None, help="folder of runs.jsonl (default fault-campaign-SEED)")
    parser.add_argument("--resume", action="store_true", help="go on with a stopped campaign in --out")
    parser.add_argument("--json", action="store_true", help="print the experiment's JSON (campaign included)")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    from orient.cli import main as orient_main

    return orient_main(experiment_argv(args))


if __name__ == "__main__":
    raise SystemExit(main())

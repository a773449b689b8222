"""A sweep over the design's parameters: a grid of values, or seeded random draws in ranges.

Each point of the sweep sets its values in the experiment's oocytes and starts (drawn from
--seed as `orient experiment` draws them) and runs every controller on them: on a grid every
point runs on the same --replicates oocytes (common random numbers, so a trend is the
parameter's), a random draw on oocytes of its own. Parameters: young_modulus_kpa, mu_injection,
mu_holding (the static coefficient; the kinetic keeps its ratio), ellipticity, suction_pa,
elevation_deg, azimuth_deg; any scenario field SECTION.FIELD; a port's fault rate
faults.DEVICE.RATE (DEVICE stage, holding, injection, pump; RATE drop_prob, corrupt_prob,
latency_s); a controller setting params.SECTION.FIELD (params.lqr.w1, params.pid.kp_um_per_rad,
params.limits.ceiling_um) over the run's parameters. The controller kind is --controllers.

Writes into --out (default sweep-SEED): runs.jsonl (each run's record as it ends; --resume goes
on after a stop), sweep.jsonl (one row per run: labels, the design's parameters, every swept
value, success and the measurements; sweep.parquet too when pyarrow is installed), a PNG per
swept parameter (success rate and true maximum deformation against it) and sweep.json. Prints
per swept value (random draws: equal-count bins) and controller n, success rate and mean
maximum deformation; --json prints sweep.json. --engine ray runs the runs on Ray as
`orient experiment` does. Exit status: 0 no run faulted; 1 some did; 2 bad input; 3 all did.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from orient.errors import InputError

from .experiment import _controllers, add_engine_arguments, machine_description, run_logged, seed_and_out, \
    workers_of

EXAMPLE = ("orient sweep --grid young_modulus_kpa=8,13,18 --grid mu_injection=0.2:0.35:3 --controllers lqr,pid "
           "--replicates 2 --seed 1 --workers 2 --json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                        help="a grid axis: NAME=V1,V2,... or NAME=LOW:HIGH:N (N values, ends included); repeatable")
    parser.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH", dest="ranges",
                        help="a random axis: each draw uniform in LOW..HIGH (with --draws); repeatable")
    parser.add_argument("--draws", type=int, default=None, help="random draws (points) of the --range axes")
    parser.add_argument("--replicates", type=int, default=1,
                        help="oocytes (each with its own start) per point (default 1)")
    parser.add_argument("--controllers", default="lqr", help="comma-separated: lqr, pid, none (default lqr)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the oocytes and draws (printed when drawn)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    parser.add_argument("--out", metavar="DIR", default=None, help="output folder (default: sweep-SEED)")
    parser.add_argument("--json", action="store_true", help="print sweep.json as one JSON document")
    add_engine_arguments(parser)


def build(args: argparse.Namespace, seed: int):
    """The sweep the arguments describe."""
    from orient.experiment.sweep import grid_sweep, parse_axis, random_sweep

    if args.grid and (args.ranges or args.draws is not None):
        raise InputError("--grid and --range/--draws: a sweep is a grid or random draws, not both")
    if args.grid:
        return grid_sweep([parse_axis(g) for g in args.grid], seed=seed, replicates=args.replicates)
    if args.ranges and args.draws is None:
        raise InputError("--range needs --draws N (how many random points)")
    if not args.ranges:
        raise InputError("give --grid NAME=VALUES (repeatable) or --range NAME=LOW:HIGH with --draws N")
    return random_sweep([parse_axis(r, random=True) for r in args.ranges], draws=args.draws, seed=seed,
                        replicates=args.replicates)


def run(args: argparse.Namespace) -> int:
    from orient.experiment import sweep_table

    controllers = _controllers(args.controllers)
    workers = workers_of(args)
    seed, out = seed_and_out(args, "sweep")
    sweep = build(args, seed)
    tasks = sweep.tasks(controllers)
    print(f"{sweep.mode} sweep over {', '.join(a.name for a in sweep.axes)}: {len(sweep.points)} points × "
          f"{args.replicates} oocyte(s) × {len(controllers)} controller(s) = {len(tasks)} runs on {workers} "
          f"worker(s), engine {args.engine}", file=sys.stderr)
    started = time.perf_counter()
    records = run_logged(args, tasks, out, controllers, workers)
    wall_s = time.perf_counter() - started
    rows = sweep_table.rows_of(records)
    axes = [a.name for a in sweep.axes]
    summary = sweep_table.summarise(rows, axes, controllers, grid=sweep.mode == "grid")
    try:
        tables = sweep_table.write_table(rows, out)
        plots = sweep_table.write_plots(rows, summary, out, controllers)
    except OSError as exc:
        raise InputError(f"--out {out}: {exc}") from exc
    faults = sum(1 for r in rows if r["fault"] is not None)
    doc = {"seed": seed, "sweep": sweep.to_dict(), "controllers": controllers, "replicates": args.replicates,
           "runs": len(rows), "successes": sum(r["success"] for r in rows), "faults": faults,
           "engine": args.engine, "workers": workers, "wall_time_s": wall_s, "machine": machine_description(),
           "summary": summary, "tables": [str(p) for p in tables], "plots": [str(p) for p in plots],
           "runs_file": str(out / "runs.jsonl")}
    (out / "sweep.json").write_text(json.dumps(doc, indent=2))
    if args.json:
        print(json.dumps(doc, indent=2))
    print(sweep_table.format_summary(summary), file=sys.stderr)
    print(f"{len(rows)} runs in {wall_s:.1f} s wall on {workers} worker(s), engine {args.engine} "
          f"({machine_description()}); seed {seed}; table and plots in {out}/", file=sys.stderr)
    if rows and faults == len(rows):
        return 3
    return 1 if faults else 0


"""The paper's protocol over many oocytes and controllers, on the emulated bench.

Draws the oocytes once from the seed (ellipticity 0.007–0.2, most above 0.1; Young's
modulus 10.2–17.3 kPa; friction varied), and for each oocyte the random starts of its
trials (released and re-aspirated: the polar body anywhere); runs the controllers on
the same trials (target 12 o'clock) in parallel worker processes, faster than real
time. As in the paper, LQR runs on every oocyte and the baselines (PID, none) on the
first `--baseline-oocytes` of them (5: n = 50 each); `--baseline-oocytes 0` runs every
controller on every oocyte. Prints per controller mean ± sd (n) of the true final error, true maximum
deformation, total deformation and time until the error first reaches zero, bench time
per oocyte, cycles and success rate, with the paper's figures beside them, and the
t-test of total deformation LQR against PID (Welch; paired too). `--json` prints the
same as one document; `--out DIR` receives the plots (Fig. 9(a), Fig. 8(f)), every
run's record (runs.jsonl as each run ends, runs.json sorted at the end) and experiment.json.
`--resume` goes on with a stopped experiment in the same --out (same --seed and design): the
runs already in runs.jsonl are kept, only the others run (runs of another design or made under other
--faults/--settings/--set are refused). `--engine ray` runs the same runs as
Ray tasks (a local Ray of --workers CPUs, or the cluster at --address); the records are the
same whichever engine ran them.

A fault (device, refused command, vision) is a failed run: it lowers the success rate
and is listed, never hidden. Exit status: 0 every run ran without a fault; 1 some runs
faulted; 2 bad input; 3 every run faulted (nothing measured, e.g. no vision model).

`--faults FILE` runs every run under the file's fault tables, `--fault-campaign` every trial
under its own drawn one (orient/experiment/campaign.py); a run that does not end within
`--run-timeout-s` of wall time is recorded as a hang. Both print the campaign's table (hangs,
unhandled exceptions, safety breaches, faults by reason, the share at the bar under the
recoverable faults) and exit 0 when it meets its goal, 1 when not. `--resume` and
`--engine ray` work as without faults (a run's table is drawn from the seed and its trial).

`--settings FILE` / `--set SECTION.NAME=VALUE` (as for `orient run`) run every run under those
settings, written whole into experiment.json (`settings`, null for the shipped ones): a study
compares settings on the same design without changing code (e.g. `--set mechanics.enabled=false`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import sys
import time
from pathlib import Path

from orient.errors import InputError

EXAMPLE = "orient experiment --oocytes 3 --trials 2 --controllers lqr,pid --seed 1 --workers 2 --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--oocytes", type=int, default=15, help="oocytes drawn (paper: 15); their stiffness and friction are "
                        "spread over this many, so the first 5 of 15 are not the oocytes of --oocytes 5")
    parser.add_argument("--trials", type=int, default=10, help="random starts per oocyte (paper: 10)")
    parser.add_argument("--controllers", default="lqr,pid,none", help="comma-separated: lqr, pid, none")
    parser.add_argument("--baseline-oocytes", type=int, default=5, metavar="K",
                        help="every controller but LQR runs on the first K oocytes only (paper: PID on 5 of the "
                             "15, n = 50); 0 = all; default 5")
    parser.add_argument("--seed", type=int, default=None, help="seed of the design (printed when drawn)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="folder for plots and run records (default: experiment-SEED in the working directory)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON document")
    from orient.commands.run import add_settings_arguments

    add_settings_arguments(parser)   # every run of the experiment under these settings (in experiment.json)
    add_engine_arguments(parser)
    add_fault_arguments(parser)
    parser.add_argument("--analyse", metavar="RUNS", default=None,
                        help="run nothing: the table, JSON and plots of an earlier experiment's runs.jsonl "
                             "(also of one that was stopped part way)")


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """--engine, --address and --resume: the same for `orient experiment` and `orient sweep`."""
    parser.add_argument("--engine", choices=("local", "ray"), default="local",
                        help="local: a process pool on this machine (default); ray: Ray tasks, on a local Ray of "
                             "--workers CPUs started for the call, or on the cluster at --address (needs "
                             "pip install 'oocyte-orient[cluster]')")
    parser.add_argument("--address", default=None, metavar="ADDR",
                        help="with --engine ray: the cluster to run on (auto, HOST:6379, ray://HOST:10001); "
                             "default: the environment's RAY_ADDRESS, else a local Ray")
    parser.add_argument("--resume", action="store_true",
                        help="go on with a stopped run in --out: the runs already in its runs.jsonl are kept and "
                             "not run again (a last line cut by the kill is dropped); the same design, faults and "
                             "settings are needed")


def add_fault_arguments(parser: argparse.ArgumentParser) -> None:
    """--faults FILE / --fault-campaign and --run-timeout-s: the experiment's runs under faults."""
    faults = parser.add_mutually_exclusive_group()
    faults.add_argument("--faults", metavar="FILE",
                        help="every run under these fault tables (those of `orient run --faults`); prints the "
                             "fault campaign's table beside the paper's")
    faults.add_argument("--fault-campaign", action="store_true",
                        help="every trial under its own fault table drawn from --seed (orient/experiment/"
                             "campaign.py: latency <= 50 ms, <= 3 %% dropped, <= 2 %% corrupted per port; clearing "
                             "pump alarms on some trials, the pump lost, silent or stuck on a few); prints the "
                             "campaign's table; exit 0 when it meets its goal, 1 when not")
    parser.add_argument("--run-timeout-s", type=float, default=900.0, metavar="S",
                        help="with --faults or --fault-campaign: wall time after which a run is counted as a "
                             "hang (default 900: a long faulted run took 349 s on a machine at load 18, 64 s of CPU)")


def fault_tasks(args: argparse.Namespace, tasks: list[dict], seed: int) -> list[dict]:
    """The tasks under `--faults FILE` or `--fault-campaign` (each with its table); as they are without either."""
    from orient.commands.fault_file import load_faults
    from orient.experiment.campaign import with_campaign_faults

    if args.faults is None and not args.fault_campaign:
        return tasks
    if not args.run_timeout_s > 0:
        raise InputError(f"--run-timeout-s {args.run_timeout_s}: must be above 0 s")
    file_faults = load_faults(args.faults) if args.faults is not None else None
    return with_campaign_faults(tasks, seed, file_faults=file_faults, timeout_s=args.run_timeout_s)


def _controllers(text: str) -> list[str]:
    from orient.control import CONTROLLERS

    names = [c.strip().lower() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if not names or bad:
        raise InputError(f"--controllers {text!r}: give a comma-separated list of {', '.join(CONTROLLERS)}")
    return list(dict.fromkeys(names))


def machine_description() -> str:
    """CPU model and count of this machine and its load now (for the report)."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = ", load average {:.1f}".format(os.getloadavg()[0])  # other jobs on the machine slow every figure
    except OSError:  # pragma: no cover
        load = ""
    return (f"{os.cpu_count()} × {model}, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}{load}")


def comparison_note(result: dict) -> str:
    """Whether LQR's total deformation is lower than PID's on the same trials, with the numbers."""
    c = result["controllers"]
    if "lqr" not in c or "pid" not in c:
        return "LQR vs PID: not both run."
    test = result.get("lqr_vs_pid") or {}
    lq = test.get("lqr") or c["lqr"]["total_deformation_um"]
    pi = test.get("pid") or c["pid"]["total_deformation_um"]
    if not lq["n"] or not pi["n"]:
        why = []
        for name in ("lqr", "pid"):
            e = c[name]
            why.append(f"{name}: {e['total_deformation_um']['n']} of {e['runs']} runs reached zero error "
                       f"({e['faults']} faulted)")
        return "LQR vs PID: no comparison, " + "; ".join(why) + "."
    p = result.get("lqr_vs_pid_p")
    pp = result.get("lqr_vs_pid_paired_p")
    welch = f"Welch p = {p:.2g}" if p is not None else "Welch p not computable (n < 2)"
    pr = result.get("lqr_vs_pid_paired") or {}
    if pr.get("n") and pr.get("lqr") and pr.get("pid"):
        # the verdict on the trials both reached zero error on: the means over all runs can differ
        # by a long run that only one controller has (its pair faulted)
        ptext = (f"paired p = {_p2(pp)}; LQR lower on {pr['lqr_lower']} of {pr['n']}, PID on {pr['pid_lower']}, "
                 f"{pr['ties']} tied; over every run that reached zero error LQR {lq['mean']:.2f} µm "
                 f"(n = {lq['n']}), PID {pi['mean']:.2f} µm (n = {pi['n']}), {welch}")
        lq, pi, trials = pr["lqr"], pr["pid"], f"the {pr['n']} trials both reached zero error on"
    else:
        ptext, trials = welch, f"the same {test.get('trials', '?')} trials"
    verdict = "lower" if lq["mean"] < pi["mean"] else "NOT lower"
    return (f"LQR total deformation {lq['mean']:.2f} µm (n = {lq['n']}) is {verdict} than PID's "
            f"{pi['mean']:.2f} µm (n = {pi['n']}) on {trials} ({ptext}).")


def _campaign(records: list[dict]) -> dict | None:
    """The fault campaign's table when the runs ran under faults (their records carry their tables), else None."""
    if not any("faults" in r for r in records):
        return None
    from orient.experiment.campaign import campaign_table
    from rig.config import RigConfig

    return campaign_table(records, RigConfig().safety.indentation_ceiling_um)


def _p2(p: float | None) -> str:
    return "not computable" if p is None else f"{p:.2g}"


def run(args: argparse.Namespace) -> int:
    from orient.experiment import draw_design
    from orient.experiment.harness import tasks_of

    controllers = _controllers(args.controllers)
    if args.analyse is not None:
        return _report(args, *_load_runs(args.analyse, controllers))
    if args.oocytes < 1 or args.trials < 1:
        raise InputError(f"--oocytes {args.oocytes} --trials {args.trials}: both must be at least 1")
    workers = workers_of(args)
    if args.baseline_oocytes < 0:
        raise InputError(f"--baseline-oocytes {args.baseline_oocytes}: must be 0 (all) or more")
    seed, out = seed_and_out(args, "experiment")
    design = draw_design(seed, args.oocytes, args.trials)
    baseline = min(args.baseline_oocytes or args.oocytes, args.oocytes)
    tasks = fault_tasks(args, tasks_of(design, controllers, baseline), seed)
    settings = changed_settings(args)
    if settings is not None:
        for task in tasks:
            task["settings"] = settings
    others = [c for c in controllers if c != "lqr"]
    scope = (f"; {', '.join(others)} on the first {baseline}" if others and baseline < args.oocytes else "")
    under = (f", under the faults of {args.faults}" if args.faults else
             ", each trial under its own fault table (fault campaign)" if args.fault_campaign else "")
    print(f"{args.oocytes} oocytes × {args.trials} trials, controllers {', '.join(controllers)}{scope}: "
          f"{len(tasks)} runs on {workers} worker(s), engine {args.engine}{under}", file=sys.stderr)
    started = time.perf_counter()
    records = run_logged(args, tasks, out, controllers, workers)
    wall_s = time.perf_counter() - started
    return _report(args, records, controllers, seed=seed, out=out, planned=len(tasks), wall_s=wall_s,
                   workers=workers, baseline=baseline, design=design.to_dict(), settings=settings)


def changed_settings(args: argparse.Namespace) -> dict | None:
    """The runs' settings from --settings/--set, whole (as RunSettings.to_dict), or None for the shipped ones."""
    from orient.commands.run import run_settings
    from orient.orchestrator.settings import RunSettings

    settings = run_settings(args)
    if settings == RunSettings():
        return None
    print(f"settings changed: {' '.join(args.set_values)}{' from ' + args.settings if args.settings else ''}",
          file=sys.stderr)
    return settings.to_dict()


def workers_of(args: argparse.Namespace) -> int:
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise InputError(f"--workers {workers}: must be at least 1")
    return workers


def seed_and_out(args: argparse.Namespace, stem: str) -> tuple[int, Path]:
    """The design's seed (drawn and printed when not given) and the output folder (default STEM-SEED)."""
    if args.resume and args.seed is None:
        raise InputError("--resume: give the --seed of the run it goes on with (printed when that run started)")
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    print(f"seed {seed}", file=sys.stderr)
    return seed, Path(args.out) if args.out else Path(f"{stem}-{seed}")


def run_logged(args: argparse.Namespace, tasks: list[dict], out: Path, controllers: list[str],
               workers: int) -> list[dict]:
    """Run the tasks not yet in OUT/runs.jsonl (all of them unless --resume), each record streamed there as it
    ends; every record of the design, sorted (trial-major, controllers in their order)."""
    from orient.experiment.runlog import RunLog, pending
    from orient.experiment.runner import run_tasks, sort_records

    log = RunLog.open(out / "runs.jsonl", resume=args.resume)
    try:
        todo = pending(tasks, log)
        if args.resume:
            print(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} runs already in {log.path}, "
                  f"{len(todo)} to run", file=sys.stderr)
        new = run_tasks(todo, workers=workers, on_record=log.append, engine=args.engine, address=args.address)
    finally:
        log.close()
    return sort_records([*log.done, *new], controllers)


def _load_runs(path: str, controllers: list[str]) -> tuple[list[dict], list[str]]:
    """An earlier experiment's records (runs.jsonl, one per line, or runs.json), and its controllers."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
        records = json.loads(text) if p.suffix == ".json" else [json.loads(line) for line in text.splitlines() if line.strip()]
    except (OSError, ValueError) as exc:
        raise InputError(f"--analyse {path}: {exc}") from exc
    seen = list(dict.fromkeys(r.get("controller") for r in records))
    return records, [c for c in controllers if c in seen] or [c for c in seen if c]


def _report(args: argparse.Namespace, records: list[dict], controllers: list[str], *, seed: int | None = None,
            out: Path | None = None, planned: int | None = None, wall_s: float | None = None,
            workers: int | None = None, baseline: int | None = None, design: dict | None = None,
            settings: dict | None = None) -> int:
    from orient.experiment import analyse
    from orient.experiment.plots import write_plots
    from orient.experiment.table import PAPER, fault_lines, format_table

    if out is None:
        out = Path(args.out) if args.out else Path(args.analyse).parent
    if seed is None:
        seed = args.seed
    total = len(records)
    result = analyse(records, controllers)
    note = comparison_note(result)
    try:
        plots = write_plots(records, result, out, controllers)
        if args.analyse is None:
            (out / "runs.json").write_text(json.dumps(records, indent=1, default=str))
    except OSError as exc:
        raise InputError(f"--out {out}: {exc}") from exc
    doc = {
        "seed": seed,
        "oocytes": args.oocytes if args.analyse is None else len({r.get("oocyte") for r in records}),
        "trials": args.trials if args.analyse is None else len({r.get("trial") for r in records}),
        "runs": total,
        "planned_runs": planned if planned is not None else total,
        "baseline_oocytes": baseline,
        "workers": workers,
        "wall_time_s": wall_s,
        "machine": machine_description(),
        "controllers": result["controllers"],
        "lqr_vs_pid_p": result["lqr_vs_pid_p"],
        "lqr_vs_pid": result["lqr_vs_pid"],
        "lqr_vs_pid_paired_p": result["lqr_vs_pid_paired_p"],
        "lqr_vs_pid_paired": result["lqr_vs_pid_paired"],
        "note": note,
        "paper": PAPER,
        "design": design,
        "settings": settings,   # None: the shipped RunSettings
        "analysed_from": args.analyse,
        "plots": [str(p) for p in plots],
        "runs_file": str(out / "runs.json"),
    }
    campaign = _campaign(records)
    if campaign is not None:
        doc["campaign"] = campaign
    (out / ("experiment.json" if args.analyse is None else "experiment-analysed.json")).write_text(json.dumps(doc, indent=2))
    if args.json:
        print(json.dumps(doc, indent=2))
    lines = [format_table(result, controllers), "", note, *fault_lines(result),
             (f"{total} runs in {wall_s:.1f} s wall on {workers} worker(s) ({machine_description()}); "
              f"seed {seed}; plots and runs in {out}/" if args.analyse is None else
              f"{total} runs analysed from {args.analyse}; plots in {out}/")]
    if campaign is not None:
        from orient.experiment.campaign import format_campaign

        lines += ["", "fault campaign:", format_campaign(campaign)]
    print("\n".join(lines), file=sys.stderr)
    if campaign is not None:   # faults are what was run: the campaign's goal decides
        return 0 if campaign["met"] else 1
    faults = sum(c["faults"] for c in result["controllers"].values())
    if faults == total:
        return 3
    return 1 if faults else 0

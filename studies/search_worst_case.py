"""How deep the truth is against the search's bounds, frame by frame: the safety guard's margin (issue 21).

    .venv/bin/python studies/search_worst_case.py --seed 1 --oocytes 15 --trials 10 --runs 0:40 [--set search.gain=2.5]

Runs a design's LQR tasks (a slice of them) with an observer on the out-of-plane search's frames and
reads the hidden bench at each: the true indentation against the depth the search believes (inside the
turn tracker's largest radius) and against the depth inside the largest radius any long axis allows
(`surface_bounds`, sign unknown: the bound a guard independent of the tracker would use). Prints, over frames
in contact, how far the truth runs past each bound (its quantiles and worst) and how often such a guard would
bind at a few depths, split by whether the cycle was seen turning and the sign known. Evaluation only: it reads
the bench's truth. The guard itself (`search.worst_case_um`, 712851e) cost 7 of 150 runs at 3.5 µm and was
taken out (docs/notes/search_overindentation.md).
"""

from __future__ import annotations

import argparse
import statistics

from orient.experiment.campaign import campaign_faults
from orient.experiment.design import draw_design
from orient.experiment.harness import run_arguments, tasks_of
from orient.orchestrator import run_emulated
from orient.orchestrator.settings import RunSettings


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--oocytes", type=int, default=15)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--runs", default="0:20", help="a slice of the design's LQR tasks, START:STOP")
    ap.add_argument("--faults", action="store_true", help="each trial's fault table of the campaign")
    ap.add_argument("--set", action="append", default=[], help="a setting, e.g. search.gain=2.5")
    args = ap.parse_args()
    design = draw_design(args.seed, args.oocytes, args.trials)
    start, stop = (int(v) for v in args.runs.split(":"))
    tasks = list(tasks_of(design, ["lqr"]))[start:stop]
    settings = RunSettings().with_overrides(args.set) if args.set else None
    frames: list[tuple[float, float, float]] = []     # (true, believed depth, worst-case depth) in contact
    for task in tasks:
        if args.faults:
            task["faults"] = campaign_faults(args.seed, task["oocyte"], task["trial"])
        bench = {}

        class Tap:
            def on_search_frame(self, t_s: float, p: dict) -> None:
                truth = bench["b"].world.truth()
                if truth["contact"] != "none" and p["worst_um"] > 0:
                    frames.append((truth["indentation_um"], p["bounds_um"][1] - p["r_tip_um"],
                                   p["worst_um"] - p["r_tip_um"], p["turning"], p["sign"] is not None))

        kwargs = run_arguments(task)
        if settings is not None:
            kwargs["settings"] = settings
        s = run_emulated(task["seed"], bench_hook=lambda b: bench.__setitem__("b", b), observers=[Tap()], **kwargs)
        print(f"{task['oocyte']} {task['trial']}: {s['outcome']} true max {s['truth']['max_deformation_um']:.2f} µm, "
              f"true err {s['truth']['final_error_deg']:.2f}°, {len(frames)} search frames in contact so far", flush=True)
    if not frames:
        print("no search frame in contact")
        return
    for name, i in (("believed", 1), ("worst case", 2)):
        past = sorted(t - f[i] for f in frames for t in (f[0],))
        q = statistics.quantiles(past, n=20)
        print(f"truth past the {name} depth (µm): median {statistics.median(past):+.2f}, 95 % {q[18]:+.2f}, "
              f"worst {past[-1]:+.2f} over {len(past)} frames")
    for g in (3.0, 3.5, 3.85, 4.0):
        bound = [f for f in frames if f[2] > g]
        split = {(t, k): sum(1 for f in bound if (f[3], f[4]) == (t, k)) for t in (False, True) for k in (False, True)}
        print(f"guard at {g} µm would bind on {len(bound)} of {len(frames)} frames (turning, sign known: "
              + ", ".join(f"{t}/{k} {n}" for (t, k), n in split.items()) + ")")


if __name__ == "__main__":
    main()

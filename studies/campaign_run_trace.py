"""One run of a fault campaign again, frame by frame: the true indentation, hold and contact at each grab.

    .venv/bin/python studies/campaign_run_trace.py --seed 1 --oocytes 100 --trials 10 --oocyte 9 --trial 3 [--no-faults]

Rebuilds the campaign's task (the design of --seed/--oocytes/--trials, the trial's own fault table
from campaign_faults) and runs it with the camera tapped: per frame the bench time, the machine's
state, the bench's true indentation, hold and contact, and the oocyte's elevation. Prints the
frames around every true indentation above --above-um. Written for the safety breach of the
1,000-run campaign at ff70b43 (oocyte 9 trial 3: true max 6.68 um in the out-of-plane search,
commanded d' <= 2.9 um; the same trial without faults: 2.85 um, reached).
"""

from __future__ import annotations

import argparse

from orient.experiment.campaign import campaign_faults
from orient.experiment.design import draw_design
from orient.experiment.harness import run_arguments, tasks_of
from orient.orchestrator import run_emulated


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--oocytes", type=int, default=100)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--oocyte", type=int, required=True)
    ap.add_argument("--trial", type=int, required=True)
    ap.add_argument("--no-faults", action="store_true")
    ap.add_argument("--above-um", type=float, default=3.0)
    args = ap.parse_args()
    design = draw_design(args.seed, args.oocytes, args.trials)
    task = next(t for t in tasks_of(design, ["lqr"]) if t["oocyte"] == args.oocyte and t["trial"] == args.trial)
    if not args.no_faults:
        task["faults"] = campaign_faults(args.seed, args.oocyte, args.trial)
    frames: list[tuple] = []
    state = {"now": ""}

    def tap(bench) -> None:
        grab = bench.rig.camera.grab

        def tapped(*a, **k):
            out = grab(*a, **k)
            t = bench.truth()
            frames.append((round(bench.world.t_s, 2), state["now"], round(t.get("indentation_um", 0.0), 2),
                           t.get("hold"), bench.world.contact, round(float(t.get("elevation_deg", 0.0)), 1)))
            return out
        bench.rig.camera.grab = tapped

    def on_state(name, *_a, **_k) -> None:
        state["now"] = str(name)

    s = run_emulated(task["seed"], bench_hook=tap, on_state=on_state, **run_arguments(task))
    print(f"outcome {s['outcome']}, fault {s['fault']}, true max {s['truth']['max_deformation_um']:.2f} um, "
          f"commanded max {s['max_deformation_um']} um, hold {s['truth']['hold']}")
    above = [i for i, f in enumerate(frames) if f[2] > args.above_um]
    print(f"{len(frames)} frames, {len(above)} above {args.above_um} um (t, state, true indentation, hold, contact, "
          f"elevation)")
    shown: set[int] = set()
    for i in above:
        for j in range(max(0, i - 3), min(len(frames), i + 2)):
            if j not in shown:
                print(frames[j])
                shown.add(j)


if __name__ == "__main__":
    main()

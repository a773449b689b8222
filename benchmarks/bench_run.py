"""A whole emulated orientation: simulated seconds, wall seconds and their ratio (realtime factor).

Each run is `orient.orchestrator.run_emulated(seed)` with the shipped VisionPipeline (real
ptys, rendered frames, CNN on one thread): bring-up, aspirate, detect, cycles, retract.
Prints one line per run, then the median and spread (min..max) over the seeds, beside the
paper's 10–15 s per oocyte. Goal: sim < 10–15 s and a realtime factor > 1. `cpu s` is the
process's CPU time (every thread) for the run: on a shared, loaded machine the wall time
mostly measures waiting for a core, and sim/cpu is the factor an idle core would give.

Run: .venv/bin/python benchmarks/bench_run.py [--seeds 6,5,0,9,7] [--controller lqr] [--scenario FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")


def spread(values: list[float]) -> str:
    return f"median {statistics.median(values):6.2f}  ({min(values):.2f}..{max(values):.2f})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="6,5,0,9,7", help="comma-separated seeds (default: in-focus seeds)")
    ap.add_argument("--controller", default="lqr", choices=("lqr", "pid", "none"))
    ap.add_argument("--scenario", default=None, help="scenario TOML for every run")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from orient.orchestrator import run_emulated
    from orient.vision.pipeline import VisionPipeline

    vision = VisionPipeline()
    seeds = [int(s) for s in args.seeds.split(",")]
    sims, walls, ratios, cpus = [], [], [], []
    print(f"{'seed':>5} {'outcome':>12} {'sim s':>7} {'wall s':>7} {'x real':>7} {'cpu s':>6} {'err°':>6} {'max µm':>7} "
          f"{'cycles':>6} {'Σd to e=0 µm':>13} {'t to e=0 s':>10}")
    for seed in seeds:
        t0, c0 = time.perf_counter(), time.process_time()
        s = run_emulated(seed, scenario=args.scenario, controller=args.controller, estimator=vision)
        wall = time.perf_counter() - t0            # bring-up and shut-down included
        cpu = time.process_time() - c0
        cpus.append(cpu)
        t = s.get("truth") or {}
        z = s["total_deformation_to_zero_error_um"] or {}
        sims.append(s["sim_time_s"])
        walls.append(wall)
        ratios.append(s["sim_time_s"] / wall)
        zt = z.get("truth")
        tz = s["time_to_zero_error_s"]
        print(f"{seed:>5} {s['outcome']:>12} {s['sim_time_s']:7.2f} {wall:7.2f} {s['sim_time_s'] / wall:7.2f} {cpu:6.2f} "
              f"{t.get('final_error_deg', float('nan')):6.2f} {t.get('max_deformation_um', float('nan')):7.2f} "
              f"{s['cycles']:>6} {'–' if zt is None else f'{zt:.1f}':>13} {'–' if tz is None else f'{tz:.2f}':>10}",
              flush=True)
    print(f"simulated s per orientation  {spread(sims)}   (paper: 10–15 s per oocyte)")
    print(f"wall s per orientation       {spread(walls)}")
    print(f"realtime factor (sim/wall)   {spread(ratios)}   (> 1: faster than real time)")
    print(f"cpu s per orientation        {spread(cpus)}")
    print(f"sim/cpu                      {spread([a / b for a, b in zip(sims, cpus)])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

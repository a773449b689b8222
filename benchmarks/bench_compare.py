"""Before / after in one run: the speed figures of another commit's code and of this tree, interleaved.

    .venv/bin/python benchmarks/bench_compare.py --base main [--only vision,render,run] [--repeats 5]

`--base` is a commit (a temporary git worktree of it is made and removed) or a folder holding
another checkout. Each repeat measures both sides, one fresh process each, in alternating order
(A B, B A, ...), so both see the same machine load; each process imports that side's code
(its folder first on sys.path) and runs the same measuring code, this file's. Figures:
- vision: a whole 1296 × 966 frame in detection mode (from scratch) and in tracking mode (the
  next frame, the dish moved by a fraction of a pixel), ms, median over the frames;
- render: one full-size camera frame of a bench whose tip moves and whose focus changes, ms;
- run: whole emulated orientations (`run_emulated`, the shipped CNN) in a warm process (the first
  seed warms it, uncounted): simulated s per wall s and per CPU s of the process (on a shared
  machine the wall time mostly measures waiting).
Each figure is given as wall time and as the process's CPU time. Printed: each side's median
(min..max) over the repeats and the ratio base / new of the repeats' pairs (median, min..max):
> 1 means this tree is faster.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve()
TREE = HERE.parents[1]
KINDS = ("vision", "render", "run")


# --- the measuring side (one process per side and repeat) -----------------------------------

def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.thread_time()


def _since(t: tuple[float, float]) -> tuple[float, float]:
    w, c = _clock()
    return w - t[0], c - t[1]


def measure_vision(frames: int, seed: int) -> dict[str, float]:
    """Median ms of a whole frame in detection and in tracking mode (wall and CPU)."""
    import cv2
    import numpy as np

    from orient.vision.pipeline import VisionPipeline
    from rig.emulated import render_frame

    pipe = VisionPipeline(None, threads=1)
    images = [render_frame(seed + i)[0] for i in range(frames)]
    pipe.estimate(images[0], 0.36)
    det, trk = [], []
    for f in images:
        pipe.reset()
        t = _clock()
        pipe.estimate(f, 0.36)
        det.append(_since(t))
        moved = cv2.warpAffine(f, np.float32([[1, 0, 0.8], [0, 1, -0.6]]), (f.shape[1], f.shape[0]),
                               borderMode=cv2.BORDER_REFLECT)
        t = _clock()
        pipe.estimate(moved, 0.36)
        trk.append(_since(t))
    out = {}
    for name, v in (("detection", det), ("tracking", trk)):
        out[f"vision {name} ms wall"] = 1e3 * statistics.median(x[0] for x in v)
        out[f"vision {name} ms cpu"] = 1e3 * statistics.median(x[1] for x in v)
    return out


def measure_render(frames: int, seed: int) -> dict[str, float]:
    """Mean ms of one full-size frame, the tip moving along the zona and the focus changing."""
    import numpy as np

    from firmware_emulator.bench.world import StaticInputs, World
    from firmware_emulator.camera.emulator import CameraEmulator
    from firmware_emulator.clock import SimClock

    clock, inputs = SimClock(), StaticInputs(suction=30.0)
    world = World(None, seed, clock, inputs)
    cam = CameraEmulator(world, clock)
    scenes = []
    for k in range(frames):
        c = world.oocyte.centre_um
        r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))
        a = math.radians(20.0 - (k % 60))
        inputs.injection_tip = (float(c[0] + math.cos(a) * (r - 3.0)), float(c[1] + math.sin(a) * (r - 3.0)), 0.0)
        inputs.focus = 4.0 * math.sin(k / 6.0) if k >= frames // 2 else 0.0   # the second half refocuses
        clock.sleep(1 / 30)
        world.advance_to(clock.now())
        scenes.append(cam.builder.build(k)[0])
    cam.renderer.render(scenes[0])
    t = _clock()
    for s in scenes:
        cam.renderer.render(s)
    w, c = _since(t)
    return {"render ms wall": 1e3 * w / frames, "render ms cpu": 1e3 * c / frames}


def measure_run(seeds: list[int]) -> dict[str, float]:
    """Simulated s per wall s and per CPU s (the process's, every thread) of whole orientations in a warm
    process, as an experiment's worker runs them: the first seed warms it (imports, the CNN, compiled
    kernels) and is not counted."""
    import torch

    torch.set_num_threads(1)
    from orient.orchestrator import run_emulated
    from orient.vision.pipeline import VisionPipeline

    run_emulated(seeds[0], controller="lqr", estimator=VisionPipeline())
    sim = wall = cpu = 0.0
    for seed in seeds[1:]:
        w0, c0 = time.perf_counter(), time.process_time()
        s = run_emulated(seed, controller="lqr", estimator=VisionPipeline())
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        sim += float(s["sim_time_s"])
    return {"run sim/wall": sim / wall, "run sim/cpu": sim / cpu}


def worker(kind: str, args: argparse.Namespace) -> dict[str, float]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2

    cv2.setNumThreads(1)
    if kind == "vision":
        return measure_vision(args.frames, args.seed)
    if kind == "render":
        return measure_render(args.frames * 3, args.seed)
    return measure_run([int(s) for s in args.run_seeds.split(",")])


# --- the comparing side ---------------------------------------------------------------------

def run_side(tree: Path, kind: str, args: argparse.Namespace) -> dict[str, float]:
    """One measuring process on `tree`'s code."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    cmd = [sys.executable, str(HERE), "--worker", kind, "--tree", str(tree), "--frames", str(args.frames),
           "--seed", str(args.seed), "--run-seeds", args.run_seeds]
    out = subprocess.run(cmd, env=env, cwd=str(tree), capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"bench_compare: the {kind} measurement on {tree} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def base_tree(ref: str, stack: list) -> Path:
    """The folder of the base code: `ref` itself if it is one, else a temporary worktree of that commit."""
    p = Path(ref)
    if p.is_dir():
        return p.resolve()
    tmp = Path(tempfile.mkdtemp(prefix="bench-base-")) / "tree"
    subprocess.run(["git", "-C", str(TREE), "worktree", "add", "--detach", str(tmp), ref], check=True,
                   capture_output=True)
    stack.append(tmp)
    return tmp


def spread(v: list[float]) -> str:
    return f"{statistics.median(v):8.2f} ({min(v):.2f}..{max(v):.2f})"


def compare(args: argparse.Namespace) -> dict:
    kinds = [k.strip() for k in args.only.split(",") if k.strip()]
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise SystemExit(f"bench_compare: --only {bad[0]!r}: choose from {', '.join(KINDS)}")
    made: list[Path] = []
    try:
        base = base_tree(args.base, made)
        sides = {"base": base, "new": TREE}
        got: dict[str, dict[str, list[float]]] = {"base": {}, "new": {}}
        for r in range(args.repeats):
            order = ("base", "new") if r % 2 == 0 else ("new", "base")
            for kind in kinds:
                for side in order:
                    for k, v in run_side(sides[side], kind, args).items():
                        got[side].setdefault(k, []).append(v)
                print(f"repeat {r + 1}/{args.repeats}: {kind} done", file=sys.stderr, flush=True)
    finally:
        for tmp in made:
            subprocess.run(["git", "-C", str(TREE), "worktree", "remove", "--force", str(tmp)], check=False,
                           capture_output=True)
    rows = {}
    for k in got["new"]:
        b, n = got["base"][k], got["new"][k]
        faster = [(x / y) if "ms" in k else (y / x) for x, y in zip(b, n)]   # > 1: the new code is faster
        rows[k] = {"base": b, "new": n, "speedup": faster}
    return {"base": args.base, "repeats": args.repeats, "figures": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="main", help="commit or folder of the code to compare with (default: main)")
    ap.add_argument("--only", default=",".join(KINDS), help=f"comma-separated subset of: {', '.join(KINDS)}")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=20, help="vision frames per process (render: 3x as many)")
    ap.add_argument("--seed", type=int, default=2_000_000)
    ap.add_argument("--run-seeds", default="5,6,0", help="orientations per run process, the first to warm it "
                                                         "(default: 5,6,0)")
    ap.add_argument("--json", action="store_true", help="one JSON document on stdout")
    ap.add_argument("--worker", choices=KINDS, help=argparse.SUPPRESS)
    ap.add_argument("--tree", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        sys.path.insert(0, args.tree)
        print(json.dumps(worker(args.worker, args)))
        return 0
    result = compare(args)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"before = {args.base}, after = this tree; {args.repeats} interleaved repeats, one process each; "
          f"median (min..max)")
    print(f"{'figure':<30} {'before':>22} {'after':>22} {'speed-up (pairs)':>24}")
    for k, row in result["figures"].items():
        print(f"{k:<30} {spread(row['base']):>22} {spread(row['new']):>22} {spread(row['speedup']):>24}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

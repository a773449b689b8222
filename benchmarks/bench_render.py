"""Camera emulator speed: full-size frames per second on one core, and the whole bench's
simulated seconds per wall second (world physics + a frame every 1/30 s).

Run: .venv/bin/python benchmarks/bench_render.py [--frames 90] [--repeats 5]
Prints median and spread (min..max) over repeats. Goal: well above 30 frames/s.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from firmware_emulator.bench.world import StaticInputs, World  # noqa: E402
from firmware_emulator.camera.emulator import CameraEmulator  # noqa: E402
from firmware_emulator.clock import SimClock  # noqa: E402


def make(seed: int):
    clock = SimClock()
    inputs = StaticInputs(suction=30.0)
    world = World(None, seed, clock, inputs)
    cam = CameraEmulator(world, clock)
    return clock, inputs, world, cam


def tip_path(world: World, k: int) -> tuple[float, float, float]:
    c = world.oocyte.centre_um
    r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))
    a = math.radians(20.0 - (k % 60))
    return (float(c[0] + math.cos(a) * (r - 3.0)), float(c[1] + math.sin(a) * (r - 3.0)), 0.0)


def bench_render(frames: int, seed: int) -> float:
    """Frames/s of rendering alone (the world is advanced outside the timing)."""
    clock, inputs, world, cam = make(seed)
    scenes = []
    for k in range(frames):
        inputs.injection_tip = tip_path(world, k)
        clock.sleep(1 / 30)
        world.advance_to(clock.now())
        scenes.append(cam.builder.build(k)[0])
    cam.renderer.render(scenes[0])  # warm the static layers
    t0 = time.perf_counter()
    for s in scenes:
        cam.renderer.render(s)
    return frames / (time.perf_counter() - t0)


def bench_bench(frames: int, seed: int) -> float:
    """Simulated seconds per wall second: tip moves, physics substeps, grab() every frame."""
    clock, inputs, world, cam = make(seed)
    cam.grab()
    t0 = time.perf_counter()
    for k in range(frames):
        inputs.injection_tip = tip_path(world, k)
        cam.grab()
    wall = time.perf_counter() - t0
    return (frames / 30.0) / wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    for name, fn, unit in (("render, full size", bench_render, "frames/s"), ("whole bench", bench_bench, "sim s / wall s")):
        vals = [fn(args.frames, seed) for seed in range(args.repeats)]
        print(f"{name:18s}: median {statistics.median(vals):7.1f} {unit}  (min {min(vals):.1f}, max {max(vals):.1f}, n={len(vals)}, {args.frames} frames each)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

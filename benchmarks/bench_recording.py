"""What recording costs: wall time of an emulated run with and without the recorder, and file size.

    python -m benchmarks.bench_recording [--seed 6] [--controller lqr] [--repeats 3] [--frames default|reference]

Prints, per configuration: the run's wall time without and with recording (median of
the repeats, min–max beside it), the difference in percent (the cost that counts, but
noisy on a shared machine), the time the run's own thread spends in the recorder
(queueing), the writer thread's busy time (JSON, JPEG, MCAP; on the other core, partly
under the GIL), the file size, and the size per simulated second.

Vision is by default a stand-in that reads the emulator's truth (the run's own cost is
the smallest it can be: the worst case for the recorder's share); `--vision shipped`
runs the shipped VisionPipeline, as `orient run` does.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

from rig.emulated import TruthVision
from rig.recorder import FrameEncoding

FRAMES = {"default": FrameEncoding(), "reference": FrameEncoding(format="jpeg", quality=50, scale=0.25, every=10)}


def measure(seed: int = 6, controller: str = "lqr", repeats: int = 3, frames: str = "default",
            quick: bool = False, vision: str = "truth") -> dict:
    """Median wall time with and without recording, the recorder's share, file size (see module doc).

    vision: "truth" (the stand-in; the recorder's worst case) or "shipped" (the VisionPipeline).
    """
    repeats = 1 if quick else repeats
    estimator = TruthVision if vision == "truth" else None
    from orient.orchestrator import run_emulated
    from orient.recording import record_emulated

    plain, recorded, own, writer = [], [], [], []
    size = sim = messages = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            t = time.perf_counter()
            s0 = run_emulated(seed, controller=controller, target_rad=math.pi / 2, estimator=estimator)
            plain.append(time.perf_counter() - t)
            path = Path(tmp) / f"run{i}.mcap"
            t = time.perf_counter()
            s1 = record_emulated(path, seed, controller=controller, target_rad=math.pi / 2, estimator=estimator,
                                 frames=FRAMES[frames])
            recorded.append(time.perf_counter() - t)
            own.append(s1["recording_s"])
            writer.append(s1["recording_writer_s"])
            size, sim, messages = path.stat().st_size, s1["sim_time_s"], s1["recording_messages"]
            assert s0["steps"] == s1["steps"]
    p, r, o = statistics.median(plain), statistics.median(recorded), statistics.median(own)
    return {"frames": frames, "vision": vision, "seed": seed, "controller": controller, "repeats": repeats, "sim_time_s": sim,
            "messages": messages, "wall_plain_s": p, "wall_recorded_s": r, "overhead_pct": 100 * (r - p) / p,
            "recorder_own_s": o, "writer_thread_s": statistics.median(writer), "recorder_own_pct": 100 * o / r, "file_kb": size / 1024,
            "kb_per_sim_s": size / 1024 / sim if sim else None,
            "spread_plain_s": [min(plain), max(plain)], "spread_recorded_s": [min(recorded), max(recorded)]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=6)
    parser.add_argument("--controller", default="lqr")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", choices=(*FRAMES, "all"), default="all")
    parser.add_argument("--vision", choices=("truth", "shipped"), default="truth",
                        help="truth stand-in (default, the recorder's worst case) or the shipped VisionPipeline")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = [measure(args.seed, args.controller, args.repeats, f, vision=args.vision)
            for f in (FRAMES if args.frames == "all" else [args.frames])]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("| frames, vision | sim s | messages | wall, no recording (s) | wall, recording (s) | difference | run thread in recorder "
          "| writer thread busy | file kB | kB per sim s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['frames']}, {r['vision']} | {r['sim_time_s']:.2f} | {r['messages']} | {r['wall_plain_s']:.2f} "
              f"({r['spread_plain_s'][0]:.2f}–{r['spread_plain_s'][1]:.2f}) | {r['wall_recorded_s']:.2f} "
              f"({r['spread_recorded_s'][0]:.2f}–{r['spread_recorded_s'][1]:.2f}) | {r['overhead_pct']:+.1f} % "
              f"| {r['recorder_own_s']:.3f} s = {r['recorder_own_pct']:.1f} % | {r['writer_thread_s']:.2f} s "
              f"| {r['file_kb']:.0f} "
              f"| {r['kb_per_sim_s']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Per-frame time of each vision stage at full frame size (1296x966) on the CPU, one thread.

    .venv/bin/python benchmarks/bench_vision.py [--frames 40] [--model FILE] [--threads 1]

Stages, as VisionPipeline runs them: resample (to 0.72 um/px), zona (local std, granular
cores, rays, robust ellipse, then the sub-pixel contour on the frame; "zona, tracked": the
contour refined from the previous frame's, no search), cytoplasm (segmentation + exclusion ellipse), detection
(the CNN coarse-to-fine over the zona's box), tracking (LK between two frames of a moving
polar body, with the CNN check and the refined centre it is pulled to), polar_body_refine
(the rotation-averaged map's centroid around a detection's peak, then the outline's centre when the
outline is clear: polar_body_rim), and the whole pipeline in detection mode (every frame
from scratch) and in tracking mode (frame-to-frame). Prints median and the 10-90 %
spread of each; the target is < 33 ms per frame (30 frames/s).
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np


def _spread(v: list[float]) -> str:
    q = np.percentile(v, [10, 50, 90])
    return f"median {q[1]:6.2f} ms   10-90 % {q[0]:6.2f} .. {q[2]:6.2f} ms   (n={len(v)})"


STAGE_ORDER = ("resample", "zona", "zona, tracked", "cytoplasm", "detection", "tracking", "polar_body_refine")


def measure(frames: int = 40, seed: int = 2_000_000, threads: int = 1, model: str | None = None) -> dict[str, list[float]]:
    """Per-frame times (ms) of each stage and of the whole pipeline, detection and tracking mode.

    Keys: the pipeline's stages (STAGE_ORDER, those it ran), "whole frame, detection" (every
    frame from scratch) and "whole frame, tracking" (a second frame, the dish moved by a
    fraction of a pixel per axis: the frame-to-frame path)."""
    import torch

    from rig.emulated import render_frame
    from orient.vision.pipeline import VisionPipeline

    torch.set_num_threads(threads)
    pipe = VisionPipeline(model, threads=threads)
    images = [render_frame(seed + i)[0] for i in range(frames)]
    pipe.estimate(images[0], 0.36)  # warm-up
    stages: dict[str, list[float]] = {}
    whole_detect, whole_track = [], []
    for f in images:
        pipe.reset()
        t0 = time.perf_counter()
        est = pipe.estimate(f, 0.36)
        whole_detect.append((time.perf_counter() - t0) * 1e3)
        for k, v in est.timings_ms.items():
            if k != "total":
                stages.setdefault(k, []).append(float(v))
        moved = cv2.warpAffine(f, np.float32([[1, 0, 0.8], [0, 1, -0.6]]), (f.shape[1], f.shape[0]),
                               borderMode=cv2.BORDER_REFLECT)
        t0 = time.perf_counter()
        est2 = pipe.estimate(moved, 0.36)
        whole_track.append((time.perf_counter() - t0) * 1e3)
        if "tracking" in est2.timings_ms:
            stages.setdefault("tracking", []).append(float(est2.timings_ms["tracking"]))
        if est2.zona_tracked:
            stages.setdefault("zona, tracked", []).append(float(est2.timings_ms["zona"]))
    out = {k: stages[k] for k in STAGE_ORDER if k in stages}
    out["whole frame, detection"] = whole_detect
    out["whole frame, tracking"] = whole_track
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--model", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2_000_000)
    args = ap.parse_args()

    import torch

    times = measure(args.frames, args.seed, args.threads, args.model)
    print(f"vision pipeline, {args.frames} emulator frames 1296x966, {args.threads} thread(s), "
          f"torch {torch.__version__}", file=sys.stderr)
    for k, v in times.items():
        print(f"  {k:<28} {_spread(v)}")
    print(f"  target: < 33 ms per frame (30 frames/s); paper: 200 ms detection on a GTX 1080")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

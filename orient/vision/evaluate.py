"""Per-frame evaluation of the detector on fresh emulator frames (the paper's Table I).

Each frame is analysed from scratch (no tracking), the best candidate compared with the
truth (metrics.FrameOutcome), and the time per frame of the whole pipeline measured.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from orient.vision.dataset import render
from orient.vision.metrics import TOL_PX_RIG, FrameOutcome
from orient.vision.geometry import RIG_UM_PER_PX
from orient.vision.pipeline import VisionPipeline


@dataclass(frozen=True)
class EvalResult:
    outcomes: list[FrameOutcome]
    ms_per_frame: float          # median over frames, whole pipeline
    zona_centre_err_px: float    # median, against truth
    zona_axis_err_px: float      # median |a - a_true| + |b - b_true| / 2
    n_positive: int


def evaluate(pipe: VisionPipeline, seeds: range, renderer: Callable[[int], tuple[np.ndarray, dict]] = render,
             progress: Callable[[int, int], None] | None = None) -> EvalResult:
    """Run the pipeline on each seed's frame and score its best candidate."""
    outcomes, times, cerr, aerr = [], [], [], []
    for i, s in enumerate(seeds):
        frame, truth = renderer(s)
        um = float(truth["um_per_px"])
        pipe.reset()
        t0 = time.perf_counter()
        est = pipe.estimate(frame, um)
        times.append((time.perf_counter() - t0) * 1e3)
        pb = truth.get("polar_body_px")
        positive = bool(pb is not None and truth.get("polar_body_visible") and truth.get("polar_body_in_focus"))
        cand = est.candidate
        tol = TOL_PX_RIG * RIG_UM_PER_PX / um
        near = bool(positive and cand is not None and math.hypot(cand.x_px - pb[0], cand.y_px - pb[1]) <= tol)
        outcomes.append(FrameOutcome(positive, float(est.best_p) if cand is not None else 0.0, near))
        z = truth["zona"]
        if est.zona is not None:
            cerr.append(math.hypot(est.zona.cx_px - z["cx_px"], est.zona.cy_px - z["cy_px"]))
            aerr.append((abs(est.zona.a_px - z["a_px"]) + abs(est.zona.b_px - z["b_px"])) / 2)
        else:
            cerr.append(math.inf), aerr.append(math.inf)
        if progress:
            progress(i + 1, len(seeds))
    return EvalResult(outcomes, float(np.median(times)), float(np.median(cerr)), float(np.median(aerr)),
                      sum(o.positive for o in outcomes))

"""Per-frame evaluation of the detector on fresh emulator frames (the paper's Table I).

Each frame is analysed from scratch (no tracking), the best candidate compared with the
truth (metrics.FrameOutcome), and the time per frame of the whole pipeline measured.

Which frames count (issue 4: "a mix of frames with the polar body in focus and frames
where none is visible (out of focus, or turned away)"): positives are frames whose polar
body is in focus (the emulator's |defocus| <= 4 um); negatives are frames where it is not
visible at all (beyond 12 um, turned away, out of frame) or clearly out of focus (6-12 um,
a blurred blob the detector must not take). Frames in the gray zone just past the limit
(4-6 um: with a ~3 um depth of field they look nearly in focus) are scored apart, and
`orient eval-detector` reports them too, counted as negatives, so nothing is hidden.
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


GRAY_ZONE_UM = (4.0, 6.0)   # visible, just past the emulator's in-focus limit (|defocus| <= 4 um)


def frame_kind(truth: dict) -> str:
    """'in_focus', 'none_visible' (out of focus beyond the visibility limit, turned away, out of frame),
    'defocused' (visible, clearly out of focus) or 'gray' (visible, just past the in-focus limit)."""
    if truth.get("polar_body_px") is None or not truth.get("polar_body_visible"):
        return "none_visible"
    if truth.get("polar_body_in_focus"):
        return "in_focus"
    dz = abs(float(truth.get("polar_body_defocus_um", 99.0)))
    return "gray" if dz < GRAY_ZONE_UM[1] else "defocused"


@dataclass(frozen=True)
class EvalResult:
    outcomes: list[FrameOutcome]          # the Table I frames: in focus, none visible, clearly defocused
    gray: list[FrameOutcome]              # frames just past the in-focus limit (reported apart)
    kinds: dict                           # frame_kind -> count
    seeds: tuple[int, int]                # first and last seed rendered
    ms_per_frame: float                   # median over frames, whole pipeline
    zona_centre_err_px: float             # median, against truth
    zona_axis_err_px: float               # median (|a - a_true| + |b - b_true|) / 2
    n_positive: int


def evaluate(pipe: VisionPipeline, first_seed: int, n_images: int,
             renderer: Callable[[int], tuple[np.ndarray, dict]] = render,
             progress: Callable[[int, int], None] | None = None) -> EvalResult:
    """Render seeds from first_seed on until n_images Table-I frames are scored (gray-zone frames apart)."""
    outcomes, gray, times, cerr, aerr = [], [], [], [], []
    kinds: dict[str, int] = {}
    s = first_seed
    while len(outcomes) < n_images:
        frame, truth = renderer(s)
        s += 1
        kind = frame_kind(truth)
        kinds[kind] = kinds.get(kind, 0) + 1
        um = float(truth["um_per_px"])
        pipe.reset()
        t0 = time.perf_counter()
        est = pipe.estimate(frame, um)
        times.append((time.perf_counter() - t0) * 1e3)
        pb = truth.get("polar_body_px")
        positive = kind == "in_focus"
        cand = est.candidate
        tol = TOL_PX_RIG * RIG_UM_PER_PX / um
        near = bool(pb is not None and cand is not None and math.hypot(cand.x_px - pb[0], cand.y_px - pb[1]) <= tol)
        o = FrameOutcome(positive, float(est.best_p) if cand is not None else 0.0, near and positive)
        (gray if kind == "gray" else outcomes).append(o)
        z = truth["zona"]
        if est.zona is not None:
            cerr.append(math.hypot(est.zona.cx_px - z["cx_px"], est.zona.cy_px - z["cy_px"]))
            aerr.append((abs(est.zona.a_px - z["a_px"]) + abs(est.zona.b_px - z["b_px"])) / 2)
        else:
            cerr.append(math.inf), aerr.append(math.inf)
        if progress:
            progress(len(outcomes), n_images)
    return EvalResult(outcomes, gray, kinds, (first_seed, s - 1), float(np.median(times)), float(np.median(cerr)),
                      float(np.median(aerr)), sum(o.positive for o in outcomes))

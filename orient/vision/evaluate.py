"""Per-frame evaluation of the detector on fresh emulator frames (the paper's Table I).

Each frame is analysed from scratch (no tracking), the best candidate compared with the
truth (metrics.FrameOutcome), and the time per frame of the whole pipeline measured.

Which frames count (issue 4: "a mix of frames with the polar body in focus and frames
where none is visible (out of focus, or turned away)"): the Table-I frames are those
whose polar body is in focus (the emulator's |defocus| <= 4 um: positives) and those
where none is visible (the emulator's `polar_body_visible` false: out of focus beyond
visibility, turned away, out of frame: negatives). Frames with a polar body that is
visible but not in focus (4-12 um, still rendered with 48-92 % of its contrast) are in
neither class; they are scored apart (`apart`) and `orient eval-detector` reports them
both ways, as negatives ("the detector must not take a blurred polar body") and as
positives (a detection within 10 px of it is a find), so nothing is hidden.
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
TABLE_KINDS = ("in_focus", "none_visible")


def frame_kind(truth: dict) -> str:
    """'in_focus', 'none_visible' (out of focus beyond the visibility limit, turned away, out of frame),
    'defocused' (visible, 6-12 um out of focus) or 'gray' (visible, 4-6 um: just past the in-focus limit)."""
    if truth.get("polar_body_px") is None or not truth.get("polar_body_visible"):
        return "none_visible"
    if truth.get("polar_body_in_focus"):
        return "in_focus"
    dz = abs(float(truth.get("polar_body_defocus_um", 99.0)))
    return "gray" if dz < GRAY_ZONE_UM[1] else "defocused"


@dataclass(frozen=True)
class FrameRecord:
    """One scored frame: what the truth was and what the detector reported (for listing errors)."""

    seed: int
    kind: str                     # frame_kind
    defocus_um: float | None      # the polar body's defocus (None when the emulator gives none)
    p: float                      # best candidate's probability (0 if none)
    dist_px: float | None         # candidate to the polar body's centre, rig px (None if either is missing)
    near: bool                    # within TOL_PX of a visible polar body

    def outcome(self, positive: bool) -> FrameOutcome:
        """The frame counted with the polar body as present (positive) or not."""
        return FrameOutcome(positive, self.p, self.near and positive)


@dataclass(frozen=True)
class EvalResult:
    records: list[FrameRecord]            # every frame rendered, in seed order
    seeds: tuple[int, int]                # first and last seed rendered
    ms_per_frame: float                   # median over frames, whole pipeline
    zona_centre_err_px: float             # median, against truth
    zona_axis_err_px: float               # median (|a - a_true| + |b - b_true|) / 2

    @property
    def kinds(self) -> dict[str, int]:
        """frame_kind -> count, over every frame rendered (in the order first seen)."""
        out: dict[str, int] = {}
        for r in self.records:
            out[r.kind] = out.get(r.kind, 0) + 1
        return out

    @property
    def table_records(self) -> list[FrameRecord]:
        """The Table-I frames: in focus or none visible."""
        return [r for r in self.records if r.kind in TABLE_KINDS]

    @property
    def apart_records(self) -> list[FrameRecord]:
        """Frames with a visible polar body 4-12 um out of focus (outside Table I)."""
        return [r for r in self.records if r.kind not in TABLE_KINDS]

    @property
    def outcomes(self) -> list[FrameOutcome]:
        """Table I's outcomes: positive iff the polar body is in focus."""
        return [r.outcome(r.kind == "in_focus") for r in self.table_records]

    def apart_outcomes(self, as_positive: bool) -> list[FrameOutcome]:
        """The apart frames counted as negatives (as_positive False) or positives."""
        return [r.outcome(as_positive) for r in self.apart_records]

    @property
    def n_positive(self) -> int:
        return sum(r.kind == "in_focus" for r in self.records)


def evaluate(pipe: VisionPipeline, first_seed: int, n_images: int,
             renderer: Callable[[int], tuple[np.ndarray, dict]] = render,
             progress: Callable[[int, int], None] | None = None) -> EvalResult:
    """Render seeds from first_seed on until n_images Table-I frames are scored (the others apart)."""
    records, times, cerr, aerr = [], [], [], []
    n_table = 0
    s = first_seed
    while n_table < n_images:
        frame, truth = renderer(s)
        kind = frame_kind(truth)
        um = float(truth["um_per_px"])
        pipe.reset()
        t0 = time.perf_counter()
        est = pipe.estimate(frame, um)
        times.append((time.perf_counter() - t0) * 1e3)
        records.append(_record(s, kind, truth, est, um))
        n_table += kind in TABLE_KINDS
        cerr_px, aerr_px = _zona_errors(truth, est)
        cerr.append(cerr_px), aerr.append(aerr_px)
        s += 1
        if progress:
            progress(n_table, n_images)
    return EvalResult(records, (first_seed, s - 1), float(np.median(times)), float(np.median(cerr)),
                      float(np.median(aerr)))


def _record(seed: int, kind: str, truth: dict, est, um_per_px: float) -> FrameRecord:
    """The frame's record: its best candidate against the visible polar body (if any), within 10 rig px."""
    pb = truth.get("polar_body_px")
    cand = est.candidate
    dist = None
    if pb is not None and cand is not None:
        dist = math.hypot(cand.x_px - pb[0], cand.y_px - pb[1]) * um_per_px / RIG_UM_PER_PX
    dz = truth.get("polar_body_defocus_um")
    return FrameRecord(seed, kind, None if dz is None else float(dz),
                       float(est.best_p) if cand is not None else 0.0, dist,
                       bool(dist is not None and dist <= TOL_PX_RIG))


def _zona_errors(truth: dict, est) -> tuple[float, float]:
    """Centre and mean axis error of the zona fit against the truth (inf if no fit)."""
    z = truth["zona"]
    if est.zona is None:
        return math.inf, math.inf
    return (math.hypot(est.zona.cx_px - z["cx_px"], est.zona.cy_px - z["cy_px"]),
            (abs(est.zona.a_px - z["a_px"]) + abs(est.zona.b_px - z["b_px"])) / 2)


def errors(res: EvalResult, threshold: float) -> list[dict]:
    """Table-I frames counted wrong at the threshold: which seed, what kind, what the detector said."""
    out = []
    for r in res.table_records:
        hit = r.p >= threshold
        positive = r.kind == "in_focus"
        if positive and hit and r.near or (not positive and not hit):
            continue
        what = ("missed" if not hit else "wrong place") if positive else "false detection"
        out.append({"seed": r.seed, "kind": r.kind, "error": what, "p": r.p, "defocus_um": r.defocus_um,
                    "dist_px": r.dist_px})
    return out

"""The paper's Table I, counted per frame, with ROC and PR areas computed without extra libraries.

Per frame (issue 4): the detector reports its best candidate (position, smoothed p).
- polar body visible and in focus, candidate within TOL_PX of it and p >= threshold: TP;
- visible, p < threshold: FN;
- visible, p >= threshold but elsewhere: FP (a wrong detection) and FN (the body was
  missed) -- both are counted, so wrong-place detections are punished twice, not hidden;
- none visible (out of focus, turned away), p >= threshold: FP; p < threshold: TN.
(Frames with a polar body visible but not in focus are in neither class; evaluate.py
scores them apart, both ways.)
For the curves, each frame adds its candidate as one scored item, positive iff it is a
correct find; a visible polar body whose candidate is elsewhere also adds a positive
item with score -inf (no threshold finds it). At the threshold the curves' counts are
exactly the table's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TOL_PX_RIG = 10.0   # 3.6 um at the rig's 0.36 um/px


@dataclass(frozen=True)
class FrameOutcome:
    """Detector's best candidate on one frame against the truth."""

    positive: bool            # a visible, in-focus polar body is in the frame
    p: float                  # best smoothed probability (0 if no candidate)
    correct_place: bool       # the candidate lies within tolerance of the polar body


def table(outcomes: list[FrameOutcome], threshold: float) -> dict:
    """Accuracy, precision, sensitivity, specificity, F1 at the threshold; ROC AUC, PR AUC; raw counts."""
    tp = fp = tn = fn = 0
    for o in outcomes:
        hit = o.p >= threshold
        if o.positive:
            if hit and o.correct_place:
                tp += 1
            elif hit:
                fp += 1
                fn += 1
            else:
                fn += 1
        else:
            fp += hit
            tn += not hit
    total = tp + fp + tn + fn

    def ratio(a: float, b: float) -> float:
        return a / b if b else math.nan

    precision, sensitivity = ratio(tp, tp + fp), ratio(tp, tp + fn)
    scores, labels = curve_items(outcomes)
    return {
        "accuracy": ratio(tp + tn, total),
        "precision": precision,
        "sensitivity": sensitivity,
        "specificity": ratio(tn, tn + fp),
        "f1": ratio(2 * precision * sensitivity, precision + sensitivity) if tp else 0.0,
        "roc_auc": roc_auc(scores, labels),
        "pr_auc": average_precision(scores, labels),
        "threshold": threshold,
        "counts": {"tp": tp, "fp": fp, "tn": tn, "fn": fn},
    }


def curve_items(outcomes: list[FrameOutcome]) -> tuple[np.ndarray, np.ndarray]:
    """Scored items for the ROC/PR curves (see module docstring)."""
    s, y = [], []
    for o in outcomes:
        if o.positive and not o.correct_place:
            s.append(o.p), y.append(0)
            s.append(-math.inf), y.append(1)
        else:
            s.append(o.p), y.append(int(o.positive))
    return np.array(s, float), np.array(y, int)


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U, ties count half)."""
    pos, neg = scores[labels == 1], scores[labels == 0]
    if len(pos) == 0 or len(neg) == 0:
        return math.nan
    allv = np.concatenate([pos, neg])
    finite = np.where(np.isfinite(allv), allv, -1e300)
    order = np.argsort(finite, kind="mergesort")
    ranks = np.empty(len(allv))
    sv = finite[order]
    i = 0
    while i < len(sv):  # average ranks over ties
        j = i
        while j + 1 < len(sv) and sv[j + 1] == sv[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    u = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2
    return float(u / (len(pos) * len(neg)))


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the precision-recall curve as average precision (step-wise, as scikit-learn)."""
    n_pos = int(labels.sum())
    if n_pos == 0:
        return math.nan
    order = np.argsort(-scores, kind="mergesort")
    s, y = scores[order], labels[order]
    ap, tp, fp, last_recall = 0.0, 0, 0, 0.0
    i = 0
    while i < len(s):
        j = i
        while j + 1 < len(s) and s[j + 1] == s[i]:
            j += 1
        if not np.isfinite(s[i]):
            break  # never detected at any threshold
        tp += int(y[i:j + 1].sum())
        fp += int((1 - y[i:j + 1]).sum())
        recall = tp / n_pos
        ap += (recall - last_recall) * (tp / (tp + fp))
        last_recall = recall
        i = j + 1
    return float(ap)

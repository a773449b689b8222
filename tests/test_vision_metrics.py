"""Per-frame Table I counting, ROC AUC and PR AUC."""

from __future__ import annotations

import numpy as np
import pytest

from orient.vision.metrics import FrameOutcome, average_precision, roc_auc, table


def test_counts_follow_the_issue_protocol() -> None:
    o = [
        FrameOutcome(True, 0.9, True),    # TP
        FrameOutcome(True, 0.1, True),    # FN (below threshold)
        FrameOutcome(True, 0.8, False),   # wrong place: FP and FN
        FrameOutcome(False, 0.5, False),  # FP
        FrameOutcome(False, 0.2, False),  # TN
    ]
    t = table(o, 0.33)
    assert t["counts"] == {"tp": 1, "fp": 2, "tn": 1, "fn": 2}
    assert t["accuracy"] == pytest.approx(2 / 6)
    assert t["precision"] == pytest.approx(1 / 3)
    assert t["sensitivity"] == pytest.approx(1 / 3)
    assert t["specificity"] == pytest.approx(1 / 3)


def test_perfect_and_random_aucs() -> None:
    s = np.array([0.9, 0.8, 0.3, 0.1])
    y = np.array([1, 1, 0, 0])
    assert roc_auc(s, y) == 1.0 and average_precision(s, y) == 1.0
    assert roc_auc(s, 1 - y) == 0.0
    rng = np.random.default_rng(0)
    s, y = rng.random(4000), rng.integers(0, 2, 4000)
    assert roc_auc(s, y) == pytest.approx(0.5, abs=0.03)


def test_ties_count_half() -> None:
    assert roc_auc(np.array([0.5, 0.5]), np.array([1, 0])) == 0.5


def test_never_found_polar_body_lowers_the_curves() -> None:
    good = table([FrameOutcome(True, 0.9, True), FrameOutcome(False, 0.1, False)], 0.33)
    wrong = table([FrameOutcome(True, 0.9, False), FrameOutcome(False, 0.1, False)], 0.33)
    assert good["roc_auc"] == 1.0 and wrong["roc_auc"] < 1.0

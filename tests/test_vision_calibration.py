"""Temperature scaling: recovers the temperature of scores drawn from a known one; reliability bins and ECE."""

from __future__ import annotations

import numpy as np
import pytest

from orient.vision.calibration import calibrated, fit_temperature, nll, reliability


def test_fit_temperature_recovers_a_known_overconfidence() -> None:
    rng = np.random.default_rng(3)
    z = rng.normal(0, 2.0, 20000)                   # true log-odds
    y = (rng.random(len(z)) < 1 / (1 + np.exp(-z))).astype(float)
    p_over = 1 / (1 + np.exp(-2.5 * z))             # an overconfident score: T = 2.5
    t = fit_temperature(p_over, y)
    assert t == pytest.approx(2.5, rel=0.08)
    assert nll(calibrated(p_over, t), y) < nll(p_over, y)
    _, ece_raw = reliability(p_over, y)
    _, ece_cal = reliability(calibrated(p_over, t), y)
    assert ece_cal < 0.5 * ece_raw


def test_calibration_is_monotonic_and_keeps_one_half() -> None:
    p = np.linspace(0.01, 0.99, 50)
    q = calibrated(p, 3.0)
    assert np.all(np.diff(q) > 0) and calibrated(0.5, 3.0) == pytest.approx(0.5)


def test_reliability_bins_count_every_score() -> None:
    p = np.array([0.05, 0.15, 0.15, 0.95])
    bins, ece = reliability(p, np.array([0, 0, 1, 1]))
    assert sum(b.n for b in bins) == 4 and len(bins) == 3
    assert bins[1].observed == pytest.approx(0.5) and ece == pytest.approx((0.05 + 2 * 0.35 + 0.05) / 4)


def test_fit_needs_scores() -> None:
    with pytest.raises(ValueError):
        fit_temperature(np.array([]), np.array([]))

"""Calibrated scores: temperature scaling of the detector's frame score, and reliability diagrams.

The detector's p (the CNN's smoothed probability, capped by the second stage: detector.py) ranks
frames well but is not a probability: the patch classifier was trained with positives weighted up
and its map is smoothed. Temperature scaling (Guo et al. 2017) maps it to
p_cal = sigmoid(logit(p) / T), one parameter fitted by maximum likelihood on frames that are not
evaluated (a calibration block), so p_cal reads as the fraction of frames with that score whose
candidate is the polar body. It is monotonic: the ranking (ROC AUC) and, with the threshold mapped
the same way, every detection are unchanged. The shipped model stores T in its meta
(`calibration.temperature`); `orient analyze` reports `p_calibrated` beside p.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EPS = 1e-4


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(np.asarray(p, np.float64), EPS, 1 - EPS)
    return np.log(p / (1 - p))


def calibrated(p: float | np.ndarray, temperature: float) -> float | np.ndarray:
    """sigmoid(logit(p) / T)."""
    out = 1.0 / (1.0 + np.exp(-_logit(p) / temperature))
    return float(out) if np.ndim(out) == 0 else out


def nll(p: np.ndarray, y: np.ndarray) -> float:
    """Mean negative log-likelihood of labels y (0/1) under probabilities p."""
    p = np.clip(np.asarray(p, np.float64), EPS, 1 - EPS)
    y = np.asarray(y, np.float64)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def fit_temperature(p: np.ndarray, y: np.ndarray, lo: float = 0.05, hi: float = 20.0) -> float:
    """The T minimising the NLL of sigmoid(logit(p) / T) (golden-section search on log T)."""
    if len(p) == 0:
        raise ValueError("no scores to calibrate on")
    f = lambda lt: nll(calibrated(np.asarray(p), math.exp(lt)), y)  # noqa: E731
    a, b = math.log(lo), math.log(hi)
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    for _ in range(80):
        if f(c) < f(d):
            b, d = d, c
            c = b - g * (b - a)
        else:
            a, c = c, d
            d = a + g * (b - a)
    return math.exp((a + b) / 2)


@dataclass(frozen=True)
class ReliabilityBin:
    lo: float
    hi: float
    n: int
    mean_p: float
    observed: float


def reliability(p: np.ndarray, y: np.ndarray, bins: int = 10) -> tuple[list[ReliabilityBin], float]:
    """Equal-width reliability bins (empty ones left out) and the expected calibration error."""
    p, y = np.asarray(p, np.float64), np.asarray(y, np.float64)
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, bins - 1)
    out, ece = [], 0.0
    for b in range(bins):
        m = idx == b
        if not m.any():
            continue
        out.append(ReliabilityBin(float(edges[b]), float(edges[b + 1]), int(m.sum()), float(p[m].mean()),
                                  float(y[m].mean())))
        ece += m.sum() / len(p) * abs(p[m].mean() - y[m].mean())
    return out, float(ece)

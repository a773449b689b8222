"""Second stage of the polar body detector: a small CNN that re-scores the first stage's candidates.

The first stage (detector.PolarBodyNet, the paper's network) sees 25x25 working px (18 um),
little more than the polar body itself; its remaining false detections are polar-body-sized
look-alike debris over the oocyte and polar bodies 6-8 um out of focus. The verifier looks
at a CROP_PX x CROP_PX crop (41 px, 29.5 um: the body and its surroundings) around each
candidate, normalised like the first stage, plus three scalars: the first stage's logit
and two focus cues of the crop's centre (log mean squared Laplacian and gradient energy).
It outputs q = P(the candidate is an in-focus polar body). A candidate's probability is
min(p_cnn, sqrt(q)), thresholded at the paper's 0.33: nothing the CNN puts below 0.33 is
ever taken, and the verifier vetoes candidates with q < 0.33**2 = 0.11. (This rule, rather
than p_cnn * q, min(p_cnn, q) or sqrt(p_cnn * q), was chosen on the held-out selection
block, evaluation seed 50, never on seed 0.)
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch
from torch import nn

CROP_PX = 41
CROP_HALF = CROP_PX // 2
FOCUS_HALF = 7          # centre window of the focus cues: 15x15 working px (~11 um)
N_SCALARS = 3


class VerifierNet(nn.Module):
    """conv3-pool-conv3-pool-conv3 (41 -> 19 -> 8 -> 6 px), global mean+max pool, scalars, FC-ReLU-FC."""

    def __init__(self, channels: int = 8, hidden: int = 32) -> None:
        super().__init__()
        c = channels
        self.config = {"channels": channels, "hidden": hidden}
        self.features = nn.Sequential(
            nn.Conv2d(1, c, 3), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(c, 2 * c, 3), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(2 * c, 2 * c, 3), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(4 * c + N_SCALARS, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        """Logits (N,) of (N,1,41,41) normalised crops and (N,3) scalars."""
        f = self.features(crops)
        g = torch.cat([f.mean((2, 3)), f.amax((2, 3)), scalars], 1)
        return self.head(g).reshape(-1)


def crop_at(work: np.ndarray, x_px: float, y_px: float) -> np.ndarray:
    """The CROP_PX x CROP_PX uint8 crop of a working image centred on the nearest pixel (reflected at edges)."""
    h, w = work.shape
    cx, cy = int(round(x_px)), int(round(y_px))
    x0, y0, x1, y1 = cx - CROP_HALF, cy - CROP_HALF, cx + CROP_HALF + 1, cy + CROP_HALF + 1
    if x0 >= 0 and y0 >= 0 and x1 <= w and y1 <= h:
        return work[y0:y1, x0:x1].copy()
    sub = work[max(0, y0):min(h, y1), max(0, x0):min(w, x1)]
    return cv2.copyMakeBorder(sub, max(0, -y0), max(0, y1 - h), max(0, -x0), max(0, x1 - w), cv2.BORDER_REFLECT_101)


def scalars(crop_norm: np.ndarray, p_cnn: float) -> np.ndarray:
    """The three scalar inputs of one normalised crop: first-stage logit, log Laplacian energy, log gradient energy."""
    p = min(max(p_cnn, 1e-4), 1 - 1e-4)
    c = crop_norm.astype(np.float32)
    lap = cv2.Laplacian(c, cv2.CV_32F, ksize=3)
    gx, gy = cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3)
    k = slice(CROP_HALF - FOCUS_HALF, CROP_HALF + FOCUS_HALF + 1)
    return np.array([math.log(p / (1 - p)), math.log(float((lap[k, k] ** 2).mean()) + 1e-3),
                     math.log(float((gx[k, k] ** 2 + gy[k, k] ** 2).mean()) + 1e-3)], np.float32)


def inputs(crops_u8: np.ndarray, stats: np.ndarray, p_cnn: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Network inputs of (N,41,41) uint8 crops, per-crop (mean, std) (N,2) and first-stage p (N,)."""
    norm = (crops_u8.astype(np.float32) - stats[:, :1, None]) / stats[:, 1:, None]
    sc = np.stack([scalars(c, float(p)) for c, p in zip(norm, p_cnn)]) if len(norm) else np.zeros((0, N_SCALARS))
    return torch.from_numpy(norm[:, None]), torch.from_numpy(sc.astype(np.float32))


class CandidateVerifier:
    """q for first-stage candidates of one working image."""

    def __init__(self, net: VerifierNet) -> None:
        self.net = net.eval()

    @torch.inference_mode()
    def q(self, work: np.ndarray, stats: tuple[float, float], points: list[tuple[float, float, float]]) -> np.ndarray:
        """P(in-focus polar body) for each (x_px, y_px, p_cnn) candidate."""
        if not points:
            return np.zeros(0, np.float32)
        crops = np.stack([crop_at(work, x, y) for x, y, _ in points])
        st = np.tile(np.array(stats, np.float32), (len(points), 1))
        c, s = inputs(crops, st, np.array([p for _, _, p in points], np.float32))
        return torch.sigmoid(self.net(c, s)).numpy()

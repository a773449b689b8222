"""Training of the polar body CNN with Adam on labelled patches (dataset.PatchSet).

The frames are split 90/10 (by frame, so neighbouring patches of one frame never sit on
both sides); the paper split its patches 80/10/10, with the test part here replaced by
`orient eval-detector` on frames of seeds training never used. Binary cross-entropy,
with positives weighted up to balance the classes when the set is balanced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import nn

from orient.vision.dataset import PatchSet
from orient.vision.detector import PolarBodyNet


@dataclass(frozen=True)
class TrainResult:
    model: PolarBodyNet
    epochs: int
    n_train: int
    n_val: int
    n_positive: int
    val_accuracy: float
    val_loss: float
    seconds: float


def train_model(data: PatchSet, epochs: int = 6, seed: int = 0, batch: int = 256, lr: float = 2e-3,
                config: dict | None = None, weight_classes: bool = True,
                progress: Callable[[int, float, float], None] | None = None) -> TrainResult:
    """Train a PolarBodyNet on a patch set; deterministic for a given seed on one thread."""
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    n_frames = int(data.frame.max()) + 1 if len(data.frame) else 0
    val_frames = rng.permutation(n_frames)[: max(1, n_frames // 10)] if n_frames > 1 else np.array([], int)
    is_val = np.isin(data.frame, val_frames)
    tr_idx, va_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    model = PolarBodyNet(**(config or {}))
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    y = data.labels
    n_pos = float(y[tr_idx].sum())
    pos_weight = (len(tr_idx) - n_pos) / max(n_pos, 1.0) if weight_classes else 1.0
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=torch.tensor(pos_weight, dtype=torch.float32))
    val_acc, val_loss = float("nan"), float("nan")
    for epoch in range(epochs):
        model.train()
        order = rng.permutation(tr_idx)
        for k in range(0, len(order), batch):
            idx = order[k:k + batch]
            xb = torch.from_numpy(data.normalised(idx))[:, None]
            yb = torch.from_numpy(y[idx])
            opt.zero_grad()
            loss = loss_fn(model(xb).reshape(-1), yb)
            loss.backward()
            opt.step()
        sched.step()
        val_acc, val_loss = evaluate_patches(model, data, va_idx)
        if progress:
            progress(epoch + 1, val_acc, val_loss)
    model.eval()
    return TrainResult(model, epochs, len(tr_idx), len(va_idx), int(y.sum()), val_acc, val_loss,
                       time.perf_counter() - t0)


@torch.inference_mode()
def evaluate_patches(model: PolarBodyNet, data: PatchSet, idx: np.ndarray) -> tuple[float, float]:
    """Patch accuracy at 0.5 and mean BCE on the given patches."""
    if len(idx) == 0:
        return float("nan"), float("nan")
    model.eval()
    logits = []
    for k in range(0, len(idx), 2048):
        xb = torch.from_numpy(data.normalised(idx[k:k + 2048]))[:, None]
        logits.append(model(xb).reshape(-1))
    z = torch.cat(logits)
    yt = torch.from_numpy(data.labels[idx])
    loss = float(nn.functional.binary_cross_entropy_with_logits(z, yt))
    acc = float(((z > 0).float() == yt).float().mean())
    return acc, loss

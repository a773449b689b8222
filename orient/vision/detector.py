"""Polar body CNN: the paper's shape (conv, max-pool, three fully connected layers), run fully convolutionally.

Patches are PATCH_PX x PATCH_PX = 25x25 working pixels (0.72 um/px): the paper's 50x50
field of view at the rig's 0.36 um/px, i.e. 18 um. Layers: conv 6x6 (C channels) + ReLU,
max-pool 2x2, then three fully connected layers. The first is written as a 10x10
convolution and the other two as 1x1 convolutions, so the same weights classify one
patch (1x1 output) or a whole region in one pass; the pass yields a map at stride 2
working px (1.44 um, 4 rig px) whose cell (i, j) is exactly the patch classifier at
working pixel (2j + 12, 2i + 12). The map is interpolated to every pixel, smoothed by a
5x5 Gaussian, and its maximum above the threshold (paper: 0.33) is the polar body.

Inputs are normalised by the region's own mean and std (normalise()) in training and at
inference alike, so brightness and contrast of a real camera do not matter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import cv2
import numpy as np
import torch
from torch import nn

if TYPE_CHECKING:
    from orient.vision.verifier import CandidateVerifier, VerifierNet

PATCH_PX = 25
HALF = PATCH_PX // 2
STRIDE = 2
THRESHOLD = 0.33
DEFAULT_CONFIG = {"channels": 16, "hidden1": 32, "hidden2": 16}
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "polar_body_cnn.pt"


def max_pool2(x: torch.Tensor) -> torch.Tensor:
    """nn.MaxPool2d(2, 2) of an (N, C, H, W) tensor, the same values, as two elementwise maxima.

    torch's CPU max_pool2d takes ~3.8 ms on the detector's 16 × 184 × 197 features, this 0.3 ms
    (benchmarks/bench_vision.py); used for inference only (training keeps the module's gradient)."""
    h, w = x.shape[2] // 2 * 2, x.shape[3] // 2 * 2
    rows = torch.maximum(x[:, :, 0:h:2], x[:, :, 1:h:2])
    return torch.maximum(rows[:, :, :, 0:w:2], rows[:, :, :, 1:w:2])


class PolarBodyNet(nn.Module):
    """conv(6x6, C) -> ReLU -> maxpool 2 -> FC(H1) -> ReLU -> FC(H2) -> ReLU -> FC(1), FCs as convolutions."""

    def __init__(self, channels: int = 8, hidden1: int = 24, hidden2: int = 16) -> None:
        super().__init__()
        self.stage2 = None   # a verifier.CandidateVerifier once loaded with one (load_model)
        self.config = {"channels": channels, "hidden1": hidden1, "hidden2": hidden2}
        self.conv = nn.Conv2d(1, channels, 6)
        self.pool = nn.MaxPool2d(2, 2)
        self.fc1 = nn.Conv2d(channels, hidden1, 10)
        self.fc2 = nn.Conv2d(hidden1, hidden2, 1)
        self.fc3 = nn.Conv2d(hidden2, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits: (N,1,25,25) patches -> (N,1,1,1); (N,1,H,W) region -> (N,1,(H-23)//2,(W-23)//2)-ish map."""
        x = torch.relu(self.conv(x))
        x = self.pool(x) if torch.is_grad_enabled() else max_pool2(x)
        x = torch.relu(self.fc1(x))
        x = torch.relu(self.fc2(x))
        return self.fc3(x)


def normalise(region: np.ndarray) -> tuple[float, float]:
    """Mean and std (floored) that normalise a region's intensities for the CNN."""
    f = region.astype(np.float32)
    return float(f.mean()), max(float(f.std()), 4.0)


def save_model(model: PolarBodyNet, path: str | Path, meta: dict, stage2: "VerifierNet | None" = None) -> None:
    """Save weights (float32 state dict), architecture and training metadata (and a second stage, if any)."""
    blob = {"config": model.config, "state_dict": model.state_dict(), "meta": meta}
    if stage2 is not None:
        blob["stage2"] = {"config": stage2.config, "state_dict": stage2.state_dict()}
    torch.save(blob, str(path))


def load_model(path: str | Path | None = None) -> tuple[PolarBodyNet, dict]:
    """Load a model saved by save_model (the shipped one by default).

    A saved second stage rides along as `model.stage2` (a verifier.CandidateVerifier, not a
    submodule), which CoarseToFineDetector uses; absent, `model.stage2` is None.
    """
    from orient.vision.verifier import CandidateVerifier, VerifierNet

    p = Path(path) if path is not None else DEFAULT_MODEL
    blob = torch.load(str(p), map_location="cpu", weights_only=True)
    model = PolarBodyNet(**blob["config"])
    model.load_state_dict(blob["state_dict"])
    model.eval()
    if "stage2" in blob:
        v = VerifierNet(**blob["stage2"]["config"])
        v.load_state_dict(blob["stage2"]["state_dict"])
        model.stage2 = CandidateVerifier(v)
    return model, blob.get("meta", {})


@dataclass(frozen=True)
class Detection:
    """Most probable polar body in working pixels (its probability p), found if p >= threshold.

    p is the CNN's smoothed probability, or min(p_cnn, sqrt(q)) when a second stage (verifier.py) re-scored it.
    """

    x_px: float
    y_px: float
    p: float
    found: bool
    p_cnn: float = math.nan     # the first stage's smoothed probability (set by CoarseToFineDetector)


class ProbabilityMapper:
    """Runs a PolarBodyNet over a region of a working-resolution image in one pass."""

    def __init__(self, model: PolarBodyNet) -> None:
        self.model = model.eval()

    @torch.inference_mode()
    def probability_map(self, work: np.ndarray, box: tuple[int, int, int, int],
                        stats: tuple[float, float] | None = None) -> tuple[np.ndarray, int, int]:
        """Smoothed P(polar body centre) for every pixel of box=(x0, y0, x1, y1), with the box's origin.

        Pixels whose 25x25 patch would leave the image get probability 0.
        """
        h, w = work.shape
        x0, y0, x1, y1 = max(0, box[0]), max(0, box[1]), min(w, box[2]), min(h, box[3])
        out = np.zeros((max(0, y1 - y0), max(0, x1 - x0)), np.float32)
        # input window: patch centres from x0..x1-1 need pixels x0-HALF .. x1-1+HALF
        ix0, iy0 = max(0, x0 - HALF), max(0, y0 - HALF)
        ix1, iy1 = min(w, x1 + HALF + STRIDE), min(h, y1 + HALF + STRIDE)
        if ix1 - ix0 < PATCH_PX or iy1 - iy0 < PATCH_PX or out.size == 0:
            return out, x0, y0
        region = work[iy0:iy1, ix0:ix1]
        mean, std = stats if stats is not None else normalise(region)
        t = torch.from_numpy((region.astype(np.float32) - mean) / std)[None, None]
        prob = torch.sigmoid(self.model(t))[0, 0].numpy()
        gh, gw = prob.shape
        # grid cell (i, j) is the patch centred at (ix0 + HALF + STRIDE*j, iy0 + HALF + STRIDE*i)
        xs = np.arange(x0, x1, dtype=np.float32)
        ys = np.arange(y0, y1, dtype=np.float32)
        gx = (xs - ix0 - HALF) / STRIDE
        gy = (ys - iy0 - HALF) / STRIDE
        mapx, mapy = np.meshgrid(gx, gy)
        dense = cv2.remap(prob.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0.0)
        valid = (mapx >= -0.01) & (mapx <= gw - 0.99) & (mapy >= -0.01) & (mapy <= gh - 0.99)
        out = np.where(valid, dense, 0.0).astype(np.float32)
        return cv2.GaussianBlur(out, (5, 5), 0), x0, y0

    @torch.inference_mode()
    def patch_probability(self, patches: np.ndarray, stats: tuple[float, float]) -> np.ndarray:
        """Unsmoothed P(polar body) of (N,25,25) uint8/float patches under the given normalisation."""
        t = torch.from_numpy((patches.astype(np.float32) - stats[0]) / stats[1])[:, None]
        return torch.sigmoid(self.model(t)).reshape(-1).numpy()


def pick_maximum(prob: np.ndarray, x0: int, y0: int, allowed: np.ndarray | None, threshold: float) -> Detection:
    """Maximum of a probability map where allowed (same shape as prob), as a Detection."""
    p = prob if allowed is None else np.where(allowed, prob, 0.0)
    if p.size == 0:
        return Detection(math.nan, math.nan, 0.0, False)
    _, pmax, _, (mx, my) = cv2.minMaxLoc(p)
    # sub-pixel refinement: quadratic peak in x and y
    fx, fy = float(mx), float(my)
    if 0 < mx < p.shape[1] - 1:
        l, c, r = p[my, mx - 1], p[my, mx], p[my, mx + 1]
        den = l - 2 * c + r
        fx += 0.5 * (l - r) / den if den < 0 else 0.0
    if 0 < my < p.shape[0] - 1:
        u, c, d = p[my - 1, mx], p[my, mx], p[my + 1, mx]
        den = u - 2 * c + d
        fy += 0.5 * (u - d) / den if den < 0 else 0.0
    return Detection(fx + x0, fy + y0, float(pmax), bool(pmax >= threshold))


def upsample2(p: np.ndarray) -> np.ndarray:
    """Bilinear upsampling of a grid by 2, keeping its samples: (H, W) -> (2H-1, 2W-1)."""
    h, w = p.shape
    d = np.empty((2 * h - 1, 2 * w - 1), np.float32)
    d[::2, ::2] = p
    d[1::2, ::2] = 0.5 * (p[:-1] + p[1:])
    d[:, 1::2] = 0.5 * (d[:, :-1:2] + d[:, 2::2])
    return d


class CoarseToFineDetector:
    """The probability map's maximum, fast: the CNN at stride 4 over the region, then at its
    native stride 2 (and interpolated to every pixel, 5x5 Gaussian) around the best few cells.

    Equivalent to ProbabilityMapper + pick_maximum wherever the true peak is among the
    `candidates` best coarse cells (its response is ~5 px wide, wider than the 4 px grid);
    4x fewer evaluations of the fully connected layers, which dominate the cost.
    """

    FINE_HALF = 4      # fine window: +-4 stride-2 cells (+-8 px) around a coarse candidate

    def __init__(self, model: PolarBodyNet, candidates: int = 4, tta: bool = False,
                 stage2: "CandidateVerifier | None | bool" = True) -> None:
        self.model = model.eval()
        self.candidates = candidates
        self.tta = tta
        # True: the model's own second stage, if it has one; None/False: none; or a verifier
        self.stage2 = getattr(model, "stage2", None) if stage2 is True else (stage2 or None)
        self.last_candidates: list[Detection] = []   # the first stage's maxima of the last detect()
        self.last_stats: tuple[float, float] = (0.0, 1.0)  # and the normalisation it ran with

    def _dihedral_mean(self, crop: torch.Tensor) -> np.ndarray:
        """The stride-2 map of a square crop averaged over its 8 rotations/reflections (mapped back)."""
        views = [torch.rot90(crop, k, (2, 3)) for k in range(4)]
        views += [torch.flip(v, (3,)) for v in views]
        out = torch.sigmoid(self.model(torch.cat(views)))           # (8, 1, n, n)
        back = [torch.rot90(out[k:k + 1], -k, (2, 3)) for k in range(4)]
        back += [torch.rot90(torch.flip(out[4 + k:5 + k], (3,)), -k, (2, 3)) for k in range(4)]
        return torch.cat(back).mean(0)[0].numpy()

    def _head(self, feats: torch.Tensor, stride: int) -> torch.Tensor:
        m = self.model
        x = torch.relu(nn.functional.conv2d(feats, m.fc1.weight, m.fc1.bias, stride=stride))
        return m.fc3(torch.relu(m.fc2(x)))

    def _head_at(self, feats: torch.Tensor, ci: np.ndarray, cj: np.ndarray) -> np.ndarray:
        """Logits of the stride-4 cells (ci, cj) only: their fc1 windows gathered, the three layers as matmuls.

        The allowed centres (inside the zona's ring, outside the cytoplasm) are ~20 % of the zona's
        box, and fc1 over the whole box was most of a detection (~3 ms of CPU): the same sums, on
        a fifth of the cells."""
        m = self.model
        k = m.fc1.kernel_size[0]
        win = np.lib.stride_tricks.sliding_window_view(feats[0].numpy(), (k, k), axis=(1, 2))  # (C, y, x, k, k)
        cols = torch.from_numpy(np.ascontiguousarray(win[:, 2 * ci, 2 * cj].transpose(1, 0, 2, 3))).reshape(len(ci), -1)
        x = torch.relu(torch.addmm(m.fc1.bias, cols, m.fc1.weight.reshape(m.fc1.out_channels, -1).t()))
        x = torch.relu(torch.addmm(m.fc2.bias, x, m.fc2.weight.reshape(m.fc2.out_channels, -1).t()))
        return torch.addmm(m.fc3.bias, x, m.fc3.weight.reshape(1, -1).t())[:, 0].numpy()

    @torch.inference_mode()
    def detect(self, work: np.ndarray, box: tuple[int, int, int, int], stats: tuple[float, float],
               allowed: Callable[[np.ndarray, np.ndarray], np.ndarray] | None, threshold: float) -> Detection:
        """Best polar body candidate with centre in box; allowed(xs, ys) -> bool mask of permitted centres."""
        self.last_candidates, self.last_stats = [], stats
        h, w = work.shape
        x0, y0, x1, y1 = max(0, box[0]), max(0, box[1]), min(w, box[2]), min(h, box[3])
        ix0, iy0 = max(0, x0 - HALF), max(0, y0 - HALF)
        ix1, iy1 = min(w, x1 + HALF + 4), min(h, y1 + HALF + 4)
        none = Detection(math.nan, math.nan, 0.0, False)
        if ix1 - ix0 < PATCH_PX + 8 or iy1 - iy0 < PATCH_PX + 8:
            return none
        t = torch.from_numpy((work[iy0:iy1, ix0:ix1].astype(np.float32) - stats[0]) / stats[1])[None, None]
        m = self.model
        feats = max_pool2(torch.relu(m.conv(t)))                    # stride-2 features
        fc1k = m.fc1.kernel_size[0]
        gh, gw = (feats.shape[2] - fc1k) // 2 + 1, (feats.shape[3] - fc1k) // 2 + 1  # the stride-4 grid
        cy, cx = np.mgrid[0:gh, 0:gw]
        px, py = ix0 + HALF + 4 * cx, iy0 + HALF + 4 * cy
        ok = (px >= x0) & (px < x1) & (py >= y0) & (py < y1)
        if allowed is not None:
            ok &= allowed(px, py)
        if not ok.any():
            return none
        score = np.full(gh * gw, -np.inf, np.float32)               # logits at stride 4, where allowed
        score[np.flatnonzero(ok)] = self._head_at(feats, *np.nonzero(ok))
        best = np.argsort(-score)[: self.candidates]
        best = best[np.isfinite(score[best])]
        fh = self.FINE_HALF
        result = none
        found: list[Detection] = []
        for b in best:
            i2, j2 = 2 * (b // gw), 2 * (b % gw)                     # the coarse cell on the stride-2 grid
            a0, a1 = max(0, i2 - fh), min(feats.shape[2] - fc1k + 1, i2 + fh + 1)
            b0, b1 = max(0, j2 - fh), min(feats.shape[3] - fc1k + 1, j2 + fh + 1)
            if a1 <= a0 or b1 <= b0:
                continue
            if self.tta and a1 - a0 == b1 - b0:
                prob = self._dihedral_mean(t[:, :, 2 * a0:2 * (a1 - 1) + PATCH_PX, 2 * b0:2 * (b1 - 1) + PATCH_PX])
            else:
                sub = feats[:, :, a0:a1 + fc1k - 1, b0:b1 + fc1k - 1]
                prob = torch.sigmoid(self._head(sub, 1))[0, 0].numpy()   # stride-2 cells (a0.., b0..)
            # to every pixel between the cells' centres, then the paper's 5x5 Gaussian
            fx0, fy0 = ix0 + HALF + 2 * b0, iy0 + HALF + 2 * a0
            dense = cv2.GaussianBlur(upsample2(prob), (5, 5), 0)
            ys, xs = np.mgrid[fy0:fy0 + dense.shape[0], fx0:fx0 + dense.shape[1]]
            keep = (xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1)
            if allowed is not None:
                keep &= allowed(xs, ys)
            # the Gaussian is only complete 2 px inside the window
            edge = np.zeros_like(keep)
            edge[2:-2, 2:-2] = True
            d = pick_maximum(dense, fx0, fy0, keep & edge if (keep & edge).any() else keep, threshold)
            found.append(Detection(d.x_px, d.y_px, d.p, d.found, d.p))
        self.last_candidates = found
        found = self.rescore(work, stats, found, threshold)
        for d in found:
            if d.p > result.p:
                result = d
        return result

    def rescore(self, work: np.ndarray, stats: tuple[float, float], cands: list[Detection],
                threshold: float) -> list[Detection]:
        """The second stage on first-stage maxima: p = min(p_cnn, sqrt(q)) (the CNN must still clear the
        threshold, and the verifier vetoes q < threshold**2); unchanged without a second stage."""
        cands = [Detection(d.x_px, d.y_px, d.p, d.found, d.p if math.isnan(d.p_cnn) else d.p_cnn) for d in cands]
        live = [d for d in cands if math.isfinite(d.x_px)]
        if self.stage2 is None or not live:
            return cands
        q = self.stage2.q(work, stats, [(d.x_px, d.y_px, d.p_cnn) for d in live])
        return [Detection(d.x_px, d.y_px, min(d.p_cnn, math.sqrt(float(qi))),
                          min(d.p_cnn, math.sqrt(float(qi))) >= threshold, d.p_cnn) for d, qi in zip(live, q)]

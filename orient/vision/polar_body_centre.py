"""Polar body centre regressed from a crop larger than the body (issue 18, 21, 23).

Why: the CNN scores 18-µm patches (detector.PATCH_PX at 0.72 µm), and a large, elongated body
(7-7.5 µm, aspect 1.3-1.35: semi-major up to 10 µm) does not fit one; its centre then slides
along the body by 3-6 px (full resolution, 90th percentile of the tangential error) and the run
"reaches" the target 1-4° off (fault campaign at ff70b43: oocytes 25, 42, 49 of seed 1's
100-oocyte design, tangential p90 4.9-5.9 px). The outline fit (polar_body_rim) takes over only on a
clear rim, and a light body's rim is seldom clear.

How: a crop of CROP_PX × CROP_PX at CROP_UM_PER_PX (29 µm) around the candidate, normalised to
zero mean and unit spread, and a small CNN that gives the offset of the body's centre from the
crop's centre (µm). The offset is averaged over the crop's 8 rotations and reflections (each
turned back), which removes the net's own bias along the pixel grid, and their spread tells how
sure it is: kept only within MAX_SHIFT_UM of the candidate and with the views agreeing within
MAX_SPREAD_UM. Trained on camera-emulator frames of both styles, each body cropped from several
candidates drawn around its true centre (`training_samples`), so the net learns to find the body
from a start as far off as the CNN's.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn.utils import fuse_conv_bn_eval

from orient.vision.detector import max_pool2

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "polar_body_centre.pt"
CROP_UM_PER_PX = 0.6
CROP_PX = 48                 # 28.8 µm a side: a 20 µm body and a start 4 µm off
START_OFF_UM = 4.0           # training: candidates drawn this far (at most) from the true centre
MAX_SHIFT_UM = 4.0           # use: farther than this from the candidate, the candidate stands
MAX_SPREAD_UM = 0.8          # use: the 8 views' offsets agree within this (rms), else the candidate stands


class CentreNet(nn.Module):
    """Three conv blocks (16, 32, 64 channels, each halving the crop) and a 2-number head: the offset (µm)."""

    def __init__(self) -> None:
        super().__init__()

        def block(c_in: int, c_out: int) -> list[nn.Module]:
            return [nn.Conv2d(c_in, c_out, 3, padding=1), nn.BatchNorm2d(c_out), nn.ReLU(),
                    nn.Conv2d(c_out, c_out, 3, padding=1), nn.BatchNorm2d(c_out), nn.ReLU(), nn.MaxPool2d(2)]

        self.features = nn.Sequential(*block(1, 16), *block(16, 32), *block(32, 64))
        n = CROP_PX // 8
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(64 * n * n, 64), nn.ReLU(), nn.Linear(64, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    def infer(self, x: torch.Tensor) -> torch.Tensor:
        """`forward` for inference (eval mode), the same values to float32 rounding (~1e-6 µm): each batch norm
        folded into its convolution (a quarter of the net's time) and the pools as two elementwise maxima
        (detector.max_pool2), which torch's CPU max_pool2d takes several times longer over."""
        for layer in self._inference_features():
            x = max_pool2(x) if isinstance(layer, nn.MaxPool2d) else layer(x)
        return self.head(x)

    def _inference_features(self) -> list[nn.Module]:
        """`features` with every BatchNorm2d folded into the convolution before it, rebuilt whenever a weight or
        running statistic changed (tensor versions: training steps and load_state_dict bump them); in training
        mode the layers as they are (batch statistics cannot be folded)."""
        if self.training:
            return list(self.features)
        version = tuple(t._version for t in (*self.features.parameters(), *self.features.buffers()))
        cached = self.__dict__.get("_folded")
        if cached is not None and cached[0] == version:
            return cached[1]
        layers, folded = list(self.features), []
        for i, layer in enumerate(layers):
            if isinstance(layer, nn.BatchNorm2d):
                continue
            nxt = layers[i + 1] if i + 1 < len(layers) else None
            if isinstance(layer, nn.Conv2d) and isinstance(nxt, nn.BatchNorm2d):
                layer = fuse_conv_bn_eval(layer, nxt)
            folded.append(layer)
        self.__dict__["_folded"] = (version, folded)   # not a submodule: state_dict and .parameters() ignore it
        return folded


def crop_at(frame: np.ndarray, x_px: float, y_px: float, um_per_px: float) -> np.ndarray | None:
    """The normalised CROP_PX² crop at CROP_UM_PER_PX centred on (x, y) of a mono frame; None off the frame."""
    k = CROP_UM_PER_PX / um_per_px                      # frame px per crop px
    half_frame_px = (CROP_PX / 2) * k
    h, w = frame.shape[:2]
    if x_px - half_frame_px < 0 or y_px - half_frame_px < 0 or x_px + half_frame_px > w or y_px + half_frame_px > h:
        return None
    c = (CROP_PX - 1) / 2.0
    # only the crop's window of the frame is smoothed (the blur's reach and a pixel more on each side: the
    # same values as the whole frame smoothed, at a fraction of the work)
    sigma = 0.5 * k if k > 1.2 else 0.0
    reach = int(math.ceil(4.0 * sigma)) + 2
    x0, y0 = max(int(x_px - half_frame_px) - reach, 0), max(int(y_px - half_frame_px) - reach, 0)
    x1, y1 = min(int(x_px + half_frame_px) + reach + 2, w), min(int(y_px + half_frame_px) + reach + 2, h)
    window = frame[y0:y1, x0:x1]
    img = window if window.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(window), cv2.COLOR_BGR2GRAY)
    blur = cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigma) if sigma else img.astype(np.float32)
    m = np.array([[k, 0.0, x_px - x0 - c * k], [0.0, k, y_px - y0 - c * k]], np.float64)   # crop px -> window px
    out = cv2.warpAffine(blur, m, (CROP_PX, CROP_PX), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REFLECT)
    return ((out - out.mean()) / (out.std() + 1e-3)).astype(np.float32)


# the 8 rotations / reflections of a crop, and how an offset (dx, dy) seen in the view turns back
_VIEWS = [(k, flip) for flip in (False, True) for k in range(4)]


def _view(t: torch.Tensor, k: int, flip: bool) -> torch.Tensor:
    v = torch.flip(t, (3,)) if flip else t
    return torch.rot90(v, k, (2, 3))


def _offset_of_view(dx: np.ndarray, dy: np.ndarray, k: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """An offset predicted on view (k, flip) back in the crop's axes (x right, y down)."""
    for _ in range(k):              # torch.rot90(k=1) on (H, W) maps crop (x, y) to view (y, W-1-x): undo it
        dx, dy = -dy, dx
    if flip:
        dx = -dx
    return dx, dy


def _rotate_target(dx: np.ndarray, dy: np.ndarray, k: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """An offset in the crop's axes as seen in view (k, flip) (the inverse of `_offset_of_view`)."""
    if flip:
        dx = -dx
    for _ in range(k):
        dx, dy = dy, -dx
    return dx, dy


@dataclass(frozen=True)
class CentreFit:
    """The regressed centre (frame px) and the rms spread of the 8 views' offsets (µm)."""

    x_px: float
    y_px: float
    spread_um: float

    def accept(self, x_px: float, y_px: float, um_per_px: float) -> bool:
        shift_um = math.hypot(self.x_px - x_px, self.y_px - y_px) * um_per_px
        return shift_um <= MAX_SHIFT_UM and self.spread_um <= MAX_SPREAD_UM


@torch.inference_mode()
def regress(model: CentreNet, frame: np.ndarray, x_px: float, y_px: float, um_per_px: float) -> CentreFit | None:
    """The body's centre near the candidate (x, y), the 8 views averaged; None off the frame."""
    crop = crop_at(frame, x_px, y_px, um_per_px)
    if crop is None:
        return None
    t = torch.from_numpy(crop)[None, None]
    out = model.infer(torch.cat([_view(t, k, f) for k, f in _VIEWS])).numpy()
    back = np.array([_offset_of_view(out[i, 0], out[i, 1], k, f) for i, (k, f) in enumerate(_VIEWS)])
    mean = back.mean(0)
    spread = float(np.sqrt(((back - mean) ** 2).sum(1).mean()))
    return CentreFit(float(x_px + mean[0] / um_per_px), float(y_px + mean[1] / um_per_px), spread)


def refine_centre(model: CentreNet | None, frame: np.ndarray, x_px: float, y_px: float,
                  um_per_px: float) -> tuple[float, float]:
    """The regressed centre when the net is sure of it (CentreFit.accept), else (x, y) itself."""
    if model is None:
        return x_px, y_px
    fit = regress(model, frame, x_px, y_px, um_per_px)
    if fit is None or not fit.accept(x_px, y_px, um_per_px):
        return x_px, y_px
    return fit.x_px, fit.y_px


# --- training ------------------------------------------------------------------------------------------------

# the corner of the emulator's polar bodies (scenario: radius 5-7.5 µm, aspect 1-1.35, lobes 0-0.25) whose centre the
# regressor read 1-3.5 px off at the closed loop's final poses (bench 11 of the hidden-mounting benches, tuning design
# 3's oocyte 5): a share of the training frames draws its body from here (`train-centre --hard-fraction`)
HARD_BODY = {"radius_um": (6.3, 7.5), "aspect": (1.2, 1.35), "lobes": (0.15, 0.25)}
NEAR_TIP_AZIMUTH_DEG = 75.0   # a body beside the tip: within this of 3 o'clock, where the injection pipette reaches
NEAR_TIP_SPREAD_DEG = 30.0    # and the tip within this of the body


def training_polar_body(rng: np.random.Generator, hard_fraction: float, near_tip_fraction: float) -> tuple[dict, bool]:
    """One training frame's polar body overrides (within 6° of the equator, so most are in focus; from HARD_BODY on
    `hard_fraction` of frames; beside the injection tip on `near_tip_fraction`) and whether the tip goes beside it."""
    body: dict = {"elevation_deg": float(rng.uniform(-6.0, 6.0))}
    if rng.random() < hard_fraction:
        body.update({name: float(rng.uniform(lo, hi)) for name, (lo, hi) in HARD_BODY.items()})
    near_tip = bool(rng.random() < near_tip_fraction)
    if near_tip:
        body["azimuth_deg"] = float(rng.uniform(-NEAR_TIP_AZIMUTH_DEG, NEAR_TIP_AZIMUTH_DEG))
    return body, near_tip


def training_samples(frames: Iterable[tuple[np.ndarray, dict]], per_frame: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Crops (N, CROP_PX, CROP_PX) and their targets (N, 2: true centre - crop centre, µm) from frames whose polar
    body is visible within 4 µm of focus, `per_frame` candidates each, drawn uniformly within START_OFF_UM."""
    xs, ys = [], []
    for frame, truth in frames:
        pb = truth.get("polar_body_px")
        if pb is None or abs(truth.get("polar_body_defocus_um", 99.0)) > 4.0:
            continue
        s = float(truth["um_per_px"])
        for _ in range(per_frame):
            r, a = START_OFF_UM * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
            ox, oy = r * math.cos(a), r * math.sin(a)             # candidate = truth + offset (µm)
            crop = crop_at(frame, pb[0] + ox / s, pb[1] + oy / s, s)
            if crop is None:
                continue
            xs.append(crop)
            ys.append((-ox, -oy))
    return np.stack(xs), np.asarray(ys, np.float32)


def train(crops: np.ndarray, targets: np.ndarray, *, epochs: int, seed: int, batch: int = 128, lr: float = 2e-3,
          progress: Callable[[int, float], None] | None = None) -> CentreNet:
    """A CentreNet fitted to (crops, targets) with Adam and a random view of each crop per step (smooth L1, µm)."""
    torch.manual_seed(seed)
    gen = np.random.default_rng(seed)
    model = CentreNet()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    x_all = torch.from_numpy(crops)[:, None]
    n = len(crops)
    for epoch in range(epochs):
        model.train()
        order = gen.permutation(n)
        total = 0.0
        for i in range(0, n, batch):
            idx = order[i:i + batch]
            k, flip = _VIEWS[int(gen.integers(len(_VIEWS)))]
            xb = _view(x_all[idx], k, flip)
            dx, dy = _rotate_target(targets[idx, 0], targets[idx, 1], k, flip)
            yb = torch.from_numpy(np.stack([dx, dy], 1).astype(np.float32))
            noise = float(gen.uniform(0.0, 0.15))           # a little pixel noise beyond the renderer's
            xb = xb + noise * torch.randn(xb.shape, generator=torch.Generator().manual_seed(int(gen.integers(1 << 31))))
            loss = nn.functional.smooth_l1_loss(model(xb), yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        sched.step()
        if progress is not None:
            progress(epoch, total / n)
    model.eval()
    return model


def save(model: CentreNet, path: str | Path, provenance: dict) -> None:
    torch.save({"state_dict": model.state_dict(), "crop_px": CROP_PX, "crop_um_per_px": CROP_UM_PER_PX,
                "provenance": provenance}, str(path))


def load(path: str | Path | None = None) -> CentreNet:
    """A trained CentreNet (the shipped one by default); a clear error for a file that is not one."""
    path = DEFAULT_MODEL if path is None else path
    try:
        blob = torch.load(str(path), map_location="cpu", weights_only=True)
        if blob.get("crop_px") != CROP_PX or blob.get("crop_um_per_px") != CROP_UM_PER_PX:
            raise ValueError(f"crop {blob.get('crop_px')} px at {blob.get('crop_um_per_px')} µm/px, "
                             f"this code wants {CROP_PX} px at {CROP_UM_PER_PX}")
        model = CentreNet()
        model.load_state_dict(blob["state_dict"])
    except Exception as exc:
        raise ValueError(f"{path}: not a polar body centre model ({exc})") from exc
    model.eval()
    return model


@functools.lru_cache(maxsize=8)
def _shared(path: str) -> CentreNet:
    return load(path)


def shared(path: str | Path) -> CentreNet:
    """The weights at `path`, loaded once per process: every pipeline on them shares them (inference only, eval
    mode), as the experiment's workers share the detector, instead of reading 0.9 MB again for each run."""
    return _shared(str(Path(path).resolve()))

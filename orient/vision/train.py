"""Training of the polar body CNN with Adam on labelled patches (dataset.PatchSet).

The frames are split 90/10 (by frame, so neighbouring patches of one frame never sit on
both sides); the paper split its patches 80/10/10, with the test part here replaced by
`orient eval-detector` on frames of seeds training never used. Binary cross-entropy,
with positives weighted up by the square root of the class ratio when the set is balanced.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import nn

from orient.vision.dataset import NEG_MIN_DIST_PX, FrameTruth, PatchSet, patches_at, zona_box
from orient.vision.detector import PolarBodyNet, ProbabilityMapper, normalise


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
    optimizer: torch.optim.Optimizer | None = None   # to go on training where it stopped


def split_frames(n_frames: int, seed: int) -> np.ndarray:
    """The frames held out for validation (10 %)."""
    rng = np.random.default_rng(seed + 7)
    return rng.permutation(n_frames)[: max(1, n_frames // 10)] if n_frames > 1 else np.array([], int)


def train_model(data: PatchSet, epochs: int = 6, seed: int = 0, batch: int = 256, lr: float = 2e-3,
                config: dict | None = None, weight_classes: bool = True,
                progress: Callable[[int, float, float], None] | None = None,
                model: PolarBodyNet | None = None, first_epoch: int = 0, total_epochs: int | None = None,
                optimizer: torch.optim.Optimizer | None = None) -> TrainResult:
    """Train a PolarBodyNet on a patch set (or go on training `model`); deterministic for a seed on one thread."""
    t0 = time.perf_counter()
    torch.manual_seed(seed + first_epoch)
    rng = np.random.default_rng(seed + 1000 * first_epoch)
    n_frames = int(data.frame.max()) + 1 if len(data.frame) else 0
    is_val = np.isin(data.frame, split_frames(n_frames, seed))
    tr_idx, va_idx = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    model = model or PolarBodyNet(**(config or {}))
    total = total_epochs or epochs
    opt = optimizer or torch.optim.Adam(model.parameters(), lr=lr)
    for g in opt.param_groups:
        g.setdefault("initial_lr", lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, total), last_epoch=first_epoch - 1)
    y = data.labels
    n_pos = float(y[tr_idx].sum())
    # positives weighted up by the square root of the class ratio: halfway (in log odds) to
    # equal weight, so that the map stays conservative over the thousands of pixels of a frame
    pos_weight = math.sqrt((len(tr_idx) - n_pos) / max(n_pos, 1.0)) if weight_classes else 1.0
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=torch.tensor(pos_weight, dtype=torch.float32))
    val_acc, val_loss = float("nan"), float("nan")
    for epoch in range(first_epoch, first_epoch + epochs):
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
                       time.perf_counter() - t0, opt)


def mine_hard_negatives(model: PolarBodyNet, frames: list[tuple[np.ndarray, FrameTruth]], per_frame: int = 6,
                        min_p: float = 0.1, spare_visible: bool = False) -> PatchSet:
    """Hard negatives: the strongest false maxima of the model's map inside each frame's zona.

    For every frame the map is computed over the (true) zona's box, as at inference; its
    local maxima above min_p that are not within NEG_MIN_DIST_PX of an in-focus polar body
    (with spare_visible, of any visible one, however defocused) become negative patches, in
    their 8 rotations/reflections.
    """
    import cv2

    mapper = ProbabilityMapper(model)
    P, M, S, F = [], [], [], []
    for i, (work, ft) in enumerate(frames):
        box = zona_box(ft.zona, work.shape)
        stats = normalise(work[box[1]:box[3], box[0]:box[2]])
        prob, x0, y0 = mapper.probability_map(work, box, stats)
        ys, xs = np.mgrid[y0:y0 + prob.shape[0], x0:x0 + prob.shape[1]]
        inside = ft.zona.radial(np.stack([xs.ravel(), ys.ravel()], 1).astype(float)).reshape(prob.shape) < 1.05
        p = np.where(inside, prob, 0.0).astype(np.float32)
        peaks = (p == cv2.dilate(p, np.ones((9, 9), np.uint8))) & (p > min_p)
        py, px = np.nonzero(peaks)
        if len(px) == 0:
            continue
        order = np.argsort(-p[py, px])
        px, py = px[order] + x0, py[order] + y0
        if ft.positive or (spare_visible and ft.polar_body is not None):
            far = (px - ft.polar_body[0]) ** 2 + (py - ft.polar_body[1]) ** 2 > NEG_MIN_DIST_PX ** 2
            px, py = px[far], py[far]
        px, py = px[:per_frame], py[:per_frame]
        if len(px) == 0:
            continue
        patches = patches_at(work, px, py)
        P.append(patches), F.append(np.full(len(patches), i, np.int32))
        M.append(np.full(len(patches), stats[0], np.float32)), S.append(np.full(len(patches), stats[1], np.float32))
    if not P:
        return PatchSet(np.empty((0, 25, 25), np.uint8), np.empty(0, np.float32), np.empty(0, np.float32),
                        np.empty(0, np.float32), np.empty(0, np.int32))
    patches = np.concatenate(P)
    return PatchSet(patches, np.zeros(len(patches), np.float32), np.concatenate(M), np.concatenate(S),
                    np.concatenate(F))


MINE_FRAME_OFFSET = 1000       # look-alike mining frames: seeds seed*10000 + 1000 on (after the CNN's, before stage 2's)
LOOKALIKES_IN_MINING = 6      # look-alikes drawn on every mining frame


def mining_seeds(seed: int, n_images: int) -> range:
    """Frame seeds of the look-alike mining, in the run's block between the CNN's and the second stage's frames."""
    start = seed * 10_000 + MINE_FRAME_OFFSET
    if seed < 0 or n_images < 0 or MINE_FRAME_OFFSET + n_images > VERIFIER_FRAME_OFFSET:
        raise ValueError(f"mining seeds must stay in [{MINE_FRAME_OFFSET}, {VERIFIER_FRAME_OFFSET}) of the block: "
                         f"{n_images} frames")
    return range(start, start + n_images)


def mining_render(seed: int) -> tuple[np.ndarray, dict]:
    """A mining frame: the emulator's own draw with LOOKALIKES_IN_MINING look-alike debris on every seed."""
    from orient.vision.dataset import render

    return render(seed, debris={"lookalikes": LOOKALIKES_IN_MINING})


def mine_lookalikes(model: PolarBodyNet, seeds: range, per_frame: int = 8, min_p: float = 0.1,
                    progress: Callable[[int, int], None] | None = None) -> PatchSet:
    """Negatives mined on look-alike frames: the model's local maxima (p >= min_p) inside the zona
    that are not within NEG_MIN_DIST_PX (about 10 rig px) of a visible polar body, 8 rotations each.

    Only the maxima's patches are kept (not the frames), so thousands of frames fit in memory.
    """
    from orient.vision.dataset import truth_to_work
    from orient.vision.geometry import to_work

    out: PatchSet | None = None
    for i, s in enumerate(seeds):
        frame, truth = mining_render(s)
        ft = truth_to_work(truth)
        got = mine_hard_negatives(model, [(to_work(frame, ft.scale), ft)], per_frame, min_p, spare_visible=True)
        got.frame[:] = i
        out = got if out is None else out.extend(got)
        if progress:
            progress(i + 1, len(seeds))
    return out if out is not None else mine_hard_negatives(model, [], per_frame, min_p)


def fine_tune(model: PolarBodyNet, data: PatchSet, epochs: int, seed: int, lr: float = 5e-4,
              progress: Callable[[int, float, float], None] | None = None) -> TrainResult:
    """Go on training a trained CNN on (data + mined negatives) with a fresh Adam at a lower rate (cosine decay)."""
    return train_model(data, epochs=epochs, seed=seed, lr=lr, model=model, progress=progress)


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


def epoch_plan(epochs: int, mining_rounds: int) -> list[int]:
    """Split the epochs into 1 + mining_rounds stages (first stage the largest)."""
    stages = 1 + max(0, min(mining_rounds, epochs - 1))
    base, extra = divmod(epochs, stages)
    return [base + (1 if i < extra else 0) for i in range(stages)]


def train_detector(frames_data: PatchSet, frames: list[tuple[np.ndarray, FrameTruth]], epochs: int, seed: int,
                   balanced: bool = True, config: dict | None = None, mining_rounds: int = 3,
                   progress: Callable[[str], None] | None = None) -> TrainResult:
    """The whole training schedule: train, then (balanced only) mine hard negatives and go on, per round.

    The unbalanced ablation trains on its patches as drawn (no class weighting, no mining).
    """
    say = progress or (lambda msg: None)
    plan = epoch_plan(epochs, mining_rounds if balanced else 0)
    data, done, res = frames_data, 0, None
    t0 = time.perf_counter()
    for k, e in enumerate(plan):
        if k > 0:
            hard = mine_hard_negatives(res.model, frames)
            say(f"mined {len(hard.labels)} hard negatives")
            data = data.extend(hard)
        res = train_model(data, epochs=e, seed=seed, config=config, weight_classes=balanced,
                          model=res.model if res else None, first_epoch=done, total_epochs=epochs,
                          optimizer=res.optimizer if res else None,
                          progress=lambda ep, acc, loss: say(f"epoch {ep}/{epochs}: validation patch accuracy "
                                                             f"{acc:.4f}, loss {loss:.4f}"))
        done += e
    return TrainResult(res.model, epochs, res.n_train, res.n_val, int(data.labels.sum()), res.val_accuracy,
                       res.val_loss, time.perf_counter() - t0, res.optimizer)


# --- second stage (verifier.py) --------------------------------------------------------------

VERIFIER_FRAME_OFFSET = 5000   # verifier frames: seeds seed*10000 + 5000 on, never the CNN's own frames
GRAY_NEAR_PX = 8.0             # candidates this close to a polar body that is not clearly in or out of focus: unlabelled


@dataclass
class CandidateSet:
    """First-stage candidates on frames: crops (uint8), normalisation (N,2), p_cnn, label (1/0), frame index."""

    crops: np.ndarray
    stats: np.ndarray
    p_cnn: np.ndarray
    labels: np.ndarray
    frame: np.ndarray


def verifier_seeds(seed: int, n_images: int) -> range:
    """Frame seeds of the second stage's training, in the run's block but after the CNN's frames."""
    from orient.vision.dataset import EVAL_SEED_BASE, SEEDS_PER_RUN

    start = seed * SEEDS_PER_RUN + VERIFIER_FRAME_OFFSET
    if seed < 0 or n_images > SEEDS_PER_RUN - VERIFIER_FRAME_OFFSET or start + n_images > EVAL_SEED_BASE:
        raise ValueError(f"verifier seeds must stay in their block below {EVAL_SEED_BASE}: seed {seed}, {n_images}")
    return range(start, start + n_images)


def collect_candidates(model: PolarBodyNet, seeds: range, renderer: Callable | None = None,
                       progress: Callable[[int, int], None] | None = None) -> CandidateSet:
    """Run the whole pipeline (first stage only) on each frame and label its candidates against the truth.

    Label 1: within the evaluation's tolerance of an in-focus polar body; 0: anything else,
    a polar body >= 5 um out of focus included (dataset.CLEARLY_DEFOCUSED_UM, as for the CNN),
    except candidates within GRAY_NEAR_PX of a polar body 4-5 um out of focus, or 5-8 px
    from an in-focus one, which are left out (taught neither way).
    """
    from orient.vision.dataset import CLEARLY_DEFOCUSED_UM, stage2_render, truth_to_work
    from orient.vision.evaluate import frame_kind
    from orient.vision.geometry import to_work
    from orient.vision.metrics import TOL_PX_RIG
    from orient.vision.geometry import RIG_UM_PER_PX
    from orient.vision.pipeline import VisionPipeline
    from orient.vision.verifier import crop_at

    render = renderer or stage2_render
    pipe = VisionPipeline(model, threads=None)
    pipe.fast.stage2 = None
    C, S, P, L, F = [], [], [], [], []
    for i, s in enumerate(seeds):
        frame, truth = render(s)
        um = float(truth["um_per_px"])
        pipe.reset()
        pipe.estimate(frame, um)
        ft = truth_to_work(truth)
        work = to_work(frame, ft.scale)
        kind = frame_kind(truth)
        tol = TOL_PX_RIG * RIG_UM_PER_PX / um * ft.scale
        kept: list[tuple[float, float]] = []
        for d in pipe.fast.last_candidates:
            if any(math.hypot(d.x_px - x, d.y_px - y) < 2.0 for x, y in kept):
                continue
            kept.append((d.x_px, d.y_px))
            dist = math.hypot(d.x_px - ft.polar_body[0], d.y_px - ft.polar_body[1]) if ft.polar_body else math.inf
            if kind == "in_focus" and dist <= tol:
                label = 1
            elif dist <= GRAY_NEAR_PX and (kind == "in_focus" or (kind == "gray"
                                                                  and abs(ft.defocus_um) < CLEARLY_DEFOCUSED_UM)):
                continue
            else:
                label = 0
            C.append(crop_at(work, d.x_px, d.y_px)), S.append(pipe.fast.last_stats), P.append(d.p_cnn)
            L.append(label), F.append(i)
        if progress:
            progress(i + 1, len(seeds))
    from orient.vision.verifier import CROP_PX

    if not C:
        return CandidateSet(np.empty((0, CROP_PX, CROP_PX), np.uint8), np.empty((0, 2), np.float32),
                            np.empty(0, np.float32), np.empty(0, np.float32), np.empty(0, np.int32))
    return CandidateSet(np.stack(C), np.array(S, np.float32), np.array(P, np.float32), np.array(L, np.float32),
                        np.array(F, np.int32))


def train_verifier(cands: CandidateSet, epochs: int = 20, seed: int = 0, batch: int = 128, lr: float = 2e-3,
                   config: dict | None = None,
                   progress: Callable[[int, float, float], None] | None = None) -> tuple["VerifierNet", dict]:
    """Train the second stage on labelled candidates (a random rotation/reflection per crop and epoch).

    Frames split 90/10 as for the CNN; returns the net and its validation figures.
    """
    from orient.vision.verifier import VerifierNet, inputs

    t0 = time.perf_counter()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed + 11)
    n_frames = int(cands.frame.max()) + 1 if len(cands.frame) else 0
    is_val = np.isin(cands.frame, cands.frame.min() + split_frames(n_frames - int(cands.frame.min()), seed))
    tr, va = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    crops_t, scal_t = inputs(cands.crops, cands.stats, cands.p_cnn)
    y = torch.from_numpy(cands.labels.astype(np.float32))
    net = VerifierNet(**(config or {}))
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    loss_fn = nn.BCEWithLogitsLoss()
    val_acc, val_loss = float("nan"), float("nan")
    for epoch in range(epochs):
        net.train()
        order = rng.permutation(tr)
        for k in range(0, len(order), batch):
            idx = torch.from_numpy(order[k:k + batch])
            xb = crops_t[idx]
            r = int(rng.integers(8))
            xb = torch.rot90(xb, r % 4, (2, 3))
            if r >= 4:
                xb = torch.flip(xb, (3,))
            opt.zero_grad()
            loss = loss_fn(net(xb, scal_t[idx]), y[idx])
            loss.backward()
            opt.step()
        sched.step()
        if len(va):
            net.eval()
            with torch.inference_mode():
                z = net(crops_t[va], scal_t[va])
                val_loss = float(nn.functional.binary_cross_entropy_with_logits(z, y[va]))
                val_acc = float(((z > 0).float() == y[va]).float().mean())
        if progress:
            progress(epoch + 1, val_acc, val_loss)
    net.eval()
    return net, {"n_train": len(tr), "n_val": len(va), "n_positive": int(cands.labels.sum()),
                 "val_accuracy": val_acc, "val_loss": val_loss, "seconds": round(time.perf_counter() - t0, 1)}

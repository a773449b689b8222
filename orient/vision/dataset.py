"""Training patches for the polar body CNN, cut from camera-emulator frames (rig.emulated.render_frame).

Frames are resampled to the working resolution and normalised by the zona box's mean and
std (as at inference). The paper's balancing (design/method.md, Vision):
- positives: every pixel within POS_RADIUS_PX (2 px) of the labelled centre of a polar
  body that is visible and in focus, each patch in its 8 rotations/reflections;
- negatives: random centres in the search region (inside the zona, outside the cytoplasm's
  core), on the zona's ring, in the zona's box and anywhere in the frame, farther than
  NEG_MIN_DIST_PX from the polar body, with low-variance (background) patches dropped;
  hard negatives on a visible but defocused polar body (the same 2 px disc as positives:
  "out of focus" must not be detected) and around the cytoplasm's rim; and, in training,
  a round of mined hard negatives (train.py).
Without balancing (the ablation): the centre pixel alone as positive, no rotations, and
negatives drawn uniformly over the frame with none dropped.

Training frames are the emulator's own draw per seed, with extra look-alike debris on odd
seeds (training_render). Seeds: training frames use seeds [seed * 10_000, seed * 10_000 + n), always below
EVAL_SEED_BASE (1_000_000), where evaluation frames start, so the two never meet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from orient.vision.detector import HALF, PATCH_PX, normalise
from orient.vision.geometry import Ellipse, px_to_work, to_work, work_scale

EVAL_SEED_BASE = 1_000_000
SEEDS_PER_RUN = 10_000
POS_RADIUS_PX = 2.0
NEG_MIN_DIST_PX = 5.0
NEG_PER_FRAME = 300
CLEARLY_DEFOCUSED_UM = 5.0    # the emulator calls |defocus| <= 4 um "in focus"; 4-5 um left out
LOW_VARIANCE_FRACTION = 0.2   # negatives with patch std below this x the zona box's std are dropped


def training_seeds(seed: int, n_images: int) -> range:
    """Frame seeds for a training run; refuses ranges that would reach the evaluation seeds."""
    start = seed * SEEDS_PER_RUN
    if seed < 0 or n_images > SEEDS_PER_RUN or start + n_images > EVAL_SEED_BASE:
        raise ValueError(f"training seeds must stay in [0, {EVAL_SEED_BASE}): seed {seed}, {n_images} images")
    return range(start, start + n_images)


def evaluation_seeds(seed: int, n_images: int) -> range:
    """Frame seeds for an evaluation run, all >= EVAL_SEED_BASE."""
    start = EVAL_SEED_BASE + seed * SEEDS_PER_RUN
    return range(start, start + n_images)


@dataclass(frozen=True)
class FrameTruth:
    """Ground truth of one frame, in working pixels."""

    scale: float
    zona: Ellipse
    polar_body: tuple[float, float] | None    # None when not visible
    in_focus: bool
    cytoplasm: tuple[float, float, float] | None  # cx, cy, r
    defocus_um: float = 0.0

    @property
    def positive(self) -> bool:
        """The frame shows a polar body the detector must find."""
        return self.polar_body is not None and self.in_focus


def truth_to_work(truth: dict) -> FrameTruth:
    """Camera-emulator truth (rig pixels) to working pixels."""
    s = work_scale(float(truth["um_per_px"]))
    z = truth["zona"]
    zona = Ellipse(z["cx_px"], z["cy_px"], z["a_px"], z["b_px"], z["angle_deg"]).scaled(s)
    pb = truth.get("polar_body_px")
    visible = bool(truth.get("polar_body_visible", pb is not None))
    pbw = (px_to_work(pb[0], s), px_to_work(pb[1], s)) if (pb is not None and visible) else None
    c = truth.get("cytoplasm")
    cw = (px_to_work(c["cx_px"], s), px_to_work(c["cy_px"], s), c["r_px"] * s) if c else None
    return FrameTruth(s, zona, pbw, bool(truth.get("polar_body_in_focus", False)), cw,
                      float(truth.get("polar_body_defocus_um", 0.0)))


LOOKALIKES_IN_TRAINING = 6    # every other training frame carries this many polar-body look-alikes


def style_for(seed: int, mix_bench: bool) -> str:
    """The render style of a training frame: with mix_bench, half the seeds (seed // 2 odd) in the bench
    style (firmware_emulator/camera/bench_style.py), so both parities of look-alike debris get both styles."""
    return "bench" if mix_bench and (seed // 2) % 2 else "schematic"


def training_render(seed: int, mix_bench: bool = False) -> tuple[np.ndarray, dict]:
    """A training frame: the emulator's own draw, and on odd seeds extra polar-body-sized debris
    (look-alikes), which otherwise lies over the zona in too few frames to learn from."""
    style = style_for(seed, mix_bench)
    if seed % 2:
        return render(seed, debris={"lookalikes": LOOKALIKES_IN_TRAINING}, style=style)
    return render(seed, style=style)


STAGE2_DEFOCUS_DEG = (6.5, 10.5)   # polar body elevation giving ~5-9 um of defocus (orbit radius ~45 um)


def stage2_render(seed: int, mix_bench: bool = False) -> tuple[np.ndarray, dict]:
    """A frame for the second stage's training: as training_render, and on every third seed the polar
    body tilted out of the focal plane by STAGE2_DEFOCUS_DEG (up or down), i.e. just past the in-focus
    limit, where the first stage's false detections of defocused polar bodies lie."""
    over: dict = {"debris": {"lookalikes": LOOKALIKES_IN_TRAINING}} if seed % 2 else {}
    if seed % 3 == 0:
        rng = np.random.default_rng([seed, 0x5E2])
        over["polar_body"] = {"elevation_deg": float(rng.choice([-1.0, 1.0]) * rng.uniform(*STAGE2_DEFOCUS_DEG))}
    return render(seed, style=style_for(seed, mix_bench), **over)


def render(seed: int, **overrides) -> tuple[np.ndarray, dict]:
    """One emulator frame and its truth (imported lazily: rig.emulated is the one wiring module)."""
    from rig.emulated import render_frame

    return render_frame(seed, **overrides)


def zona_box(zona: Ellipse, shape: tuple[int, int], margin: int = 0) -> tuple[int, int, int, int]:
    """Bounding box (x0, y0, x1, y1) of an ellipse, clipped to the image."""
    h, w = shape
    t = math.radians(zona.angle_deg)
    hx = math.hypot(zona.a_px * math.cos(t), zona.b_px * math.sin(t))
    hy = math.hypot(zona.a_px * math.sin(t), zona.b_px * math.cos(t))
    return (max(0, int(zona.cx_px - hx) - 1 - margin), max(0, int(zona.cy_px - hy) - 1 - margin),
            min(w, int(zona.cx_px + hx) + 2 + margin), min(h, int(zona.cy_px + hy) + 2 + margin))


def _negative_centres(ft: FrameTruth, box: tuple[int, int, int, int], shape: tuple[int, int], n: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Negative patch centres: 40 % in the search region (inside the zona, outside the cytoplasm's core),
    20 % on the zona's ring, 20 % in the zona's box, 20 % anywhere in the frame."""
    h, w = shape
    z = ft.zona
    m = int(n * 0.4)
    # rejection-free sampling in the ellipse by radius/angle, then keep those outside the core
    rad = np.sqrt(rng.uniform(0.25, 1.0, 3 * m))
    ang = rng.uniform(0, 2 * math.pi, 3 * m)
    px, py = _ellipse_points(z, rad, ang)
    if ft.cytoplasm is not None:
        cx, cy, cr = ft.cytoplasm
        out = (px - cx) ** 2 + (py - cy) ** 2 > (0.8 * cr) ** 2
        px, py = px[out], py[out]
    px, py = px[:m], py[:m]
    k = int(n * 0.2)
    rx, ry = _ellipse_points(z, rng.uniform(0.85, 1.08, k), rng.uniform(0, 2 * math.pi, k))
    bx, by = rng.integers(box[0], box[2], k), rng.integers(box[1], box[3], k)
    ax, ay = rng.integers(0, w, k), rng.integers(0, h, k)
    xs = np.clip(np.round(np.concatenate([px, rx, bx, ax])), 0, w - 1).astype(int)
    ys = np.clip(np.round(np.concatenate([py, ry, by, ay])), 0, h - 1).astype(int)
    return xs, ys


def _ellipse_points(z: Ellipse, rad: np.ndarray, ang: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = math.radians(z.angle_deg)
    u, v = z.a_px * rad * np.cos(ang), z.b_px * rad * np.sin(ang)
    return z.cx_px + u * math.cos(t) - v * math.sin(t), z.cy_px + u * math.sin(t) + v * math.cos(t)


def _cut(padded: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Patches centred at integer (x, y) of the unpadded image from an image padded by HALF."""
    out = np.empty((len(xs), PATCH_PX, PATCH_PX), padded.dtype)
    for i, (x, y) in enumerate(zip(xs, ys)):
        out[i] = padded[y:y + PATCH_PX, x:x + PATCH_PX]
    return out


def _dihedral(p: np.ndarray) -> np.ndarray:
    """The 8 rotations/reflections of each patch (N,25,25) -> (8N,25,25)."""
    rots = [np.rot90(p, k, axes=(1, 2)) for k in range(4)]
    return np.concatenate(rots + [r[:, :, ::-1] for r in rots])


def frame_patches(work: np.ndarray, ft: FrameTruth, rng: np.random.Generator,
                  balanced: bool = True) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Labelled uint8 patches (N,25,25) of one working-resolution frame, labels (N,), normalisation stats."""
    h, w = work.shape
    box = zona_box(ft.zona, work.shape)
    stats = normalise(work[box[1]:box[3], box[0]:box[2]])
    padded = np.pad(work, HALF, mode="reflect")
    pos = np.empty((0, PATCH_PX, PATCH_PX), np.uint8)
    if ft.positive:
        px, py = ft.polar_body
        if balanced:
            r = int(math.ceil(POS_RADIUS_PX))
            gx, gy = np.meshgrid(np.arange(round(px) - r, round(px) + r + 1), np.arange(round(py) - r, round(py) + r + 1))
            keep = (gx - px) ** 2 + (gy - py) ** 2 <= POS_RADIUS_PX ** 2 + 1e-9
            gx, gy = gx[keep], gy[keep]
        else:
            gx, gy = np.array([round(px)]), np.array([round(py)])
        ok = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h)
        pos = _cut(padded, gx[ok], gy[ok])
        if balanced:
            pos = _dihedral(pos)
    n = NEG_PER_FRAME
    defocused = np.empty((0, PATCH_PX, PATCH_PX), np.uint8)
    protect = ft.polar_body is not None and (ft.in_focus or abs(ft.defocus_um) < CLEARLY_DEFOCUSED_UM)

    def keep_far(xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if not protect:
            return xs, ys
        far = (xs - ft.polar_body[0]) ** 2 + (ys - ft.polar_body[1]) ** 2 > NEG_MIN_DIST_PX ** 2
        return xs[far], ys[far]

    if balanced:
        xs, ys = keep_far(*_negative_centres(ft, box, (h, w), n, rng))
        hard = []
        if ft.polar_body is not None and not ft.in_focus and abs(ft.defocus_um) >= CLEARLY_DEFOCUSED_UM:
            # a clearly defocused polar body is not a detection (just past the in-focus limit
            # it looks nearly the same, so those are left out rather than taught both ways)
            bx, by = ft.polar_body
            r = int(math.ceil(POS_RADIUS_PX))
            gx, gy = np.meshgrid(np.arange(round(bx) - r, round(bx) + r + 1), np.arange(round(by) - r, round(by) + r + 1))
            keep = (gx - bx) ** 2 + (gy - by) ** 2 <= POS_RADIUS_PX ** 2 + 1e-9
            ok = (gx >= 0) & (gx < w) & (gy >= 0) & (gy < h) & keep
            defocused = _dihedral(_cut(padded, gx[ok], gy[ok]))  # mirrored like the positives
        if ft.cytoplasm is not None:                        # the cytoplasm's rim looks like a polar body
            cx, cy, cr = ft.cytoplasm
            a = rng.uniform(0, 2 * math.pi, 24)
            rr = cr * rng.uniform(0.7, 1.05, 24)
            hard.append((cx + rr * np.cos(a), cy + rr * np.sin(a)))
        for hx, hy in hard:
            xs = np.concatenate([xs, np.clip(np.round(hx), 0, w - 1).astype(int)])
            ys = np.concatenate([ys, np.clip(np.round(hy), 0, h - 1).astype(int)])
    else:
        xs, ys = keep_far(rng.integers(0, w, n), rng.integers(0, h, n))
    neg = _cut(padded, xs, ys)
    if balanced:
        keep = neg.reshape(len(neg), -1).std(axis=1) >= LOW_VARIANCE_FRACTION * stats[1]
        neg = np.concatenate([neg[keep], defocused])
    patches = np.concatenate([pos, neg]).astype(np.uint8)
    labels = np.concatenate([np.ones(len(pos), np.float32), np.zeros(len(neg), np.float32)])
    return patches, labels, stats


@dataclass
class PatchSet:
    """Patches (uint8), labels, and per-patch normalisation (mean, std) and frame index."""

    patches: np.ndarray
    labels: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    frame: np.ndarray

    def normalised(self, idx: np.ndarray) -> np.ndarray:
        return (self.patches[idx].astype(np.float32) - self.mean[idx, None, None]) / self.std[idx, None, None]


    def extend(self, other: "PatchSet") -> "PatchSet":
        return PatchSet(*(np.concatenate([getattr(self, k), getattr(other, k)])
                          for k in ("patches", "labels", "mean", "std", "frame")))


def build_patch_set(seeds: range, balanced: bool = True, seed: int = 0,
                    renderer: Callable[[int], tuple[np.ndarray, dict]] = training_render,
                    progress: Callable[[int, int], None] | None = None,
                    keep_frames: list | None = None) -> PatchSet:
    """Render every seed's frame and cut its labelled patches (optionally keeping (work, FrameTruth) pairs)."""
    rng = np.random.default_rng(seed)
    P, L, M, S, F = [], [], [], [], []
    for i, s in enumerate(seeds):
        frame, truth = renderer(s)
        ft = truth_to_work(truth)
        work = to_work(frame, ft.scale)
        if keep_frames is not None:
            keep_frames.append((work, ft))
        p, l, (m, sd) = frame_patches(work, ft, rng, balanced)
        P.append(p), L.append(l), M.append(np.full(len(p), m, np.float32)), S.append(np.full(len(p), sd, np.float32))
        F.append(np.full(len(p), i, np.int32))
        if progress:
            progress(i + 1, len(seeds))
    return PatchSet(np.concatenate(P), np.concatenate(L), np.concatenate(M), np.concatenate(S), np.concatenate(F))


def patches_at(work: np.ndarray, xs: np.ndarray, ys: np.ndarray, dihedral: bool = True) -> np.ndarray:
    """Patches centred at integer pixels (optionally in their 8 rotations/reflections)."""
    padded = np.pad(work, HALF, mode="reflect")
    p = _cut(padded, xs.astype(int), ys.astype(int))
    return _dihedral(p) if dihedral else p


def iter_frames(seeds: range, renderer: Callable[[int], tuple[np.ndarray, dict]] = render
                ) -> Iterator[tuple[int, np.ndarray, dict]]:
    """(seed, frame, truth) for each seed."""
    for s in seeds:
        frame, truth = renderer(s)
        yield s, frame, truth

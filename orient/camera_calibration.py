"""`orient calibrate camera`: the camera's scale (µm/px) and rotation against the stage axes.

The stage steps the dish by known distances (each position approached from the same side, for the
stage's backlash); at each position a few frames are averaged (the sensor noise), and divided by
the median over all positions (what does not move: illumination, pipettes, the held oocyte).
Textured patches of the first position are tracked into the others (normalised cross-correlation,
parabolic sub-pixel peak, around where the nominal scale puts them); the image shifts are fitted as
shift = A · step (least squares, outliers dropped), and A gives the scale of each stage axis, the
rotation of the x axis's image and the skew between the two (a check: near 0). The uncertainty is a
bootstrap over patches. docs/notes/camera_calibration.md has the probe this follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Callable

import cv2
import numpy as np

from rig.config import CameraCalibration

#: the stage offsets (µm, multiples of the step) visited, first the reference
PATTERN = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))


@dataclass(frozen=True)
class CameraCalibrationSettings:
    """How the stage is stepped and the dish tracked."""

    step_um: float = 20.0
    frames_per_position: int = 4
    backlash_um: float = 10.0  # each position approached from −x, −y by this much
    patch_px: int = 64
    grid_px: int = 96  # patch centres on this grid
    search_px: int = 16  # around the shift the nominal scale predicts (±5 % and ±3° are a few px)
    min_score: float = 0.5
    bootstrap: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.step_um > 0 and self.frames_per_position >= 1 and self.patch_px >= 16):
            raise ValueError("step_um > 0, frames_per_position >= 1 and patch_px >= 16 are needed")


def average_frames(camera: Any, n: int) -> np.ndarray:
    """The mean of the next `n` frames (float32), after one frame is dropped (the move's last)."""
    camera.grab()
    acc = None
    for _ in range(n):
        image = camera.grab().image.astype(np.float32)
        acc = image if acc is None else acc + image
    return acc / float(n)


def step_stage(rig: Any, settings: CameraCalibrationSettings, progress: Callable[[str], None] | None = None
               ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Visit PATTERN about the stage's position; (offsets µm (n × 2), averaged images). Back at the start after."""
    x0, y0 = rig.stage.position()
    offsets, images = [], []
    for i, (ix, iy) in enumerate(PATTERN):
        dx, dy = ix * settings.step_um, iy * settings.step_um
        rig.stage.move_to(x0 + dx - settings.backlash_um, y0 + dy - settings.backlash_um)
        rig.stage.move_to(x0 + dx, y0 + dy)
        images.append(average_frames(rig.camera, settings.frames_per_position))
        offsets.append(rig.stage.position())
        if progress is not None:
            progress(f"stage at {dx:+.0f}, {dy:+.0f} µm ({i + 1}/{len(PATTERN)})")
    rig.stage.move_to(x0 - settings.backlash_um, y0 - settings.backlash_um)
    rig.stage.move_to(x0, y0)
    return np.asarray(offsets, dtype=float) - np.asarray(offsets[0], dtype=float), images


def moving_part(images: list[np.ndarray]) -> list[np.ndarray]:
    """Each image over the median of all (what moves with the dish), lightly smoothed against the noise."""
    static = np.median(np.stack(images), axis=0) + 1.0
    return [cv2.GaussianBlur(im / static - 1.0, (0, 0), 1.2) for im in images]


def _subpixel(scores: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Parabolic peak refinement at (ix, iy) of a score map."""
    def vertex(a: float, b: float, c: float) -> float:
        den = a - 2 * b + c
        return 0.0 if abs(den) < 1e-12 else 0.5 * (a - c) / den

    h, w = scores.shape
    fx = vertex(scores[iy, ix - 1], scores[iy, ix], scores[iy, ix + 1]) if 0 < ix < w - 1 else 0.0
    fy = vertex(scores[iy - 1, ix], scores[iy, ix], scores[iy + 1, ix]) if 0 < iy < h - 1 else 0.0
    return ix + fx, iy + fy


def track_patch(ref: np.ndarray, image: np.ndarray, centre: tuple[int, int], guess_px: tuple[float, float],
                half: int, search: int) -> tuple[float, float, float] | None:
    """The shift (dx, dy) px of the patch of `ref` at `centre` found in `image` near `guess_px`, and its score."""
    cx, cy = centre
    H, W = ref.shape
    gx, gy = int(round(cx + guess_px[0])), int(round(cy + guess_px[1]))
    r = half + search
    if min(cx - half, cy - half, gx - r, gy - r) < 0 or max(cx + half, gx + r) >= W or max(cy + half, gy + r) >= H:
        return None
    template = ref[cy - half:cy + half, cx - half:cx + half]
    window = image[gy - r:gy + r, gx - r:gx + r]
    scores = cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED)
    _, best, _, (bx, by) = cv2.minMaxLoc(scores)
    sx, sy = _subpixel(scores, by, bx)
    x0, y0 = gx - r + sx, gy - r + sy  # the template's corner found in `image`
    refined = refine_ecc(template, image, x0, y0)
    if refined is not None and math.hypot(refined[0] - x0, refined[1] - y0) < 1.5:
        x0, y0 = refined
    return x0 + half - cx, y0 + half - cy, float(best)


def refine_ecc(template: np.ndarray, image: np.ndarray, x0: float, y0: float, margin: int = 4
               ) -> tuple[float, float] | None:
    """The template's corner in `image` refined from (x0, y0) by enhanced correlation (cv2.findTransformECC,
    translation): a parabola through three correlation scores locks towards whole pixels where the
    peak is a broad ridge (a pipette moved across itself), ECC does not. None if it does not converge."""
    ix, iy = int(math.floor(x0)) - margin, int(math.floor(y0)) - margin
    h, w = template.shape
    if ix < 0 or iy < 0 or iy + h + 2 * margin + 1 > image.shape[0] or ix + w + 2 * margin + 1 > image.shape[1]:
        return None
    crop = np.ascontiguousarray(image[iy:iy + h + 2 * margin + 1, ix:ix + w + 2 * margin + 1], dtype=np.float32)
    warp = np.array([[1.0, 0.0, x0 - ix], [0.0, 1.0, y0 - iy]], dtype=np.float32)
    try:
        _, warp = cv2.findTransformECC(np.ascontiguousarray(template, dtype=np.float32), crop, warp,
                                       cv2.MOTION_TRANSLATION,
                                       (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4), None, 1)
    except cv2.error:
        return None
    return ix + float(warp[0, 2]), iy + float(warp[1, 2])


def nominal_image_shift(um_per_px: float, rotation_deg: float, dx_um: float, dy_um: float) -> tuple[float, float]:
    """Where the rig file's scale and rotation put a stage step in the image (px; image y down)."""
    c, s = math.cos(math.radians(rotation_deg)), math.sin(math.radians(rotation_deg))
    return (c * dx_um - s * dy_um) / um_per_px, -(s * dx_um + c * dy_um) / um_per_px


def tracked_shifts(offsets_um: np.ndarray, moving: list[np.ndarray], um_per_px: float, rotation_deg: float,
                   settings: CameraCalibrationSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(patch index, stage offset µm, image shift px) of every patch tracked well into every other position."""
    ref = moving[0]
    half, g = settings.patch_px // 2, settings.grid_px
    H, W = ref.shape
    rows, steps, shifts = [], [], []
    margin = half + settings.search_px + int(abs(offsets_um).max() / um_per_px * 1.1) + 4
    centres = [(x, y) for y in range(margin, H - margin, g) for x in range(margin, W - margin, g)]
    for k, centre in enumerate(centres):
        half_patch = ref[centre[1] - half:centre[1] + half, centre[0] - half:centre[0] + half]
        if half_patch.std() < 1e-3:  # nothing to track there (saturated or blank)
            continue
        for offset, image in zip(offsets_um[1:], moving[1:]):
            guess = nominal_image_shift(um_per_px, rotation_deg, offset[0], offset[1])
            found = track_patch(ref, image, centre, guess, half, settings.search_px)
            if found is not None and found[2] >= settings.min_score:
                rows.append(k)
                steps.append(offset)
                shifts.append(found[:2])
    return np.asarray(rows), np.asarray(steps, dtype=float).reshape(-1, 2), np.asarray(shifts, dtype=float).reshape(-1, 2)


def fit_image_map(steps_um: np.ndarray, shifts_px: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A (2 × 2, px per µm) with shift = A · step, by least squares with outliers (> 4 MAD, ≥ 0.3 px) dropped; the kept mask."""
    keep = np.ones(len(steps_um), dtype=bool)
    for _ in range(rounds):
        sol, *_ = np.linalg.lstsq(steps_um[keep], shifts_px[keep], rcond=None)
        resid = np.linalg.norm(shifts_px - steps_um @ sol, axis=1)
        mad = float(np.median(resid[keep]))
        keep = resid <= max(4.0 * 1.4826 * mad, 0.3)
    sol, *_ = np.linalg.lstsq(steps_um[keep], shifts_px[keep], rcond=None)
    return sol.T, keep


def scale_and_rotation(a: np.ndarray) -> dict[str, float]:
    """µm/px of each stage axis, their mean, the rotation (ccw on screen, deg) and the skew (deg) of A."""
    col_x, col_y = a[:, 0], a[:, 1]  # image of a 1 µm step in x, in y (image y down)
    rot_x = math.degrees(math.atan2(-col_x[1], col_x[0]))
    rot_y = math.degrees(math.atan2(-col_y[0], -col_y[1]))
    sx, sy = 1.0 / float(np.hypot(*col_x)), 1.0 / float(np.hypot(*col_y))
    between = math.degrees(math.atan2(abs(col_x[0] * col_y[1] - col_x[1] * col_y[0]), float(col_x @ col_y)))
    return {"um_per_px_x": sx, "um_per_px_y": sy, "um_per_px": 2.0 / (1.0 / sx + 1.0 / sy),
            "rotation_deg": math.degrees(math.atan2(math.sin(math.radians(rot_x)) + math.sin(math.radians(rot_y)),
                                                    math.cos(math.radians(rot_x)) + math.cos(math.radians(rot_y)))),
            "skew_deg": between - 90.0}


def bootstrap_spread(rows: np.ndarray, steps: np.ndarray, shifts: np.ndarray, n: int, seed: int) -> tuple[float, float]:
    """Standard deviations of (µm/px, rotation °) over fits to patches drawn with replacement."""
    rng = np.random.default_rng(seed)
    patches = np.unique(rows)
    scales, rotations = [], []
    for _ in range(n):
        pick = rng.choice(patches, size=len(patches), replace=True)
        idx = np.concatenate([np.flatnonzero(rows == p) for p in pick])
        fit = scale_and_rotation(fit_image_map(steps[idx], shifts[idx])[0])
        scales.append(fit["um_per_px"])
        rotations.append(fit["rotation_deg"])
    return float(np.std(scales)), float(np.std(rotations))


def calibrate_camera(rig: Any, settings: CameraCalibrationSettings | None = None,
                     progress: Callable[[str], None] | None = None) -> tuple[CameraCalibration, dict]:
    """Step the stage, track the dish, fit; the rig file's [calibration.camera] and a report (patches, residuals)."""
    settings = settings or CameraCalibrationSettings()
    config = rig.config
    offsets, images = step_stage(rig, settings, progress)
    moving = moving_part(images)
    rows, steps, shifts = tracked_shifts(offsets, moving, config.camera.um_per_px, config.camera.rotation_deg, settings)
    if len(np.unique(rows)) < 3:
        raise CalibrationError(f"camera calibration: only {len(np.unique(rows))} patch(es) of the dish could be "
                               "tracked (need 3): is the dish in focus and lit, and does the stage move?")
    a, keep = fit_image_map(steps, shifts)
    fit = scale_and_rotation(a)
    rms = float(np.sqrt(np.mean(np.sum((shifts[keep] - steps[keep] @ a.T) ** 2, axis=1))))
    sd_scale, sd_rot = bootstrap_spread(rows[keep], steps[keep], shifts[keep], settings.bootstrap, settings.seed)
    result = CameraCalibration(um_per_px=fit["um_per_px"], rotation_deg=fit["rotation_deg"], um_per_px_sd=sd_scale,
                               rotation_sd_deg=sd_rot, skew_deg=fit["skew_deg"], rms_px=rms,
                               measured_at=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    report = {"patches": int(len(np.unique(rows))), "shifts": int(len(rows)), "kept": int(keep.sum()),
              "um_per_px_x": fit["um_per_px_x"], "um_per_px_y": fit["um_per_px_y"], "px_per_um": a.tolist(),
              "step_um": settings.step_um, "positions": offsets.tolist()}
    return result, report


class CalibrationError(RuntimeError):
    """A calibration could not measure what it needs (the message says what and what to check)."""

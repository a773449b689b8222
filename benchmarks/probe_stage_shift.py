"""Design probe for `orient calibrate camera`: how well the dish's shift under known stage steps gives
µm per pixel and the camera's rotation, on today's emulated bench (figures printed, never asserted).

Per seed: the emulated rig steps the stage by ±`step_um` in x and y (through its driver, as the
calibration would), averages a few frames at each position, and tracks textured patches of the
first frame into the others (normalised cross-correlation, sub-pixel peak), after taking away
the median over the positions (what does not move with the stage: the pipettes, the held oocyte,
the illumination). Patches that still do not move are dropped; the
moving ones (the dish's debris, the only content of the emulated dish that moves with the
stage) give image shift = A · stage step, fitted with outliers (a particle that left the
search window, a lookalike matched twice) rejected. The scale is 1/|A column|, the rotation
the angle of A's x column. Truth on today's emulated bench: 0.36 µm/px, 0° (not hidden yet).

    python -m benchmarks.probe_stage_shift [--seeds 1 2 3 4 5 6 7 8] [--step-um 20] [--frames 4]
"""

from __future__ import annotations

import argparse
import math
import statistics

import cv2
import numpy as np

from rig.emulated import open_emulated_rig

PATCH_PX, SEARCH_PX, MIN_SCORE, STATIC_PX = 24, 110, 0.8, 4.0


def _peak(res: np.ndarray) -> tuple[float, float, float]:
    """The best match's position (sub-pixel, parabola through its neighbours) and score."""
    _, score, _, (mx, my) = cv2.minMaxLoc(res)

    def vertex(a: float, b: float, c: float) -> float:
        den = a - 2 * b + c
        return 0.0 if den == 0 else 0.5 * (a - c) / den

    dx = vertex(res[my, mx - 1], res[my, mx], res[my, mx + 1]) if 0 < mx < res.shape[1] - 1 else 0.0
    dy = vertex(res[my - 1, mx], res[my, mx], res[my + 1, mx]) if 0 < my < res.shape[0] - 1 else 0.0
    return mx + dx, my + dy, score


def textured_patches(image: np.ndarray, count: int = 40) -> list[tuple[int, int]]:
    """Centres of the most textured patches (high-passed standard deviation), away from the border."""
    high = image - cv2.GaussianBlur(image, (0, 0), 8)
    energy = cv2.blur(high * high, (PATCH_PX, PATCH_PX))
    margin = SEARCH_PX + PATCH_PX
    energy[:margin], energy[-margin:], energy[:, :margin], energy[:, -margin:] = 0, 0, 0, 0
    centres = []
    for _ in range(count):
        _, best, _, (x, y) = cv2.minMaxLoc(energy)
        if best <= 0:
            break
        centres.append((x, y))
        cv2.circle(energy, (x, y), PATCH_PX, 0, -1)
    return centres


def track(base: np.ndarray, moved: np.ndarray, centre: tuple[int, int]) -> tuple[float, float] | None:
    x, y = centre
    h = PATCH_PX // 2
    template = base[y - h:y + h + 1, x - h:x + h + 1]
    window = moved[y - h - SEARCH_PX:y + h + SEARCH_PX + 1, x - h - SEARCH_PX:x + h + SEARCH_PX + 1]
    mx, my, score = _peak(cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED))
    return (mx - SEARCH_PX, my - SEARCH_PX) if score >= MIN_SCORE else None


def fit(steps: list[tuple[float, float]], shifts: list[tuple[float, float]]) -> tuple[np.ndarray, int]:
    """A (px per µm, 2x2) from shift = A · step, refitted without the shifts more than 1 px off."""
    S, I = np.asarray(steps, float), np.asarray(shifts, float)
    keep = np.ones(len(S), bool)
    for _ in range(4):
        A = np.linalg.lstsq(S[keep], I[keep], rcond=None)[0].T
        residual = np.linalg.norm(I - S @ A.T, axis=1)
        new = residual <= max(1.0, 3 * float(np.median(residual[keep])))
        if new.sum() < 4 or (new == keep).all():
            break
        keep = new
    return A, int(keep.sum())


def probe(seed: int, step_um: float, frames: int) -> dict:
    with open_emulated_rig(seed) as bench:
        rig = bench.rig
        rig.initialise()
        positions = [(0.0, 0.0), (step_um, 0.0), (0.0, step_um), (-step_um, 0.0), (0.0, -step_um)]
        seen = {}
        for position in positions:
            rig.stage.move_to(*position)
            seen[position] = np.mean([rig.camera.grab().image.astype(np.float32) for _ in range(frames)], axis=0)
    # what does not move with the stage (pipettes, the held oocyte, the illumination) is the
    # median over the positions (a particle is at a given pixel in one or two of them): take it away
    static = np.median(np.stack(list(seen.values())), axis=0)
    seen = {p: image - static for p, image in seen.items()}
    base = seen[positions[0]]
    steps, shifts, moving = [], [], 0
    for centre in textured_patches(base):
        tracked = [(p, track(base, seen[p], centre)) for p in positions[1:]]
        if any(s is None for _, s in tracked) or all(math.hypot(*s) < STATIC_PX for _, s in tracked):
            continue  # lost, or the camera's own (does not move with the stage)
        moving += 1
        for p, s in tracked:
            steps.append(p)
            shifts.append(s)
    if moving == 0:
        return {"seed": seed, "patches": 0}
    A, kept = fit(steps, shifts)
    return {"seed": seed, "patches": moving, "kept": kept, "um_per_px_x": 1 / math.hypot(*A[:, 0]),
            "um_per_px_y": 1 / math.hypot(*A[:, 1]), "rotation_deg": math.degrees(math.atan2(A[1, 0], A[0, 0]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 9)))
    parser.add_argument("--step-um", type=float, default=20.0)
    parser.add_argument("--frames", type=int, default=4)
    args = parser.parse_args()
    rows = [probe(seed, args.step_um, args.frames) for seed in args.seeds]
    print("seed  moving patches  kept shifts  um/px x  um/px y  rotation deg   (truth 0.36, 0.36, 0)")
    for r in rows:
        if not r["patches"]:
            print(f"{r['seed']:4d}  0 (nothing in the dish moved with the stage)")
            continue
        print(f"{r['seed']:4d}  {r['patches']:14d}  {r['kept']:11d}  {r['um_per_px_x']:7.4f}  {r['um_per_px_y']:7.4f}"
              f"  {r['rotation_deg']:+12.3f}")
    errors = [abs(r[key] / 0.36 - 1) * 100 for r in rows if r["patches"] for key in ("um_per_px_x", "um_per_px_y")]
    rotations = [abs(r["rotation_deg"]) for r in rows if r["patches"]]
    if errors:
        print(f"scale error %: median {statistics.median(errors):.2f}, max {max(errors):.2f}; "
              f"rotation error deg: median {statistics.median(rotations):.3f}, max {max(rotations):.3f}; "
              f"{len(rotations)}/{len(rows)} seeds with a moving patch")


if __name__ == "__main__":
    main()

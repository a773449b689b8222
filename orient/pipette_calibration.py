"""`orient calibrate pipettes`: each manipulator's axes and tip, measured in the image.

With the camera calibrated (`orient calibrate camera`: µm/px and rotation against the stage), each
manipulator's axes are stepped by known distances (±step, back to where they were, each axis on its
own) and the image around its tip is tracked (normalised cross-correlation on the averaged frames):
the image shift per µm of an axis, taken back through the camera's map, is that axis's bench
direction. The image shows only the plane: X and Y are taken as level (their in-plane direction,
normalised), Z as the unit vector whose in-plane part was measured (up).

The tips: the holding pipette's is the bench frame's origin, found as the run finds it (where the
held zona leaves the pipette's axis, `ImageCalibration.from_held_zona`); the injection pipette's is
found by retracting it along its approach axis T: the frames before and after differ only between
the two tip positions, and the tip is where that difference ends, along the pipette. Its bench
position, less the axes' travel, is the manipulator's origin. The tips are taken as in focus (the
engineer brings them into the focal plane before calibrating): z is not measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Callable

import cv2
import numpy as np
from scipy import ndimage

from orient.calibration import ImageCalibration
from orient.camera_calibration import CalibrationError, average_frames, track_patch
from rig.config import PipetteCalibration

AXES = ("x", "y", "z", "t")


@dataclass(frozen=True)
class PipetteCalibrationSettings:
    """How far each axis is stepped and how the tip is tracked."""

    step_um: dict | None = None  # per axis; default x, t 15 µm, y 30 µm, z 10 µm (the focus follows Z where a drive
    # is fitted). Y runs across the pipette, whose along-axis part only the tip's front shows: at 15 µm its angle
    # was 0.99° off on bench 29 (a 0.7 px misreading), at 30 µm it is at most 0.26° on benches 1-30
    retract_um: float = 40.0  # T back along the pipette, to find the injection tip
    frames_per_position: int = 4
    patch_px: int = 96
    search_px: int = 24
    margin_px: float = 170.0  # the injection tip is brought this far inside the frame before it is stepped
    rim_blur_px: float = 0.8  # the frames' difference smoothed this much before its front rim is found: wider pulls
    # the rim's peak back round the tip's curve (1.5 px: 0.28 µm behind the glass front on benches 1-10, 0.8: 0.07)

    def steps(self) -> dict[str, float]:
        return {"x": 15.0, "y": 30.0, "z": 10.0, "t": 15.0, **(self.step_um or {})}


def camera_map(config: Any, holding_tip_px: tuple[float, float]) -> ImageCalibration:
    """Image ↔ bench with the rig file's camera (measured when calibrated) and the holding tip as origin."""
    return ImageCalibration(config.camera_um_per_px, holding_tip_px[0], holding_tip_px[1],
                            math.radians(config.camera_rotation_deg))


def holding_tip_px(rig: Any, estimator: Any, frames: int) -> tuple[float, float]:
    """Where the holding pipette's tip is imaged: where the held zona leaves the pipette's axis."""
    image = average_frames(rig.camera, frames)
    est = estimator.estimate(np.clip(image + 0.5, 0, 255).astype(np.uint8), rig.config.camera_um_per_px)
    if est.zona is None:
        raise CalibrationError("pipette calibration: no held oocyte's zona in view to find the holding tip by; "
                               "hold an oocyte in the holding pipette's mouth, in focus")
    cal = ImageCalibration.from_held_zona(est.zona, rig.config.camera_um_per_px,
                                          math.radians(rig.config.camera_rotation_deg))
    return cal.x0_px, cal.y0_px


def expected_shift_px(rig: Any, name: str, cam: ImageCalibration, axis: str, step_um: float) -> tuple[float, float]:
    """Where the rig file's own geometry puts the image of an axis step (px): the search starts there."""
    frame = rig.frames[name]
    a, b = frame.to_bench({}), frame.to_bench({axis: step_um})
    x0, y0 = cam.to_image(a[0], a[1])
    x1, y1 = cam.to_image(b[0], b[1])
    return x1 - x0, y1 - y0


def axis_shifts(rig: Any, name: str, centre_px: tuple[float, float], cam: ImageCalibration,
                settings: PipetteCalibrationSettings, progress: Callable[[str], None] | None = None,
                background: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Each axis's image shift per µm (px), from steps of ±step about where the axes are; `background` (the
    frame without the pipette about its tip) is taken away first, so that only the pipette is tracked."""
    manipulator = getattr(rig, name)
    start = manipulator.position()
    half = settings.patch_px // 2
    centre = (int(round(centre_px[0])), int(round(centre_px[1])))
    out: dict[str, np.ndarray] = {}
    focus = rig.stage.focus_um() if getattr(rig.stage, "has_focus", False) else None
    for axis, step in settings.steps().items():
        seen = []
        for sign in (-1.0, 1.0):
            manipulator.move_to({**start, axis: start.get(axis, 0.0) + sign * step})
            if axis == "z" and focus is not None:  # the focus follows the tip: its image only shifts, never blurs
                rig.stage.move_focus_to(focus + sign * step)
            image = average_frames(rig.camera, settings.frames_per_position)
            seen.append(image if background is None else image - background)
        manipulator.move_to(start)
        if axis == "z" and focus is not None:
            rig.stage.move_focus_to(focus)
        guess = expected_shift_px(rig, name, cam, axis, step)
        # a rig file's approach angle is a guess, its sign even: for T, the opposite way is tried too
        tries = [guess, (-guess[0], -guess[1])] if axis == "t" else [guess]
        found = max((_track_step(seen, centre, g, half, settings.search_px) for g in tries),
                    key=lambda f: -1.0 if f is None else f[2])
        if found is None or found[2] < 0.3:  # what stays in the patch (holding: the dish) lowers the score, not the shift
            raise CalibrationError(f"pipette calibration: the {name} pipette's tip was lost stepping its {axis.upper()} "
                                   f"axis by {step:g} µm (is its tip in view, in focus, and does the axis move?)")
        out[axis] = np.array(found[:2]) / (2.0 * step)
        if progress is not None:
            progress(f"{name} {axis.upper()}: {np.hypot(*out[axis]) * step:.1f} px per {step:g} µm")
    return out


def _track_step(seen: list[np.ndarray], centre: tuple[int, int], guess: tuple[float, float], half: int,
                search: int) -> tuple[float, float, float] | None:
    """The tip at −step tracked into +step (both frames alike: as far out of focus for Z), starting at `guess`."""
    from_px = (int(round(centre[0] - guess[0])), int(round(centre[1] - guess[1])))
    return track_patch(seen[0], seen[1], from_px, (2 * guess[0], 2 * guess[1]), half, search)


def bench_directions(shifts_px_per_um: dict[str, np.ndarray], cam: ImageCalibration) -> dict[str, list[float]]:
    """The axes' bench directions (unit vectors) from their image shifts per µm."""
    out: dict[str, list[float]] = {}
    origin = cam.to_bench(cam.x0_px, cam.y0_px)
    for axis, (dx, dy) in shifts_px_per_um.items():
        bx, by = (b - o for b, o in zip(cam.to_bench(cam.x0_px + dx, cam.y0_px + dy), origin))
        bx, by = float(bx), float(by)
        if axis == "z":
            inplane = min(math.hypot(bx, by), 1.0)
            out[axis] = [bx, by, math.sqrt(1.0 - inplane * inplane)]
        else:
            n = math.hypot(bx, by) or 1.0
            out[axis] = [bx / n, by / n, 0.0]
    return out


def find_injection_tip(rig: Any, settings: PipetteCalibrationSettings) -> tuple[tuple[float, float], np.ndarray]:
    """The injection tip's pixel: retract it along T and find where the two frames stop differing, along the
    pipette; and the retracted frame (the background about the tip, for tracking the pipette alone)."""
    manipulator = rig.injection
    start = manipulator.position()
    here = average_frames(rig.camera, settings.frames_per_position)
    manipulator.move_to({**start, "t": start.get("t", 0.0) - settings.retract_um})
    back = average_frames(rig.camera, settings.frames_per_position)
    manipulator.move_to(start)
    diff = cv2.GaussianBlur(np.abs(back - here), (0, 0), settings.rim_blur_px)
    level = 0.5 * float(np.percentile(diff, 99.9))
    labels, n = ndimage.label(diff > level)
    if n == 0:
        raise CalibrationError("pipette calibration: retracting the injection pipette changed nothing in the image")
    sizes = ndimage.sum(np.ones_like(diff), labels, index=range(1, n + 1))
    ys, xs = np.nonzero(labels == 1 + int(np.argmax(sizes)))
    pts = np.column_stack([xs, ys]).astype(float)
    mean = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
    u = vt[0]
    # the tip moved back along −u_image; the tip itself is where the blob ends in the direction it points:
    # the difference peaks on the glass's dark front rim, which is what touches the zona
    tip_dir = _pointing_direction(rig, u)
    along = np.arange(0.0, float(np.max((pts - mean) @ tip_dir)) + 12.0, 0.25)
    across = np.array([-1.0, 0.0, 1.0])
    line = mean[None, None, :] + along[:, None, None] * tip_dir + across[None, :, None] * np.array([-tip_dir[1], tip_dir[0]])
    profile = ndimage.map_coordinates(diff, [line[..., 1].ravel(), line[..., 0].ravel()], order=1).reshape(line.shape[:2]).mean(axis=1)
    strong = np.flatnonzero(profile > 0.5 * profile.max())
    window = np.flatnonzero((along >= along[strong[-1]] - 8.0) & (along <= along[strong[-1]]))
    i = int(window[np.argmax(profile[window])])
    if 0 < i < len(along) - 1:
        a, b, c = profile[i - 1], profile[i], profile[i + 1]
        den = a - 2 * b + c
        peak = along[i] + (0.0 if abs(den) < 1e-12 else 0.5 * (a - c) / den * (along[1] - along[0]))
    else:
        peak = along[i]
    tip = mean + tip_dir * peak
    return (float(tip[0]), float(tip[1])), back


def _pointing_direction(rig: Any, u: np.ndarray) -> np.ndarray:
    """The blob's axis `u` signed to point where the injection tip points (towards the holding pipette, in
    image terms: the T axis's direction in the rig file's camera map)."""
    frame = rig.frames["injection"]
    d = np.array(frame.approach_dir[:2], dtype=float)
    rot = math.radians(rig.config.camera_rotation_deg)
    c, s = math.cos(rot), math.sin(rot)
    d_img = np.array([c * d[0] - s * d[1], -(s * d[0] + c * d[1])])
    return u if float(u @ d_img) >= 0 else -u


def calibrate_pipettes(rig: Any, estimator: Any, settings: PipetteCalibrationSettings | None = None,
                       progress: Callable[[str], None] | None = None) -> tuple[dict[str, PipetteCalibration], dict]:
    """Both manipulators' [calibration.holding] / [calibration.injection] and a report."""
    settings = settings or PipetteCalibrationSettings()
    hold_px = holding_tip_px(rig, estimator, settings.frames_per_position)
    cam = camera_map(rig.config, hold_px)
    starts = {name: getattr(rig, name).position() for name in ("holding", "injection")}
    try:
        return _calibrate_both(rig, cam, hold_px, settings, progress)
    finally:  # where they were, whatever happened
        for name, position in starts.items():
            getattr(rig, name).move_to(position)


def _calibrate_both(rig: Any, cam: ImageCalibration, hold_px: tuple[float, float],
                    settings: PipetteCalibrationSettings, progress: Callable[[str], None] | None
                    ) -> tuple[dict[str, PipetteCalibration], dict]:
    bring_into_view(rig, cam, settings.margin_px)
    inj_px, inj_background = find_injection_tip(rig, settings)
    if bring_into_view(rig, cam, settings.margin_px, inj_px):  # the rig file's guess was off: found nearer the edge
        inj_px, inj_background = find_injection_tip(rig, settings)
    backgrounds = {"holding": None, "injection": inj_background}
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    out, report = {}, {}
    for name, tip_px in (("holding", hold_px), ("injection", inj_px)):
        shifts = axis_shifts(rig, name, tip_px, cam, settings, progress, backgrounds[name])
        dirs = bench_directions(shifts, cam)
        tip_bench = (*cam.to_bench(*tip_px), 0.0)
        position = getattr(rig, name).position()
        travelled = [sum(position.get(a, 0.0) * dirs[a][i] for a in AXES) for i in range(3)]
        origin = [float(t - m) for t, m in zip(tip_bench, travelled)]
        out[name] = PipetteCalibration(origin_um=origin, x_axis=dirs["x"], y_axis=dirs["y"], z_axis=dirs["z"],
                                       t_axis=dirs["t"], tip_px=[float(tip_px[0]), float(tip_px[1])],
                                       measured_at=stamp)
        report[name] = {"tip_px": list(tip_px), "tip_um": list(tip_bench), "axes_position_um": position,
                        "shift_px_per_um": {a: v.tolist() for a, v in shifts.items()}}
        if progress is not None:
            progress(f"{name}: tip at ({tip_px[0]:.1f}, {tip_px[1]:.1f}) px, origin "
                     f"({origin[0]:.1f}, {origin[1]:.1f}) µm")
    return out, report


def bring_into_view(rig: Any, cam: ImageCalibration, margin_px: float,
                    seen_px: tuple[float, float] | None = None) -> bool:
    """Move the injection tip (X/Y, as the rig file believes they move it) to `margin_px` inside the frame's
    edge when it is nearer the edge or outside (where it was seen, else where the rig file puts it): its
    steps must stay in view. Whether it moved."""
    width, height = rig.config.camera.width_px, rig.config.camera.height_px
    frame = rig.frames["injection"]
    position = rig.injection.position()
    here = frame.to_bench(position)
    x_px, y_px = seen_px if seen_px is not None else cam.to_image(here[0], here[1])
    tx, ty = min(max(x_px, margin_px), width - margin_px), min(max(y_px, margin_px), height - margin_px)
    if (tx, ty) == (x_px, y_px):
        return False
    (ax, ay), (bx, by) = cam.to_bench(x_px, y_px), cam.to_bench(tx, ty)
    now, target = frame.to_axes(here), frame.to_axes((here[0] + bx - ax, here[1] + by - ay, here[2]))
    rig.injection.move_to({**position, **{a: position.get(a, 0.0) + target[a] - now[a] for a in "xy"}})
    return True

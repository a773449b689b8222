"""Refocus on the polar body for the settled final check, then back to the working plane.

Why: a polar body a few degrees above or below the zona's equator sits 1–4 µm out of
the focal plane where the tip works. It still counts as "in focus", so no out-of-plane
search runs, and turning about the optical axis keeps its elevation, so it never comes
into focus; there vision's centre on it scatters (|tangential| median 0.45 µm, p90
1.21 µm at 4–6 µm of defocus against 0.19/0.56 µm in focus). In the default experiment
(seed 1) 11 LQR runs were "reached" with a true final error of 1.0–1.6° that way.

So, on a rig with a focus drive, the final check (settle.py) first sweeps the focus
around the working plane (±`refocus_span_um` in `refocus_coarse_um` steps, then
`refocus_fine_um` steps around the best), scoring the sharpness of a window around the
polar body (orient/vision/sharpness.py), takes its measurement at the sharpest plane,
and returns the focus to the working plane (where the tip and the contact planning work
on the zona's outline) before anything else moves. A rig without a focus drive does the
final check in the working plane, as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from orient.vision.sharpness import window_sharpness

if TYPE_CHECKING:
    from .steps import RunContext


def forget_frames(ctx: "RunContext") -> None:
    """The estimator detects afresh on the next frame: its tracker's last frame was taken at
    another focus, and a track across a focus change carries the old plane's centre along."""
    reset = getattr(ctx.estimator, "reset", None)
    if callable(reset):
        reset()


def can_refocus(ctx: "RunContext") -> bool:
    """The run may refocus: asked for, and the stage controller has a focus drive."""
    return bool(ctx.refocus) and bool(getattr(ctx.rig.stage, "has_focus", False)) and ctx.rig.camera is not None


def _sharpness_at(ctx: "RunContext", z_um: float, at_px: tuple[float, float]) -> float:
    ctx.rig.stage.move_focus_to(z_um)
    frame = ctx.rig.camera.grab()
    return window_sharpness(frame.image, at_px[0], at_px[1], ctx.refocus_window_um / ctx.um_per_px)


def _steps(centre_um: float, span_um: float, step_um: float) -> list[float]:
    n = int(round(span_um / step_um))
    return [centre_um + k * step_um for k in range(-n, n + 1)]


def focus_on(ctx: "RunContext", polar_body_um: tuple[float, float]) -> float:
    """Sweep the focus about the working plane; leave it at the plane where the polar body
    is sharpest (the working plane when the best lies at the sweep's edge: something else).
    Returns the working plane's focus position (µm), to go back to."""
    stage = ctx.rig.stage
    working_um = stage.focus_um()
    at_px = ctx.calibration.to_image(*polar_body_um)
    coarse = _steps(working_um, ctx.refocus_span_um, ctx.refocus_coarse_um)
    scores = {z: _sharpness_at(ctx, z, at_px) for z in coarse}
    best = max(scores, key=scores.get)
    if best in (coarse[0], coarse[-1]):
        best = working_um
    else:
        fine = [z for z in _steps(best, ctx.refocus_coarse_um - ctx.refocus_fine_um, ctx.refocus_fine_um)
                if z not in scores]
        scores.update({z: _sharpness_at(ctx, z, at_px) for z in fine})
        best = max((z for z in scores if abs(z - best) < ctx.refocus_coarse_um), key=scores.get)
    stage.move_focus_to(best)
    ctx.refocus_offsets_um.append(round(best - working_um, 3))
    forget_frames(ctx)
    return working_um


def back_to_working_plane(ctx: "RunContext", working_um: float) -> None:
    """Return the focus to the working plane (the zona's equator, where the tip works)."""
    ctx.rig.stage.move_focus_to(working_um)
    forget_frames(ctx)

"""Refocus on the polar body for the settled final check, then back to the working plane.

Why: a polar body a few degrees above or below the zona's equator sits 1–4 µm out of
the focal plane where the tip works. It still counts as "in focus", so no out-of-plane
search runs, and turning about the optical axis keeps its elevation, so it never comes
into focus; there vision's centre on it scatters (|tangential| median 0.45 µm, p90
1.21 µm at 4–6 µm of defocus against 0.19/0.56 µm in focus). In the default experiment
(seed 1) 11 LQR runs were "reached" with a true final error of 1.0–1.6° that way.

So, on a rig with a focus drive, the final check (settle.py) first finds the plane where
the polar body's traced outline is sharpest (±`refocus.span_um` about the working plane in
`refocus.coarse_um` steps; a best at an edge followed outward until it peaks, at most
`refocus.reach_um` and within the focus limit), then refines it in `refocus.fine_um` steps
scored by the variance of the Laplacian of a window around the polar body
(orient/vision/sharpness.py), takes its measurement there, and returns the focus to the
working plane (where the tip and the contact planning work on the zona's outline) before
anything else moves. A rig without a focus drive does the final check in the working plane.

Measured (seed 1, each trial in its own process): of those 11 LQR runs, 6 ended under 1°
with the first version (a ±5 µm sweep scored by the window alone). Two runs still missed:
7 0 (body 5.9 µm below: the sweep's best was its −5 µm edge, so no refocus; 3.04°) and 9 7
(7.3 µm below; the window's Laplacian rose toward +6 µm, where the body is invisible, from
other structure; 1.74°). Outline-scored and followed outward: 7 0 0.50°, 9 7 0.13°; 15
runs that met the bar still do, and 21 more LQR trials keep their verdicts (12 3 stays at
1.05°: in focus the CNN's centre flips ~6 px along the body between planes, vision's part). A check costs ~0.6 s of bench time (~20 frames the first
time, ~10 later: those sweep only ±0.5 µm about the plane found last); 5 fresh frames
rather than 3 cost ~0.06 s a check.
"""

from __future__ import annotations

from orient.vision.sharpness import outline_sharpness, window_sharpness

from .context import RunContext
from .primitives import focus_limits, forget_frames


def can_refocus(ctx: RunContext) -> bool:
    """The run may refocus: asked for, and the stage controller has a focus drive."""
    return bool(ctx.settings.refocus.enabled) and bool(getattr(ctx.rig.stage, "has_focus", False)) and ctx.rig.camera is not None


def _sharpness_at(ctx: RunContext, z_um: float, at_px: tuple[float, float]) -> float:
    """Focus at `z_um`, one frame, its sharpness around the polar body: through the estimator
    when it measures (a recording logs it, a replay feeds it back), else window_sharpness."""
    ctx.rig.stage.move_focus_to(z_um)
    frame = ctx.rig.camera.grab()
    measure = getattr(ctx.estimator, "sharpness", None) or window_sharpness
    return float(measure(frame.image, at_px[0], at_px[1], ctx.settings.refocus.window_um / ctx.um_per_px))


def _outline_at(ctx: RunContext, z_um: float, at_px: tuple[float, float]) -> float:
    """Focus at `z_um`, one frame, how sharp the polar body's outline is there (the coarse
    measure: vision/sharpness.py), through the estimator when it measures (recording, replay)."""
    ctx.rig.stage.move_focus_to(z_um)
    frame = ctx.rig.camera.grab()
    measure = getattr(ctx.estimator, "outline_sharpness", None) or outline_sharpness
    return float(measure(frame.image, at_px[0], at_px[1], ctx.um_per_px))


def _steps(centre_um: float, span_um: float, step_um: float) -> list[float]:
    n = int(round(span_um / step_um))
    return [centre_um + k * step_um for k in range(-n, n + 1)]


def _sweep(ctx: RunContext, centre_um: float, span_um: float, step_um: float,
           at_px: tuple[float, float], scores: dict[float, float]) -> tuple[float, bool]:
    """Score the planes `centre_um` ± `span_um` in `step_um` steps (into `scores`); (the sharpest,
    whether it lies strictly inside the swept range)."""
    planes = _steps(centre_um, span_um, step_um)
    for z in planes:
        if z not in scores:
            scores[z] = _sharpness_at(ctx, z, at_px)
    best = max(planes, key=scores.get)
    return best, best not in (planes[0], planes[-1])


def _coarse_plane(ctx: RunContext, working_um: float, at_px: tuple[float, float]) -> float | None:
    """The plane (1 µm steps) where the polar body's outline is sharpest, or None.

    ±`refocus.span_um` about the working plane; a best at an edge is followed outward, a plane
    at a time, until one scores lower (the peak bracketed) or `refocus.reach_um` or the focus
    limit is reached (then None: nothing peaks). On seed 1, oocyte 7 trial 0 the body lies
    5.9 µm below the working plane, 9 7's 7.3 µm: the ±5 µm sweep's best was its edge."""
    step = ctx.settings.refocus.coarse_um
    lo_um, hi_um = focus_limits(ctx)
    scores: dict[float, float] = {}
    planes = [z for z in _steps(working_um, ctx.settings.refocus.span_um, step) if lo_um <= z <= hi_um]
    if not planes:
        return None
    for z in planes:
        scores[z] = _outline_at(ctx, z, at_px)
    best = max(planes, key=scores.get)
    while best in (planes[0], planes[-1]):
        side = -1 if best == planes[0] and best != planes[-1] else +1
        nxt = best + side * step
        if abs(nxt - working_um) > ctx.settings.refocus.reach_um + 1e-9 or not lo_um <= nxt <= hi_um:
            return None
        scores[nxt] = _outline_at(ctx, nxt, at_px)
        planes = [nxt] + planes if side < 0 else planes + [nxt]
        if scores[nxt] <= scores[best]:
            return best
        best = nxt
    return best


def focus_on(ctx: RunContext, polar_body_um: tuple[float, float]) -> float:
    """Bring the polar body into focus; returns the working plane's focus position (µm), to go back to.

    A run's first time: the plane where the body's outline is sharpest (`_coarse_plane`), then
    `refocus.fine_um` steps about it scored by the window's Laplacian; when nothing peaks the
    focus stays in the working plane. Later: turning about the optical axis keeps the polar
    body's elevation, so only a fine sweep (±2 fine steps) about the plane found last, the
    whole search again if the best is at its edge.
    """
    stage = ctx.rig.stage
    working_um = stage.focus_um()
    at_px = ctx.state.calibration.to_image(*polar_body_um)
    scores: dict[float, float] = {}
    best, inside = None, False
    if ctx.state.refocus_offsets_um:
        best, inside = _sweep(ctx, working_um + ctx.state.refocus_offsets_um[-1], 2 * ctx.settings.refocus.fine_um,
                              ctx.settings.refocus.fine_um, at_px, scores)
    if not inside:
        coarse = _coarse_plane(ctx, working_um, at_px)
        if coarse is not None:
            best, _ = _sweep(ctx, coarse, ctx.settings.refocus.coarse_um - ctx.settings.refocus.fine_um, ctx.settings.refocus.fine_um,
                             at_px, scores)
        else:
            best = working_um
    stage.move_focus_to(best)
    ctx.state.refocus_offsets_um.append(round(best - working_um, 3))
    forget_frames(ctx)
    return working_um


def back_to_working_plane(ctx: RunContext, working_um: float) -> None:
    """Return the focus to the working plane (the zona's equator, where the tip works)."""
    ctx.rig.stage.move_focus_to(working_um)
    forget_frames(ctx)

"""Before an out-of-plane search: sweep the focus to see which way the polar body is, and turn the short way first.

Why: the search (search.py) turns the oocyte about the in-plane y axis until the polar body comes
into focus. In the working plane it cannot see whether the body is above or below, so it tried
direction −1 first; half the time that is the long way round (seed 1, trial 3 2: elevation −13°,
~150° and 28 s turned, where the short way is ~27°). In the default experiment LQR runs that
started with the body out of focus took a median 28.7 s, those in focus 7.8 s.

With a focus drive the controller can look: the focus steps through the oocyte
(working plane ± `SPAN_UM` in `STEP_UM` steps), each plane detected afresh (the estimator's
tracker forgets the last plane), and the plane where the CNN finds the polar body most surely,
with a neighbouring plane finding it too within `AGREE_UM` in-plane (a lone find is debris or
noise), gives its height z_pb above the working plane and its in-plane offset x_pb from the
zona's centre. A turn with sense σ about y changes every point's X–Z elevation χ = atan2(z, x)
by σ (search.py: −1 grips the 3 o'clock side below the equator and moves down, χ decreasing),
and the body is in focus where χ ∈ {0, π}: turning −1 takes (χ mod π), +1 takes π − (χ mod π).
So −1 is the short way when x_pb·z_pb > 0, else +1; the order changes only when the other way is
`MARGIN_RAD` shorter (seed 1, trials 10 1 and 10 2: bodies near the top, x_pb −7 and −0.3 µm, +1
first, the search stalled both ways or the run ended 92° off). The focus goes back to the working plane
(where the tip and the search work) before anything moves. Nothing found, or no focus drive:
the order is kept.

Measured (seed 1, LQR, each trial in its own process, 20 trials with |elevation| ≥ 10°): the sweep
found the body in 19 (not 14 9: at the top, 40 µm up), each time on the side and at the height the
truth has (z within 4.6 µm, x within 1 µm); it costs 2.2 s of bench time (24 planes). Where it put +1
first (0 1, 0 5, 0 9, 1 3, 3 2, 12 5, 12 9) the runs took a median 17.1 s (37.3 s before), all
within the bar. Where the order stayed, the runs change only by the sweep's delay and frames, which
in a few runs changes the outcome (7 0: 3.0° off, as a plain 2.2 s wait makes it 1.2° off; 10 2: the
search stalled both ways after a loss, "zona radius ambiguous"). Median of the 20: 38.5 → 27.0 s.
In-focus starts run no sweep (0 2, 0 6, 2 1, 3 5 unchanged).

A coarser pass (`RunContext.focus_sweep_coarse_um` 8: every other plane, a find's neighbours added,
`look_coarse`) takes the sweep from 2.23 to a median 1.82 s; off by default: on all 79 out-of-focus
trials of seed 1 two searches failed after it (6 0, 2 4; docs/notes/out_of_focus_time.md).
"""

from __future__ import annotations

import math
from .context import Observation, RunContext
from .primitives import forget_frames, look_at_plane
from .zona3d import MIN_SECTION_FRACTION, Zona3D, fit_ellipsoid

SPAN_UM = 48.0      # the sweep this far each way (the zona's radius is ~40–50 µm; a body at 67° sat 44.7 µm up)
STEP_UM = 4.0       # in steps of this (the CNN finds a body within ~±6 µm of its plane)
AGREE_UM = 6.0      # a neighbouring plane's find this close in-plane: the same object
MARGIN_RAD = math.radians(30.0)   # the other way first only when it is this much shorter
NO_ZONA_PLANES = 2  # this many planes in a row without the zona: the sweep stops (the focus is not where it reads)


def can_sweep(ctx: RunContext) -> bool:
    """The run may sweep: asked for, a camera, and the stage controller has a focus drive."""
    return (ctx.settings.focus_sweep.enabled and getattr(ctx.rig, "camera", None) is not None
            and bool(getattr(getattr(ctx.rig, "stage", None), "has_focus", False)))


def sweep_planes(working_um: float) -> list[float]:
    """The planes to look at, bottom to top (one pass of the drive), the working plane left out (seen)."""
    n = int(round(SPAN_UM / STEP_UM))
    return [working_um + k * STEP_UM for k in range(-n, n + 1) if k != 0]


def look_planes(ctx: RunContext, planes: list[float],
          sections: list | None = None) -> dict[float, tuple[float, tuple[float, float]]] | None:
    """Each plane's fresh detection (`look_at_plane`): {plane: (p, polar body in bench µm)} where the CNN found
    one; None when `NO_ZONA_PLANES` planes in a row show no zona (a drifting focus: the fault injection's
    focus_drift took the plane 100+ µm off, each frame rendered for seconds, and the sweep went on)."""
    finds: dict[float, tuple[float, tuple[float, float]]] = {}
    no_zona = 0
    for z in planes:
        no_zona = no_zona + 1 if look_at_plane(ctx, z, finds, sections).ellipse is None else 0
        if no_zona >= NO_ZONA_PLANES:
            return None
    return finds


def fine_index(working_um: float, z_um: float) -> int:
    """A plane's index k on the sweep's grid (z = working + k·`STEP_UM`)."""
    return int(round((z_um - working_um) / STEP_UM))


def coarse_planes(working_um: float, coarse_um: float) -> list[float]:
    """The coarse pass's planes, bottom to top: every m-th plane of `sweep_planes` (m = coarse / `STEP_UM`),
    starting next to the working plane (±`STEP_UM`, ±(1 + m)·`STEP_UM`, ...), so that every plane of the
    fine grid is within (m / 2)·`STEP_UM` of one of them; m ≤ 1: all of `sweep_planes`."""
    m = max(1, int(round(coarse_um / STEP_UM)))
    if m == 1:
        return sweep_planes(working_um)
    n = int(round(SPAN_UM / STEP_UM))
    ks = [k for k in range(-n, n + 1) if k != 0 and (abs(k) - 1) % m == 0]
    top = max(ks)
    if n - top > m // 2:        # the outermost planes farther than half a coarse step from one: add them
        ks = sorted(set(ks) | {n, -n})
    return [working_um + k * STEP_UM for k in ks]


def look_coarse(ctx: RunContext, working_um: float, coarse_um: float, fill_p: float,
                 sections: list | None = None,
                 stop_early: bool = False) -> dict[float, tuple[float, tuple[float, float]]] | None:
    """The sweep in `coarse_um` steps (`coarse_planes`), each plane whose CNN finds the polar body, or
    shows a hint of it (p ≥ `fill_p`), followed by its two fine-grid neighbours (the confirming plane
    `best_find` needs: the CNN finds a body within ~±6 µm of its plane, so a body a coarse plane finds is
    within `STEP_UM` of one of them). Returns as `look_planes` (the finds, None on `NO_ZONA_PLANES` planes in a row
    without the zona; the sections appended).

    Why: each plane costs a focus move, accelerated from rest and stopped (2·√(d/a): 0.073 s for 4 µm
    at the drive's 3000 µm/s², 0.103 s for 8 µm), and the sweep's 24 planes were ~2.2 s of an out-of-focus
    run; the zona's fit (zona3d.py) needs sections spanning the height, not every 4 µm.
    `stop_early`: once a find is confirmed (`best_find`), the pass stops at the first plane above the
    working plane whose section is too small for the fit (`zona3d.usable_sections`): the planes beyond
    serve only to find the body."""
    n = int(round(SPAN_UM / STEP_UM))
    finds: dict[float, tuple[float, tuple[float, float]]] = {}
    seen: set[int] = set()
    no_zona = 0

    def visit(k: int) -> bool:
        """Look at plane k (`look_at_plane`); False when the zona has been missing `NO_ZONA_PLANES` planes in a row."""
        nonlocal no_zona
        seen.add(k)
        no_zona = no_zona + 1 if look_at_plane(ctx, working_um + k * STEP_UM, finds, sections).ellipse is None else 0
        return no_zona < NO_ZONA_PLANES

    for z in coarse_planes(working_um, coarse_um):
        k = fine_index(working_um, z)
        if k in seen:
            continue
        if not visit(k):
            return None
        o = ctx.state.observation
        p = o.polar_body_p if o is not None else None
        if z in finds or (p is not None and p >= fill_p):
            for nk in (k - 1, k + 1):
                if nk != 0 and abs(nk) <= n and nk not in seen and not visit(nk):
                    return None
        if stop_early and k > 0 and sections and o is not None and o.ellipse is not None \
                and o.ellipse.semi_minor_um < MIN_SECTION_FRACTION * max(el.semi_minor_um for _, el in sections) \
                and best_find(finds) is not None:
            break
    return finds


def best_find(finds: dict[float, tuple[float, tuple[float, float]]], step_um: float = STEP_UM,
              agree_um: float = AGREE_UM) -> tuple[float, tuple[float, float], float] | None:
    """(plane, polar body in bench µm, p) of the surest find that a neighbouring plane confirms; None if none."""
    def confirmed(z: float) -> bool:
        x, y = finds[z][1]
        for nz in (z - step_um, z + step_um):
            for fz, (_, (fx, fy)) in finds.items():
                if abs(fz - nz) < 1e-6 and math.hypot(fx - x, fy - y) <= agree_um:
                    return True
        return False

    ok = [z for z in finds if confirmed(z)]
    if not ok:
        return None
    z = max(ok, key=lambda q: finds[q][0])
    return z, finds[z][1], finds[z][0]


def turn_to_plane_rad(x_pb_um: float, z_pb_um: float) -> dict[int, float]:
    """The turn about y each way (search.py's sense: −1 turns χ down) that brings a point at (x, z)
    about the centre to z = 0 (χ → 0 or π)."""
    chi = math.atan2(z_pb_um, x_pb_um) % math.pi
    return {-1: chi, +1: math.pi - chi}


def short_way_first(x_pb_um: float, z_pb_um: float) -> int:
    """The way about y that brings a point at (x, z) about the centre to z = 0 through the smaller turn."""
    turn = turn_to_plane_rad(x_pb_um, z_pb_um)
    return -1 if turn[-1] <= turn[+1] else +1


def first_way(x_pb_um: float, z_pb_um: float, default: int) -> int:
    """The short way, unless it saves less than `MARGIN_RAD` over `default` (a body near the vertical:
    little to gain, and the sign of x_pb uncertain): then `default`."""
    turn, short = turn_to_plane_rad(x_pb_um, z_pb_um), short_way_first(x_pb_um, z_pb_um)
    return short if turn[default] - turn[short] >= MARGIN_RAD else default


def sweep(ctx: RunContext, coarse: bool = True,
          default_way: int | None = None) -> tuple[dict, Zona3D | None, tuple[float, float, float] | None]:
    """Look at the planes about the working plane and come back to it, the working plane's view kept.

    Returns what it found as `ctx.state.search.focus_sweep_result` keeps it (with `first_way`, the way to turn first
    against `default_way`, when that is given), the spheroid fitted to the zona's sections at the planes
    (zona3d.py; None when the zona went out of view), and the polar body's (x about the zona's centre,
    z above the working plane, the CNN's p), or None. `coarse`: the coarse pass where
    `focus_sweep.coarse_um` asks for it (else every plane)."""
    obs = ctx.state.observation
    stage = ctx.rig.stage
    working_um = stage.focus_um()
    last_error, t0 = ctx.state.last_error_rad, ctx.clock.now()
    sections = [(working_um, obs.ellipse)]
    try:
        coarse_um = float(ctx.settings.focus_sweep.coarse_um or STEP_UM) if coarse else STEP_UM
        if coarse_um > STEP_UM:
            finds = look_coarse(ctx, working_um, coarse_um, float(ctx.settings.focus_sweep.fill_p), sections,
                                 bool(ctx.settings.focus_sweep.stop_early))
        else:
            finds = look_planes(ctx, sweep_planes(working_um), sections)
    finally:
        stage.move_focus_to(working_um)
        forget_frames(ctx)
        ctx.state.observation, ctx.state.last_error_rad = obs, last_error    # the working plane's view, as before
    fit = fit_ellipsoid([(z - working_um, el) for z, el in sections]) if finds is not None else None
    best, took_s = (None if finds is None else best_find(finds)), round(ctx.clock.now() - t0, 3)
    shape = None if fit is None else {"u": [round(v, 4) for v in fit.u], "a_um": round(fit.a_um, 2),
                                      "b_um": round(fit.b_um, 2), "rms_um": round(fit.rms_um, 3),
                                      "planes": fit.planes}
    if best is None:
        return ({"found": False, "finds": None if finds is None else len(finds), "time_s": took_s, "zona3d": shape},
                fit, None)
    z, (px, _), p = best
    x_pb, z_pb = px - obs.ellipse.centre_x_um, z - working_um
    way = {} if default_way is None else {"first_way": first_way(x_pb, z_pb, default_way)}
    return ({"found": True, "z_pb_um": round(z_pb, 3), "x_pb_um": round(x_pb, 3), "p": round(p, 3), **way,
             "turn_deg": {w: round(math.degrees(a), 1) for w, a in turn_to_plane_rad(x_pb, z_pb).items()},
             "time_s": took_s, "zona3d": shape}, fit, (x_pb, z_pb, p))


def order_search_directions(ctx: RunContext) -> None:
    """Sweep the focus (on a rig with a focus drive) and put the short way first in `ctx.state.search.directions`.

    Only before a run's first search (no find yet: a lost body's later searches start the way that
    found it, search.search_entries). Records what it found in `ctx.state.search.focus_sweep_result`."""
    obs = ctx.state.observation
    if obs is None or obs.ellipse is None or ctx.state.search.found_way != 0 or not can_sweep(ctx):
        return
    ctx.state.search.focus_sweep_result, ctx.state.search.zona3d, _ = sweep(ctx, default_way=ctx.state.search.directions[0])
    first = ctx.state.search.focus_sweep_result.get("first_way")
    if first is not None:
        ctx.state.search.directions = (first,) + tuple(d for d in ctx.state.search.directions if d != first)

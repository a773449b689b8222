"""Out-of-plane search: turn the oocyte about the in-plane y axis until vision finds the polar body.

No polar body passes the CNN's threshold: it is above or below the focal plane. A turn
about the y axis (through the centre, in the focal plane) carries every point of the
oocyte round a circle in an X–Z plane, and that circle crosses the focal plane twice
(unless the point is on the axis), so within 180° either way the polar body comes into
focus. The tip works in the X–Z plane through the zona centre (y = centre y): for
direction −1 it grips the 3 o'clock side below the equator and moves down (elevation χ
from −χ0 towards −90°), for +1 above the equator and moves up. Closed loop, safe:

1. The X–Z section is not seen, so it is inferred: the zona is a prolate spheroid (a, b, b).
   Its central in-plane section always has semi-minor b, and semi-major
   a' = 1/√(cos²φ/a² + sin²φ/b²), with φ the elevation of the long axis u; the in-plane
   angle of a' is u's azimuth (`ZonaShape`, `axis_candidates`). a is bounded from the first
   search's first frame (the axis starts within `zona_model.tilt_max_rad` of the plane; kept in
   `ctx.state.search.shape` for later searches, which start with the axis turned); only the sign
   of u_z is not seen. The radius of the zona along the tip's X–Z direction follows for both signs;
   the tip goes `depth` inside the LARGER one (`surface_bounds`), so the true indentation
   never exceeds the depth (≤ `search.ceiling_um`), whatever the sign. Where the focus sweep before
   the first search (focus_search.py) fitted a spheroid to the zona's sections at its planes
   (zona3d.py: their centres shift with height with the sign of u_x·u_z), the first search starts
   with a within `zona_model.sweep_a_tol_um` and the axis's X–Z angle ψ within `zona_model.sweep_psi_tol_rad`
   of that fit (`use_sweep_shape`): the sign is known from the start where |ψ| exceeds the tolerance
   (5 3: its first cycle starts at the planned start and turns the oocyte 14°; without the fit 11 steps
   later, where the two radii agree, and 5°).
2. The sign is learnt as soon as the oocyte turns: turning with sense σ changes
   cos²φ = u_x² + u_y² by −2σ·u_x·u_z·Δβ, so a' growing means sign(u_x u_z) = −σ
   (`AxisTracker`). Once known, the two bounds close and the depth is the true one.
   Where a' is flat (the axis near the plane or near the vertical) the sign may flip unseen,
   and `AxisTracker` forgets it; `TurnTracker` keeps the axis's X–Z angle as the set of
   angles the frames allow (a turn only with σ, no faster than the tip, none for an axis that
   puts the zona off the tip), which follows the axis through the vertical. The tip's bound
   is the tighter of the two. A cycle at the ceiling that did not turn the oocyte, though a
   shallower indentation did before (+ `search.contact_margin_um`), rules out the angles that
   put the zona that far round the tip (`TurnTracker.rule_out_short`): the search misses no
   longer stall there with the tip short of the zona (seed 27: 25 idle cycles). Where a cycle's
   start is still ambiguous, the surface is looked at with the focus at the tip's height
   (surface_focus.py, `zona_model.surface_by_focus`): the angles whose least radius there lies beyond
   the section seen + `zona_model.surface_tol_um` are not the truth (`TurnTracker.within_surface`; 1 4
   of seed 1, a later search whose way down stalled short of the zona, 42 s and a fault → 32 s).
   The set can lose the truth where a turn goes unseen (campaign 9 3 at ff70b43: 6.68 µm true); a guard
   at the largest radius any axis allows cost 7 of 150 runs (docs/notes/search_overindentation.md).
3. Contact evidence: the in-plane section (a', its centre) changes once the oocyte turns.
   The depth starts at eq. (6)'s d for an out-of-plane turn (net weight included) times
   `search.gain` (later cycles: where the oocyte first turned) and deepens by
   `search.deepen_um` per step without evidence, never past the ceiling. With the sign
   unknown and the two bounds far apart, `search.probe_steps` at the ceiling without
   evidence, where half the tip's travel would have shown (`visible_change_um`), mean the tip is short of the zona (the truth is the smaller radius): the
   search turns the other way, where the same ambiguity puts the zona at the
   larger radius (r(χ, s) = r(−χ, −s)), so there the tip is in contact.
   Where the two radii differ, a cycle starts past the planned start where they agree best
   (`least_ambiguous_start`), so that the tip grips whichever is true.
4. After each step a frame is grabbed (once the oocyte follows the tip, one step in
   `search_motion.frame_every` unless the CNN's p shows a hint: `frame_needed`), after `search_motion.settle_s` for the
   oocyte to catch up with the tip (it lags a moving tip); steps without a frame wait
   `search_motion.step_settle_s` (0: the settle was ~12 s of a 28 s run, 5 3); a find is centred: the
   search keeps turning while the CNN's p rises (up to `search_centring.steps`, `search_centring.extra_steps`
   past `search_centring.p`), so that the polar body is handed over in focus, not at the edge of
   detection (a fall of p is past focus, `past_focus`); then it retracts in the X–Z plane and comes back to z = 0.
   A cycle that did not find it ends radially out at r_out (`back_off`) and the next one starts round the arc
   at r_out from there (`round_to`), not through the focal plane (~1 s a cycle). A frame that showed it and,
   out of contact, no longer does, goes on from there: every move to a setpoint keeps clear of the
   zona (`clear_waypoints_xz`).
5. Ways and budgets (`search_entries`): one way, kept to, brings the polar body into focus within
   180° (its circle about y crosses the focal plane), so each way gets the whole turn: counted as
   planned (`search.turns_rad`; a slipping turn counts too) and as measured (`TurnTracker.turned_rad`,
   done past `search.turn_max_rad`). A polar body lost after a find is near the plane: first
   `search.lost_turn_rad` the way that found it, then the other way, then that way again. Cycles not
   seen turning where the radius is ambiguous are not counted, but `search.idle_cycles` of them in a
   row turn the search the other way, and when both ways stall it ends (it burnt 26-29 identical
   cycles, 100+ s, before), unless the focus, swept again there (`search.resweeps` times a run), fits the
   zona's spheroid at this pose and finds the body's height: then the ways start again, the short one first
   (`sweep_again`; 9 8 of seed 1 faulted so in every experiment); each cycle ends before the grip goes (χ ≤ 90° − λ − `search.grip_margin_rad`);
   `search.max_cycles` and `search.max_s` (less what earlier searches of the run used of
   `search.total_max_s`) bound it; a search that never finds it faults with the reason. A frame
   without a zona (an odd section, the pipette over it) takes the tip out of contact and looks again
   (`search.zona_retries`) before it faults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from orient.model.geometry import Ellipse
from orient.planning import choose_start
from orient.planning.path import PlanningError

from .context import Observation, OrchestratorError, RunContext
from .focus_search import can_sweep, short_way_first, sweep
from .primitives import command_tip, current_tip_um, keep_suction, observe
from .surface_focus import surface_point
from .zona_model import AxisTracker, TurnTracker, Vec3, ZonaShape, surface_bounds, visible_change_um, xz_section



def least_ambiguous_start(bounds: "Callable[[float], tuple[float, float]]", chi0_rad: float, chi_max_rad: float,
                          step_rad: float, ambiguous_um: float, span_steps: int = 15) -> int:
    """Steps past the planned start where the possible zona radii agree best over the next `span_steps`
    (0 when they agree there already): where the tip is deep enough to grip whichever is true."""
    direction = 1 if chi0_rad >= 0 else -1

    def spread(k: int) -> float:
        chis = [chi0_rad + direction * (k + j) * step_rad for j in range(0, span_steps, 3)]
        return sum(hi - lo for lo, hi in (bounds(c) for c in chis)) / len(chis)

    if spread(0) <= ambiguous_um:
        return 0
    last = int((chi_max_rad - abs(chi0_rad)) / step_rad) - span_steps
    if last <= 0:
        return 0
    return min(range(0, last + 1), key=lambda k: (spread(k), k))


def clear_waypoints_xz(start_xz_um: tuple[float, float], end_xz_um: tuple[float, float], r_out_um: float,
                       arc_step_rad: float = math.radians(10.0),
                       tol_um: float = 0.05, lateral_max_um: float = 3.0) -> list[tuple[float, float]]:
    """Points (x, z from the zona centre, µm) the tip goes through from `start` to `end` (last), so that no
    move comes closer to the centre than the nearer end of it: the move itself, if its chord keeps clear
    and it is nearly radial (at most `lateral_max_um` across: a search step of 1° is ~1 µm); else
    radially out to `r_out_um`, round an arc there, radially in. A straight move between two points near the zona that are far apart in χ cuts
    through it (seed 5 of out_of_focus.toml: from 3 o'clock at r_out to χ = −63° at the setpoint, 6.2 µm
    deep, after a found-then-lost frame). So does a move whose chord keeps clear: the manipulator's axes
    run each at its own speed, not along the chord (both together, then the longer alone), so a long move
    across χ cuts the corner (experiment seed 1, trial 11 6: from 3 o'clock at 77 µm to χ = −38°, 2.2 µm
    deep at the setpoint, 5.6 µm on the way). A radial move's corner lies outside its end."""
    (x0, z0), (x1, z1) = start_xz_um, end_xz_um
    dx, dz = x1 - x0, z1 - z0
    n2 = dx * dx + dz * dz
    t = 0.0 if n2 == 0 else min(max(-(x0 * dx + z0 * dz) / n2, 0.0), 1.0)
    nearest = math.hypot(x0 + t * dx, z0 + t * dz)
    r0, r1 = math.hypot(x0, z0), math.hypot(x1, z1)
    lateral = abs(x0 * z1 - z0 * x1) / max(r0, r1, 1e-9)     # how far across the radial line the move goes
    if nearest >= min(r0, r1) - tol_um and lateral <= lateral_max_um:
        return [end_xz_um]
    r = max(r_out_um, math.hypot(x0, z0), math.hypot(x1, z1))
    a0, a1 = math.atan2(z0, x0), math.atan2(z1, x1)
    span = math.remainder(a1 - a0, 2.0 * math.pi)
    n = max(1, int(math.ceil(abs(span) / arc_step_rad)))
    arc = [(r * math.cos(a0 + span * j / n), r * math.sin(a0 + span * j / n)) for j in range(0, n + 1)]
    return arc + [end_xz_um]


def _changed_um(a: Ellipse, b: Ellipse) -> float:
    """How far the in-plane section moved between two frames: semi-axes and centre (µm)."""
    return max(abs(a.semi_major_um - b.semi_major_um), abs(a.centre_x_um - b.centre_x_um),
               abs(a.centre_y_um - b.centre_y_um))


def past_focus(p: float, best_p: float, pb_um: tuple[float, float] | None, best_pb_um: tuple[float, float] | None,
               drop: float) -> bool:
    """Whether a find being centred has turned past focus: the CNN's p fell `drop` below its best on a frame that
    shows the polar body (p is noisy at the edge of focus, 0.4-0.9 frame to frame at one pose; asking also that the
    polar body moved since that best frame missed a turn through focus: docs/notes/search_speed.md)."""
    return p < best_p - drop and pb_um is not None and best_pb_um is not None


def frame_needed(k: int, steps: int, centring: bool, last_p: float, every: int, hint_p: float) -> bool:
    """Whether step `k` of a search cycle (of `steps`) needs a frame. Each frame costs a render and vision
    (most of the search's wall time, ~0.15 s a frame against ~0.02 s for the step's moves); while the
    CNN's last p shows no hint of the polar body, one step in `every` is enough (it stays in the CNN's
    range for 10+ steps as it crosses; the depth deepens per step between frames, as it would have).
    Every step while a find is centred, when the CNN sees a hint, and at the cycle's end."""
    return centring or last_p >= hint_p or k >= steps or k % max(every, 1) == 0


def return_radius_um(ctx: RunContext, a_hi_um: float, clearance_um: float) -> float:
    """The radius (from the zona's centre, X–Z plane) a search cycle's end backs off to and the arc to the next
    start runs at: `search_motion.return_clearance_um` outside the largest semi-major the zona can have (no axis puts
    the zona further out along any direction), else the planning clearance (15 µm: the tip's way out, round the
    arc and in again was ~0.65 s of a ~2.9 s cycle, 10 8)."""
    c = ctx.settings.search_motion.return_clearance_um
    return a_hi_um + (c if c > 0 else clearance_um)


def search_entries(ctx: RunContext) -> list[list]:
    """The ways to turn, in order, each [way, planned budget, planned so far, measured so far].

    One way, kept to, brings the polar body into focus within 180° (its circle about y crosses the
    focal plane); turning back costs the way out again, so each way gets the whole turn. A polar body
    lost after a find is near the focal plane: first a short turn the way that found it, then the
    other way (back through the start), then that way again."""
    ways = [[d, b, 0.0, 0.0] for d, b in zip(ctx.state.search.directions, ctx.settings.search.turns_rad)]
    last = ctx.state.search.found_way
    if last in (-1, 1):
        ways = [[last, ctx.settings.search.lost_turn_rad, 0.0, 0.0]] + sorted(ways, key=lambda w: w[0] == last)
    return ways


def use_sweep_shape(ctx: RunContext, shape: ZonaShape, tracker: TurnTracker) -> bool:
    """Narrow a and the long axis's X–Z angle ψ to what the focus sweep's sections measured (zona3d.py), so
    that the tip's bound is the true radius, not the larger of the two signs of u_z (at 2f4b6d4 5 3's first three
    cycles went to the ceiling short of the zona). Only before the oocyte has turned (the first search) and for a
    fit `Zona3D.usable`. The set still widens as the tip turns where a' cannot show a turn (axis near the plane)."""
    fit = ctx.state.search.zona3d
    if not ctx.settings.zona_model.sweep_shape or fit is None or not fit.usable(ctx.settings.zona_model.sweep_max_rms_um):
        return False
    shape.narrow(fit.a_um, ctx.settings.zona_model.sweep_a_tol_um)
    return tracker.restrict(fit.psi_rad, ctx.settings.zona_model.sweep_psi_tol_rad)


# --- the tip's paths: pure waypoint functions (bench µm; the X–Z plane through the zona's centre) ---------------


def back_off_point(centre_um: tuple[float, float], tip_um: Vec3, r_to_um: float) -> Vec3:
    """Out of contact radially in the X–Z plane, at least to `r_to_um` from the centre."""
    cx, cy = centre_um
    dx, dz = tip_um[0] - cx, tip_um[2]
    r = math.hypot(dx, dz) or 1.0
    return (cx + dx / r * max(r, r_to_um), cy, dz / r * max(r, r_to_um))


def leave_path(centre_um: tuple[float, float], tip_um: Vec3, r_out_um: float) -> list[Vec3]:
    """Out of contact in the X–Z plane, then back to the focal plane outside the zona."""
    out = back_off_point(centre_um, tip_um, r_out_um)
    x = max(out[0], centre_um[0] + r_out_um)
    return [out, (x, out[1], out[2]), (x, out[1], 0.0)]


def round_path(centre_um: tuple[float, float], tip_um: Vec3, chi_rad: float, r_back_um: float,
               round_y_um: float) -> list[Vec3] | None:
    """From a cycle's end (out of the focal plane, at r_back in the X–Z plane) round the arc to χ, not back
    through the focal plane and down again (~1 s a cycle); None when the tip is not there."""
    cx, cy = centre_um
    dx, dz = tip_um[0] - cx, tip_um[2]
    if abs(dz) < 1e-6 or abs(tip_um[1] - cy) > round_y_um or math.hypot(dx, dz) < r_back_um - 0.5:
        return None
    end = (r_back_um * math.cos(chi_rad), r_back_um * math.sin(chi_rad))
    return [(cx + wx, cy, wz) for wx, wz in clear_waypoints_xz((dx, dz), end, r_back_um)
            if math.hypot(wx - dx, wz - dz) > 0.05]


def approach_path(centre_um: tuple[float, float], tip_um: Vec3, chi_rad: float, r_out_um: float) -> list[Vec3]:
    """From outside at χ = 0 round an arc at r_out to χ, clear of the zona (a tip in the focal plane elsewhere
    first rounds to 3 o'clock, one out of it comes back to the plane outside the zona)."""
    cx, cy = centre_um
    path: list[Vec3] = []
    tip = tip_um
    if abs(tip[1] - cy) > 1e-6 and abs(tip[2]) < 1e-6:    # in the focal plane elsewhere: round to 3 o'clock
        psi = math.atan2(tip[1] - cy, tip[0] - cx)
        r = max(math.hypot(tip[0] - cx, tip[1] - cy), r_out_um)
        path.append((cx + r * math.cos(psi), cy + r * math.sin(psi), 0.0))
        n = max(1, int(math.ceil(abs(psi) / math.radians(10.0))))
        path += [(cx + r * math.cos(psi * j / n), cy + r * math.sin(psi * j / n), 0.0) for j in range(n - 1, -1, -1)]
        tip = path[-1]
    if abs(tip[2]) > 1e-6 or tip[0] < cx + r_out_um - 1e-6:
        path += [(max(tip[0], cx + r_out_um), cy, tip[2]), (max(tip[0], cx + r_out_um), cy, 0.0)]
    n = max(1, int(math.ceil(abs(chi_rad) / math.radians(10.0))))
    path += [(cx + r_out_um * math.cos(chi_rad * i / n), cy, r_out_um * math.sin(chi_rad * i / n))
             for i in range(1, n + 1)]
    return path


def press_path(centre_um: tuple[float, float], tip_um: Vec3, chi_rad: float, r_tip_um: float,
               r_out_um: float) -> list[Vec3]:
    """To the search step's setpoint at r_tip along χ, clear of the zona from wherever the tip is (last: it)."""
    cx, cy = centre_um
    target_xz = (r_tip_um * math.cos(chi_rad), r_tip_um * math.sin(chi_rad))
    via = clear_waypoints_xz((tip_um[0] - cx, tip_um[2]), target_xz, r_out_um)[:-1]
    return [(cx + wx, cy, wz) for wx, wz in via] + [(cx + r_tip_um * math.cos(chi_rad), cy, r_tip_um * math.sin(chi_rad))]


# --- the search, step by step ----------------------------------------------------------------------------------


@dataclass
class SearchCycle:
    """One search cycle's own state: its plan, where it started, and what its steps have seen."""

    direction: int
    plan: object
    section: Ellipse
    chi0_rad: float
    offset: int
    steps: int
    first: Ellipse                    # the zona's section at the cycle's start
    el_now: Ellipse                   # ... and in its last frame
    turned_before_rad: float
    extra_um: float = 0.0             # deeper than the start depth by this (no evidence yet)
    turning: bool = False
    k_done: int = 0
    at_ceiling: int = 0
    probes: list = field(default_factory=list)   # (χ, r_tip) at the ceiling without the oocyte turning
    r_lo_um: float = 0.0
    r_hi_um: float = 0.0
    aborted: bool = False
    k_frame: int = -1                 # the step of the last frame
    last_p: float = 0.0               # the CNN's p on it


class OutOfPlaneSearch:
    """The search as the method's steps: choose the next way (`run`), plan the cycle (`plan_cycle`), step
    (`step`), end the cycle (`end_cycle`); the zona's model (`ZonaShape`, `AxisTracker`, `TurnTracker`) is
    read through `tracker` and `signs`; an observer with `on_search_frame(t_s, payload)` is told each frame's
    model (`model_payload`), so a study follows it without patching the classes."""

    def __init__(self, ctx: RunContext, max_s: float | None = None) -> None:
        obs = ctx.state.observation
        if obs is None or obs.ellipse is None:
            raise OrchestratorError("out-of-plane search without a zona")
        self.ctx, s = ctx, ctx.settings
        self.search_s, self.motion, self.centring, self.model = s.search, s.search_motion, s.search_centring, s.zona_model
        el = self.el = obs.ellipse
        ctx.state.turn_check.anchor = None     # the turn check across cycles starts again after the search
        first_search = ctx.state.search.shape is None
        if first_search:   # from the first search's first frame: later ones start with the axis turned
            ctx.state.search.shape = ZonaShape.from_first_section(el, self.model.tilt_max_rad)
        self.shape = ctx.state.search.shape
        self.shape.update(el)
        self.signs = AxisTracker(el, self.search_s.evidence_um, self.model.tilt_max_rad)
        self.tracker = TurnTracker(el, self.shape, self.model.section_tol_um,
                                   self.model.tilt_max_rad if first_search else math.pi / 2)
        if first_search:
            use_sweep_shape(ctx, self.shape, self.tracker)
        self.ceiling_um = min(self.search_s.ceiling_um, ctx.params.limits.ceiling_um)
        self.clearance_um = ctx.params.planning.clearance_um
        self.t_start = ctx.clock.now()
        self.budget_s = self.search_s.max_s if max_s is None else max_s
        self.entries = search_entries(ctx)     # [way, budget (planned), planned so far, measured so far]
        self.idle: dict[int, int] = {}         # cycles in a row, per way, not seen turning where the radius is ambiguous
        self.ruled: dict[int, int] = {}        # cycles in a row, per way, that ruled zona radii out
        self.best_p: float | None = None       # centring a find: the CNN's best p since (it goes on over cycles)
        self.best_pb_um: tuple[float, float] | None = None   # ... and where the polar body was on that frame
        self.centre_left = 0
        self.learnt_depth_um: float | None = None   # the depth at which the oocyte first turned: later cycles start there
        self.learnt_way = 0                    # the way it turned then (up costs the net weight, down gains it)
        self.chi_max_rad = math.pi / 2 - ctx.params.pipettes.tip_half_apex_angle_rad - self.search_s.grip_margin_rad
        self.notes: list[str] = []
        self.cycles = 0

    # radii and moves ---------------------------------------------------------------------------------------------

    def r_out(self) -> float:
        return self.shape.a_hi_um + self.clearance_um

    def r_back(self) -> float:
        """Where a cycle's end backs off to and the arc to the next start runs (`return_radius_um`)."""
        return return_radius_um(self.ctx, self.shape.a_hi_um, self.clearance_um)

    def zona_centre(self) -> tuple[float, float]:
        """The zona's centre in the last frame that showed it (else the search's first)."""
        o = self.ctx.state.observation
        return o.ellipse.centre_um if o and o.ellipse else self.el.centre_um

    def go(self, path: list[Vec3]) -> None:
        for point in path:
            command_tip(self.ctx, point)

    def back_off(self, radius_um: float) -> None:
        """Out of contact radially to `radius_um` (the end of a cycle: the next one starts from here)."""
        self.go([back_off_point(self.zona_centre(), current_tip_um(self.ctx), radius_um)])

    def leave(self) -> None:
        self.go(leave_path(self.zona_centre(), current_tip_um(self.ctx), self.r_out()))

    def approach(self, centre: tuple[float, float], chi_rad: float) -> None:
        """To the cycle's start at χ: round from a cycle's end (`round_path`), else from outside (`approach_path`)."""
        tip = current_tip_um(self.ctx)
        path = (round_path(centre, tip, chi_rad, self.r_back(), self.motion.round_y_um)
                if self.motion.round_between_cycles else None)
        self.go(path if path is not None else approach_path(centre, tip, chi_rad, self.r_out()))

    def model_payload(self, cyc: SearchCycle, k: int, chi_rad: float, r_tip_um: float) -> dict:
        """What the search believes after a frame: the shape's bounds, the sign, the axis angles left, the tip."""
        psi = self.tracker.psi[self.tracker.alive]
        return {"cycle": self.cycles, "way": cyc.direction, "step": k, "chi_rad": float(chi_rad),
                "r_tip_um": float(r_tip_um), "a_lo_um": float(self.shape.a_lo_um), "a_hi_um": float(self.shape.a_hi_um),
                "b_um": float(self.shape.b_um), "sign": self.signs.sign, "turning": cyc.turning,
                "psi_min_rad": float(psi.min()), "psi_max_rad": float(psi.max()), "psi_count": int(psi.size),
                "turned_rad": float(self.tracker.turned_rad), "bounds_um": [cyc.r_lo_um, cyc.r_hi_um],
                "worst_um": surface_bounds(cyc.el_now, self.shape, chi_rad, None)[1]}   # any axis: studies

    # looking -----------------------------------------------------------------------------------------------------

    def found(self, direction: int) -> str:
        self.ctx.state.search.found_way = direction
        return "found"

    def found_at_rest(self, o: Observation) -> bool:
        if o.orientation_rad is None:
            return False
        self.leave()
        return observe(self.ctx).orientation_rad is not None

    def look_again(self) -> Observation:
        """No zona in a frame (an odd section, the pipette over it): out of contact, a few more frames."""
        self.leave()
        for _ in range(self.search_s.zona_retries):
            o = observe(self.ctx)
            if o.ellipse is not None:
                return o
        raise OrchestratorError("vision: no zona in view during the out-of-plane search")

    def centred(self, o: Observation) -> bool:
        """A find: keep turning while the CNN grows surer (the polar body nears the focal plane), so that it is
        handed over well in focus, not at the edge of detection (0 9: found at 7 µm, lost, 4 times)."""
        seen = o.orientation_rad is not None
        p = o.polar_body_p if o.polar_body_p is not None else 0.0
        if self.best_p is None:
            self.best_p, self.best_pb_um, self.centre_left = p, o.polar_body_um, self.centring.steps
            done = self.centre_left <= 0
        else:
            self.centre_left -= 1
            done = (not seen or self.centre_left <= 0
                    or past_focus(p, self.best_p, o.polar_body_um, self.best_pb_um, self.centring.drop))
            if p >= self.best_p:
                self.best_p, self.best_pb_um = p, o.polar_body_um
        if p >= self.centring.p:     # sure: the CNN is from 5-6 µm of defocus; a few steps more
            self.centre_left = min(self.centre_left, self.centring.extra_steps)
            done = done or self.centre_left <= 0
        return done

    # the cycle -----------------------------------------------------------------------------------------------

    def plan_cycle(self, direction: int, budget_rad: float, done_rad: float, o: Observation) -> SearchCycle:
        """A cycle from the frame at rest: its start where the possible radii agree best (`least_ambiguous_start`),
        the tip round to it, the surface looked at where the start is still ambiguous (surface_focus.py)."""
        ctx, shape, tracker = self.ctx, self.shape, self.tracker
        el_now = o.ellipse
        shape.update(el_now)
        tracker.update(el_now, shape, direction, 0.0)
        section = xz_section(el_now)
        try:
            plan = choose_start(section, ctx.params, direction, True)
        except PlanningError as exc:
            raise OrchestratorError(f"out-of-plane search: {exc}") from exc
        self.cycles += 1
        keep_suction(ctx)
        turned_before = tracker.turned_rad
        chi0 = direction * plan.start_polar_angle_rad        # X–Z elevation of the start (bench)
        offset = least_ambiguous_start(lambda c: tracker.bounds(el_now, shape, c, self.signs.sign), chi0,
                                       self.chi_max_rad, plan.step_rad, self.search_s.ambiguity_um,
                                       self.search_s.min_cycle_steps)
        chi0 += direction * offset * plan.step_rad
        self.approach(el_now.centre_um, chi0)
        if self.model.surface_by_focus:
            self.look_at_surface(direction, el_now, chi0)
        steps = min(plan.max_steps - offset, max(self.search_s.min_cycle_steps,
                                                 int(math.ceil((budget_rad - done_rad) / plan.step_rad))))
        return SearchCycle(direction, plan, section, chi0, offset, steps, el_now, el_now, turned_before)

    def look_at_surface(self, direction: int, el_now: Ellipse, chi0: float) -> None:
        """Where the start's radius is ambiguous, the surface seen at the tip's height cuts the axis angles."""
        tracker, shape = self.tracker, self.shape
        lo0, hi0 = tracker.bounds(el_now, shape, chi0, self.signs.sign)
        if hi0 - lo0 <= self.search_s.ambiguity_um:
            return
        seen_at = surface_point(self.ctx, el_now.centre_um, chi0, 0.5 * (lo0 + hi0))
        cut = seen_at is not None and tracker.within_surface(shape, *seen_at, self.model.surface_tol_um)
        lo1, hi1 = tracker.bounds(el_now, shape, chi0, self.signs.sign)
        self.ctx.state.search.surface_checks.append({
            "cycle": self.cycles, "way": direction, "chi_deg": round(math.degrees(chi0), 2),
            "bounds_um": [round(lo0, 2), round(hi0, 2)], "cut": cut,
            "seen": None if seen_at is None else [round(math.degrees(seen_at[0]), 2), round(seen_at[1], 2)],
            "bounds_after_um": [round(lo1, 2), round(hi1, 2)]})

    def step(self, cyc: SearchCycle, k: int) -> str | None:
        """Step k of a cycle: press `depth` inside the larger possible radius along χ, look (one step in
        `frame_every` while no hint), centre a find; "found", "stop" (the cycle ends here) or None (go on)."""
        ctx, plan, direction = self.ctx, cyc.plan, cyc.direction
        try:
            sp = plan.setpoint(k + cyc.offset, ellipse=cyc.section)
        except ValueError:
            return "stop"
        chi = cyc.chi0_rad + direction * k * plan.step_rad
        if abs(chi) > self.chi_max_rad:          # the cone's flank turns onto the zona: the grip goes
            return "stop"
        cyc.r_lo_um, cyc.r_hi_um = self.tracker.bounds(cyc.el_now, self.shape, chi, self.signs.sign)
        d_um = self.search_s.gain * sp.contact_indentation_um
        start = d_um if self.learnt_depth_um is None else self.learnt_depth_um
        depth = min(start + cyc.extra_um, self.ceiling_um)
        r_tip = cyc.r_hi_um - depth
        path = press_path(cyc.el_now.centre_um, current_tip_um(ctx), chi, r_tip, self.r_out())
        self.go(path[:-1])
        command_tip(ctx, path[-1], depth)
        framed = frame_needed(k, cyc.steps, self.best_p is not None, cyc.last_p, self.motion.frame_every,
                              self.motion.hint_p)
        settle_s = self.motion.settle_s if framed else self.motion.step_settle_s
        if settle_s > 0:     # let the oocyte keep up with the tip (it lags a moving tip) before a frame
            ctx.clock.sleep(settle_s)
        ctx.state.commanded_um.append(depth)
        ctx.state.steps += 1
        if not framed:
            ctx.sample_truth()
            cyc.k_done = k
            return None
        return self.frame(cyc, k, chi, r_tip, depth, d_um)

    def frame(self, cyc: SearchCycle, k: int, chi: float, r_tip: float, depth: float, d_um: float) -> str | None:
        """A step's frame: a find centred and handed over ("found"), the model told what the section shows, the
        depth deepened without evidence, a probe at the ceiling that would have shown a turn ends it ("stop")."""
        ctx, direction, step_rad = self.ctx, cyc.direction, cyc.plan.step_rad
        o = observe(ctx)
        ctx.sample_truth()
        cyc.last_p = o.polar_body_p if o.polar_body_p is not None else 0.0
        if o.ellipse is None:
            self.look_again()
            return "stop"                       # the zona is back: a new cycle from where the oocyte is now
        if (o.orientation_rad is not None or self.best_p is not None) and self.centred(o):
            self.leave()
            if observe(ctx).orientation_rad is not None:
                return self.found(direction)
            self.best_p = None                  # not in view at rest: go on from there
        cyc.el_now = o.ellipse
        self.shape.update(cyc.el_now)
        if not cyc.turning and _changed_um(cyc.el_now, cyc.first) >= self.search_s.evidence_um:
            cyc.turning = True
            self.learnt_depth_um = max(depth - self.search_s.evidence_um / 2, d_um)
            self.learnt_way = direction
        since = k - cyc.k_frame                 # steps since the last frame (1, or `frame_every`)
        cyc.k_frame = k
        self.tracker.update(cyc.el_now, self.shape, direction, self.model.turn_slack * step_rad * since, (chi, r_tip))
        self.signs.update(cyc.el_now, self.shape, direction, cyc.turning)
        if ctx.observers:       # the zona model after each frame, for studies (the recorder does not take it)
            ctx.notify("on_search_frame", self.model_payload(cyc, k, chi, r_tip))
        cyc.k_done = k
        if cyc.turning:
            return None
        at_ceiling = depth >= self.ceiling_um - 1e-9
        cyc.extra_um += self.search_s.deepen_um * since
        cyc.at_ceiling += since if at_ceiling else 0
        if at_ceiling:
            cyc.probes.append((chi, r_tip))
        if (self.learnt_depth_um is None and cyc.at_ceiling >= self.search_s.probe_steps
                and cyc.r_hi_um - cyc.r_lo_um > self.search_s.ambiguity_um
                and visible_change_um(cyc.first, self.shape, direction, 0.5 * k * step_rad)
                >= 2 * self.search_s.evidence_um):
            cyc.aborted = True     # short of the zona: the truth is the smaller radius on this side
            return "stop"
        return None

    def end_cycle(self, cyc: SearchCycle, i: int) -> bool:
        """Out of contact, the turn counted; whether the cycle counts as planned (False: once again, or this way
        given up for the other: not counted)."""
        direction, ss = cyc.direction, self.search_s
        self.back_off(self.r_back())                 # the next cycle goes round from here (`approach`)
        self.entries[i][3] += max(0.0, self.tracker.turned_rad - cyc.turned_before_rad)
        ambiguous = cyc.r_hi_um - cyc.r_lo_um > ss.ambiguity_um
        if cyc.turning:
            self.idle[direction] = self.ruled[direction] = 0
        elif self.rules_out(cyc):
            # short of the zona where it turned before: the larger radii are not the truth, the next cycle
            # goes deeper (capped below the ceiling, else nothing is ruled out when it first turned near it)
            self.ruled[direction] = self.ruled.get(direction, 0) + 1
            return False
        elif cyc.aborted or ambiguous:
            # nothing seen where the radius is ambiguous: the tip may be short of the zona (the truth the smaller
            # radius). Once again from the least ambiguous start, not counted; after `idle_cycles` such cycles
            # (or a probe at the ceiling that would have shown a turn) the other way, where the same ambiguity
            # puts the zona at the larger radius (9 7, 6 0, 2 4, 10 5: 26-29 cycles alike, 100+ s)
            self.idle[direction] = self.idle.get(direction, 0) + 1
            if not cyc.aborted and self.idle[direction] < ss.idle_cycles:
                return False
            way = 'down' if direction < 0 else 'up'
            why = (f"no contact turning {way} (zona radius ambiguous)" if cyc.aborted
                   else f"the oocyte did not turn {way} in {self.idle[direction]} cycle(s) (zona radius ambiguous)")
            if self.give_up_way(i, direction, why):
                return False
        self.entries[i][2] += max(cyc.k_done, 1) * cyc.plan.step_rad   # as planned: seen turning, or cannot be seen to
        return True

    def rules_out(self, cyc: SearchCycle) -> bool:
        """A stalled cycle at the ceiling this way, where a shallower depth turned it before: rule radii out."""
        ss, direction = self.search_s, cyc.direction
        if not (self.learnt_depth_um is not None and self.learnt_way == direction
                and cyc.at_ceiling >= ss.probe_steps and self.ruled.get(direction, 0) < ss.rule_outs):
            return False
        unseen = (direction, self.model.turn_slack, cyc.probes[-1][0]) if ss.rule_out_turned else None
        return self.tracker.rule_out_short(self.shape, cyc.probes,
                                           min(self.learnt_depth_um + ss.contact_margin_um,
                                               self.ceiling_um - ss.rule_out_gap_um), unseen)

    # the ways --------------------------------------------------------------------------------------------------

    def give_up_way(self, i: int, direction: int, why: str) -> bool:
        """This way cannot turn the oocyte now: the other way next (this one after it); False if none left."""
        entries = self.entries
        if why not in self.notes:
            self.notes.append(why)
        other = [j for j in range(i + 1, len(entries)) if entries[j][0] != direction]
        if not other:
            return False
        entries[i], entries[other[0]] = entries[other[0]], entries[i]
        return True

    def sweep_again(self) -> bool:
        """Both ways stalled where the zona's radius along the tip is ambiguous (the sign of the long axis's
        elevation not told apart): out of contact, the focus swept again (focus_search.sweep, every plane). A
        spheroid fitted there gives the axis's X–Z angle ψ at this pose, so the tip's bound is the true radius;
        the polar body's height, the short way. Whether the ways start again (False: not allowed, no focus
        drive, no usable fit: the search ends as before). Seed 1, 9 8: both ways given up so in every experiment
        since session 4; 2 6 and 2 4 too, when the frames or the sweep changed a little (out_of_focus_time.md)."""
        ctx, shape, model = self.ctx, self.shape, self.model
        resweeps = ctx.state.search.resweep_results
        if len(resweeps) >= self.search_s.resweeps or not can_sweep(ctx):
            return False
        self.leave()
        o = observe(ctx)
        if o.ellipse is None:
            return False
        result, fit, pb = sweep(ctx, coarse=False)
        result = {**result, "cycle": self.cycles, "t_s": round(ctx.clock.now() - self.t_start, 3)}
        resweeps.append(result)
        if fit is None or not fit.usable(model.sweep_max_rms_um):
            return False
        shape.update(o.ellipse)
        shape.narrow(fit.a_um, model.sweep_a_tol_um)
        fresh = TurnTracker(o.ellipse, shape, model.section_tol_um, math.pi / 2)
        if not fresh.restrict(fit.psi_rad, model.sweep_psi_tol_rad):
            return False
        ways = list(ctx.state.search.directions)
        if pb is not None:
            first = short_way_first(pb[0], pb[1])
            ways = [first] + [d for d in ways if d != first]
        result["ways"] = ways
        self.notes.append(f"the focus swept again at cycle {self.cycles}")
        self.tracker = fresh
        self.signs = AxisTracker(o.ellipse, self.search_s.evidence_um, model.tilt_max_rad)
        self.entries = [[d, b, 0.0, 0.0] for d, b in zip(ways, self.search_s.turns_rad)]
        self.idle.clear()
        self.ruled.clear()
        return True

    def ease_hold(self) -> bool:
        """Both ways stalled again after the focus was swept again: the holding suction lowered once by
        `search.stall_suction_drop_pa` (eq. 5: the holding friction μH·Fh falls with it) and the ways once more.
        False when off, already lowered, or no pump control: the search ends as before. Tuning design 3's 4 2,
        judging 22's 10 9, 23's 11 2 and 11 5 (elongated zonae, ellipticity 0.18-0.20; μH 0.14-0.20): the tip's
        ceiling did not turn them at the line's suction. It stays lowered for the cycles after the find (their Fh
        is the control's belief) until the end. Not every stall: 27's 13 2 did not turn 16 Pa lower either."""
        suction, drop_pa = self.ctx.state.mechanics.suction, self.search_s.stall_suction_drop_pa
        if suction is None or not self.ctx.state.search.resweep_results or suction.drop_for(drop_pa) <= 0:
            return False              # decided before leaving: else the tip leaves twice, here and in sweep_again
        self.leave()
        dropped = suction.ease(drop_pa)
        if dropped <= 0:
            return False
        self.notes.append(f"the suction lowered by {dropped:.1f} Pa at cycle {self.cycles}")
        self.ctx.state.search.suction_eased_pa = dropped
        self.idle.clear()
        self.ruled.clear()
        return True

    def run(self) -> str:
        """Way by way (`search_entries`): a cycle at a time until the polar body is found and handed over in
        focus ("found"), or the ways and budgets are used up (OrchestratorError with what was tried)."""
        ctx, ss = self.ctx, self.search_s
        i = 0
        while i < len(self.entries):
            direction, budget, done_rad, measured_rad = self.entries[i]
            if done_rad >= budget - 1e-9 or measured_rad >= ss.turn_max_rad:
                i += 1
                continue
            if self.cycles >= ss.max_cycles or ctx.clock.now() - self.t_start > self.budget_s:
                break
            if all(self.idle.get(d, 0) >= ss.idle_cycles for d in {w[0] for w in self.entries}):
                # neither way turns the oocyte where the radius is ambiguous: more cycles will not either, unless
                # the focus, swept again at this pose, tells the zona's axis (so the radius along the tip) and the way;
                # stalled again after that, less holding suction (ease_hold)
                if not self.ease_hold() and not self.sweep_again():
                    break
                i = 0
                continue
            o = observe(ctx)
            if o.ellipse is None:
                o = self.look_again()
            if self.best_p is None and self.found_at_rest(o):
                return self.found(direction)
            if self.best_p is not None and o.orientation_rad is None:
                self.best_p = None               # a find left unfinished by the last cycle, gone at rest
            cyc = self.plan_cycle(direction, budget, done_rad, o)
            for k in range(0, cyc.steps + 1):
                event = self.step(cyc, k)
                if event == "found":
                    return event
                if event == "stop":
                    break
            self.end_cycle(cyc, i)
        self.leave()
        done = ", ".join(f"{math.degrees(t):.0f}° {'down' if d < 0 else 'up'}"
                         + (f" (measured {math.degrees(m):.0f}°)" if m > 0 else "") for d, _, t, m in self.entries)
        raise OrchestratorError(f"polar body not found by the out-of-plane search ({done}; {self.cycles} cycle(s), "
                                f"budget {ss.max_cycles} cycles / {self.budget_s:.0f} s"
                                + (f"; {'; '.join(self.notes)}" if self.notes else "") + ")")


def search_out_of_plane(ctx: RunContext, max_s: float | None = None) -> str:
    """The search (`OutOfPlaneSearch`); returns "found" (the polar body is in view, tip out of contact at z = 0)
    or raises. `max_s`: its time budget (simulated s; default `search.max_s`)."""
    return OutOfPlaneSearch(ctx, max_s).run()

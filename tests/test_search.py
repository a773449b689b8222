"""The out-of-plane search (orient/orchestrator/search.py): its zona model, and end to end.

The model tests cut the emulator's own spheroid (firmware_emulator.bench.oocyte) with the
focal plane, as the camera does, and check the search's bounds on the X–Z radius hold the
true one; the e2e test runs the out_of_focus scenario with the shipped vision pipeline.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_emulator.bench.oocyte import rot_axis, section
from orient.model.geometry import Ellipse
from orient.orchestrator.search import (approach_path, back_off_point, clear_waypoints_xz, frame_needed,
                                       leave_path, past_focus, return_radius_um, round_path, search_entries)
from orient.orchestrator.zona_model import AxisTracker, TurnTracker, ZonaShape, surface_bounds, xz_direction
from orient.orchestrator.context import RunContext
from orient.orchestrator.settings import RunSettings

ROOT = Path(__file__).resolve().parents[1]
Y = np.array([0.0, 1.0, 0.0])
TILT_MAX = math.radians(10.0)


def spheroid(a_um: float, b_um: float, rot: np.ndarray) -> np.ndarray:
    return rot @ np.diag(1.0 / np.array([a_um, b_um, b_um]) ** 2) @ rot.T


def in_plane(shape: np.ndarray) -> Ellipse:
    """The central section as vision reports it (bench frame, angle counter-clockwise)."""
    e = section(shape, np.zeros(3), 0.0)
    return Ellipse(e.cx, e.cy, e.a, e.b, e.angle_rad)


def true_radius_um(shape: np.ndarray, chi_rad: float) -> float:
    v = np.array(xz_direction(chi_rad))
    return 1.0 / math.sqrt(float(v @ shape @ v))


def true_sign(rot: np.ndarray) -> int:
    u = rot[:, 0] * (1 if rot[0, 0] >= 0 else -1)
    return 1 if u[2] > 0 else -1


@pytest.mark.parametrize("azimuth_deg", [0.0, 30.0, 75.0, 150.0])
@pytest.mark.parametrize("tilt_deg", [-10.0, -4.0, 0.0, 6.0, 10.0])
def test_bounds_hold_the_true_radius_at_the_start(azimuth_deg: float, tilt_deg: float) -> None:
    a, b = 67.0, 53.6                       # ellipticity 0.2, the paper's largest
    rot = rot_axis(np.array([0.0, 0.0, 1.0]), math.radians(azimuth_deg)) @ rot_axis(Y, math.radians(tilt_deg))
    shape_m = spheroid(a, b, rot)
    el = in_plane(shape_m)
    zona = ZonaShape.from_first_section(el, TILT_MAX)
    assert zona.a_lo_um - 1e-6 <= a <= zona.a_hi_um + 1e-6
    for chi_deg in range(-85, 86, 5):
        lo, hi = surface_bounds(el, zona, math.radians(chi_deg), None)
        r = true_radius_um(shape_m, math.radians(chi_deg))
        assert r <= hi + 1e-6, (chi_deg, lo, r, hi)      # safety: the tip never deeper than planned
        assert r >= lo - 0.2, (chi_deg, lo, r, hi)
        # with the sign known, the bound is as tight as the unknown a allows
        lo_k, hi_k = surface_bounds(el, zona, math.radians(chi_deg), true_sign(rot))
        assert lo_k - 0.2 <= r <= hi_k + 1e-6
        assert hi_k - lo_k <= hi - lo + 1e-9


@pytest.mark.parametrize("direction", [-1, +1])
@pytest.mark.parametrize("tilt_deg", [-8.0, 5.0])
@pytest.mark.parametrize("azimuth_deg", [0.0, 20.0, 60.0])
def test_tracker_learns_the_sign_while_turning_and_never_holds_a_wrong_one(direction: int, tilt_deg: float,
                                                                           azimuth_deg: float) -> None:
    a, b = 66.0, 54.0
    rot = rot_axis(np.array([0.0, 0.0, 1.0]), math.radians(azimuth_deg)) @ rot_axis(Y, math.radians(tilt_deg))
    el = in_plane(spheroid(a, b, rot))
    zona = ZonaShape.from_first_section(el, TILT_MAX)
    tracker = AxisTracker(el, 0.6, TILT_MAX)
    known = 0
    for _ in range(180):           # 1° steps: the tip's direction σ moves material points towards σχ
        rot = rot_axis(Y, -direction * math.radians(1.0)) @ rot
        shape_m = spheroid(a, b, rot)
        el = in_plane(shape_m)
        zona.update(el)
        tracker.update(el, zona, direction, turning=True)
        if tracker.sign is not None:
            known += 1
            if abs(rot[0, 0]) > 0.15:     # near a vertical axis the sign is moot (and flips with u_x)
                assert tracker.sign == true_sign(rot)
        for chi_deg in (-60, -40, 40, 60):
            lo, hi = surface_bounds(el, zona, math.radians(chi_deg), tracker.sign)
            r = true_radius_um(shape_m, math.radians(chi_deg))
            assert r <= hi + 0.15        # the sign lags a little where the axis passes the vertical
    if azimuth_deg <= 20.0:          # long axis mostly along x: learnt for most of the turn
        assert known > 60


@pytest.mark.parametrize("direction", [-1, +1])
@pytest.mark.parametrize("tilt_deg", [-8.0, 5.0])
@pytest.mark.parametrize("azimuth_deg", [0.0, 40.0])
def test_turn_tracker_follows_the_axis_through_a_half_turn(direction: int, tilt_deg: float, azimuth_deg: float) -> None:
    """The set of X–Z axis angles keeps the truth (its bounds hold the true radius) over 180°, the axis passing
    the vertical and the plane, and past the first turn it is tighter than both signs (what a' alone allows)."""
    a, b = 66.0, 54.0
    rot = rot_axis(np.array([0.0, 0.0, 1.0]), math.radians(azimuth_deg)) @ rot_axis(Y, math.radians(tilt_deg))
    el = in_plane(spheroid(a, b, rot))
    zona = ZonaShape.from_first_section(el, TILT_MAX)
    tracker = TurnTracker(el, zona, 0.25, TILT_MAX)
    tighter = 0
    for step in range(180):
        turn_deg = 0.6 if step % 3 else 0.0          # lags the tip (1° a step), sometimes not at all
        rot = rot_axis(Y, -direction * math.radians(turn_deg)) @ rot
        shape_m = spheroid(a, b, rot)
        el = in_plane(shape_m)
        zona.update(el)
        tracker.update(el, zona, direction, math.radians(1.25))
        for chi_deg in (-60, -40, 40, 60):
            lo, hi = tracker.bounds(el, zona, math.radians(chi_deg), None)
            r = true_radius_um(shape_m, math.radians(chi_deg))
            assert lo - 0.2 <= r <= hi + 1e-6, (step, chi_deg, lo, r, hi)     # hi: safety
            lo_a, hi_a = surface_bounds(el, zona, math.radians(chi_deg), None)
            tighter += step > 30 and hi - lo < hi_a - lo_a - 0.5
    assert tracker.resets == 0
    assert tighter > 100


class SearchTruth:
    """Observer: the largest true indentation while the run is in the out-of-plane search, its time, and the
    polar body's true defocus on the search's last sample (where it hands over)."""

    def __init__(self) -> None:
        self.state: str | None = None
        self.max_um = 0.0
        self.entered_s: list[float] = []
        self.left_s: list[float] = []
        self.defocus_um: float | None = None
        self.models: list[dict] = []

    def on_search_frame(self, t_s: float, model: dict) -> None:
        self.models.append(model)

    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        if state == "out_of_plane_search" and self.state != state:
            self.entered_s.append(t_s)
        elif self.state == "out_of_plane_search" and state != self.state:
            self.left_s.append(t_s)
        self.state = state

    def on_truth(self, t_s: float, truth: dict) -> None:
        if self.state == "out_of_plane_search":
            self.max_um = max(self.max_um, float(truth.get("indentation_um", 0.0)))
            self.defocus_um = truth.get("polar_body_defocus_um")

    @property
    def search_s(self) -> float:
        return sum(b - a for a, b in zip(self.entered_s, self.left_s))


def test_out_of_focus_polar_body_found_and_reached_safely_with_the_vision_pipeline() -> None:
    """Issue 6: polar body 35° above the focal plane; the search finds it (< 4 µm true), then it is oriented."""
    from orient.orchestrator.api import run_emulated

    watch = SearchTruth()
    summary = run_emulated(0, scenario=ROOT / "firmware_emulator/scenarios/out_of_focus.toml", observers=[watch])
    states = summary["states"]
    assert "out_of_plane_search" in states
    assert "in_plane_cycle" in states[states.index("out_of_plane_search"):]        # found
    assert summary["outcome"] == "reached", summary["fault"] or summary["not_reached_reason"]
    assert summary["truth"]["final_error_deg"] < 1.0
    assert 0.5 < watch.max_um < 4.0          # in contact, and under the bar, during the search
    assert summary["safety_refusals"] == []
    # the zona model is observable through the observers (no patching): every frame of the search
    assert watch.models and all(m["a_lo_um"] <= m["a_hi_um"] and m["psi_count"] > 0 for m in watch.models)
    assert all(m["bounds_um"][0] <= m["bounds_um"][1] for m in watch.models)
    # the largest radius any axis allows bounds the tracker's (studies/search_worst_case.py reads it)
    assert all(m["worst_um"] >= m["bounds_um"][0] - 1e-9 for m in watch.models)


def test_the_tip_s_paths_are_pure_waypoints_that_keep_clear_of_the_zona() -> None:
    centre, r_out = (100.0, 20.0), 70.0
    out = back_off_point(centre, (150.0, 20.0, -20.0), r_out)         # radially out in the X–Z plane
    assert math.hypot(out[0] - 100.0, out[2]) == pytest.approx(r_out) and out[1] == 20.0
    assert out[2] / (out[0] - 100.0) == pytest.approx(-20.0 / 50.0)
    leave = leave_path(centre, (150.0, 20.0, -20.0), r_out)
    assert leave[0] == out and leave[-1][2] == 0.0 and leave[-1][0] >= 100.0 + r_out
    assert round_path(centre, (170.0, 20.0, 0.0), math.radians(-40.0), r_out, 2.0) is None   # in the plane: no
    arc = approach_path(centre, (170.0, 20.0, 0.0), math.radians(-40.0), r_out)
    assert all(math.hypot(x - 100.0, z) == pytest.approx(r_out) for x, _, z in arc)
    assert math.atan2(arc[-1][2], arc[-1][0] - 100.0) == pytest.approx(math.radians(-40.0))
    back = round_path(centre, arc[-1], math.radians(-10.0), r_out, 2.0)   # from a cycle's end, round the arc
    assert back and math.atan2(back[-1][2], back[-1][0] - 100.0) == pytest.approx(math.radians(-10.0))


def test_turn_tracker_never_left_empty_by_a_frame_nothing_explains() -> None:
    """A section no axis angle explains (a fit gone wrong) leaves every angle, not none (which crashed
    `bounds` with an empty reduction in the experiment)."""
    a, b = 67.0, 53.6
    rot = rot_axis(Y, math.radians(6.0))
    el = in_plane(spheroid(a, b, rot))
    zona = ZonaShape.from_first_section(el, TILT_MAX)
    tracker = TurnTracker(el, zona, 0.25, TILT_MAX)
    odd = Ellipse(el.centre_x_um, el.centre_y_um, zona.a_hi_um + 15.0, b, el.theta_rad)
    tracker.update(odd, zona, +1, math.radians(1.0))
    assert tracker.alive.any()
    lo, hi = tracker.bounds(el, zona, math.radians(-30.0), None)
    assert math.isfinite(lo) and math.isfinite(hi) and lo <= hi


def _nearest_um(path: list[tuple[float, float]]) -> float:
    """The least distance from the centre over a polyline of straight moves."""
    least = math.inf
    for (x0, z0), (x1, z1) in zip(path, path[1:]):
        for t in np.linspace(0.0, 1.0, 201):
            least = min(least, math.hypot(x0 + t * (x1 - x0), z0 + t * (z1 - z0)))
    return least


@pytest.mark.parametrize("chi_end_deg", [-63.0, -80.0, 60.0, 75.0])
def test_moves_to_a_setpoint_never_cut_through_the_zona(chi_end_deg: float) -> None:
    """Seed 5 of out_of_focus.toml: a found-then-lost frame left the tip at 3 o'clock, r_out = 79.9 µm, and the
    next setpoint (χ = −63°, 59.8 µm, 2.9 µm deep) was a straight move: 6.2 µm deep on the way."""
    r_zona, r_out, depth = 62.7, 79.9, 2.9
    chi = math.radians(chi_end_deg)
    end = ((r_zona - depth) * math.cos(chi), (r_zona - depth) * math.sin(chi))
    start = (r_out, 0.0)
    assert _nearest_um([start, end]) < r_zona - depth - 1.0         # the straight move would go deeper
    path = [start] + clear_waypoints_xz(start, end, r_out)
    assert path[-1] == end
    assert _nearest_um(path) >= r_zona - depth - 0.05


def test_small_steps_go_straight() -> None:
    """A search step (1° along the zona, a little deeper) is one move."""
    a, b = (59.8 * math.cos(math.radians(-40.0)), 59.8 * math.sin(math.radians(-40.0))), \
        (59.7 * math.cos(math.radians(-41.0)), 59.7 * math.sin(math.radians(-41.0)))
    assert clear_waypoints_xz(a, b, 79.9) == [b]


def _axes_path(points: list[tuple[float, float]], n: int = 50) -> list[tuple[float, float]]:
    """The points the tip passes through when each axis runs at the same speed on its own (the MC-2000's
    nodes): both together, then the longer alone."""
    out = [points[0]]
    for (x0, z0), (x1, z1) in zip(points, points[1:]):
        dx, dz = x1 - x0, z1 - z0
        m = min(abs(dx), abs(dz))
        corner = (x0 + math.copysign(m, dx), z0 + math.copysign(m, dz))
        for a, b in (((x0, z0), corner), (corner, (x1, z1))):
            out += [(a[0] + (b[0] - a[0]) * j / n, a[1] + (b[1] - a[1]) * j / n) for j in range(1, n + 1)]
    return out


def test_a_long_move_across_chi_goes_round_though_its_chord_keeps_clear() -> None:
    """Experiment seed 1, trial 11 6: after a found-then-lost frame the tip at 3 o'clock (77.4 µm from the centre)
    went straight to the setpoint at χ = −38° (59.2 µm): the chord keeps clear, but the axes cut the corner,
    5.6 µm deep on the way for 2.2 µm at the setpoint."""
    start, end = (77.4, 0.0), (46.5, -36.7)
    assert _nearest_um(_axes_path([start, end])) < math.hypot(*end) - 3.0      # the axes' own path: the corner
    path = [start] + clear_waypoints_xz(start, end, 74.0)
    assert path[-1] == end and len(path) > 2
    assert _nearest_um(_axes_path(path)) >= math.hypot(*end) - 0.05


def test_each_way_gets_the_whole_turn_and_a_lost_polar_body_is_looked_for_near_first() -> None:
    """Kept to, one way brings the polar body into focus within 180°: down first for the whole of it (it was
    120°, then back up through the start: 240° + the way there). A polar body lost after a find is near the
    focal plane: a short turn the way that found it first, then the other way, then that way again."""
    ctx = RunContext(None, None, None, 0.0)
    ways = search_entries(ctx)
    assert [w[0] for w in ways] == [-1, +1]
    assert all(w[1] >= math.radians(180.0) for w in ways)
    assert ctx.settings.search.turn_max_rad >= math.radians(180.0)
    ctx.state.search.found_way = +1
    ways = search_entries(ctx)
    assert [w[0] for w in ways] == [+1, -1, +1]
    assert ways[0][1] == ctx.settings.search.lost_turn_rad < math.radians(90.0)
    assert all(w[2] == w[3] == 0.0 for w in ways)


def test_search_frames_are_skipped_only_while_the_cnn_sees_no_hint() -> None:
    kw = dict(steps=30, every=2, hint_p=0.05)
    plain = [frame_needed(k, centring=False, last_p=0.0, **kw) for k in range(31)]
    assert sum(plain) == 16 and plain[-1] and plain[0]          # one in two, and the cycle's last step
    assert all(frame_needed(k, centring=True, last_p=0.0, **kw) for k in range(31))
    assert all(frame_needed(k, centring=False, last_p=0.2, **kw) for k in range(31))
    assert all(frame_needed(k, centring=False, last_p=0.0, steps=30, every=1, hint_p=0.05) for k in range(31))


def test_a_find_is_past_focus_when_p_fell_by_the_drop_on_a_frame_that_shows_it() -> None:
    kw = dict(best_p=0.8, best_pb_um=(10.0, 40.0), drop=0.2)
    assert past_focus(0.5, pb_um=(10.1, 40.0), **kw)              # fell: past focus
    assert not past_focus(0.7, pb_um=(13.0, 40.0), **kw)          # p within the drop
    assert not past_focus(0.5, pb_um=None, **kw)                  # not seen: the caller's own rule


class EdgeVision:
    """The bench's truth, seeing the polar body out to `edge_um` of defocus (the CNN sees a blurred one), with a
    probability that rises towards focus."""

    def __init__(self, bench, edge_um: float = 7.0) -> None:
        from rig.emulated import TruthVision

        self.truth = TruthVision(bench)
        self.edge_um = edge_um

    def estimate(self, image, um_per_px):
        est = self.truth.estimate(image, um_per_px)
        t = self.truth.last or {}
        pb = t.get("polar_body_px")
        dz = abs(float(t.get("polar_body_defocus_um", 99.0)))
        seen = pb is not None and dz <= self.edge_um
        p = 0.33 + 0.67 * (1.0 - dz / self.edge_um)      # surer nearer focus, as the CNN is
        est.polar_body = SimpleNamespace(x_px=pb[0], y_px=pb[1], p=p) if seen else None
        est.best_p = p if seen else 0.0
        return est


class SearchSightings:
    """Observer: the polar body's true defocus on each search frame that showed it (truth follows each step)."""

    def __init__(self) -> None:
        self.state: str | None = None
        self.seen = False
        self.defocus_um: list[float] = []

    def on_state(self, t_s: float, state: str, reason: str | None) -> None:
        self.state = state

    def on_estimate(self, t_s: float, estimate: dict) -> None:
        self.seen = self.state == "out_of_plane_search" and estimate["polar_body_um"] is not None

    def on_truth(self, t_s: float, truth: dict) -> None:
        if self.seen:
            self.defocus_um.append(abs(float(truth["polar_body_defocus_um"])))
            self.seen = False


def test_the_search_turns_on_past_the_edge_of_focus() -> None:
    """Stopped at the first frame that showed it, the search left the polar body at the edge of focus, where
    vision misses it frame after frame and every miss ended an in-plane cycle (default experiment, seed 1:
    229 of the 240 cycles of its 20 LQR runs not reached within 12 cycles ended so). A find is centred: the
    search turns on while the polar body shows (`search_centre_steps`; 0 hands it over at the first sighting)."""
    from orient.orchestrator.api import run_emulated

    scenario = ROOT / "firmware_emulator/scenarios/out_of_focus.toml"
    runs = {}
    for centre_steps in (0, RunSettings().search_centring.steps):
        watch = SearchSightings()
        s = run_emulated(0, scenario=scenario, estimator=EdgeVision, observers=[watch],
                         settings=RunSettings.from_dict({"search_centring": {"steps": centre_steps}}))
        assert s["outcome"] == "reached" and s["truth"]["final_error_deg"] < 1.0
        runs[centre_steps] = watch.defocus_um
    first, centred = runs.values()
    assert len(first) >= 1 and len(centred) > len(first)     # handed over at the first sighting / turned on
    assert centred[-1] < first[-1] - 1.0                       # deeper in focus


@pytest.mark.parametrize("unseen, kept", [(None, False), ((+1, 1.25, math.radians(62.0)), True)])
def test_a_stall_rules_out_no_axis_angle_the_oocyte_may_have_turned_into_unseen(unseen, kept: bool) -> None:
    """A stalled cycle's probes rule out the axis angles that put the zona far outside the tip. The oocyte may
    have turned unseen since a probe (a' flat, the axis near the focal plane: 2 6 at settle 0.06 turned 12°):
    with `unseen`, an angle it can have turned into from one the probe allows is kept (the true one here)."""
    a, b = 67.0, 53.6
    psi0, psi_end, chi = math.radians(-5.0), math.radians(7.0), math.radians(50.0)
    el = in_plane(spheroid(a, b, rot_axis(Y, -psi0)))
    zona = ZonaShape(a, a, b)
    tracker = TurnTracker(el, zona, 0.25, math.radians(30.0))
    tracker.alive = np.abs(tracker.psi) <= math.radians(20.0) + 1e-9
    r_tip = float(tracker.radius_um(a, b, chi)[np.argmin(np.abs(tracker.psi - psi0))]) - 1.0   # the truth 1 µm in
    tracker.rule_out_short(zona, [(chi, r_tip)], 2.5, unseen)
    assert bool(tracker.alive[np.argmin(np.abs(tracker.psi - psi_end))]) is kept
    assert bool(tracker.alive[np.argmin(np.abs(tracker.psi - psi0))])


def test_the_return_between_cycles_stays_outside_the_largest_zona_radius() -> None:
    ctx = RunContext(None, None, None, 0.0)
    assert return_radius_um(ctx, 66.0, 15.0) == pytest.approx(81.0)     # the planning clearance by default
    ctx.settings = ctx.settings.merged({"search_motion": {"return_clearance_um": 5.0}})
    assert return_radius_um(ctx, 66.0, 15.0) == pytest.approx(71.0)
    a, b = 66.0, 53.0
    for tilt in range(0, 91, 15):          # no axis puts the zona out to the return arc, along any direction
        zona = spheroid(a, b, rot_axis(Y, math.radians(tilt)))
        assert max(true_radius_um(zona, math.radians(c)) for c in range(-90, 91, 5)) <= return_radius_um(ctx, a, 15.0) - 4.9

"""The orchestrator's ground floor: the run's context, its errors and what vision observed.

`RunContext` carries the rig, the estimator and the controller, the run's settings and what the run
found and did; every floor above works on it. Frames: the estimator works in image pixels;
`ImageCalibration` (orient/calibration.py) maps its zona ellipse and polar body into the bench frame
(µm, origin at the holding pipette tip, x towards 3 o'clock, y towards 12 o'clock). Orientation is
the polar body's in-plane angle about the zona centre, counter-clockwise from 3 o'clock, in radians.

`RunContext.truth_probe` (emulated bench only) is sampled after each step for the summary's truth
section; no step reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from orient.calibration import ImageCalibration
from orient.model.geometry import Ellipse
from orient.parameters import DEFAULT, Parameters
from orient.planning.path import CyclePlan

from .observer import jsonable, notify

class Estimator(Protocol):
    """What the orchestrator needs of vision (orient.vision.pipeline.VisionPipeline offers it).

    Optional: `reset()` (detect afresh on the next frame) and `sharpness(image, x_px, y_px,
    half_px)` (the refocus's focus measure; orient/vision/sharpness.py when absent)."""

    def estimate(self, frame: Any, um_per_px: float) -> Any: ...


class OrchestratorError(RuntimeError):
    """The run cannot go on (no zona, polar body not found, cycle budget used up...)."""


def wrap(angle_rad: float) -> float:
    """Angle in (−π, π]."""
    return math.remainder(angle_rad, 2 * math.pi)


@dataclass
class Observation:
    t_s: float
    ellipse: Ellipse | None                 # bench frame
    orientation_rad: float | None           # None: polar body not found
    polar_body_um: tuple[float, float] | None
    polar_body_p: float | None = None       # the CNN's probability of the polar body (its best below threshold)


@dataclass
class RunContext:
    rig: Any
    estimator: Estimator
    controller: Any
    target_rad: float
    params: Parameters = DEFAULT
    calibration: ImageCalibration | None = None
    tolerance_rad: float = math.radians(0.5)
    max_cycles: int = 12
    max_search_cycles: int = 30
    search_directions: tuple[int, ...] = (-1, +1)   # X–Z plane: −1 near side down first, then up
    search_turns_rad: tuple[float, ...] = (math.radians(360.0), math.radians(360.0))  # planned, each way
    # the search's first depth: eq. (6)'s d (out of plane) times this, never past the ceiling. At 1.0 each cycle of
    # 10 8 pressed from 1.38 µm to 2.49 µm (1.2-2.3 true) without turning the oocyte (~0.6 s a cycle); it turned
    # from 2.7 µm true. 2.0: out-of-focus starts 17.8 -> 16.9 s median (70 trials of seed 1, none lost the bar)
    search_gain: float = 2.0
    search_ceiling_um: float = 2.9    # depth inside the largest possible zona radius, at most (CNN zona fit: true ran 0.9 over)
    search_tilt_max_rad: float = math.radians(10.0)  # the long axis starts within this of the focal plane
    search_evidence_um: float = 0.6   # the in-plane section moved this much: the oocyte turns
    search_deepen_um: float = 0.25    # deeper by this per step without that evidence
    search_probe_steps: int = 4       # steps at the ceiling without evidence: try the other way (radius ambiguous)
    search_grip_margin_rad: float = math.radians(8.0)  # cycles end this short of the cone's flank on the zona
    search_ambiguity_um: float = 1.0  # the two possible zona radii this far apart: "ambiguous"
    search_max_s: float = 150.0       # the search's time budget (simulated s)
    search_min_cycle_steps: int = 20  # a search cycle at least this many steps (its start only reaches contact)
    # pause after a search step that grabs a frame (the oocyte lags a moving tip) and after one without: 0.1 s
    # after every step was ~12 s of 5 3's 27.8 s; 0.07 / 0 (out-of-focus sample of 24, with the sweep's shape and
    # the rounds between cycles): median 16.9 s, 24 at the bar, against 19.4 s (22) at 0.1 / 0. 0.05 with the three
    # below (session 8, seed 1's 79 out-of-focus trials): see search_acceleration_ac
    search_settle_s: float = 0.05
    search_step_settle_s: float = 0.0
    # the injection manipulator's AC during the search only (None: the rig's, AC 25; its 1-3 µm steps never reach SP,
    # so their time is the acceleration's). Seed 1's 79 out-of-focus trials, median (at the bar): 16.0 s (79) by
    # 572f13a; AC 50 alone 15.2 s (77: 10 1 search fault, 7 2 1.002°); with settle 0.05 14.3 s (78: 1 4, a later
    # search stalled both ways); and the surface by focus 14.6 s (78: 9 8); and 2 second sweeps, 79
    # (docs/notes/out_of_focus_time.md, session 8)
    search_acceleration_ac: int | None = 50
    search_section_tol_um: float = 0.25  # a' explains an axis angle within this (zona fit noise)
    search_surface_by_focus: bool = True   # a cycle's start ambiguous: see the surface at the tip's height (surface_focus.py)
    search_surface_tol_um: float = 1.0     # ... the axis angles whose least radius there is beyond what is seen + this: out
    search_surface_checks: list = field(default_factory=list)   # ... what each look saw
    search_contact_margin_um: float = 0.75  # this much deeper than where it turned (same way) turns it again
    search_turn_slack: float = 1.25   # the oocyte turns at most this many tip steps per step (it lags the tip)
    search_total_max_s: float = 200.0  # all the run's out-of-plane searches together (simulated s)
    search_turn_max_rad: float = math.radians(200.0)  # measured turn one way: past 180° the polar body has crossed
    search_idle_cycles: int = 2       # cycles in a row one way without the oocyte turning: turn the other way
    search_rule_outs: int = 3         # stalled cycles in a row one way that may each rule radii out (deeper next)
    search_rule_out_gap_um: float = 0.4  # a stalled cycle rules out zona radii this much short of the ceiling
    search_rule_out_turned: bool = True   # a stall's rule-out allows the turn the frames may not show (safety: 2 6 at settle 0.06)
    search_centre_steps: int = 20     # after a find, up to this many steps more while the CNN's p still rises
    search_centre_p: float = 0.95     # ... until it is this sure, then `search_centre_extra_steps` more ...
    search_centre_extra_steps: int = 3
    search_centre_drop: float = 0.2   # ... or its p falls this far below the best (past focus; p is noisy) ...
    search_lost_turn_rad: float = math.radians(30.0)  # a lost polar body: first this far the way that found it
    search_frame_every: int = 2       # a frame every this many search steps ...
    search_hint_p: float = 0.05       # ... unless the CNN's p shows a hint of the polar body
    search_zona_retries: int = 2      # frames without a zona during the search: out of contact, look again
    search_found_way: int = 0         # the way the last search found the polar body (0: none yet)
    search_time_s: float = 0.0
    search_shape: Any = None          # the zona's 3-D shape as the first search found it (search.ZonaShape), kept
    search_round_between_cycles: bool = True  # a search cycle's end to the next start round the arc at r_out,
    search_return_clearance_um: float = 0.0   # ... at this much outside the largest zona radius (0: the planning clearance; search.return_radius_um)
    search_round_y_um: float = 2.0    # ... when the tip is this close to the X–Z plane through the centre
    search_zona3d: Any = None         # the spheroid fitted to the focus sweep's sections (zona3d.Zona3D), or None
    search_sweep_shape: bool = True   # the first search narrows a and the axis's X–Z angle ψ to that fit ...
    search_sweep_psi_tol_rad: float = math.radians(6.0)  # ... ψ within this (fit vs truth: ≤ 3.8°, 8 trials) ...
    search_sweep_a_tol_um: float = 1.0    # ... a within this (≤ 0.25 µm) ...
    search_sweep_max_rms_um: float = 1.0  # ... when its outline points sit this close to it (rms 0.2–0.7 µm)
    focus_search: bool = True         # before the first search, a focus sweep puts the short way first (focus_search.py)
    focus_search_result: dict | None = None   # ... what it found
    search_resweeps: int = 2          # both ways stalled, radius ambiguous: sweep the focus again this often a run (search.py)
    search_resweep_results: list[dict] = field(default_factory=list)   # ... what each found
    # the focus sweep in coarser steps (focus_search._look_coarse): the planes this far apart, a find's 4 µm
    # neighbours added (4: every plane, as before). Off: 8 µm took the out-of-focus median 18.2 -> 16.8 s with
    # the chord shortcut below, but 2 of 79 searches failed after it (docs/notes/out_of_focus_time.md)
    focus_sweep_coarse_um: float = 4.0
    focus_sweep_fill_p: float = 0.05     # ... and a plane's neighbours added when the CNN's p is this high there
    focus_sweep_stop_early: bool = True  # ... found, the pass stops above where the sections are too small to fit
    aspirate_pa: float | None = None   # None: keep the line as found (the pump cannot know its start suction)
    truth_probe: Callable[[], dict] | None = None
    # what the run found and did
    observation: Observation | None = None
    plan: CyclePlan | None = None
    direction: int = +1
    tip_um: tuple[float, float, float] | None = None
    cycles: int = 0
    steps: int = 0
    reached: bool = False
    fault: str | None = None
    fault_cleanup: list[str] = field(default_factory=list)
    commanded_um: list[float] = field(default_factory=list)
    tip_path: list[dict] = field(default_factory=list)
    truth_samples: list[dict] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    suction_pa: float | None = None
    last_error_rad: float | None = None
    observers: list = field(default_factory=list)   # RunObserver (orient/orchestrator/observer.py)
    observer_errors: list[str] = field(default_factory=list)
    # slip-aware stepping (orient/orchestrator/cycle.py)
    controller_kind: str = "lqr"
    max_lead_steps: float = 30.0       # the plan at most this many Δθd ahead of the measured orientation
    min_lead_steps: float = 0.6        # the last step's lead never less (a smaller one does not load the grip)
    keep_up_fraction: float = 0.5      # a step "keeps up" when it turns at least this share of Δθd
    keep_up_steps: int = 2             # consecutive such steps: the slip is overcome (the error first 0)
    glitch_back_rad: float | None = math.radians(1.5)  # a frame turned back this far: a glitch (cycle.py GLITCH_FRAMES)
    glitch_frames: int = 0             # ... how many the run had
    stuck_steps: int = 30              # steps without turning before a cycle is given up as slipping
    max_slipping_cycles: int = 2       # cycles without any turn before the run gives up (not reached)
    settle_s: float = 0.0              # extra pause after each step's move (the tip re-sticks at rest)
    final_settle_s: float = 0.1        # within tolerance: hold the tip this long, then look again (settle.py)
    final_settle_frames: int = 3       # ...on the median of this many frames
    settle_checks: int = 0
    refocus: bool = True               # the final check with the polar body in focus, on a rig with a focus drive (refocus.py)
    refocus_span_um: float = 5.0       # ... sweeping the focus this far each way (8 µm: debris far off the plane won, trial 3 5)
    refocus_coarse_um: float = 1.0     # ... in steps of this (scoring the polar body's outline)
    refocus_reach_um: float = 10.0     # ... a best at the span's edge followed outward at most this far
    refocus_fine_um: float = 0.25      # ... then in these around the sharpest (the window's Laplacian)
    refocus_window_um: float = 9.0     # half-size of the window around the polar body that is scored
    refocus_frames: int = 5            # frames read in focus (each a fresh detection), on their median
    refocus_offsets_um: list[float] = field(default_factory=list)  # where each final check found it sharpest
    seen_depth_slack_um: float = 0.15  # the tip at most d' + this inside the zona as vision sees it (cycle.within_seen_zona)
    depth_bounded_steps: int = 0       # steps whose tip that bound pulled out
    depth_bounded_max_um: float = 0.0  # the most it pulled one out
    dropout_frames: int = 4            # frames grabbed again while the zona shows but the polar body does not
    dropout_jump_um: float = 5.0       # found again farther than this from where it was last: another object
    dropouts: int = 0                  # frames that missed the polar body and were grabbed again
    indentation_gain: float = 1.0      # d'/d learnt where the oocyte first kept up; scales later cycles' d
    cycle_gain: float | None = None
    slip_steps: int = 0
    slip_cycles: int = 0
    cycles_without_turn: int = 0
    slip_note: str | None = None
    not_reached_reason: str | None = None
    # the turn check (orient/orchestrator/turn_check.py): the polar body reading must turn with the zona's axis
    turn_check: bool = True
    turn_check_min_ellipticity: float = 0.08   # (a − b)/a of the fitted zona: its axis angle is measurable
    turn_check_min_rad: float = math.radians(8.0)   # the zona's axis turned this much in the cycle ...
    turn_check_share: float = 0.5      # ... and the reading's turn is off it by more than this share of it
    turn_check_reject_um: float = 5.0  # later readings this close to a rejected one are not the polar body
    turn_check_cycles_min_ellipticity: float = 0.02  # the check across cycles (false_across_cycles): from this e ...
    turn_check_cycles_min_rad: float = math.radians(20.0)  # ... once the zona's axis turned this much
    turn_check_jump_rad: float = math.radians(20.0)  # a reading that turned this much more than the zona: another
    turn_check_anchor: tuple[float, float] | None = None  # (zona axis, reading) where the check across cycles starts
    rejected_polar_body_um: tuple[float, float] | None = None
    false_polar_bodies: int = 0
    turn_check_note: str | None = None
    contact: dict | None = None        # first push of the first cycle: t_s, commanded/truth sample index
    zero_error: dict | None = None     # first step that kept up: t_s, cumulative deformation since contact

    @property
    def um_per_px(self) -> float:
        return float(self.rig.config.camera.um_per_px)

    @property
    def clock(self):
        return self.rig.clock

    def sample_truth(self) -> None:
        if self.truth_probe is not None:
            truth = self.truth_probe()
            self.truth_samples.append(truth)
            self.notify("on_truth", jsonable(truth))

    def mark_contact(self) -> None:
        """The first push of the first in-plane cycle: where the slip metrics start."""
        if self.contact is None:
            self.contact = {"t_s": self.clock.now(), "commanded_index": len(self.commanded_um) - 1,
                            "truth_index": len(self.truth_samples)}

    def mark_zero_error(self) -> None:
        """The first step whose increment kept up with the expected one (the paper's e first 0)."""
        c = self.contact
        if c is None or self.zero_error is not None:
            return
        truth = self.truth_samples[c["truth_index"]:]
        self.zero_error = {
            "time_s": self.clock.now() - c["t_s"],
            "commanded_um": float(sum(self.commanded_um[c["commanded_index"]:])),
            "truth_um": float(sum(float(s.get("indentation_um", 0.0)) for s in truth)) if truth else None,
            "steps": len(self.commanded_um) - c["commanded_index"],
            "cycle": self.cycles,
        }

    def notify(self, method: str, *payload: Any) -> None:
        """Tell the observers (time: the rig clock now); see orient/orchestrator/observer.py."""
        if self.observers:
            notify(self.observers, self.observer_errors, method, self.clock.now(), *payload)


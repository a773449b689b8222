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
from .settings import RunSettings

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
class SlipState:
    """What the in-plane cycles learnt and counted (cycle.py, settle.py, primitives.observe_polar_body)."""

    indentation_gain: float = 1.0      # d'/d learnt where the oocyte first kept up; scales later cycles' d
    cycle_gain: float | None = None    # ... this cycle's, once it kept up (or its peak, when it slipped)
    slip_steps: int = 0
    slip_cycles: int = 0
    cycles_without_turn: int = 0
    slip_note: str | None = None
    glitch_frames: int = 0             # frames turned back past `cycle.glitch_back_rad`, not given to the controller
    settle_checks: int = 0
    depth_bounded_steps: int = 0       # steps whose tip the seen zona pulled out (cycle.within_seen_zona)
    depth_bounded_max_um: float = 0.0  # ... the most it pulled one out
    dropouts: int = 0                  # frames that missed the polar body and were grabbed again


@dataclass
class TurnCheckState:
    """The turn check's memory (turn_check.py)."""

    anchor: tuple[float, float] | None = None   # (zona axis, reading) where the check across cycles starts
    rejected_polar_body_um: tuple[float, float] | None = None
    false_polar_bodies: int = 0
    note: str | None = None


@dataclass
class SearchState:
    """What the out-of-plane searches found and keep between them (search.py, focus_search.py)."""

    directions: tuple[int, ...] = (-1, +1)   # the ways, in order (the focus sweep puts the short one first)
    found_way: int = 0                # the way the last search found the polar body (0: none yet)
    time_s: float = 0.0               # all the run's searches so far (simulated s)
    shape: Any = None                 # the zona's 3-D shape as the first search found it (search.ZonaShape)
    zona3d: Any = None                # the spheroid fitted to the focus sweep's sections (zona3d.Zona3D)
    focus_sweep_result: dict | None = None   # what the focus sweep before the first search found
    surface_checks: list[dict] = field(default_factory=list)   # each look at the surface at the tip's height
    resweep_results: list[dict] = field(default_factory=list)  # each second sweep
    suction_eased_pa: float = 0.0     # the suction a stalled search lowered (search.OutOfPlaneSearch.ease_hold)


@dataclass
class MechanicsState:
    """The oocyte's mechanics as learnt, the suction as set, the hold as watched (orient/mechanics/)."""

    estimator: Any = None              # MechanicsEstimator, from the first in-plane cycle
    suction: Any = None                # SuctionControl, from the aspirate step
    hold: Any = None                   # HoldWatch, from the aspirate step


@dataclass
class RunState:
    """What the run found and did: everything that changes while it runs (the settings do not)."""

    calibration: ImageCalibration | None = None   # from the first zona seen (orient/calibration.py)
    observation: Observation | None = None
    plan: CyclePlan | None = None
    direction: int = +1
    tip_um: tuple[float, float, float] | None = None
    cycles: int = 0
    steps: int = 0
    reached: bool = False
    fault: str | None = None
    fault_cleanup: list[str] = field(default_factory=list)
    not_reached_reason: str | None = None
    commanded_um: list[float] = field(default_factory=list)
    tip_path: list[dict] = field(default_factory=list)
    truth_samples: list[dict] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    state_entered_s: list[float] = field(default_factory=list)   # bench time each of `states` was entered
    suction_pa: float | None = None
    last_error_rad: float | None = None
    observer_errors: list[str] = field(default_factory=list)
    refocus_offsets_um: list[float] = field(default_factory=list)  # where each final check found it sharpest
    contact: dict | None = None        # first push of the first cycle: t_s, commanded/truth sample index
    zero_error: dict | None = None     # first step that kept up: t_s, cumulative deformation since contact
    slip: SlipState = field(default_factory=SlipState)
    turn_check: TurnCheckState = field(default_factory=TurnCheckState)
    search: SearchState = field(default_factory=SearchState)
    mechanics: MechanicsState = field(default_factory=MechanicsState)


@dataclass
class RunContext:
    """One run's wiring (rig, estimator, controller), its parameters and settings, and its `RunState`."""

    rig: Any
    estimator: Estimator
    controller: Any
    target_rad: float
    params: Parameters = DEFAULT
    settings: RunSettings = field(default_factory=RunSettings)
    controller_kind: str = "lqr"
    truth_probe: Callable[[], dict] | None = None   # emulated bench only: sampled for the summary, never read
    observers: list = field(default_factory=list)   # RunObserver (orient/orchestrator/observer.py)
    state: RunState = field(default_factory=RunState)

    def __post_init__(self) -> None:
        self.state.search.directions = tuple(self.settings.search.directions)

    @property
    def um_per_px(self) -> float:
        """The image scale: the rig file's measured calibration when it has one, else its nominal value."""
        return float(self.rig.config.camera_um_per_px)

    @property
    def camera_rotation_rad(self) -> float:
        return math.radians(self.rig.config.camera_rotation_deg)

    @property
    def clock(self):
        return self.rig.clock

    def sample_truth(self) -> None:
        if self.truth_probe is not None:
            truth = self.truth_probe()
            self.state.truth_samples.append(truth)
            self.notify("on_truth", jsonable(truth))

    def mark_contact(self) -> None:
        """The first push of the first in-plane cycle: where the slip metrics start."""
        if self.state.contact is None:
            self.state.contact = {"t_s": self.clock.now(), "commanded_index": len(self.state.commanded_um) - 1,
                            "truth_index": len(self.state.truth_samples)}

    def mark_zero_error(self) -> None:
        """The first step whose increment kept up with the expected one (the paper's e first 0)."""
        c = self.state.contact
        if c is None or self.state.zero_error is not None:
            return
        truth = self.state.truth_samples[c["truth_index"]:]
        self.state.zero_error = {
            "time_s": self.clock.now() - c["t_s"],
            "commanded_um": float(sum(self.state.commanded_um[c["commanded_index"]:])),
            "truth_um": float(sum(float(s.get("indentation_um", 0.0)) for s in truth)) if truth else None,
            "steps": len(self.state.commanded_um) - c["commanded_index"],
            "cycle": self.state.cycles,
        }

    def notify(self, method: str, *payload: Any) -> None:
        """Tell the observers (time: the rig clock now); see orient/orchestrator/observer.py."""
        if self.observers:
            notify(self.observers, self.state.observer_errors, method, self.clock.now(), *payload)


"""The run's settings: one frozen, validated object per concern, gathered in `RunSettings`.

Beside orient/parameters.py (the method's model and controller parameters), these are the
orchestrator's own choices: when a cycle ends, how the settled check and the refocus look, the
turn check, the focus sweep, and the out-of-plane search. Units are in the names; each default
says its source ("measured": chosen on the emulated bench, the numbers in docs/notes/
settings_notes.md) or "assumption", and why. A run takes them whole (`run_emulated(settings=...)`),
from a TOML file (`RunSettings.from_toml`) or `--set search.gain=2.0` (`with_overrides`); a bad
name or value is refused with the key and the allowed range. Recordings keep `to_dict()` whole.

What the run finds and does lives apart, in `context.RunState`.
"""

from __future__ import annotations

import math
import tomllib
import typing
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, Sequence


class SettingsError(ValueError):
    """A setting's name or value is not one the run takes; the message names the key."""


def _setting(default: Any, lo: float | None = None, hi: float | None = None, *, why: str) -> Any:
    """A field with its allowed range (inclusive) and the one-line why of its default."""
    meta = {"why": why, "range": None if lo is None else (lo, hi)}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


class _Settings:
    """Validation shared by every settings class: types and ranges, naming the key."""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            key = f"{SECTION_OF[type(self).__name__]}.{f.name}"
            object.__setattr__(self, f.name, _coerce(key, value, hints[f.name]))
            rng = f.metadata.get("range")
            v = getattr(self, f.name)
            if rng is not None and v is not None:
                for x in (v if isinstance(v, tuple) else (v,)):
                    if isinstance(x, bool) or not (math.isfinite(x) and rng[0] <= x <= rng[1]):
                        raise SettingsError(f"{key} = {v!r} is outside its allowed range [{rng[0]}, {rng[1]}]")


def _coerce(key: str, value: Any, hint: Any) -> Any:
    """`value` as the field's type (int, float, bool, str, a tuple of them, or None where allowed)."""
    args = typing.get_args(hint)
    if type(None) in args:
        if value is None:
            return None
        hint = next(a for a in args if a is not type(None))
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise SettingsError(f"{key} = {value!r}: a list is expected")
        inner = typing.get_args(hint)[0]
        return tuple(_coerce(key, v, inner) for v in value)
    if hint is bool:
        if not isinstance(value, bool):
            raise SettingsError(f"{key} = {value!r}: true or false is expected")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
            raise SettingsError(f"{key} = {value!r}: a whole number is expected")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SettingsError(f"{key} = {value!r}: a number is expected")
        return float(value)
    return value


@dataclass(frozen=True)
class AspirateSettings(_Settings):
    """The holding suction at the start (steps.step_aspirate)."""

    pressure_pa: float | None = _setting(None, 0.0, 1e5, why="None: the line kept as found (the pump cannot know "
                                                               "its start suction; pumping 'up to' doubled it)")
    rate_ul_min: float = _setting(5.0, 0.01, 100.0, why="assumption: a gentle withdraw")


@dataclass(frozen=True)
class CalibrationSettings(_Settings):
    """The image ↔ bench map found on the held zona at the first look (primitives.calibrate_on_held_zona)."""

    held_zona_frames: int = _setting(5, 1, 100, why="measured: one poor first zona fit (58 × 49 µm of 65 × 57) put "
                                     "the holding tip 13 µm off and every push that much deeper (sweep 40, point 22)")


@dataclass(frozen=True)
class CycleSettings(_Settings):
    """The in-plane cycles (cycle.py) and the run's cycle budget (steps.py)."""

    tolerance_rad: float = _setting(math.radians(0.5), 0.0, math.radians(10.0),
                                    why="measured: half the 1° bar, so vision's noise stays inside it")
    max_cycles: int = _setting(12, 1, 1000, why="measured: no run at the bar needed more")
    max_lead_steps: float = _setting(30.0, 0.0, 1000.0, why="measured: the plan at most this many Δθd ahead")
    min_lead_steps: float = _setting(0.6, 0.0, 100.0, why="measured: a smaller last lead does not load the grip")
    keep_up_fraction: float = _setting(0.5, 0.0, 1.0, why="assumption: a step that turned half of Δθd keeps up")
    keep_up_steps: int = _setting(2, 1, 100, why="assumption: one step alone can be vision's noise")
    glitch_back_rad: float | None = _setting(math.radians(1.5), 0.0, math.pi,
                                             why="measured: trial 4 4's 3.7° glitch ran d' to 3.47 µm")
    stuck_steps: int = _setting(30, 1, 10_000, why="measured: steps without turning before a cycle is given up")
    max_slipping_cycles: int = _setting(2, 1, 1000, why="measured: cycles without any turn before the run gives up")
    settle_s: float = _setting(0.0, 0.0, 10.0, why="measured: an extra pause after each step did not pay")
    seen_depth_slack_um: float = _setting(0.15, 0.0, 10.0, why="measured: the zona fit's noise (4 4: 8.5 µm true)")
    dropout_frames: int = _setting(4, 0, 1000, why="measured: frames grabbed again at the edge of focus")
    dropout_jump_um: float = _setting(5.0, 0.0, 1000.0, why="measured: found farther than this: another object")


@dataclass(frozen=True)
class SettleSettings(_Settings):
    """The settled final check (settle.py): hold, then decide on the median of a few frames."""

    hold_s: float = _setting(0.1, 0.0, 10.0, why="measured: the oocyte lags the tip by 0.1–1.5°")
    frames: int = _setting(3, 1, 100, why="measured: one frame without the polar body sent 0 0 back")


@dataclass(frozen=True)
class RefocusSettings(_Settings):
    """The final check with the polar body in focus, on a rig with a focus drive (refocus.py)."""

    enabled: bool = _setting(True, why="measured: 11 LQR runs ended 1.0–1.6° off without it (seed 1)")
    span_um: float = _setting(5.0, 0.0, 100.0, why="measured: 8 µm let debris far off the plane win (3 5)")
    coarse_um: float = _setting(1.0, 0.01, 20.0, why="measured: the outline's sharpness in these steps")
    reach_um: float = _setting(10.0, 0.0, 100.0, why="measured: a best at the edge followed out (7 0, 9 7)")
    fine_um: float = _setting(0.25, 0.01, 10.0, why="measured: the window's Laplacian in these about the best")
    window_um: float = _setting(9.0, 0.5, 100.0, why="assumption: half-size of the scored window")
    frames: int = _setting(5, 1, 100, why="measured: 5 fresh frames cost 0.06 s more than 3")


@dataclass(frozen=True)
class TurnCheckSettings(_Settings):
    """The turn check (turn_check.py): the polar body reading must turn with the zona's long axis."""

    enabled: bool = _setting(True, why="measured: 4 4, 1 4, 12 3, 5 1, 9 5, 7 0 followed a false reading")
    min_ellipticity: float = _setting(0.08, 0.0, 1.0, why="measured: the axis angle is measurable from here")
    min_rad: float = _setting(math.radians(8.0), 0.0, math.pi, why="measured: far above the axis fit's ≤ 0.8°")
    share: float = _setting(0.5, 0.0, 10.0, why="measured: never fired on 10 elliptical runs at the bar")
    reject_um: float = _setting(5.0, 0.0, 1000.0, why="assumption: readings this close to a rejected one")
    cycles_min_ellipticity: float = _setting(0.02, 0.0, 1.0, why="measured: 5 1's section (e 0.015–0.07)")
    cycles_min_rad: float = _setting(math.radians(20.0), 0.0, math.pi, why="measured: 5 1 over 3 cycles")
    jump_rad: float = _setting(math.radians(20.0), 0.0, 2 * math.pi, why="assumption: more is another object")


@dataclass(frozen=True)
class FocusSweepSettings(_Settings):
    """The focus sweep before the first search (focus_search.py): which way is short."""

    enabled: bool = _setting(True, why="measured: 20 out-of-focus runs 38.5 -> 27.0 s median")
    coarse_um: float = _setting(4.0, 0.5, 48.0, why="measured: 8 µm lost 2 of 79 searches (6 0, 2 4)")
    fill_p: float = _setting(0.05, 0.0, 1.0, why="measured: a coarse plane's neighbours looked at from this p")
    stop_early: bool = _setting(True, why="measured: the planes beyond serve only to find the body")


@dataclass(frozen=True)
class SearchSettings(_Settings):
    """The out-of-plane search's ways, depth and budgets (search.py)."""

    max_cycles: int = _setting(30, 1, 10_000, why="assumption: a bound on the cycles of one search")
    directions: tuple[int, ...] = _setting((-1, +1), -1, 1, why="assumption: down first (the sweep reorders)")
    turns_rad: tuple[float, ...] = _setting((math.radians(360.0), math.radians(360.0)), 0.0, 4 * math.pi,
                                            why="each way gets the whole turn (180° brings the body into focus)")
    gain: float = _setting(2.0, 0.0, 100.0, why="measured: out-of-focus 17.8 -> 16.9 s median at 2 (70 trials)")
    ceiling_um: float = _setting(2.9, 0.0, 8.0, why="measured: the CNN zona fit ran true 0.9 µm over")
    evidence_um: float = _setting(0.6, 0.0, 100.0, why="measured: the section moved this much: it turns")
    deepen_um: float = _setting(0.25, 0.0, 10.0, why="measured: deeper by this per step without evidence")
    probe_steps: int = _setting(4, 1, 1000, why="measured: at the ceiling without evidence: the other way")
    grip_margin_rad: float = _setting(math.radians(8.0), 0.0, math.pi / 2, why="measured: before the cone's flank")
    ambiguity_um: float = _setting(1.0, 0.0, 100.0, why="measured: the two zona radii this far apart: ambiguous")
    max_s: float = _setting(150.0, 0.0, 1e5, why="assumption: one search's time budget (simulated s)")
    total_max_s: float = _setting(200.0, 0.0, 1e5, why="assumption: all the run's searches together")
    min_cycle_steps: int = _setting(20, 1, 10_000, why="measured: a cycle's start only reaches contact")
    contact_margin_um: float = _setting(0.75, 0.0, 10.0, why="measured: deeper than where it turned turns it")
    turn_max_rad: float = _setting(math.radians(200.0), 0.0, 4 * math.pi, why="past 180° the body has crossed")
    idle_cycles: int = _setting(2, 1, 1000, why="measured: 26-29 identical cycles burnt before (9 7, 6 0)")
    rule_outs: int = _setting(3, 0, 1000, why="measured: seed 27's 25 idle cycles")
    rule_out_gap_um: float = _setting(0.4, 0.0, 10.0, why="measured: radii ruled out this short of the ceiling")
    rule_out_turned: bool = _setting(True, why="measured: safety, 2 6 at settle 0.06 went 6.4 µm deep without")
    lost_turn_rad: float = _setting(math.radians(30.0), 0.0, 2 * math.pi, why="a lost body is near the plane")
    zona_retries: int = _setting(2, 0, 100, why="assumption: frames without a zona before the search faults")
    resweeps: int = _setting(2, 0, 100, why="measured: 9 8 faulted so in every experiment before")
    stall_suction_drop_pa: float = _setting(16.0, 0.0, 1000.0, why="derived: the design's least line suction "
                                            "(25 Pa) less this leaves 9 Pa, above the true minimum from μH 0.135; 8 "
                                            "Pa did not turn 23 11 2, 16 did; 0: off")
    acceleration_ac: int | None = _setting(50, 1, 10_000, why="measured: 16.0 -> 15.2 s median (79 trials)")


@dataclass(frozen=True)
class SearchMotionSettings(_Settings):
    """How the search's tip moves and when it looks (search.py)."""

    settle_s: float = _setting(0.05, 0.0, 10.0, why="measured: with AC 50, 14.3 s median (78 at the bar)")
    step_settle_s: float = _setting(0.0, 0.0, 10.0, why="measured: 0.1 s a step was ~12 s of 5 3's 27.8 s")
    frame_every: int = _setting(2, 1, 1000, why="measured: the body stays in the CNN's range 10+ steps")
    hint_p: float = _setting(0.05, 0.0, 1.0, why="measured: every step's frame from this p")
    round_between_cycles: bool = _setting(True, why="measured: not through the focal plane, ~1 s a cycle")
    return_clearance_um: float = _setting(0.0, 0.0, 500.0, why="0: the planning clearance")
    round_y_um: float = _setting(2.0, 0.0, 100.0, why="assumption: the tip this close to the X–Z plane")


@dataclass(frozen=True)
class SearchCentringSettings(_Settings):
    """A find centred before it is handed over (search.py): keep turning while the CNN grows surer."""

    steps: int = _setting(20, 0, 1000, why="measured: 0 9 found at 7 µm, lost, 4 times without")
    p: float = _setting(0.95, 0.0, 1.0, why="measured: the CNN is this sure from 5-6 µm of defocus")
    extra_steps: int = _setting(3, 0, 1000, why="measured: a few steps more once that sure")
    drop: float = _setting(0.2, 0.0, 1.0, why="measured: p this far below its best: past focus (p is noisy)")


@dataclass(frozen=True)
class ZonaModelSettings(_Settings):
    """The search's model of the zona's 3-D shape and long axis (search.py: ZonaShape, TurnTracker)."""

    tilt_max_rad: float = _setting(math.radians(10.0), 0.0, math.pi / 2, why="assumption: the axis starts this "
                                                                            "close to the focal plane")
    section_tol_um: float = _setting(0.25, 0.0, 10.0, why="measured: the zona fit's noise")
    turn_slack: float = _setting(1.25, 1.0, 10.0, why="measured: the oocyte lags the tip, at most this many steps")
    sweep_shape: bool = _setting(True, why="measured: 5 3's first cycle turns 14° at the planned start")
    sweep_psi_tol_rad: float = _setting(math.radians(6.0), 0.0, math.pi, why="measured: fit vs truth ≤ 3.8°")
    sweep_a_tol_um: float = _setting(1.0, 0.0, 100.0, why="measured: fit vs truth ≤ 0.25 µm")
    sweep_max_rms_um: float = _setting(1.0, 0.0, 100.0, why="measured: the outline points' rms 0.2–0.7 µm")
    surface_by_focus: bool = _setting(True, why="measured: 1 4 42 s and a fault -> 32 s")
    surface_tol_um: float = _setting(1.0, 0.0, 100.0, why="measured: the section seen once 0.66 µm narrow (10 1)")


@dataclass(frozen=True)
class MechanicsSettings(_Settings):
    """The online estimate of the oocyte's E, μI, μH (orient/mechanics/estimator.py) and the first push it sets."""

    enabled: bool = _setting(True, why="issue 19: a cycle's first push from the estimate once a turn was seen")
    prior_young_modulus_log_sd: float = _setting(0.25, 0.01, 2.0, why="assumption: the paper's 10.2-17.3 kPa "
                                                                     "around the literature 15 kPa")
    prior_mu_injection_sd: float = _setting(0.05, 0.001, 1.0, why="assumption: μI 0.2 ± 0.05 (no source gives it)")
    prior_mu_holding_sd: float = _setting(0.03, 0.001, 1.0, why="assumption: μH 0.15 ± 0.03 (no source gives it)")
    threshold_log_sd: float = _setting(0.08, 0.001, 1.0, why="measured: the d' a turn is first seen at "
                                                             "brackets the threshold by a step of the controller")
    margin_sd: float = _setting(1.0, 0.0, 5.0, why="measured: the first push this many σ of the predicted "
                                                    "threshold above it")


@dataclass(frozen=True)
class SuctionSettings(_Settings):
    """Suction as a second input (orient/mechanics/suction.py): less while the tip turns, raised when it leaves."""

    enabled: bool = _setting(False, why="measured: seed 2, 5 x 4, LQR with the estimate and 8 Pa less: max 2.98 -> 2.77 µm but bench "
                                           "median 10.1 -> 11.2 s (one run 8.8 -> 30 s), 18 of 20 at the bar (19)")
    drop_pa: float = _setting(8.0, 0.0, 1000.0, why="measured: the line's start suction is unknown to the pump; "
                                                   "8 Pa below it lost 0.15 % of the design's oocytes, 16 Pa 3 %")
    floor_factor: float = _setting(2.0, 1.0, 100.0, why="assumption: never below this many times the literature "
                                                        "minimum (G - Fb)/μH")
    rate_ul_min: float = _setting(20.0, 0.01, 500.0, why="assumption: 0.08 µL in 0.24 s, quick beside a cycle")
    top_up_fraction: float | None = _setting(0.25, 0.01, 1.0, why="assumption: the leak took this share of the "
                                              "start's suction: withdraw it back (a 12 s run loses ~10 %); None: off")
    lost_hold_um: float = _setting(6.0, 0.5, 100.0, why="assumption: the zona's back this far off the holding "
                                                        "pipette is a lost hold (drift 2-6 µm/s)")


@dataclass(frozen=True)
class VisionSettings(_Settings):
    """The trained models the run's vision loads (orient/vision/models.py): a file of orient/models, or a path."""

    detector_model: str = _setting("polar_body_cnn.pt", why="measured: Table I 0.997 / AUC 1.000 schematic, 0.973 "
                                   "/ 0.992 bench style (both styles trained); polar_body_cnn_schematic.pt: the one before")
    centre_model: str | None = _setting("polar_body_centre.pt", why="measured: tangential p90 1.77 -> 1.01 px on "
                                        "the tuning designs; None: the CNN's and the outline's centre only")


@dataclass(frozen=True)
class RunSettings:
    """Every setting of a run, by concern; `RunSettings()` is the shipped configuration."""

    aspirate: AspirateSettings = field(default_factory=AspirateSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    cycle: CycleSettings = field(default_factory=CycleSettings)
    settle: SettleSettings = field(default_factory=SettleSettings)
    refocus: RefocusSettings = field(default_factory=RefocusSettings)
    turn_check: TurnCheckSettings = field(default_factory=TurnCheckSettings)
    focus_sweep: FocusSweepSettings = field(default_factory=FocusSweepSettings)
    search: SearchSettings = field(default_factory=SearchSettings)
    search_motion: SearchMotionSettings = field(default_factory=SearchMotionSettings)
    search_centring: SearchCentringSettings = field(default_factory=SearchCentringSettings)
    zona_model: ZonaModelSettings = field(default_factory=ZonaModelSettings)
    mechanics: MechanicsSettings = field(default_factory=MechanicsSettings)
    suction: SuctionSettings = field(default_factory=SuctionSettings)
    vision: VisionSettings = field(default_factory=VisionSettings)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """{section: {name: value}} (tuples as lists), for recordings, reports and TOML."""
        return {name: {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(getattr(self, name)).items()}
                for name in SECTIONS}

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Mapping[str, Any]]) -> "RunSettings":
        """Settings from {section: {name: value}}; missing names keep their defaults, unknown ones are refused."""
        return cls().merged(mapping)

    def merged(self, mapping: Mapping[str, Mapping[str, Any]]) -> "RunSettings":
        """These settings with the values of `mapping` ({section: {name: value}}) put in."""
        if not isinstance(mapping, Mapping):
            raise SettingsError(f"settings must be a table of sections, got {type(mapping).__name__}")
        out = self
        for section, values in mapping.items():
            if section not in SECTIONS:
                raise SettingsError(f"unknown settings section {section!r}; known: {', '.join(SECTIONS)}")
            if not isinstance(values, Mapping):
                raise SettingsError(f"[{section}] must be a table of name = value")
            known = {f.name for f in fields(SECTIONS[section])}
            unknown = sorted(set(values) - known)
            if unknown:
                raise SettingsError(f"unknown setting(s) {', '.join(f'{section}.{k}' for k in unknown)}; "
                                    f"known in [{section}]: {', '.join(sorted(known))}")
            out = replace(out, **{section: replace(getattr(out, section), **dict(values))})
        return out

    @classmethod
    def from_toml(cls, path: str | Path) -> "RunSettings":
        """Settings from a TOML file of [section] tables; errors name the file and the key."""
        try:
            data = tomllib.loads(Path(path).read_text())
        except OSError as exc:
            raise SettingsError(f"{path}: {exc.strerror or exc}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise SettingsError(f"{path}: not TOML ({exc})") from exc
        try:
            return cls.from_dict(data)
        except SettingsError as exc:
            raise SettingsError(f"{path}: {exc}") from exc

    def with_overrides(self, assignments: Sequence[str]) -> "RunSettings":
        """These settings with `section.name=value` assignments (TOML values: 2.0, true, [1, -1]; none for None)."""
        out = self
        for text in assignments:
            key, sep, raw = text.partition("=")
            key, raw = key.strip(), raw.strip()
            section, dot, name = key.partition(".")
            if not sep or not dot or not name:
                raise SettingsError(f"--set {text!r}: write section.name=value (e.g. search.gain=2.0)")
            if raw.lower() in ("none", "null"):
                value: Any = None
            else:
                try:
                    value = tomllib.loads(f"v = {raw}")["v"]
                except tomllib.TOMLDecodeError:
                    value = raw
            try:
                out = out.merged({section: {name: value}})
            except SettingsError as exc:
                raise SettingsError(f"--set {text!r}: {exc}") from exc
        return out


#: {section name: its settings class}, from RunSettings' own fields (one list of the sections)
SECTIONS: dict[str, type] = {f.name: f.default_factory for f in fields(RunSettings)}  # type: ignore[misc]
SECTION_OF = {cls.__name__: name for name, cls in SECTIONS.items()}


def why(section: str, name: str) -> str:
    """The one-line why of a setting's default (for docs and `--help`)."""
    f = next(f for f in fields(SECTIONS[section]) if f.name == name)
    return f.metadata.get("why", "")


def defaults_differ(settings: RunSettings) -> dict[str, dict[str, Any]]:
    """The settings that differ from the shipped defaults, {section: {name: value}}."""
    base, now = RunSettings().to_dict(), settings.to_dict()
    return {s: d for s in now if (d := {k: v for k, v in now[s].items() if base[s][k] != v})}


#: The run's settings as `RunContext` keyword arguments had them before issue 18 (recordings made then keep
#: them under `context`), and their `section.name` now.
OLD_NAMES: dict[str, str] = {
    "aspirate_pa": "aspirate.pressure_pa",
    "dropout_frames": "cycle.dropout_frames",
    "dropout_jump_um": "cycle.dropout_jump_um",
    "final_settle_frames": "settle.frames",
    "final_settle_s": "settle.hold_s",
    "focus_search": "focus_sweep.enabled",
    "focus_sweep_coarse_um": "focus_sweep.coarse_um",
    "focus_sweep_fill_p": "focus_sweep.fill_p",
    "focus_sweep_stop_early": "focus_sweep.stop_early",
    "glitch_back_rad": "cycle.glitch_back_rad",
    "keep_up_fraction": "cycle.keep_up_fraction",
    "keep_up_steps": "cycle.keep_up_steps",
    "max_cycles": "cycle.max_cycles",
    "max_lead_steps": "cycle.max_lead_steps",
    "max_search_cycles": "search.max_cycles",
    "max_slipping_cycles": "cycle.max_slipping_cycles",
    "min_lead_steps": "cycle.min_lead_steps",
    "refocus": "refocus.enabled",
    "refocus_coarse_um": "refocus.coarse_um",
    "refocus_fine_um": "refocus.fine_um",
    "refocus_frames": "refocus.frames",
    "refocus_reach_um": "refocus.reach_um",
    "refocus_span_um": "refocus.span_um",
    "refocus_window_um": "refocus.window_um",
    "search_acceleration_ac": "search.acceleration_ac",
    "search_ambiguity_um": "search.ambiguity_um",
    "search_ceiling_um": "search.ceiling_um",
    "search_centre_drop": "search_centring.drop",
    "search_centre_extra_steps": "search_centring.extra_steps",
    "search_centre_p": "search_centring.p",
    "search_centre_steps": "search_centring.steps",
    "search_contact_margin_um": "search.contact_margin_um",
    "search_deepen_um": "search.deepen_um",
    "search_directions": "search.directions",
    "search_evidence_um": "search.evidence_um",
    "search_frame_every": "search_motion.frame_every",
    "search_gain": "search.gain",
    "search_grip_margin_rad": "search.grip_margin_rad",
    "search_hint_p": "search_motion.hint_p",
    "search_idle_cycles": "search.idle_cycles",
    "search_lost_turn_rad": "search.lost_turn_rad",
    "search_max_s": "search.max_s",
    "search_min_cycle_steps": "search.min_cycle_steps",
    "search_probe_steps": "search.probe_steps",
    "search_resweeps": "search.resweeps",
    "search_return_clearance_um": "search_motion.return_clearance_um",
    "search_round_between_cycles": "search_motion.round_between_cycles",
    "search_round_y_um": "search_motion.round_y_um",
    "search_rule_out_gap_um": "search.rule_out_gap_um",
    "search_rule_out_turned": "search.rule_out_turned",
    "search_rule_outs": "search.rule_outs",
    "search_section_tol_um": "zona_model.section_tol_um",
    "search_settle_s": "search_motion.settle_s",
    "search_step_settle_s": "search_motion.step_settle_s",
    "search_surface_by_focus": "zona_model.surface_by_focus",
    "search_surface_tol_um": "zona_model.surface_tol_um",
    "search_sweep_a_tol_um": "zona_model.sweep_a_tol_um",
    "search_sweep_max_rms_um": "zona_model.sweep_max_rms_um",
    "search_sweep_psi_tol_rad": "zona_model.sweep_psi_tol_rad",
    "search_sweep_shape": "zona_model.sweep_shape",
    "search_tilt_max_rad": "zona_model.tilt_max_rad",
    "search_total_max_s": "search.total_max_s",
    "search_turn_max_rad": "search.turn_max_rad",
    "search_turn_slack": "zona_model.turn_slack",
    "search_turns_rad": "search.turns_rad",
    "search_zona_retries": "search.zona_retries",
    "seen_depth_slack_um": "cycle.seen_depth_slack_um",
    "settle_s": "cycle.settle_s",
    "stuck_steps": "cycle.stuck_steps",
    "tolerance_rad": "cycle.tolerance_rad",
    "turn_check": "turn_check.enabled",
    "turn_check_cycles_min_ellipticity": "turn_check.cycles_min_ellipticity",
    "turn_check_cycles_min_rad": "turn_check.cycles_min_rad",
    "turn_check_jump_rad": "turn_check.jump_rad",
    "turn_check_min_ellipticity": "turn_check.min_ellipticity",
    "turn_check_min_rad": "turn_check.min_rad",
    "turn_check_reject_um": "turn_check.reject_um",
    "turn_check_share": "turn_check.share",
}


def from_old_context(context: Mapping[str, Any]) -> RunSettings:
    """`RunSettings()` with a pre-issue-18 recording's `context` overrides (old flat names) put in."""
    mapping: dict[str, dict[str, Any]] = {}
    for name, value in context.items():
        if name not in OLD_NAMES:
            raise SettingsError(f"recorded setting {name!r} is not one the run takes any more "
                                f"(docs/notes/removed_switches.md)")
        section, key = OLD_NAMES[name].split(".")
        mapping.setdefault(section, {})[key] = value
    return RunSettings.from_dict(mapping)

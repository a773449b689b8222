"""Every model and controller parameter of the orientation method, in one place.

Units are in the names (micrometres, seconds, radians, micronewtons, kPa); the
paper's values are the defaults, each with its source. Where the paper gives no
value (friction coefficients, tip angle, densities, aspiration, the lumped plant,
the LQR weights) the default is an assumption, said so beside it, chosen to fit
what the paper does report (Fig. 8: ~2–2.8 µm indentation, ~70° in one cycle,
slip overcome in ~1.2 s). Invalid values raise ValueError naming the parameter
and its allowed range, so a bad configuration fails before it reaches the bench.

Force unit: µN. Stress: 1 kPa = 1e-3 µN/µm². Torque: µN·µm.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

from rig.config import INDENTATION_CEILING_UM


def _check_range(name: str, value: float, low: float, high: float, *, low_open: bool = False,
                 high_open: bool = False) -> None:
    """Raise ValueError unless low ≤ value ≤ high (bounds open where asked)."""
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and (
        value < high if high_open else value <= high)
    if not ok:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise ValueError(f"{name} = {value!r} is outside its allowed range {lo}{low}, {high}{hi}")


@dataclass(frozen=True)
class OocyteParameters:
    """The oocyte as the controller believes it to be (literature values, no calibration)."""

    radius_um: float = 60.0            # paper §VI: "radius around 60 µm"
    zona_thickness_um: float = 8.0     # paper §VI: "zona pellucida thickness around 8 µm"
    young_modulus_kpa: float = 15.0    # paper Fig. 9(b): measured 10.2–17.3 kPa; the literature value
    #                                    used by the paper is not stated, 15 kPa sits in that range
    poisson_ratio: float = 0.5         # paper eq. (6): "typical value of 0.5"
    cell_density_kg_m3: float = 1050.0   # assumption (mammalian oocytes ~1.05 g/mL); only sets G
    medium_density_kg_m3: float = 1007.0  # assumption (culture medium ~1.007 g/mL); only sets Fb

    def __post_init__(self) -> None:
        _check_range("radius_um", self.radius_um, 1.0, 1000.0)
        _check_range("zona_thickness_um", self.zona_thickness_um, 0.1, 100.0)
        _check_range("young_modulus_kpa", self.young_modulus_kpa, 0.0, 1e6, low_open=True)
        _check_range("poisson_ratio", self.poisson_ratio, 0.0, 0.5)
        _check_range("cell_density_kg_m3", self.cell_density_kg_m3, 500.0, 3000.0)
        _check_range("medium_density_kg_m3", self.medium_density_kg_m3, 500.0, 3000.0)


@dataclass(frozen=True)
class FrictionParameters:
    """Friction coefficients μI (injection pipette–zona) and μH (holding pipette–zona)."""

    mu_injection: float = 0.2   # assumption: the paper uses literature values without stating them;
    mu_holding: float = 0.15    # these put the start constraint (eq. 5) at α > 19.8°, which leaves
    #                             a ~70° cycle as in Fig. 8

    def __post_init__(self) -> None:
        _check_range("mu_injection", self.mu_injection, 0.0, 5.0)
        _check_range("mu_holding", self.mu_holding, 0.0, 5.0, low_open=True)


@dataclass(frozen=True)
class PipetteParameters:
    """The two micropipettes: injection tip geometry and holding pipette aspiration."""

    tip_half_apex_angle_rad: float = math.radians(10.0)  # assumption: λ of eq. (6) is not stated; a
    #                                                      slender drawn-glass ICSI tip (MIC-50-35), ~10°
    holding_inner_radius_um: float = 10.0   # assumption: MPH-SM-35 holding pipette, ~20 µm inner diameter
    aspiration_pressure_pa: float = 40.0    # assumption: "gentle" suction, ~5× the Fh,min = (G − Fb)/μH of
    #                                         the literature values (~8 Pa); gives the ~2–3 µm at a
    #                                         cycle's start of Fig. 8(d). Set it to the pump's actual value.

    def __post_init__(self) -> None:
        _check_range("tip_half_apex_angle_rad", self.tip_half_apex_angle_rad, 0.0, math.pi / 2,
                     low_open=True, high_open=True)
        _check_range("holding_inner_radius_um", self.holding_inner_radius_um, 0.1, 1000.0)
        _check_range("aspiration_pressure_pa", self.aspiration_pressure_pa, 0.0, 1e5, low_open=True)

    @property
    def aspiration_force_un(self) -> float:
        """Fh = Δp · π r² (1 Pa·µm² = 1e-6 µN): the aspiration force eq. (5) uses."""
        return self.aspiration_pressure_pa * math.pi * self.holding_inner_radius_um ** 2 * 1e-6


@dataclass(frozen=True)
class StepParameters:
    """The orientation step: Δθd per control cycle and the rotation speed."""

    step_rad: float = math.radians(1.0)    # paper §V: Δθd = 1° per orientation step
    rate_rad_s: float = math.radians(30.0)  # paper §V-A: "rotation speed is constant at 30°/s"

    def __post_init__(self) -> None:
        _check_range("step_rad", self.step_rad, 0.0, math.radians(10.0), low_open=True)
        _check_range("rate_rad_s", self.rate_rad_s, 0.0, math.radians(360.0), low_open=True)

    @property
    def dt_s(self) -> float:
        """Duration of one orientation step (1°/30°/s = 1/30 s, one camera frame)."""
        return self.step_rad / self.rate_rad_s


@dataclass(frozen=True)
class IndentationLimits:
    """Safety bounds on the commanded indentation d'; every controller clips to them."""

    ceiling_um: float = INDENTATION_CEILING_UM   # the rig's safety ceiling (rig/config.py), written there once
    floor_um: float = 0.0     # no negative indentation (the tip never leaves contact mid-cycle)

    def __post_init__(self) -> None:
        _check_range("ceiling_um", self.ceiling_um, 0.0, 8.0, low_open=True, high_open=True)
        _check_range("floor_um", self.floor_um, 0.0, self.ceiling_um, high_open=True)

    def clip(self, indentation_um: float) -> float:
        """The indentation brought inside [floor, ceiling]."""
        return min(max(indentation_um, self.floor_um), self.ceiling_um)


@dataclass(frozen=True)
class PlantParameters:
    """Lumped first-order plant standing in for eq. (7), which the paper leaves without I or D.

    I θ̈ + D θ̇ = S (d'² − d²) with τ = I/D and g = S/D gives eq. (12) with
    A = [[0, 1], [0, −1/τ]], B = [[0], [g/τ]] and u = d'² − d² in µm² (S folded in).
    """

    lag_time_constant_s: float = 1.0 / 30.0   # assumption: one camera frame; inertia is negligible
    rate_gain_rad_s_per_um2: float = 0.038     # identified: with Q = w1·I₂ the LQR's kd/kp depends
    #                                            only on the plant; 0.038 rad/s per µm² reproduces the
    #                                            paper's kd/kp (0.0091/0.077) at the default weights

    def __post_init__(self) -> None:
        _check_range("lag_time_constant_s", self.lag_time_constant_s, 1e-6, 100.0)
        _check_range("rate_gain_rad_s_per_um2", self.rate_gain_rad_s_per_um2, 0.0, 1e3, low_open=True)


@dataclass(frozen=True)
class LqrWeights:
    """Cost weights of eq. (14): w1 on the orientation state, w2 on the deformation input."""

    w1: float = 20.0   # assumption (paper gives K, not the weights): with w2 = 1 these give
    w2: float = 1.0    # kp = √(w1/w2) = 4.47 µm²/rad = 0.078 µm²/deg, the paper's kp = 0.077

    def __post_init__(self) -> None:
        _check_range("w1", self.w1, 0.0, 1e9, low_open=True)
        _check_range("w2", self.w2, 0.0, 1e9, low_open=True)


@dataclass(frozen=True)
class PidGains:
    """Gains of the PID baseline, eq. (19): d' = d + kP e + kI ∫e dt + kD ė (e in rad)."""

    kp_um_per_rad: float = 0.40      # paper §VI: kP = 0.40 (tuned experimentally)
    ki_um_per_rad_s: float = 0.05    # paper §VI: kI = 0.05
    kd_um_s_per_rad: float = 0.08    # paper §VI: kD = 0.08

    def __post_init__(self) -> None:
        _check_range("kp_um_per_rad", self.kp_um_per_rad, 0.0, 1e3)
        _check_range("ki_um_per_rad_s", self.ki_um_per_rad_s, 0.0, 1e3)
        _check_range("kd_um_s_per_rad", self.kd_um_s_per_rad, 0.0, 1e3)


@dataclass(frozen=True)
class PlanningParameters:
    """Where a cycle may start and how the tip moves between cycles."""

    start_margin_rad: float = math.radians(2.0)   # safety choice: keep α this far above the eq. (5) bound
    start_indentation_max_um: float = 3.0         # safety choice: start where d (eq. 6) ≤ this; the
    #                                               paper's maximum deformation was 2.70 ± 0.37 µm
    start_search_step_rad: float = math.radians(0.25)
    start_separation_rad: float = math.radians(5.0)  # paper §V-A: "the starting position is not the
    #                                               same in each cycle": a new start at least this far
    #                                               (on the oocyte's own contour) from the last one
    normal_limit_rad: float = math.pi / 2         # paper §V-A: the cycle ends where the pipette is tangent
    #                                               to the contour, i.e. the normal α turns vertical; for a
    #                                               circle that is the paper's θ + γ = 90°
    clearance_um: float = 15.0                    # safety choice: tip distance outside the zona when moving
    transfer_arc_step_rad: float = math.radians(10.0)

    def __post_init__(self) -> None:
        _check_range("start_margin_rad", self.start_margin_rad, 0.0, math.radians(60.0))
        _check_range("start_indentation_max_um", self.start_indentation_max_um, 0.0, 8.0, low_open=True)
        _check_range("start_search_step_rad", self.start_search_step_rad, 1e-4, math.radians(5.0))
        _check_range("start_separation_rad", self.start_separation_rad, 0.0, math.radians(45.0))
        _check_range("normal_limit_rad", self.normal_limit_rad, math.radians(30.0), math.pi / 2)
        _check_range("clearance_um", self.clearance_um, 1.0, 500.0)
        _check_range("transfer_arc_step_rad", self.transfer_arc_step_rad, math.radians(1.0),
                     math.radians(30.0))


@dataclass(frozen=True)
class Parameters:
    """All parameters of the method; `Parameters()` is the paper's configuration."""

    oocyte: OocyteParameters = field(default_factory=OocyteParameters)
    friction: FrictionParameters = field(default_factory=FrictionParameters)
    pipettes: PipetteParameters = field(default_factory=PipetteParameters)
    step: StepParameters = field(default_factory=StepParameters)
    limits: IndentationLimits = field(default_factory=IndentationLimits)
    plant: PlantParameters = field(default_factory=PlantParameters)
    lqr: LqrWeights = field(default_factory=LqrWeights)
    pid: PidGains = field(default_factory=PidGains)
    planning: PlanningParameters = field(default_factory=PlanningParameters)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Mapping[str, Any]]) -> "Parameters":
        """Parameters from {section: {field: value}} (e.g. a TOML table); unknown names are refused."""
        sections = {f.name: f for f in fields(cls)}
        kwargs = {}
        for section, values in mapping.items():
            if section not in sections:
                raise ValueError(f"unknown parameter section {section!r}; known: {', '.join(sections)}")
            section_type = sections[section].default_factory
            known = {f.name for f in fields(section_type)}
            unknown = set(values) - known
            if unknown:
                raise ValueError(f"unknown parameter(s) {', '.join(sorted(unknown))} in [{section}]; "
                                 f"known: {', '.join(sorted(known))}")
            kwargs[section] = section_type(**{k: float(v) for k, v in values.items()})
        return cls(**kwargs)

    def to_dict(self) -> dict[str, dict[str, float]]:
        """{section: {field: value}}, for recordings and reports."""
        return asdict(self)

    def __post_init__(self) -> None:
        if self.limits.ceiling_um >= self.oocyte.zona_thickness_um:
            raise ValueError(
                f"limits.ceiling_um = {self.limits.ceiling_um} must stay below "
                f"oocyte.zona_thickness_um = {self.oocyte.zona_thickness_um}")


#: The paper's configuration.
DEFAULT = Parameters()

#: The paper's reported LQR gains (§VI), read as e in degrees and u/S in µm² (see docs/control.md).
PAPER_KP_UM2_PER_DEG = 0.077
PAPER_KD_UM2_S_PER_DEG = 0.0091

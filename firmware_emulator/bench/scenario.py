"""Scenarios: one oocyte and its start, from a TOML file plus a seed for what it leaves out.

A scenario file has optional sections `[oocyte]`, `[polar_body]`, `[mechanics]`,
`[holding]`, `[injection]`, `[camera]`, `[debris]` and a list `[[faults]]`; every key is
optional. `draw_scenario(raw, seed)` draws *every* field from the paper's ranges in a
fixed order and then applies the given values, so a field's draw does not depend on
which other fields a file sets: same file and seed, same world.

Units are in the names (µm, kPa, Pa, deg, s). Angles here are degrees (an edge: files
are written by people); the world converts them to radians. Azimuths follow the image
convention of the whole bench: 0° = 3 o'clock, +90° = 12 o'clock (counter-clockwise on
screen); elevation is positive above the focal plane (towards +z).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"


class ScenarioError(ValueError):
    """A scenario file or dict is malformed: unknown key, wrong type, impossible value."""


@dataclass
class OocyteParams:
    """Geometry of the outer zona contour (an ellipsoid with semi-axes a ≥ b = c)."""

    radius_um: float = 60.0  # mean in-plane radius sqrt(a b)
    ellipticity: float = 0.1  # (a - b) / a, the paper's 0.007..0.203
    major_axis_deg: float = 0.0  # in-plane angle of the major axis (image convention)
    tilt_deg: float = 0.0  # out-of-plane tilt of the major axis about the bench y axis
    zona_thickness_um: float = 8.0
    perivitelline_um: float = 3.0  # gap between zona and cytoplasm
    cytoplasm_offset_um: tuple[float, float] = (0.0, 0.0)  # cytoplasm centre vs zona centre
    density_contrast_kg_m3: float = 50.0  # oocyte minus medium density


@dataclass
class PolarBodyParams:
    """The polar body in the perivitelline space, at an orientation on the sphere."""

    radius_um: float = 6.0
    aspect: float = 1.1  # long over short axis of its outline
    azimuth_deg: float = 90.0  # in-plane angle about the oocyte centre (0 = 3 o'clock)
    elevation_deg: float = 0.0  # above (+) / below (-) the focal plane
    texture: float = 0.5  # 0 smooth .. 1 strongly granular
    darkness: float = 0.5  # 0 pale .. 1 dark body
    lobes: float = 0.1  # irregularity of the outline (0 = a clean ellipse)


@dataclass
class MechanicsParams:
    """Hidden true mechanics, drawn per oocyte; the controller only has literature values."""

    young_modulus_kpa: float = 13.0
    poisson_ratio: float = 0.5
    contact_stiffening: float = 0.15  # nonlinear term of the true contact law (not Hertz)
    contact_exponent: float = 2.0  # exponent of the true contact law (Sneddon cone: 2)
    mu_injection_static: float = 0.28
    mu_injection_kinetic: float = 0.25
    mu_holding_static: float = 0.16
    mu_holding_kinetic: float = 0.14
    rotational_damping_nn_um_s: float = 100.0  # viscous lag of the rotation (torque per rad/s)
    tangential_compliance_um: float = 0.8  # elastic stick travel before slip


@dataclass
class HoldingParams:
    """The holding pipette at 9 o'clock and the suction of its pump."""

    inner_radius_um: float = 10.0
    outer_radius_um: float = 45.0
    suction_pa: float = 40.0  # used when the world's inputs give no pump (render)
    damage_aspiration_um: float = 4.0  # aspirated zona length counted as damage


@dataclass
class InjectionParams:
    """The injection pipette entering from 3 o'clock and its start."""

    half_apex_deg: float = 10.0  # λ of the conical tip
    tip_radius_um: float = 1.0
    shaft_radius_um: float = 4.5
    axis_deg: float = 180.0  # in-plane direction the tip points to (180 = towards 9 o'clock)
    start_um: tuple[float, float, float] | None = None  # tip start in the bench frame


@dataclass
class CameraParams:
    """Optics and sensor of the 20x bright-field camera (hidden rendering truth)."""

    um_per_px: float = 0.36
    width_px: int = 1296
    height_px: int = 966
    fps: float = 30.0
    holding_tip_px: tuple[float, float] = (420.0, 483.0)  # where the bench origin is imaged
    focus_offset_um: float = 0.0  # focal plane z relative to the oocyte centre
    brightness_dn: float = 150.0
    vignetting: float = 0.35
    read_noise_dn: float = 2.0
    gain_e_per_dn: float = 8.0
    zona_contrast: float = 0.5  # 0 faint .. 1 strong ring
    zona_polarity: float = 0.0  # -1 dark band .. +1 bright band
    cytoplasm_darkness: float = 0.5
    cytoplasm_granularity: float = 0.5
    halo: float = 0.5  # bright halo beside edges (phase effect)
    rotation_deg: float = 0.0  # the image turned counter-clockwise on screen against the stage axes


@dataclass
class MountingParams:
    """How the camera and the manipulators are really mounted (hidden from the controller).

    `hidden = false` (the default): the camera at its nominal scale, unturned, the manipulators'
    axes along the bench's, as every bench drew before. `hidden = true`: what is not given is drawn
    from the seed (its own stream, so no other field moves): the camera's scale within ±5 % of
    `camera.um_per_px` and its rotation within ±3°, each manipulator's X/Y/Z block turned about z
    (±3°), the injection's approach axis off by ±3° and its tip start off by ±30 µm in x and y,
    and a dish texture the camera can track. The rig file keeps what the user believes."""

    hidden: bool = False
    camera_scale: float = 1.0  # true um_per_px over the nominal camera.um_per_px
    camera_rotation_deg: float = 0.0  # becomes camera.rotation_deg
    holding_yaw_deg: float = 0.0  # the holding manipulator's X/Y/Z axes turned about z (ccw from above)
    injection_yaw_deg: float = 0.0
    injection_offset_um: tuple[float, float] = (0.0, 0.0)  # tip start off the nominal one (bench x, y)
    injection_axis_offset_deg: float = 0.0  # the approach axis (and pipette) turned off injection.axis_deg
    dish_texture: bool = False  # a faint texture fixed to the dish (on with `hidden`)
    resolved: bool = False  # set once applied to the camera and injection (a written-back scenario is not turned twice)


def draw_mounting(seed: int) -> dict[str, Any]:
    """The hidden mounting of a bench, from its own stream of the seed."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x3047]))
    u = rng.uniform
    return {
        "camera_scale": 1.0 + u(-0.05, 0.05),
        "camera_rotation_deg": u(-3.0, 3.0),
        "holding_yaw_deg": u(-3.0, 3.0),
        "injection_yaw_deg": u(-3.0, 3.0),
        "injection_offset_um": (u(-30.0, 30.0), u(-30.0, 30.0)),
        "injection_axis_offset_deg": u(-3.0, 3.0),
        "dish_texture": True,
    }


@dataclass
class DebrisParams:
    """A few particles in the dish, some of polar-body size (look-alikes)."""

    count: int = 5
    lookalikes: int = 1


@dataclass
class Fault:
    """A fault injected into the world at a time: `suction_drop` (factor), `focus_drift`
    (rate_um_s), `release` (the oocyte comes off the holding pipette)."""

    kind: str
    at_s: float = 0.0
    factor: float = 0.1
    rate_um_s: float = 1.0


@dataclass
class Scenario:
    """Everything the world needs for one oocyte, resolved (no missing values)."""

    seed: int
    name: str = "drawn"
    oocyte: OocyteParams = field(default_factory=OocyteParams)
    polar_body: PolarBodyParams = field(default_factory=PolarBodyParams)
    mechanics: MechanicsParams = field(default_factory=MechanicsParams)
    holding: HoldingParams = field(default_factory=HoldingParams)
    injection: InjectionParams = field(default_factory=InjectionParams)
    camera: CameraParams = field(default_factory=CameraParams)
    debris: DebrisParams = field(default_factory=DebrisParams)
    mounting: MountingParams = field(default_factory=MountingParams)
    faults: list[Fault] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """A plain dict (JSON/TOML friendly) that `draw_scenario` maps back to this scenario."""
        return dataclasses.asdict(self)


SECTIONS: dict[str, type] = {
    "oocyte": OocyteParams,
    "polar_body": PolarBodyParams,
    "mechanics": MechanicsParams,
    "holding": HoldingParams,
    "injection": InjectionParams,
    "camera": CameraParams,
    "debris": DebrisParams,
    "mounting": MountingParams,
}


def load_scenario_file(path: str | Path) -> dict[str, Any]:
    """Read a scenario TOML file into a raw dict; a bare name looks in the packaged scenarios."""
    p = Path(path)
    if not p.exists() and not p.suffix and (SCENARIO_DIR / f"{p.name}.toml").exists():
        p = SCENARIO_DIR / f"{p.name}.toml"
    try:
        with open(p, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ScenarioError(f"scenario file not found: {p}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario file {p} is not valid TOML: {exc}") from exc
    raw.setdefault("name", p.stem)
    return raw


def _draw_defaults(rng: np.random.Generator) -> dict[str, dict[str, Any]]:
    """Every field drawn from the paper's ranges, always in the same order."""
    u = rng.uniform
    ell = u(0.1, 0.203) if rng.random() < 11 / 15 else u(0.007, 0.1)
    # Polar body: about half of the oocytes start with it near the focal plane.
    near_focus = rng.random() < 0.5
    elevation = u(-6.0, 6.0) if near_focus else float(rng.choice([-1.0, 1.0])) * u(8.0, 70.0)
    e_kpa = u(8.0, 18.0)
    # near the controller's literature values (μI ≈ 0.2, μH ≈ 0.15) but per oocyte; the
    # pipette must grip better than the holder or no indentation can turn the oocyte
    mu_hs = u(0.12, 0.2)
    mu_is = u(max(0.18, 1.25 * mu_hs), 0.35)
    d: dict[str, dict[str, Any]] = {
        "oocyte": {
            "radius_um": u(54.0, 66.0),
            "ellipticity": ell,
            "major_axis_deg": u(0.0, 180.0),
            "tilt_deg": u(-10.0, 10.0),
            "zona_thickness_um": u(6.5, 9.5),
            "perivitelline_um": u(1.5, 5.0),
            "cytoplasm_offset_um": (u(-2.0, 2.0), u(-2.0, 2.0)),
            "density_contrast_kg_m3": u(30.0, 70.0),
        },
        "polar_body": {
            "radius_um": u(5.0, 7.5),
            "aspect": u(1.0, 1.35),
            "azimuth_deg": u(-180.0, 180.0),
            "elevation_deg": elevation,
            "texture": u(0.0, 1.0),
            "darkness": u(0.0, 1.0),
            "lobes": u(0.0, 0.25),
        },
        "mechanics": {
            "young_modulus_kpa": e_kpa,
            "poisson_ratio": 0.5,
            "contact_stiffening": u(0.05, 0.3),
            "contact_exponent": u(1.8, 2.2),
            "mu_injection_static": mu_is,
            "mu_injection_kinetic": mu_is * u(0.8, 0.92),
            "mu_holding_static": mu_hs,
            "mu_holding_kinetic": mu_hs * u(0.8, 0.92),
            "rotational_damping_nn_um_s": u(50.0, 150.0),
            "tangential_compliance_um": u(0.5, 1.2),
        },
        "holding": {
            "inner_radius_um": u(8.0, 12.0),
            "outer_radius_um": u(38.0, 55.0),
            "suction_pa": u(25.0, 60.0),
            "damage_aspiration_um": 4.0,
        },
        "injection": {
            "half_apex_deg": u(8.0, 12.0),
            "tip_radius_um": u(0.7, 1.5),
            "shaft_radius_um": u(3.5, 5.5),
            "axis_deg": 180.0 + u(-4.0, 4.0),
            "start_um": None,
        },
        "camera": {
            "um_per_px": 0.36,
            "width_px": 1296,
            "height_px": 966,
            "fps": 30.0,
            "holding_tip_px": (u(330.0, 480.0), u(400.0, 566.0)),
            "focus_offset_um": u(-1.0, 1.0),
            "brightness_dn": u(120.0, 175.0),
            "vignetting": u(0.15, 0.55),
            "read_noise_dn": u(1.2, 3.0),
            "gain_e_per_dn": u(4.0, 12.0),
            "zona_contrast": u(0.25, 1.0),
            "zona_polarity": u(-1.0, 1.0),
            "cytoplasm_darkness": u(0.2, 0.9),
            "cytoplasm_granularity": u(0.2, 1.0),
            "halo": u(0.0, 1.0),
        },
        "debris": {"count": int(rng.integers(2, 9)), "lookalikes": int(rng.integers(0, 3))},
        "mounting": {},  # drawn from its own stream, and only when hidden (`_apply_mounting`)
    }
    return d


def _coerce(section: str, cls: type, values: dict[str, Any]) -> Any:
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in values:
        if key not in names:
            raise ScenarioError(f"unknown key [{section}].{key}; known: {', '.join(sorted(names))}")
    out = {}
    for key, val in values.items():
        default = names[key].default
        if isinstance(val, list):
            val = tuple(float(v) for v in val)
        elif isinstance(default, bool):
            val = bool(val)
        elif isinstance(default, int) and not isinstance(default, bool):
            if not isinstance(val, (int, float)):
                raise ScenarioError(f"[{section}].{key} must be a number, got {val!r}")
            val = int(val)
        elif isinstance(default, float):
            if not isinstance(val, (int, float)):
                raise ScenarioError(f"[{section}].{key} must be a number, got {val!r}")
            val = float(val)
        out[key] = val
    return cls(**out)


def draw_scenario(raw: dict[str, Any] | None, seed: int) -> Scenario:
    """Resolve a raw scenario (from TOML, or None) with a seed into a complete `Scenario`.

    Given values win; everything else is drawn from the paper's ranges (radius ~60 µm,
    ellipticity 0.007–0.203, E 8–18 kPa, polar body 10–15 µm, ...). Deterministic.
    """
    raw = dict(raw or {})
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0B5E]))
    drawn = _draw_defaults(rng)
    known = set(SECTIONS) | {"name", "faults", "seed", "description"}
    for key in raw:
        if key not in known:
            raise ScenarioError(f"unknown scenario section or key {key!r}")
    sections = {}
    for name, cls in SECTIONS.items():
        given = raw.get(name) or {}
        if not isinstance(given, dict):
            raise ScenarioError(f"[{name}] must be a table")
        merged = {**drawn[name], **given}
        sections[name] = _coerce(name, cls, merged)
    faults = []
    for i, f in enumerate(raw.get("faults") or []):
        if not isinstance(f, dict) or "kind" not in f:
            raise ScenarioError(f"[[faults]] entry {i} needs a kind")
        if f["kind"] not in {"suction_drop", "focus_drift", "release"}:
            raise ScenarioError(f"[[faults]] entry {i}: unknown kind {f['kind']!r}")
        faults.append(_coerce("faults", Fault, f))
    _apply_mounting(raw, sections, seed)
    _validate(sections)
    return Scenario(seed=int(seed), name=str(raw.get("name", "drawn")), faults=faults, **sections)


def _apply_mounting(raw: dict[str, Any], sections: dict[str, Any], seed: int) -> None:
    """A hidden mounting: what the file does not give drawn, and put where the world and camera read it.

    Applied once, when the mounting is first resolved (`hidden` and not yet `resolved` in the camera):
    a scenario written back with `to_dict` carries the true values and is not turned twice."""
    given = dict(raw.get("mounting") or {})
    if not sections["mounting"].hidden or sections["mounting"].resolved:
        return
    m = _coerce("mounting", MountingParams, {**draw_mounting(seed), **given, "hidden": True, "resolved": True})
    sections["mounting"] = m
    cam, inj = sections["camera"], sections["injection"]
    sections["camera"] = dataclasses.replace(cam, um_per_px=cam.um_per_px * m.camera_scale,
                                             rotation_deg=cam.rotation_deg + m.camera_rotation_deg)
    sections["injection"] = dataclasses.replace(inj, axis_deg=inj.axis_deg + m.injection_axis_offset_deg)


def _validate(s: dict[str, Any]) -> None:
    o, pb, m, h = s["oocyte"], s["polar_body"], s["mechanics"], s["holding"]
    checks = [
        (20.0 <= o.radius_um <= 150.0, "oocyte.radius_um must be 20..150"),
        (0.0 <= o.ellipticity < 0.5, "oocyte.ellipticity must be 0..0.5"),
        (0.5 <= o.zona_thickness_um < o.radius_um / 3, "oocyte.zona_thickness_um out of range"),
        (0.0 <= o.perivitelline_um < o.radius_um / 3, "oocyte.perivitelline_um out of range"),
        (1.0 <= pb.radius_um <= 20.0, "polar_body.radius_um must be 1..20"),
        (1.0 <= pb.aspect <= 2.0, "polar_body.aspect must be 1..2"),
        (-90.0 <= pb.elevation_deg <= 90.0, "polar_body.elevation_deg must be -90..90"),
        (m.young_modulus_kpa > 0, "mechanics.young_modulus_kpa must be > 0"),
        (0.0 <= m.poisson_ratio < 0.5 + 1e-9, "mechanics.poisson_ratio must be 0..0.5"),
        (m.mu_injection_kinetic <= m.mu_injection_static, "kinetic friction must not exceed static"),
        (m.mu_holding_kinetic <= m.mu_holding_static, "kinetic friction must not exceed static"),
        (0 < h.inner_radius_um < h.outer_radius_um, "holding radii must be 0 < inner < outer"),
        (s["debris"].count >= 0 and s["debris"].lookalikes >= 0, "debris counts must be >= 0"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ScenarioError(msg)

"""The rig configuration file (TOML): each device's port, baud rate, units and limits.

One file shape serves the real bench and the emulated one; on the emulated bench a port
may be given as "emulated" and the wiring module puts its pty there. Errors name the
file and the key, and unknown keys are refused (a typo must not silently become a
default on a real bench).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_type_hints

EMULATED = "emulated"


class ConfigError(ValueError):
    """The rig configuration is malformed; the message names the file and the key."""


@dataclass
class Range:
    min: float
    max: float

    def __post_init__(self) -> None:
        if self.min > self.max:
            raise ValueError(f"range min {self.min} is above max {self.max}")

    def contains(self, value: float) -> bool:
        return self.min <= value <= self.max


@dataclass
class StageConfig:
    """Prior ProScan III with an H117 stage."""

    port: str = EMULATED
    baudrate: int = 9600
    timeout_s: float = 1.0
    resolution_um: float = 1.0  # µm per user unit (RES,s)
    speed_percent: int = 100  # SMS
    travel_x_um: Range = field(default_factory=lambda: Range(-57000.0, 57000.0))
    travel_y_um: Range = field(default_factory=lambda: Range(-37000.0, 37000.0))


@dataclass
class ManipulatorConfig:
    """A Siskiyou MX7600 on an MC-2000 (MicroMo MVP 2001 nodes)."""

    port: str = EMULATED
    baudrate: int = 38400
    timeout_s: float = 1.0
    counts_per_um: float = 198.472  # 198472 counts per mm (Siskiyou client)
    echo: bool = True
    leading_terminator: bool = True
    node_t: int = 1  # approach (diagonal) axis
    node_x: int = 2
    node_y: int = 3
    node_z: int = 4
    speed: int = 1000  # SP
    acceleration: int = 25  # AC
    # where the manipulator's zero sits in the bench frame, and its approach angle
    origin_um: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    approach_angle_deg: float = 30.0
    # the software travel limits (LL -, LL) programmed in each node of this controller, µm from
    # the node's zero: the controller's own; `orient check` reads them to tell the two apart
    travel_um: Range = field(default_factory=lambda: Range(-20000.0, 20000.0))
    # workspace box in the bench frame (never into the holding pipette or the dish)
    workspace_x_um: Range = field(default_factory=lambda: Range(-2000.0, 2000.0))
    workspace_y_um: Range = field(default_factory=lambda: Range(-2000.0, 2000.0))
    workspace_z_um: Range = field(default_factory=lambda: Range(-200.0, 500.0))


@dataclass
class SuctionCalibrationConfig:
    """Holding-line suction from the pump's withdrawn volume (the pump knows only volumes)."""

    pa_per_ul: float = 100.0  # the emulated holding line's default (firmware_emulator/holding_line.py)
    leak_tau_s: float = 120.0


@dataclass
class PumpConfig:
    """New Era NE-1000 in Basic mode, on the holding pipette."""

    port: str = EMULATED
    baudrate: int = 19200
    timeout_s: float = 1.0
    address: int = 0
    syringe_diameter_mm: float = 4.61
    suction: SuctionCalibrationConfig = field(default_factory=SuctionCalibrationConfig)


@dataclass
class CameraConfig:
    backend: str = EMULATED  # emulated | opencv | basler | files
    device: str = "0"  # OpenCV index or path; Basler serial; file glob
    um_per_px: float = 0.36  # 20x objective: 10 px = 3.6 µm
    rotation_deg: float = 0.0  # the image turned counter-clockwise on screen against the stage axes
    fps: float = 30.0
    width_px: int = 1296
    height_px: int = 966


# The rig's indentation ceiling (µm), written once: the safety layer refuses a deeper indentation, and the
# method's `IndentationLimits.ceiling_um` (orient/parameters.py) takes it as its default; the run's own clip
# (orient/orchestrator/tuning.py, lower) is the controller's, and the lower of the two wins (api.clipped_to_rig).
INDENTATION_CEILING_UM = 5.0  # well under the ~8 µm zona thickness; the paper's maxima were < 4 µm


@dataclass
class SafetyConfig:
    indentation_ceiling_um: float = INDENTATION_CEILING_UM
    speed_ceiling_um_s: float = 500.0
    suction_pa: Range = field(default_factory=lambda: Range(0.0, 3000.0))
    # the focus drive (µm from where it was at power-on, + up): a few oocyte radii each way
    focus_range_um: Range = field(default_factory=lambda: Range(-200.0, 200.0))


@dataclass
class CameraCalibration:
    """The camera against the stage as `orient calibrate camera` measured it (0 µm/px: not measured)."""

    um_per_px: float = 0.0
    rotation_deg: float = 0.0
    um_per_px_sd: float = 0.0  # standard error of the fit
    rotation_sd_deg: float = 0.0
    skew_deg: float = 0.0  # the angle between the stage axes' images less 90° (a check: near 0)
    rms_px: float = 0.0  # residual of the tracked shifts
    measured_at: str = ""

    @property
    def measured(self) -> bool:
        return self.um_per_px > 0.0


@dataclass
class PipetteCalibration:
    """A manipulator against the bench as `orient calibrate pipettes` measured it (zero axes: not measured).

    `origin_um`: where the tip is (bench frame) with the X/Y/Z axes at 0; `x_axis`, `y_axis`,
    `z_axis`, `t_axis`: the bench directions the axes move the tip along (unit vectors);
    `tip_px`: the tip's pixel where it was found."""

    origin_um: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    x_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    y_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    z_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    t_axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    tip_px: list[float] = field(default_factory=lambda: [0.0, 0.0])
    measured_at: str = ""

    @property
    def measured(self) -> bool:
        return any(self.x_axis) and any(self.y_axis) and any(self.z_axis)


@dataclass
class CalibrationConfig:
    """The rig file's [calibration] section, written by `orient calibrate`: measured geometry that wins
    over the nominal `[camera] um_per_px` / `rotation_deg` and each manipulator's `origin_um` /
    `approach_angle_deg`."""

    camera: CameraCalibration = field(default_factory=CameraCalibration)
    holding: PipetteCalibration = field(default_factory=PipetteCalibration)
    injection: PipetteCalibration = field(default_factory=PipetteCalibration)
    required: bool = False  # `orient run --rig` refuses the rig until all three are measured
    max_age_days: float = 0.0  # ... and (when > 0) measured within this many days

    def refusal(self, rig_file: str, now: "datetime | None" = None) -> str | None:
        """Why a run must not start on this calibration (with the command to run), or None."""
        from datetime import datetime, timezone

        if not self.required:
            return None
        now = now or datetime.now(timezone.utc)
        for name, command in (("camera", "camera"), ("holding", "pipettes"), ("injection", "pipettes")):
            part = getattr(self, name)
            fix = f"run `orient calibrate {command} --rig {rig_file} --write`"
            if not part.measured:
                return f"{rig_file}: [calibration.{name}] is missing and the file requires it: {fix}"
            if self.max_age_days > 0:
                try:
                    when = datetime.fromisoformat(part.measured_at)
                except ValueError:
                    return f"{rig_file}: [calibration.{name}] has no date (measured_at): {fix}"
                age_days = (now - when).total_seconds() / 86400.0
                if age_days > self.max_age_days:
                    return (f"{rig_file}: [calibration.{name}] is {age_days:.0f} days old, the file allows "
                            f"{self.max_age_days:g}: {fix}")
        return None


@dataclass
class RigConfig:
    name: str = "emulated bench"
    stage: StageConfig = field(default_factory=StageConfig)
    holding: ManipulatorConfig = field(
        default_factory=lambda: ManipulatorConfig(origin_um=[-150.0, 0.0, 0.0], approach_angle_deg=-30.0,
                                                  travel_um=Range(-10000.0, 10000.0))
    )
    injection: ManipulatorConfig = field(
        # SP 2500 (420 µm/s, under the safety ceiling; the Siskiyou client's advice: not above 4000): the
        # moves out of contact (retract, round, approach: 10-70 µm) were at SP 1000's 168 µm/s; the steps in
        # contact (1-3 µm) never reach either speed, their time is the acceleration's
        default_factory=lambda: ManipulatorConfig(origin_um=[150.0, 0.0, 0.0], approach_angle_deg=30.0, speed=2500)
    )
    pump: PumpConfig = field(default_factory=PumpConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)

    @property
    def camera_um_per_px(self) -> float:
        """The image scale the run uses: measured when calibrated, else the nominal one."""
        cal = self.calibration.camera
        return cal.um_per_px if cal.measured else self.camera.um_per_px

    @property
    def camera_rotation_deg(self) -> float:
        cal = self.calibration.camera
        return cal.rotation_deg if cal.measured else self.camera.rotation_deg

    @property
    def is_emulated(self) -> bool:
        ports = (self.stage.port, self.holding.port, self.injection.port, self.pump.port)
        return all(p == EMULATED for p in ports) and self.camera.backend == EMULATED


def _build(cls: type, values: Any, where: str, source: str, base: Any = None) -> Any:
    """`cls` from a TOML table; a missing key keeps `base`'s value (the enclosing default's, so that
    `[holding]` with only a port keeps the holding's own defaults, not a generic manipulator's)."""
    if not isinstance(values, dict):
        raise ConfigError(f"{source}: [{where}] must be a table, got {type(values).__name__}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        table = where or "top level"
        raise ConfigError(f"{source}: unknown key(s) in [{table}]: {', '.join(unknown)}")
    defaults = base if base is not None else cls()
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        key = f"{where}.{name}" if where else name
        target = hints[name]
        default = getattr(defaults, name)
        if is_dataclass(default):
            if target is Range or isinstance(default, Range):
                kwargs[name] = _range(value, key, source)
            else:
                kwargs[name] = _build(type(default), value, key, source, base=default)
        else:
            kwargs[name] = _scalar(value, default, key, source)
    try:
        return replace(defaults, **kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: [{where}] {exc}") from exc


def _range(value: Any, key: str, source: str) -> Range:
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        lo, hi = value
    elif isinstance(value, dict) and set(value) == {"min", "max"}:
        lo, hi = value["min"], value["max"]
    else:
        raise ConfigError(f"{source}: {key} must be [min, max], got {value!r}")
    try:
        return Range(float(lo), float(hi))
    except ValueError as exc:
        raise ConfigError(f"{source}: {key}: {exc}") from exc


def _scalar(value: Any, default: Any, key: str, source: str) -> Any:
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list):
        ok = isinstance(value, list) and all(isinstance(v, (int, float)) for v in value) and len(value) == len(default)
        value = [float(v) for v in value] if ok else value
    else:
        ok = True
    if not ok:
        raise ConfigError(f"{source}: {key} must be like {default!r}, got {value!r}")
    return value


def load_rig_config(path: str | Path) -> RigConfig:
    """Read a rig configuration; a missing key keeps the emulated bench's default."""
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read rig configuration: {exc.strerror or exc}") from exc
    try:
        values = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from exc
    return _build(RigConfig, values, "", source)


def rig_config_from_dict(values: dict, source: str = "<dict>") -> RigConfig:
    return _build(RigConfig, values, "", source)


# --- the calibration section, written back into a rig file ---------------------------

CALIBRATION_HEADER = "# measured by `orient calibrate` (it rewrites the [calibration] tables below; edits there are lost)"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(round(value, 6))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def calibration_toml(calibration: CalibrationConfig) -> str:
    """The [calibration.*] tables of a rig file, for the parts that were measured."""
    lines = [CALIBRATION_HEADER]
    if calibration.required or calibration.max_age_days:
        lines += ["[calibration]", f"required = {_toml_value(calibration.required)}",
                  f"max_age_days = {_toml_value(float(calibration.max_age_days))}"]
    for name in ("camera", "holding", "injection"):
        part = getattr(calibration, name)
        if not part.measured:
            continue
        lines.append(f"[calibration.{name}]")
        lines.extend(f"{f.name} = {_toml_value(getattr(part, f.name))}" for f in fields(part))
    return "\n".join(lines) + "\n"


def _without_calibration(text: str) -> str:
    """The rig file's text less its [calibration...] tables (and the header line `calibration_toml` writes)."""
    out: list[str] = []
    inside = False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            inside = stripped.startswith("[calibration")
        if not inside and stripped != CALIBRATION_HEADER:
            out.append(line)
    while out and not out[-1].strip():
        out.pop()
    return "\n".join(out) + "\n"


def write_calibration(path: str | Path, calibration: CalibrationConfig) -> Path:
    """Put the measured parts of `calibration` into the rig file at `path`, merged over the calibration it
    already holds; the old file is kept as PATH.bak. Returns the backup's path. The result is read back
    (an unreadable file is refused before anything is written)."""
    path = Path(path)
    old = load_rig_config(path)
    merged = CalibrationConfig(**{name: getattr(calibration, name) if getattr(calibration, name).measured
                                  else getattr(old.calibration, name) for name in ("camera", "holding", "injection")},
                               required=old.calibration.required, max_age_days=old.calibration.max_age_days)
    text = path.read_text()
    new_text = _without_calibration(text) + "\n" + calibration_toml(merged)
    _build(RigConfig, tomllib.loads(new_text), "", f"{path} (as rewritten)")
    backup = path.with_name(path.name + ".bak")
    backup.write_text(text)
    path.write_text(new_text)
    return backup

"""The rig as the controller sees it: the four drivers, the camera, the clock and the limits.

`open_rig(config)` opens a real bench's ports; `rig.emulated.open_emulated_rig` builds
the same `Rig` on the emulated bench, so everything above this line runs one code path.
Manipulator targets are given in the bench frame (µm, origin at the holding pipette
tip) and turned into the manipulator's own axes by its calibration (`origin_um`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .camera import CAMERA_KINDS, Camera, open_camera
from .clock import Clock, WallClock
import numpy as np

from .config import EMULATED, ConfigError, ManipulatorConfig, PipetteCalibration, RigConfig
from .errors import PortLost
from .gate import InjectionGate
from .manipulator import SiskiyouManipulator
from .pump import NewEraPump, SuctionCalibration
from .safety import SafetyLimits
from .stage import PriorStage
from .transport import SerialTransport


@dataclass
class ManipulatorFrame:
    """Bench frame ↔ a manipulator's own axes (the calibration): X/Y/Z move the tip from
    `origin_um` along `axes` (the bench directions of the X, Y and Z axes, unit vectors; None:
    along the bench's own x, y, z); the approach axis T moves it along `approach_dir`."""

    origin_um: tuple[float, float, float]
    approach_dir: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    axes: tuple[tuple[float, float, float], ...] | None = None

    def to_axes(self, bench_um: tuple[float, float, float]) -> dict[str, float]:
        """X/Y/Z targets that put the tip at `bench_um` with the approach axis at 0."""
        offset = [float(b - o) for b, o in zip(bench_um, self.origin_um)]
        if self.axes is None:
            return dict(zip("xyz", offset))
        solved = np.linalg.solve(np.array(self.axes, dtype=float).T, np.array(offset))
        return {axis: float(v) for axis, v in zip("xyz", solved)}

    def to_bench(self, axes_um: dict[str, float]) -> tuple[float, float, float]:
        t_um = axes_um.get("t", 0.0)
        moved = [axes_um.get(axis, 0.0) for axis in "xyz"]
        if self.axes is not None:
            moved = [sum(axes_um.get(a, 0.0) * d[i] for a, d in zip("xyz", self.axes)) for i in range(3)]
        return tuple(  # type: ignore[return-value]
            float(m + o + t_um * d) for m, o, d in zip(moved, self.origin_um, self.approach_dir)
        )

    @classmethod
    def from_config(cls, config: ManipulatorConfig, calibration: "PipetteCalibration | None" = None) -> "ManipulatorFrame":
        """The approach axis points from the manipulator's side towards the bench origin,
        tilted down into the dish by `approach_angle_deg`; a measured calibration (`orient calibrate
        pipettes`, the rig file's [calibration.holding] / [calibration.injection]) wins over both."""
        a = math.radians(abs(config.approach_angle_deg))
        side = 1.0 if config.origin_um[0] >= 0 else -1.0
        nominal = cls(tuple(config.origin_um), (-side * math.cos(a), 0.0, -math.sin(a)))  # type: ignore[arg-type]
        if calibration is None or not calibration.measured:
            return nominal
        approach = tuple(calibration.t_axis) if any(calibration.t_axis) else nominal.approach_dir
        return cls(tuple(calibration.origin_um), approach,  # type: ignore[arg-type]
                   tuple(tuple(v) for v in (calibration.x_axis, calibration.y_axis, calibration.z_axis)))  # type: ignore[arg-type]


@dataclass
class Rig:
    config: RigConfig
    clock: Clock
    stage: PriorStage
    holding: SiskiyouManipulator
    injection: SiskiyouManipulator
    pump: NewEraPump
    camera: Camera | None
    limits: SafetyLimits
    frames: dict[str, ManipulatorFrame]
    transports: dict[str, SerialTransport] = field(default_factory=dict)
    gate: InjectionGate | None = None

    def __post_init__(self) -> None:
        # every injection-manipulator command passes the rig's own checks (rig/gate.py)
        if self.gate is None:
            self.gate = InjectionGate(self).install()

    def initialise(self) -> dict[str, Any]:
        """Bring every device to a known state; returns what each reported."""
        report: dict[str, Any] = {}
        report["stage"] = self.stage.initialise()
        for name in ("holding", "injection"):
            getattr(self, name).initialise()
            report[name] = getattr(self, name).position()
        report["pump"] = self.pump.initialise()
        return report

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        for transport in self.transports.values():
            transport.close()


def config_frames(config: RigConfig) -> dict[str, ManipulatorFrame]:
    """Each manipulator's frame as the rig file gives it: measured when calibrated, else nominal."""
    return {name: ManipulatorFrame.from_config(getattr(config, name), getattr(config.calibration, name))
            for name in ("holding", "injection")}


def build_manipulator(transport: SerialTransport, config: ManipulatorConfig, limits: SafetyLimits,
                      device: str, calibration: PipetteCalibration | None = None) -> SiskiyouManipulator:
    nodes = {"t": config.node_t, "x": config.node_x, "y": config.node_y, "z": config.node_z}
    origin = calibration.origin_um if calibration is not None and calibration.measured else config.origin_um
    box = limits.workspaces_um.get(device)
    workspace = None
    if box is not None:
        # the workspace box is in the bench frame; the driver checks its own axes
        workspace = {axis: (r.min - o, r.max - o) for axis, r, o in zip("xyz", box, origin)}
    return SiskiyouManipulator(
        transport,
        counts_per_um=config.counts_per_um,
        nodes=nodes,
        echo=config.echo,
        leading_terminator=config.leading_terminator,
        speed_sp=config.speed,
        accel_ac=config.acceleration,
        workspace_um=workspace,
    )


def build_drivers(config: RigConfig, transports: dict[str, SerialTransport], limits: SafetyLimits) -> dict[str, Any]:
    """The four drivers on their transports, set up from the rig configuration."""
    pump_cfg = config.pump
    return {
        "stage": PriorStage.from_config(transports["stage"], config.stage, limits=limits),
        "holding": build_manipulator(transports["holding"], config.holding, limits, "holding",
                                     config.calibration.holding),
        "injection": build_manipulator(transports["injection"], config.injection, limits, "injection",
                                       config.calibration.injection),
        "pump": NewEraPump(
            transports["pump"],
            address=pump_cfg.address,
            diameter_mm=pump_cfg.syringe_diameter_mm,
            calibration=SuctionCalibration(pa_per_ul=pump_cfg.suction.pa_per_ul,
                                           leak_tau_s=pump_cfg.suction.leak_tau_s),
            max_suction_pa=config.safety.suction_pa.max,
        ),
    }


def open_rig(config: RigConfig, clock: Clock | None = None) -> Rig:
    """Open a real bench: every port named in the configuration, and its camera."""
    clock = clock or WallClock()
    sections = {"stage": config.stage, "holding": config.holding, "injection": config.injection, "pump": config.pump}
    emulated = [name for name, s in sections.items() if s.port == EMULATED]
    if emulated:
        raise ValueError(f"rig configuration {config.name!r}: port of {', '.join(emulated)} is 'emulated'; "
                         "use rig.emulated.open_emulated_rig for the emulated bench")
    if config.camera.backend not in CAMERA_KINDS:   # bad input: said before any port is opened
        raise ConfigError(f"rig configuration {config.name!r}: [camera] backend {config.camera.backend!r} is not "
                          f"one of {', '.join(CAMERA_KINDS)}")
    transports: dict[str, SerialTransport] = {}
    try:
        for name, section in sections.items():
            transports[name] = SerialTransport(section.port, name=name, baudrate=section.baudrate,
                                               clock=clock, timeout_s=section.timeout_s)
    except PortLost:
        for t in transports.values():
            t.close()
        raise
    try:
        limits = SafetyLimits.from_config(config)
        drivers = build_drivers(config, transports, limits)
        camera = open_camera(f"{config.camera.backend}:{config.camera.device}", clock)
    except BaseException as exc:
        for t in transports.values():   # no port left open behind a camera that did not open
            t.close()
        if isinstance(exc, ValueError) and not isinstance(exc, ConfigError):
            raise ConfigError(f"rig configuration {config.name!r}: [camera] backend {config.camera.backend!r} "
                              f"device {config.camera.device!r}: {exc}") from exc
        raise
    frames = config_frames(config)
    return Rig(config=config, clock=clock, camera=camera, limits=limits, frames=frames,
               transports=transports, **drivers)

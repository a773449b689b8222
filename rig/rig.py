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
from .config import EMULATED, ConfigError, ManipulatorConfig, RigConfig
from .errors import PortLost
from .gate import InjectionGate
from .manipulator import SiskiyouManipulator
from .pump import NewEraPump, SuctionCalibration
from .safety import SafetyLimits
from .stage import PriorStage
from .transport import SerialTransport


@dataclass
class ManipulatorFrame:
    """Bench frame ↔ a manipulator's own axes (the calibration): X/Y/Z translate from
    `origin_um`; the approach axis T moves the tip along `approach_dir` (a unit vector)."""

    origin_um: tuple[float, float, float]
    approach_dir: tuple[float, float, float] = (-1.0, 0.0, 0.0)

    def to_axes(self, bench_um: tuple[float, float, float]) -> dict[str, float]:
        """X/Y/Z targets that put the tip at `bench_um` with the approach axis at 0."""
        return {axis: float(b - o) for axis, b, o in zip("xyz", bench_um, self.origin_um)}

    def to_bench(self, axes_um: dict[str, float]) -> tuple[float, float, float]:
        t_um = axes_um.get("t", 0.0)
        return tuple(  # type: ignore[return-value]
            float(axes_um.get(axis, 0.0) + o + t_um * d)
            for axis, o, d in zip("xyz", self.origin_um, self.approach_dir)
        )

    @classmethod
    def from_config(cls, config: ManipulatorConfig) -> "ManipulatorFrame":
        """The approach axis points from the manipulator's side towards the bench origin,
        tilted down into the dish by `approach_angle_deg`."""
        a = math.radians(abs(config.approach_angle_deg))
        side = 1.0 if config.origin_um[0] >= 0 else -1.0
        return cls(tuple(config.origin_um), (-side * math.cos(a), 0.0, -math.sin(a)))  # type: ignore[arg-type]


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


def build_manipulator(transport: SerialTransport, config: ManipulatorConfig, limits: SafetyLimits,
                      device: str) -> SiskiyouManipulator:
    nodes = {"t": config.node_t, "x": config.node_x, "y": config.node_y, "z": config.node_z}
    origin = config.origin_um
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
        "holding": build_manipulator(transports["holding"], config.holding, limits, "holding"),
        "injection": build_manipulator(transports["injection"], config.injection, limits, "injection"),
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
    frames = {name: ManipulatorFrame.from_config(getattr(config, name)) for name in ("holding", "injection")}
    return Rig(config=config, clock=clock, camera=camera, limits=limits, frames=frames,
               transports=transports, **drivers)

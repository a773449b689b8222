"""A rig file against the devices on its ports: what is wrong, and the fix, device by device.

Each port is identified from its device's own replies (rig/identify.py: queries only);
then what answered is compared with what the file says is there: the device on that
port, its baud rate, the MC-2000's echo and leading-terminator switches and nodes, the
travel limits that tell the two manipulators apart, the ProScan's focus drive and
stage travel, the pump's address and syringe diameter. Every problem is said with its
fix, in the file's own key names.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from .config import EMULATED, ManipulatorConfig, RigConfig
from .errors import PortLost
from .identify import (BAUD_RATES, KIND_NAMES, MC2000, NE1000, PROSCAN, Identity, MC2000Identity,
                       ProScanIdentity, PumpIdentity, identify_port)

ROLES = ("stage", "holding", "injection", "pump")
EXPECTED_KIND = {"stage": PROSCAN, "holding": MC2000, "injection": MC2000, "pump": NE1000}
TRAVEL_TOLERANCE_UM = 0.5
DIAMETER_TOLERANCE_MM = 0.005


@dataclass
class Finding:
    """One device of the rig file: ok, something to fix, or its port unusable."""

    device: str
    port: str
    identity: Identity | None = None
    problems: list[str] = field(default_factory=list)
    unusable: bool = False

    @property
    def status(self) -> str:
        return "unusable" if self.unusable else ("fix" if self.problems else "ok")

    def line(self) -> str:
        """One line for the engineer: the device, its port, ok (what answered) or what to fix."""
        head = f"{self.device:9s} {self.port}"
        if self.status == "ok":
            return f"{head}  ok: {self.identity.describe() if self.identity else ''}"
        return f"{head}  {self.status.upper()}: " + "; ".join(self.problems)

    def to_dict(self) -> dict:
        return {"device": self.device, "port": self.port, "status": self.status, "problems": list(self.problems),
                "found": self.identity.describe() if self.identity else None,
                "identity": asdict(self.identity) if self.identity else None}


Identify = Callable[..., "Identity | None"]


def _nodes(section: ManipulatorConfig) -> dict[str, int]:
    return {"t": section.node_t, "x": section.node_x, "y": section.node_y, "z": section.node_z}


def identify_rig(config: RigConfig, identify: Identify = identify_port) -> dict[str, Identity | None | PortLost]:
    """What answers on each device's port (a PortLost where the port cannot be opened)."""
    found: dict[str, Identity | None | PortLost] = {}
    seen: dict[str, Identity | None | PortLost] = {}
    for role in ROLES:
        section = getattr(config, role)
        if section.port in seen:
            found[role] = seen[section.port]
            continue
        nodes = tuple(_nodes(section).values()) if EXPECTED_KIND[role] == MC2000 else (1, 2, 3, 4)
        try:
            result: Identity | None | PortLost = identify(section.port, expect=EXPECTED_KIND[role],
                                                          baudrate=section.baudrate, nodes=nodes)
        except PortLost as exc:
            result = exc
        found[role] = seen[section.port] = result
    return found


def check_rig(config: RigConfig, identify: Identify = identify_port) -> list[Finding]:
    """One finding per device of the rig file, in the file's order (stage, holding, injection, pump)."""
    emulated = [role for role in ROLES if getattr(config, role).port == EMULATED]
    if emulated:
        raise ValueError(f"[{emulated[0]}] port is {EMULATED!r}: nothing to check; give each device's serial port "
                         "(`orient emulate --link-dir DIR` serves DIR/stage, DIR/holding, DIR/injection, DIR/pump)")
    found = identify_rig(config, identify)
    return [_finding(role, config, found) for role in ROLES]


def _finding(role: str, config: RigConfig, found: dict) -> Finding:
    section = getattr(config, role)
    finding = Finding(role, section.port)
    result = found[role]
    shared = [other for other in ROLES if other != role and getattr(config, other).port == section.port]
    if shared:
        finding.problems.append(f"the file gives [{role}] and [{shared[0]}] the same port {section.port}: "
                                "each device needs its own")
    if isinstance(result, PortLost):
        finding.unusable = True
        cause = result.__cause__
        reason = getattr(cause, "strerror", None) or (str(cause) if cause else str(result))
        if not Path(section.port).exists():
            reason = "no such port"
        finding.problems.append(f"cannot open {section.port} ({reason}): is the USB-serial adapter plugged in, "
                                "and is this its name (ls /dev/serial/by-id/)?")
        return finding
    if result is None:
        finding.unusable = True
        rates = "/".join(str(r) for r in BAUD_RATES)
        finding.problems.append(f"no device answers on {section.port} at any of {rates} baud: check that "
                                f"the {role} controller is powered and cabled to this port, or give its port")
        return finding
    finding.identity = result
    expected = EXPECTED_KIND[role]
    if result.kind != expected:
        finding.problems.append(_wrong_device(role, result, config, found))
        return finding
    if result.baudrate != section.baudrate:
        finding.problems.append(f"it answers at {result.baudrate} baud, the file says {section.baudrate}: "
                                f"set [{role}] baudrate = {result.baudrate}")
    if isinstance(result, ProScanIdentity):
        finding.problems += _stage_problems(result, config)
    elif isinstance(result, MC2000Identity):
        finding.problems += _manipulator_problems(role, result, config, found)
    elif isinstance(result, PumpIdentity):
        finding.problems += _pump_problems(result, config)
    return finding


def _wrong_device(role: str, result: Identity, config: RigConfig, found: dict) -> str:
    expected = EXPECTED_KIND[role]
    text = f"{result.port} answers as {KIND_NAMES[result.kind]}, not the {role}'s {KIND_NAMES[expected][2:]}"
    for other in ROLES:
        other_result = found[other]
        if other != role and isinstance(other_result, (ProScanIdentity, MC2000Identity, PumpIdentity)) \
                and other_result.kind == expected:
            return text + (f"; {KIND_NAMES[expected][2:]} answers on {other_result.port} (the file's [{other}] port): "
                           f"swap the [{role}] and [{other}] ports (or the cables)")
    return text + f": give [{role}] port the port of the {role} controller"


# -- per device ---------------------------------------------------------------------


def _stage_problems(found: ProScanIdentity, config: RigConfig) -> list[str]:
    problems = []
    if not found.focus_fitted:
        problems.append("no focus drive: the ProScan reports FOCUS = NONE, and the run's focus search moves one; "
                        "connect the focus drive to the controller's Z output and power the controller off and on")
    for axis, size_mm in (("x", found.size_x_mm), ("y", found.size_y_mm)):
        travel = getattr(config.stage, f"travel_{axis}_um")
        if size_mm is not None and travel.max - travel.min > size_mm * 1000.0 + TRAVEL_TOLERANCE_UM:
            half = size_mm * 500.0
            problems.append(f"travel_{axis}_um [{travel.min:g}, {travel.max:g}] spans "
                            f"{(travel.max - travel.min) / 1000:g} mm but the stage ({found.stage}) travels "
                            f"{size_mm:g} mm: set [stage] travel_{axis}_um = [{-half:g}, {half:g}] or narrower")
    return problems


def _travel_matches(found: MC2000Identity, section: ManipulatorConfig) -> bool:
    """Every answering node holds the section's travel limits (within half a µm)."""
    if not found.travel_counts:
        return False
    cpu = section.counts_per_um
    return all(abs(lo / cpu - section.travel_um.min) <= TRAVEL_TOLERANCE_UM
               and abs(hi / cpu - section.travel_um.max) <= TRAVEL_TOLERANCE_UM
               for lo, hi in found.travel_counts.values())


def _travel_text(found: MC2000Identity, cpu: float) -> str:
    spans = sorted({(lo, hi) for lo, hi in found.travel_counts.values()})
    return ", ".join(f"LL {lo}..{hi} counts = [{lo / cpu:.0f}, {hi / cpu:.0f}] µm" for lo, hi in spans) or "no LL"


def _manipulator_problems(role: str, found: MC2000Identity, config: RigConfig, found_all: dict) -> list[str]:
    section: ManipulatorConfig = getattr(config, role)
    other = "injection" if role == "holding" else "holding"
    other_section: ManipulatorConfig = getattr(config, other)
    problems = []
    if not _travel_matches(found, section):
        travel = _travel_text(found, section.counts_per_um)
        if _travel_matches(found, other_section):
            other_found = found_all.get(other)
            nodes = ",".join(str(n) for n in found.nodes)
            text = (f"{role} and {other} are swapped: {found.port} answers as nodes {nodes} with the {other}'s "
                    f"travel ({travel})")
            if isinstance(other_found, MC2000Identity) and _travel_matches(other_found, section):
                text += f", and {other_found.port} with the {role}'s"
            problems.append(text + f": swap the [{role}] and [{other}] ports (or the cables)")
        else:
            lo, hi = section.travel_um.min, section.travel_um.max
            problems.append(f"travel limits: the nodes hold {travel}, the file's travel_um is [{lo:g}, {hi:g}]: "
                            f"set [{role}] travel_um to the controller's, or program each node "
                            f"(n ll {round(hi * section.counts_per_um)}, n ll {round(lo * section.counts_per_um)})")
    if found.echo != section.echo:
        problems.append(f"echo: the controller {'echoes' if found.echo else 'does not echo'} each request, the file "
                        f"says echo = {str(section.echo).lower()}: set [{role}] echo = {str(found.echo).lower()}")
    if found.leading_terminator != section.leading_terminator:
        problems.append(f"leading terminator: the replies {'are' if found.leading_terminator else 'are not'} "
                        f"preceded by CRLF, the file says leading_terminator = "
                        f"{str(section.leading_terminator).lower()}: set [{role}] leading_terminator = "
                        f"{str(found.leading_terminator).lower()}")
    silent = {axis: node for axis, node in _nodes(section).items() if node not in found.nodes}
    if silent:
        named = ", ".join(f"node_{axis} = {node}" for axis, node in silent.items())
        problems.append(f"{named} does not answer (nodes answering: {', '.join(map(str, found.nodes))}): "
                        f"check the axis cable or set [{role}] node_* to the controller's nodes")
    return problems


def _pump_problems(found: PumpIdentity, config: RigConfig) -> list[str]:
    pump = config.pump
    problems = []
    if found.address != pump.address:
        problems.append(f"the pump answers at address {found.address}, the file says {pump.address}: "
                        f"set [pump] address = {found.address}")
    if found.diameter_mm is not None and abs(found.diameter_mm - pump.syringe_diameter_mm) > DIAMETER_TOLERANCE_MM:
        ratio = (pump.syringe_diameter_mm / found.diameter_mm) ** 2
        problems.append(f"syringe diameter: the pump is set to {found.diameter_mm:g} mm, the file says "
                        f"{pump.syringe_diameter_mm:g} mm; the run sets the file's, and the suction per step "
                        f"scales with the bore's area (x{ratio:.2g}): measure the syringe fitted and set "
                        f"[pump] syringe_diameter_mm to it (and DIA on the pump)")
    return problems


def exit_status(findings: list[Finding]) -> int:
    """0 all ok, 1 something to fix, 3 a port unusable (cli.md)."""
    if any(f.unusable for f in findings):
        return 3
    return 1 if any(f.problems for f in findings) else 0

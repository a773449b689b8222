"""The one module that wires an emulated rig together: emulated firmware behind ptys,
the simulated bench, the camera emulator, and the one simulated clock both sides share.

This is the only place in `rig/` and `orient/` that may import `firmware_emulator`
(tests/test_architecture.py enforces it). Everything else reaches the emulated bench
through ports, the camera interface and the clock, as it would the real one.
"""

from __future__ import annotations

import threading
import time

from firmware_emulator.clock import SimClock
from firmware_emulator.pty_port import DeviceServer

from .transport import SerialTransport

# --- clock and ports (wire) -------------------------------------------------


def make_exact(transport: SerialTransport, server: DeviceServer, clock: SimClock, max_wall_s: float = 5.0) -> None:
    """Make an emulated port deterministic on the simulated clock.

    Before time moves, the emulator must have handled every byte the driver wrote (so a
    command is handled at the simulated time it was sent); before the driver looks for a
    reply, every byte the emulator sent must be readable (a pty hands bytes over
    asynchronously, so "nothing there yet" would otherwise depend on thread timing).
    """

    def settle() -> None:
        server.wait_received(transport.bytes_written, max_wall_s)

    def sync(t: SerialTransport) -> None:
        settle()
        deadline = time.monotonic() + max_wall_s
        waiter = threading.Event()
        while t.bytes_pulled + t._serial.in_waiting < server.bytes_sent:
            if server.port.closed or time.monotonic() > deadline:
                return
            waiter.wait(0.0001)

    def wait(deadline_s: float) -> None:
        # Jump to the next event (a reply can only appear when one fires), never past the deadline.
        next_event = clock.next_event_s()
        target = deadline_s if next_event is None else min(deadline_s, next_event)
        clock.advance_to(max(target, clock.now()))

    clock.add_settle_hook(settle)
    transport.emulated_sync = sync
    transport.emulated_wait = wait


def connect_emulated_port(
    server: DeviceServer, clock: SimClock, *, name: str, baudrate: int, timeout_s: float = 1.0
) -> SerialTransport:
    """Open a driver-side transport on an emulated device's pty, made exact on `clock`."""
    transport = SerialTransport(server.path, name=name, baudrate=baudrate, clock=clock, timeout_s=timeout_s)
    make_exact(transport, server, clock)
    return transport

DEVICE_NAMES = ("stage", "holding", "injection", "pump")


def build_firmware(name: str, clock, options: dict | None = None):
    """The emulated firmware of one bench device, by its rig name."""
    options = dict(options or {})
    if name == "stage":
        from firmware_emulator.prior_proscan import ProScanFirmware, ProScanOptions

        return ProScanFirmware(clock, ProScanOptions(**options))
    if name in ("holding", "injection"):
        from firmware_emulator.mc2000 import MC2000Firmware

        return MC2000Firmware(clock, **options)
    if name == "pump":
        from firmware_emulator.ne1000 import NE1000Firmware

        return NE1000Firmware(clock, **options)
    raise ValueError(f"no emulated device named {name!r}; known: {', '.join(DEVICE_NAMES)}")


def serve_devices(
    clock,
    *,
    link_dir: str | None = None,
    faults: dict[str, dict] | None = None,
    options: dict[str, dict] | None = None,
    seed: int = 0,
) -> dict[str, DeviceServer]:
    """Start every emulated device behind its own pty; fault plans and options per device name."""
    from firmware_emulator.pty_port import FaultPlan

    faults = faults or {}
    options = options or {}
    unknown = sorted((set(faults) | set(options)) - set(DEVICE_NAMES))
    if unknown:
        raise ValueError(f"no emulated device named {', '.join(unknown)}; known: {', '.join(DEVICE_NAMES)}")
    servers: dict[str, DeviceServer] = {}
    try:
        for index, name in enumerate(DEVICE_NAMES):
            firmware = build_firmware(name, clock, options.get(name))
            plan = dict(faults.get(name, {}))
            plan.setdefault("seed", seed * 16 + index)
            firmware.faults = FaultPlan.from_dict(plan)
            servers[name] = DeviceServer(name, firmware, link_dir=link_dir)
    except Exception:
        for server in servers.values():
            server.close()
        raise
    return servers


def real_time_scheduler():
    """A wall-clock scheduler for emulators that serve outside programs (`orient emulate`)."""
    from firmware_emulator.clock import RealTimeScheduler

    return RealTimeScheduler()


# --- bench and camera -------------------------------------------------------
# The simulated bench and its camera live in firmware_emulator; these are the names the
# rest of the project uses. `render_frame` is the still renderer for the polar-body
# detector (training and evaluation): every seed varies the oocyte (size, ellipticity,
# orientation), the polar body (size, shape, texture, focus), debris and the pipettes.

from typing import Any as _Any

import numpy as _np

from firmware_emulator.bench.scenario import Scenario, ScenarioError, draw_scenario, load_scenario_file  # noqa: F401
from firmware_emulator.bench.world import BenchInputs, StaticInputs, World  # noqa: F401
from firmware_emulator.camera.emulator import CameraEmulator, render_still  # noqa: F401


def render_frame(seed: int, scenario: dict | None = None, **overrides: _Any) -> tuple[_np.ndarray, dict]:
    """One emulated camera frame (966×1296 uint8) and its ground truth, for a seed.

    `scenario` is a raw scenario dict (as read from TOML) or None; `overrides` are
    scenario sections merged over it (`polar_body={"elevation_deg": 0.0}`), plus
    `injection_tip_um=(x, y, z)`, `suction_pa`, `stage_um=(x, y)`, `frame_index`.
    Truth keys: `um_per_px` (0.36), `polar_body_px` ([x, y] or None when not visible at
    all), `polar_body_in_focus`, `polar_body_visible`, `polar_body_radius_px`,
    `zona` {cx_px, cy_px, a_px, b_px, angle_deg} (outer contour, a ≥ b, angle of the
    major axis from image +x towards +y, i.e. clockwise on screen, cv2.ellipse
    convention), `cytoplasm` {cx_px, cy_px, r_px, ...}, `indentation_um`,
    `orientation_deg` (polar body about the zona centre, counter-clockwise on screen
    from 3 o'clock: 12 o'clock = +90, 9 o'clock = 180, 6 o'clock = −90), and more
    (see firmware_emulator.camera.emulator). Deterministic: same arguments, same frame.
    """
    return render_still(seed, scenario, **overrides)


class EmulatedCamera:
    """The camera emulator behind the `rig.camera.Camera` interface.

    `grab()` waits on the simulated clock until the next frame time (30 frames/s of
    simulated time), advances the world, renders, and returns a `rig.camera.Frame`
    whose `truth` is the emulator's ground truth (for recordings and evaluation only).
    """

    def __init__(self, world: World, clock: _Any, fps: float = 30.0) -> None:
        self.emulator = CameraEmulator(world, clock, fps=fps)

    def grab(self):
        from rig.camera import Frame

        image, t_s, truth = self.emulator.grab()
        return Frame(image, t_s, truth)

    def close(self) -> None:
        pass

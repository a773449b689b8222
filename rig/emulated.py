"""The one module that wires an emulated rig together: emulated firmware behind ptys,
the simulated bench, the camera emulator, and the one simulated clock both sides share.

This is the only place in `rig/` and `orient/` that may import `firmware_emulator`
(tests/test_architecture.py enforces it). Everything else reaches the emulated bench
through ports, the camera interface and the clock, as it would the real one.
"""

from __future__ import annotations

import select
import threading
import time

from firmware_emulator.clock import SimClock
from firmware_emulator.pty_port import DeviceServer

from .errors import PortLost
from .transport import SerialTransport

# --- clock and ports (wire) -------------------------------------------------


def make_exact(transport: SerialTransport, server: DeviceServer, clock: SimClock, max_wall_s: float = 5.0) -> None:
    """Make an emulated port deterministic on the simulated clock.

    Before time moves, the emulator must have handled every byte the driver wrote (so a
    command is handled at the simulated time it was sent); before the driver looks for a
    reply, every byte the emulator sent must be readable (a pty hands bytes over
    asynchronously, so "nothing there yet" would otherwise depend on thread timing).
    The emulator is served on demand, on the driver's own thread (no thread hand-over
    per request): the bytes still go through the pty both ways.
    """
    server.serve_on_demand()

    def settle() -> None:
        if server.bytes_received < transport.bytes_written:  # else: nothing in flight
            server.serve_until(transport.bytes_written, max_wall_s)

    def sync(t: SerialTransport) -> None:
        if server.port.closed:
            # The kernel tells the client of a hang-up only asynchronously; on the
            # simulated clock the port has vanished now, so say so now.
            raise PortLost("port vanished (the device's pty was closed)", port=t.name,
                           last_exchange=t.last_exchange)
        settle()
        if t.bytes_pulled >= server.bytes_sent:
            return
        deadline = time.monotonic() + max_wall_s
        waiter = threading.Event()
        fd = t._serial.fd
        while True:
            waiting = t._serial.in_waiting
            if t.bytes_pulled + waiting >= server.bytes_sent:
                return
            remaining = deadline - time.monotonic()
            if server.port.closed or remaining <= 0:
                return
            if waiting == 0:  # the kernel has handed over nothing yet: wait in select()
                select.select([fd], [], [], min(remaining, 0.05))
            else:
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


def bench_device_options(config) -> dict[str, dict]:
    """The emulated devices' own settings that a rig file describes (a `rig.config.RigConfig`):
    each MC-2000's travel limits and the pump's syringe diameter, as the bench's engineer set them."""
    options: dict[str, dict] = {"pump": {"diameter_mm": config.pump.syringe_diameter_mm}}
    for name in ("holding", "injection"):
        section = getattr(config, name)
        travel = section.travel_um
        options[name] = {"range_limits_counts": (round(travel.min * section.counts_per_um),
                                                 round(travel.max * section.counts_per_um))}
    return options


def check_faults(faults: dict) -> None:
    """Refuse a fault table the emulators would refuse (ValueError naming the device and what is wrong),
    before anything starts: `orient run --faults FILE` checks the file so."""
    from firmware_emulator.pty_port import FaultPlan

    if not isinstance(faults, dict):
        raise ValueError("a fault table is a table per device")
    for name, plan in faults.items():
        if name not in DEVICE_NAMES:
            raise ValueError(f"no emulated device named {name!r}; known: {', '.join(DEVICE_NAMES)}")
        if not isinstance(plan, dict):
            raise ValueError(f"[{name}]: a table of fault settings, got {plan!r}")
        try:
            FaultPlan.from_dict(plan)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"[{name}]: {exc}") from exc


def serve_devices(
    clock,
    *,
    link_dir: str | None = None,
    faults: dict[str, dict] | None = None,
    options: dict[str, dict] | None = None,
    seed: int = 0,
    pace_baud: dict[str, int] | None = None,
    check_baud: bool = False,
) -> dict[str, DeviceServer]:
    """Start every emulated device behind its own pty; fault plans and options per device name;
    `pace_baud` (wall clock only) releases each named device's replies at that baud rate.

    `check_baud`: a client whose port speed is not the device's own gets garbled bytes both
    ways (as on a real line), instead of the pty's any-speed-goes."""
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
            servers[name] = DeviceServer(name, firmware, link_dir=link_dir,
                                         pace_baud=(pace_baud or {}).get(name), check_baud=check_baud)
    except Exception:
        for server in servers.values():
            server.close()
        raise
    return servers


class DeviceInputs:
    """The simulated bench's inputs, read from the emulated devices' own states.

    A manipulator's tip in the bench frame is its calibration origin plus its X/Y/Z
    axes plus its approach (T) axis along the pipette's direction, as on the real rig.
    """

    def __init__(self, firmware: dict, origins_um: dict[str, tuple[float, float, float]],
                 approach_dirs: dict[str, tuple[float, float, float]], nodes: dict[str, int],
                 axes: dict[str, tuple[tuple[float, float, float], ...]] | None = None) -> None:
        self.firmware = firmware
        self.origins_um = origins_um
        self.approach_dirs = approach_dirs
        self.nodes = nodes
        self.axes = axes or {}  # a manipulator's X/Y/Z directions in the bench frame (hidden mounting)
        self._last: dict[str, tuple[dict, tuple[float, float, float]]] = {}

    def _tip(self, name: str) -> tuple[float, float, float]:
        positions = self.firmware[name].positions_um()
        last = self._last.get(name)
        if last is not None and last[0] == positions:  # the axes have not moved (read every substep)
            return last[1]
        t_um = positions.get(self.nodes["t"], 0.0)
        origin, direction = self.origins_um[name], self.approach_dirs[name]
        moved = [positions.get(self.nodes[axis], 0.0) for axis in "xyz"]
        axes = self.axes.get(name)
        if axes is not None:
            moved = [sum(m * d[i] for m, d in zip(moved, axes)) for i in range(3)]
        tip = tuple(o + m + t_um * d for m, o, d in zip(moved, origin, direction))  # type: ignore[assignment]
        self._last[name] = (positions, tip)  # type: ignore[assignment]
        return tip  # type: ignore[return-value]

    def injection_tip_um(self) -> tuple[float, float, float]:
        return self._tip("injection")

    def holding_tip_um(self) -> tuple[float, float, float]:
        return self._tip("holding")

    def stage_um(self) -> tuple[float, float]:
        x, y, _ = self.firmware["stage"].position_um()
        return (x, y)

    def suction_pa(self) -> float:
        return self.firmware["pump"].suction_pa()

    def focus_um(self) -> float:
        """The focus drive's position (µm, + up; 0 when the ProScan has none fitted)."""
        return self.firmware["stage"].focus_um()


class EmulatedBench:
    """An emulated bench, running: the `Rig` the controller drives, and the hidden world.

    `rig` is the same `rig.rig.Rig` a real bench gives; `world.truth()` is for
    evaluation and recordings only. Close it to stop the emulators.
    """

    def __init__(self, rig, world, clock: SimClock, servers: dict[str, DeviceServer], scenario) -> None:
        self.rig = rig
        self.world = world
        self.clock = clock
        self.servers = servers
        self.scenario = scenario

    def truth(self) -> dict:
        return self.world.truth()

    def close(self) -> None:
        self.rig.close()
        for server in self.servers.values():
            server.close()

    def __enter__(self) -> "EmulatedBench":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _emulated_world(seed: int, scenario, clock, config=None, *, faults: dict[str, dict] | None = None,
                    link_dir: str | None = None, device_options: dict[str, dict] | None = None,
                    pace_baud: dict[str, int] | None = None, check_baud: bool = False):
    """The devices behind their ptys and the hidden world reading them, on `clock` (simulated or
    wall): the scenario drawn, the calibration it implies written into `config`.
    Returns (scenario, config, world, servers, inputs)."""
    import math
    from pathlib import Path

    from firmware_emulator.bench.oocyte import Oocyte
    from firmware_emulator.holding_line import HoldingLine

    from .config import RigConfig

    if isinstance(scenario, (str, Path)):
        scenario = load_scenario_file(scenario)
    drawn = scenario if isinstance(scenario, Scenario) else draw_scenario(scenario, seed)
    config = config or RigConfig()
    start = drawn.injection.start_um or (Oocyte(drawn).a_um * 2 + 60.0, 0.0, 0.0)
    axis = math.radians(drawn.injection.axis_deg)
    # what the rig file believes: the nominal start (the true one is off by the hidden mounting's offset)
    config.injection.origin_um = [float(v) for v in start]
    config.holding.origin_um = [0.0, 0.0, 0.0]
    mount = hidden_geometry(drawn)
    # the workspace boxes follow the calibration: around the oocyte, never behind the holder
    from .config import Range

    config.injection.workspace_x_um = Range(-20.0, start[0] + 400.0)
    config.injection.workspace_y_um = Range(-250.0, 250.0)
    config.injection.workspace_z_um = Range(-120.0, 120.0)
    line = HoldingLine(clock, pa_per_ul=config.pump.suction.pa_per_ul, leak_tau_s=config.pump.suction.leak_tau_s,
                       initial_suction_pa=drawn.holding.suction_pa)
    options = bench_device_options(config)
    for name, value in (device_options or {}).items():
        options.setdefault(name, {}).update(value)
    options["pump"]["line"] = line
    servers = serve_devices(clock, faults=faults, seed=seed, link_dir=link_dir, options=options, pace_baud=pace_baud,
                            check_baud=check_baud)
    try:
        nodes = {"t": config.injection.node_t, "x": config.injection.node_x,
                 "y": config.injection.node_y, "z": config.injection.node_z}
        inputs = DeviceInputs(
            {name: server.firmware for name, server in servers.items()},
            origins_um={"injection": tuple(mount["injection"]["origin_um"]), "holding": (0.0, 0.0, 0.0)},
            approach_dirs={"injection": (math.cos(axis), math.sin(axis), 0.0), "holding": (1.0, 0.0, 0.0)},
            nodes=nodes,
            axes={name: tuple(tuple(mount[name][f"{a}_axis"]) for a in "xyz") for name in ("holding", "injection")}
            if drawn.mounting.hidden else None,
        )
        world = World(drawn, seed, clock, inputs)
    except Exception:
        for server in servers.values():
            server.close()
        raise
    return drawn, config, world, servers, inputs


def hidden_geometry(scenario) -> dict:
    """The bench's true geometry (what `orient calibrate` must find): the camera's scale and rotation, and
    per manipulator the tip with its axes at 0 (bench µm) and its axes' bench directions. For evaluation
    only: the controller never reads it. `scenario` is a drawn `Scenario`."""
    import math

    from firmware_emulator.bench.oocyte import Oocyte

    m, cam = scenario.mounting, scenario.camera
    start = scenario.injection.start_um or (Oocyte(scenario).a_um * 2 + 60.0, 0.0, 0.0)
    offset = m.injection_offset_um if m.hidden else (0.0, 0.0)
    axis = math.radians(scenario.injection.axis_deg)

    def turned(yaw_deg: float) -> dict:
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        return {"x_axis": [c, s, 0.0], "y_axis": [-s, c, 0.0], "z_axis": [0.0, 0.0, 1.0]}

    return {
        "camera": {"um_per_px": cam.um_per_px, "rotation_deg": cam.rotation_deg,
                   "holding_tip_px": list(cam.holding_tip_px)},
        "holding": {"origin_um": [0.0, 0.0, 0.0], "t_axis": [1.0, 0.0, 0.0], **turned(m.holding_yaw_deg)},
        "injection": {"origin_um": [float(start[0]) + offset[0], float(start[1]) + offset[1], float(start[2])],
                      "t_axis": [math.cos(axis), math.sin(axis), 0.0], **turned(m.injection_yaw_deg)},
    }


def open_emulated_rig(
    seed: int,
    scenario: dict | str | None = None,
    *,
    faults: dict[str, dict] | None = None,
    config=None,
    world_step_s: float = 0.002,
    link_dir: str | None = None,
    device_options: dict[str, dict] | None = None,
) -> EmulatedBench:
    """Start the emulated bench for `seed` (and a scenario dict or TOML path) on one simulated clock.

    `device_options` gives emulator options per device name (e.g. `{"stage": {"focus_fitted":
    False}}` for a ProScan without a focus drive; the bench has one by default).

    The oocyte starts held at the scenario's suction; the injection manipulator's
    calibration origin is the scenario's tip start (what a calibration would find).
    """
    from .rig import ManipulatorFrame, Rig, build_drivers, config_frames
    from .safety import SafetyLimits

    clock = SimClock()
    drawn, config, world, servers, inputs = _emulated_world(seed, scenario, clock, config, faults=faults,
                                                            link_dir=link_dir, device_options=device_options)
    try:
        def step() -> None:
            world.advance_to(clock.now())
            clock.call_later(world_step_s, step)

        clock.call_later(world_step_s, step)
        transports = {}
        for name, server in servers.items():
            section = getattr(config, name)
            transports[name] = connect_emulated_port(server, clock, name=name, baudrate=section.baudrate,
                                                     timeout_s=section.timeout_s)
        limits = SafetyLimits.from_config(config)
        drivers = build_drivers(config, transports, limits)
        if drawn.mounting.hidden:  # the controller has only what the rig file says (or its calibration)
            frames = config_frames(config)
        else:  # the frames the bench was built with (what a calibration would find)
            frames = {name: ManipulatorFrame(inputs.origins_um[name], inputs.approach_dirs[name])
                      for name in ("holding", "injection")}
        rig = Rig(config=config, clock=clock, camera=EmulatedCamera(world, clock, fps=config.camera.fps),
                  limits=limits, frames=frames, transports=transports, **drivers)
    except Exception:
        for server in servers.values():
            server.close()
        raise
    return EmulatedBench(rig, world, clock, servers, drawn)


def probe_emulated_wire(seed: int) -> dict:
    """Bring up the emulated bench and talk to every device through its driver once (a smoke run)."""
    with open_emulated_rig(seed) as bench:
        rig = bench.rig
        report = {name: repr(value) for name, value in rig.initialise().items()}
        rig.stage.move_by(10.0, -5.0)
        report["stage"] += f"; after move_by(10, -5): {rig.stage.position()}"
        frame = rig.camera.grab() if rig.camera is not None else None
        if frame is not None:
            report["camera"] = f"{frame.image.shape[1]}x{frame.image.shape[0]} frame at t = {frame.t_s:.3f} s"
        report["sim_time_s"] = f"{bench.clock.now():.3f}"
        return report


EMULATE_INJECTION_START_UM = (260.0, 0.0, 0.0)
"""Where `orient emulate` puts the injection tip (its calibration origin): docs/rig.emulated.toml's."""


class ServedBench:
    """The emulated bench in wall time for outside programs (`orient emulate`): the four devices
    on ptys and, with a link directory, the camera of the same world on LINK_DIR/camera."""

    def __init__(self, seed: int, *, link_dir: str | None = None, faults: dict[str, dict] | None = None,
                 pace_baud: dict[str, int] | None = None, world_step_s: float = 0.005,
                 device_options: dict[str, dict] | None = None, check_baud: bool = False,
                 hidden_geometry: bool = False) -> None:
        import threading

        self.clock = real_time_scheduler()
        scenario = {"injection": {"axis_deg": 180.0, "start_um": list(EMULATE_INJECTION_START_UM)}}
        if hidden_geometry:  # the camera's and manipulators' mounting drawn from the seed (`orient calibrate`)
            scenario["mounting"] = {"hidden": True}
        try:
            self.scenario, self.config, self.world, self.servers, _ = _emulated_world(
                seed, scenario, self.clock, faults=faults, link_dir=link_dir, pace_baud=pace_baud,
                device_options=device_options, check_baud=check_baud)
        except Exception:
            self.clock.close()
            raise
        self.world_lock = threading.Lock()
        self.frame_server = None
        self._stop = threading.Event()
        self._stepper = threading.Thread(target=self._step, args=(world_step_s,), name="world", daemon=True)
        self._stepper.start()
        if link_dir is not None:
            from pathlib import Path

            from firmware_emulator.camera.frame_server import FrameServer

            camera = CameraEmulator(self.world, self.clock, fps=self.config.camera.fps)
            self.frame_server = FrameServer(camera, self.clock, Path(link_dir) / "camera", self.world_lock)

    def _step(self, step_s: float) -> None:
        """The world follows the devices in wall time."""
        while not self._stop.wait(step_s):
            with self.world_lock:
                self.world.advance_to(max(self.clock.now(), self.world.t_s))

    def ports(self) -> dict[str, str]:
        ports = {name: server.path for name, server in self.servers.items()}
        if self.frame_server is not None:
            ports["camera"] = self.frame_server.path
        return ports

    def truth(self) -> dict:
        with self.world_lock:
            return self.world.truth()

    def close(self) -> None:
        self._stop.set()
        self._stepper.join(timeout=1.0)
        if self.frame_server is not None:
            self.frame_server.close()
        for server in self.servers.values():
            server.close()
        self.clock.close()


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


class TruthVision:
    """A stand-in for vision that reads the emulator's own truth for each frame.

    For tests, reference recordings and benchmarks only, never a run: it hands the
    orchestrator the true zona ellipse and the polar body (when in focus) in the shape
    of `orient.vision.pipeline.Estimate`. Built from an `EmulatedBench`, whose camera it
    taps to see each frame's truth.
    """

    def __init__(self, bench: EmulatedBench) -> None:
        from types import SimpleNamespace

        self._ns = SimpleNamespace
        self.last: dict | None = None
        camera = bench.rig.camera
        grab = camera.grab

        def tapped():
            frame = grab()
            self.last = frame.truth
            return frame

        camera.grab = tapped

    def estimate(self, image: _Any, um_per_px: float) -> _Any:
        truth = self.last or {}
        z = truth.get("zona")
        ns = self._ns
        zona = None if z is None else ns(**{k: z[k] for k in ("cx_px", "cy_px", "a_px", "b_px", "angle_deg")})
        pb = truth.get("polar_body_px") if truth.get("polar_body_in_focus") else None
        return ns(zona=zona, polar_body=None if pb is None else ns(x_px=pb[0], y_px=pb[1], p=1.0))

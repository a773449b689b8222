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

# --- bench and camera -------------------------------------------------------

"""The one module that wires an emulated rig together: emulated firmware behind ptys,
the simulated bench, the camera emulator, and the one simulated clock both sides share.

This is the only place in `rig/` and `orient/` that may import `firmware_emulator`
(tests/test_architecture.py enforces it). Everything else reaches the emulated bench
through ports, the camera interface and the clock, as it would the real one.
"""

from __future__ import annotations

from firmware_emulator.clock import SimClock

# --- clock and ports (wire) -------------------------------------------------

# --- bench and camera -------------------------------------------------------

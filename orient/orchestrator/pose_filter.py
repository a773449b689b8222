"""The polar body's angle carried by the zona's turn: one estimate from every in-plane frame, not the last few.

Why: vision's polar body centre carries an error that stays with the pose for many frames (the CNN's
centre or the traced outline's slides along a large or lobed body: on experiment seed 2, 3 5 ended
"reached" with the last frames 1.8° off while earlier frames of the same cycle were within 0.2°), so
the median of the settled check's few frames keeps it, and the run says "reached" 1-1.6° from the
target. Turning about the optical axis turns the zona's long axis and the polar body alike: their
difference c = φ − θ (mod 180°) is the same in every in-plane frame of one rigid oocyte, and vision's
axis angle of an elliptical zona is steady to ~0.1° frame to frame (its own offset cancels in the
difference). So each frame's reading, carried to now by the axis's turn since (θ_now + c_k), is a
measurement of the polar body's angle now; their median over the frames since the last out-of-plane
turn (hundreds, over the poses the cycles went through) averages out what one pose's error was,
with the readings that fall off it (another object, a jump) gated out.

Used where the run decides it is at the target (settle.settled_reading): the settled frames' own
median when the zona is too round for its axis to be read (`pose.min_ellipticity`) or too few frames
were carried (`pose.min_frames`). An out-of-plane search starts it again (that turn moves the
section's axis differently from the polar body's angle).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field

from .context import Observation, RunContext, wrap

# the states whose frames see the oocyte turned only about the optical axis since the last search
IN_PLANE_STATES = frozenset({"detect", "in_plane_cycle", "reset_cycle"})


def _wrap_half(angle_rad: float) -> float:
    """Angle in (−π/2, π/2] (an axis is known mod 180°)."""
    return math.remainder(angle_rad, math.pi)


@dataclass
class CarriedAngle:
    """The frames' offsets c_k = φ_k − θ_k (mod 180°, about the first one) since the last out-of-plane turn."""

    offsets_rad: list[float] = field(default_factory=list)
    reference_rad: float | None = None

    def clear(self) -> None:
        self.offsets_rad.clear()
        self.reference_rad = None

    def add(self, obs: Observation, min_ellipticity: float) -> None:
        """One in-plane frame with a zona elliptical enough for its axis to be read, and a polar body."""
        el = obs.ellipse
        if el is None or obs.orientation_rad is None or el.semi_major_um <= 0:
            return
        if (el.semi_major_um - el.semi_minor_um) / el.semi_major_um < min_ellipticity:
            return
        c = _wrap_half(obs.orientation_rad - el.theta_rad)
        if self.reference_rad is None:
            self.reference_rad = c
        self.offsets_rad.append(_wrap_half(c - self.reference_rad))

    def offset_rad(self, gate_rad: float) -> tuple[float, int] | None:
        """The median offset with the frames farther than `gate_rad` from the first median left out, and how
        many frames it stands on; None before any frame."""
        if not self.offsets_rad or self.reference_rad is None:
            return None
        first = statistics.median(self.offsets_rad)
        kept = [c for c in self.offsets_rad if abs(c - first) <= gate_rad]
        return self.reference_rad + statistics.median(kept), len(kept)

    def angle_now(self, theta_now_rad: float, near_rad: float, gate_rad: float, min_frames: int) -> float | None:
        """The polar body's angle carried to an axis at `theta_now_rad` (of the two mod 180°, the one nearer
        `near_rad`, the direct reading), or None with fewer than `min_frames` frames after the gate."""
        got = self.offset_rad(gate_rad)
        if got is None or got[1] < min_frames:
            return None
        phi = wrap(theta_now_rad + got[0])
        other = wrap(phi + math.pi)
        return phi if abs(wrap(phi - near_rad)) <= abs(wrap(other - near_rad)) else other


def carried(ctx: RunContext) -> CarriedAngle:
    """The run's carried angle (made on first use)."""
    if ctx.state.carried is None:
        ctx.state.carried = CarriedAngle()
    return ctx.state.carried


def take_frame(ctx: RunContext, obs: Observation) -> None:
    """A frame of the working plane, while the oocyte turns only in the plane (primitives.observe)."""
    if ctx.state.states and ctx.state.states[-1] in IN_PLANE_STATES:
        carried(ctx).add(obs, ctx.settings.pose.min_ellipticity)


def carried_orientation(ctx: RunContext, theta_now_rad: float, direct_rad: float) -> float | None:
    """The polar body's angle now as the frames carried by the zona's turn put it, or None (too round a zona,
    too few frames): `direct_rad`, the settled frames' own reading, picks the branch of the axis's 180°."""
    s = ctx.settings.pose
    return carried(ctx).angle_now(theta_now_rad, direct_rad, s.gate_rad, s.min_frames)

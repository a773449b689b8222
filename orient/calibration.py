"""Image (px, x right, y down) ↔ bench frame (µm, origin at the holding pipette tip, y up).

The camera and both pipettes are fixed to the microscope, so one similarity maps the
image onto the bench's working plane:

    x_um = (x_px − x0_px) · s,      y_um = −(y_px − y0_px) · s

with s = `um_per_px` (rig config `[camera]`) and (x0, y0) the pixel where the holding
pipette's tip is imaged. On the emulated bench that pixel is drawn per scenario (it is
hidden rendering truth), so the orchestrator finds it the way a user would on the bench:
the held oocyte sits in the holding pipette's mouth at 9 o'clock, on the pipette's axis, so
the tip is imaged where the horizontal line through the zona's centre leaves the zona on
the left (`from_held_zona`): not at the zona's leftmost point, which on a tilted ellipse
lies off that line and up to (a − b)/2 further out (1.5 µm at e = 0.2, θ = 40°, which
put every push 1.5·cos α µm shallower than commanded). A rig that knows
its calibration can give it in full with `ImageCalibration(um_per_px, x0_px, y0_px)`.

A camera turned against the stage (`rotation_deg`, counter-clockwise on screen: the rig file's
`[camera]` or its measured `[calibration.camera]`, `orient calibrate camera`) turns the whole map:
a bench direction at angle φ is imaged at φ + rotation on screen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from orient.model.geometry import Ellipse

#: where the emulated bench images the holding pipette tip by default (a fallback only)
DEFAULT_HOLDING_TIP_PX = (420.0, 483.0)


@dataclass(frozen=True)
class ImageCalibration:
    um_per_px: float
    x0_px: float = DEFAULT_HOLDING_TIP_PX[0]
    y0_px: float = DEFAULT_HOLDING_TIP_PX[1]
    rotation_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.um_per_px) and self.um_per_px > 0):
            raise ValueError(f"um_per_px must be > 0, got {self.um_per_px!r}")

    def to_bench(self, x_px: float, y_px: float) -> tuple[float, float]:
        u, v = (x_px - self.x0_px) * self.um_per_px, -(y_px - self.y0_px) * self.um_per_px
        if self.rotation_rad == 0.0:
            return (u, v)
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        return (c * u + s * v, -s * u + c * v)

    def to_image(self, x_um: float, y_um: float) -> tuple[float, float]:
        if self.rotation_rad != 0.0:
            c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
            x_um, y_um = c * x_um - s * y_um, s * x_um + c * y_um
        return (self.x0_px + x_um / self.um_per_px, self.y0_px - y_um / self.um_per_px)

    def ellipse_to_bench(self, zona) -> Ellipse:
        """A vision ellipse (px; angle in degrees from image +x towards image +y) in the bench frame."""
        cx, cy = self.to_bench(zona.cx_px, zona.cy_px)
        a = max(zona.a_px, zona.b_px) * self.um_per_px
        b = min(zona.a_px, zona.b_px) * self.um_per_px
        theta = -math.radians(zona.angle_deg) if zona.a_px >= zona.b_px else -math.radians(zona.angle_deg + 90.0)
        theta = math.remainder(theta - self.rotation_rad, math.pi)
        return Ellipse(cx, cy, a, b, theta)

    @classmethod
    def from_held_zona(cls, zona, um_per_px: float, rotation_rad: float = 0.0) -> "ImageCalibration":
        """Holding tip on the zona's contour through its centre along the pipette's axis (the bench's x,
        level on screen unless the camera is turned), on the pipette's side."""
        beta = -rotation_rad  # the image angle of the bench's +x
        t = math.radians(zona.angle_deg) - beta
        # the contour's radius along that direction: 1/r² = cos²t/a² + sin²t/b²
        radius = 1.0 / math.hypot(math.cos(t) / zona.a_px, math.sin(t) / zona.b_px)
        if beta == 0.0:
            return cls(um_per_px, zona.cx_px - radius, zona.cy_px)
        return cls(um_per_px, zona.cx_px - radius * math.cos(beta), zona.cy_px - radius * math.sin(beta), rotation_rad)

"""The search's models of the zona: its 3-D shape (a prolate spheroid) and its long axis, from in-plane sections.

The out-of-plane search (search.py) cannot see the X–Z plane it works in; these say what the sections seen
allow: `ZonaShape` bounds the spheroid's a, `AxisTracker` the sign of u_x·u_z, `TurnTracker` the set of the
long axis's X–Z angles ψ, and `surface_bounds` / `TurnTracker.bounds` the zona's radius along a direction.
Pure models on ellipses: no rig, no context (search.py's module doc explains the method).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orient.model.geometry import Ellipse

Vec3 = tuple[float, float, float]


def xz_section(el: Ellipse) -> Ellipse:
    """A nominal X–Z section through the centre (in-plane extent along x, b along z): for planning d only."""
    t = el.theta_rad
    rx = 1.0 / math.sqrt((math.cos(t) / el.semi_major_um) ** 2 + (math.sin(t) / el.semi_minor_um) ** 2)
    rz = el.semi_minor_um
    if rx >= rz:
        return Ellipse(el.centre_x_um, 0.0, rx, rz, 0.0)
    return Ellipse(el.centre_x_um, 0.0, rz, rx, math.pi / 2)


@dataclass
class ZonaShape:
    """What the search knows of the zona's 3-D shape, a prolate spheroid (a, b, b), from in-plane sections."""

    a_lo_um: float      # the largest in-plane semi-major seen: a is at least this
    a_hi_um: float      # a at most this (the first section's axis within the tilt bound of the plane)
    b_um: float         # the in-plane semi-minor (b for every central section)

    @classmethod
    def from_first_section(cls, el: Ellipse, tilt_max_rad: float) -> "ZonaShape":
        a1, b = el.semi_major_um, el.semi_minor_um
        s2, c2 = math.sin(tilt_max_rad) ** 2, math.cos(tilt_max_rad) ** 2
        inv = (1.0 / a1 ** 2 - s2 / b ** 2) / c2
        a_hi = 1.0 / math.sqrt(inv) if inv > 0 else a1
        return cls(a1, max(a_hi, a1), b)

    def update(self, el: Ellipse) -> None:
        self.a_lo_um = max(self.a_lo_um, el.semi_major_um)
        self.a_hi_um = max(self.a_hi_um, self.a_lo_um)

    def narrow(self, a_um: float, tol_um: float) -> None:
        """a measured (the focus sweep's fit, zona3d.py) within `tol_um`: the bounds closed round it, never
        emptied (a measure outside them is off: they are kept)."""
        lo, hi = max(self.a_lo_um, a_um - tol_um), min(self.a_hi_um, a_um + tol_um)
        if lo <= hi:
            self.a_lo_um, self.a_hi_um = lo, hi


def cos2_elevation(el: Ellipse, a_um: float, b_um: float) -> float:
    """cos²φ of the long axis from the in-plane semi-major a' (1 when the zona is nearly round)."""
    if a_um - b_um < 0.3:
        return 1.0
    a1 = min(max(el.semi_major_um, b_um), a_um)
    return (1.0 / b_um ** 2 - 1.0 / a1 ** 2) / (1.0 / b_um ** 2 - 1.0 / a_um ** 2)


def axis_candidates(el: Ellipse, a_um: float, b_um: float, sign: int | None) -> list[Vec3]:
    """The long axis u (u_x ≥ 0) that explains the in-plane section; both signs of u_z unless `sign` is known."""
    c2 = min(max(cos2_elevation(el, a_um, b_um), 0.0), 1.0)
    c, sz = math.sqrt(c2), math.sqrt(1.0 - c2)
    ux, uy = c * math.cos(el.theta_rad), c * math.sin(el.theta_rad)
    if ux < 0:
        ux, uy = -ux, -uy
    signs = (+1, -1) if sign is None else (sign,)
    return [(ux, uy, s * sz) for s in signs]


def radius_along_um(u: Vec3, a_um: float, b_um: float, v: Vec3) -> float:
    """Centre-to-zona distance of the spheroid (long axis u) along the unit direction v."""
    k = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    return 1.0 / math.sqrt(k * k / a_um ** 2 + (1.0 - k * k) / b_um ** 2)


def xz_direction(chi_rad: float) -> Vec3:
    return (math.cos(chi_rad), 0.0, math.sin(chi_rad))


def surface_bounds(el: Ellipse, shape: ZonaShape, chi_rad: float, sign: int | None) -> tuple[float, float]:
    """(least, largest) distance from the centre to the zona along the X–Z direction χ, over what is not known."""
    v = xz_direction(chi_rad)
    radii = [radius_along_um(u, a, shape.b_um, v)
             for a in (shape.a_lo_um, shape.a_hi_um) for u in axis_candidates(el, a, shape.b_um, sign)]
    return min(radii), max(radii)


class AxisTracker:
    """The sign of u_x·u_z (u_x ≥ 0), learnt from how a' changes while the oocyte turns with sense σ.

    The sign flips unseen where the long axis crosses the focal plane (a' at its largest)
    or the vertical plane through y (u_x = 0): a' changes only to second order there. Within
    `band_rad` of elevation of the first (a' above a'(band)) and with |u_x| < sin
    `vertical_band_rad`, the sign is taken as unknown again (both radii bound the tip).
    """

    def __init__(self, el: Ellipse, evidence_um: float, band_rad: float,
                 vertical_band_rad: float = math.radians(30.0)) -> None:
        self.sign: int | None = None
        self.evidence_um = evidence_um
        self.band_rad = band_rad
        self.vertical_band_rad = vertical_band_rad
        self._ref = el.semi_major_um
        self._trend: int | None = None     # sign(d cos²φ/dβ)·σ seen last while turning: −sign(u_x u_z)

    def in_band(self, el: Ellipse, shape: ZonaShape) -> bool:
        """Where the sign may flip unseen: the axis near the focal plane (a' near its largest) or near
        the vertical plane through y (u_x near 0: a' changes only to second order there)."""
        a, b = shape.a_lo_um, shape.b_um
        c2, s2 = math.cos(self.band_rad) ** 2, math.sin(self.band_rad) ** 2
        a_band = 1.0 / math.sqrt(c2 / a ** 2 + s2 / b ** 2)
        ux = math.sqrt(max(cos2_elevation(el, a, b), 0.0)) * abs(math.cos(el.theta_rad))
        return el.semi_major_um > a_band - 1e-9 or ux < math.sin(self.vertical_band_rad)

    def update(self, el: Ellipse, shape: ZonaShape, direction: int, turning: bool) -> None:
        """Called after each step; `turning`: this cycle has shown the oocyte turning."""
        change = el.semi_major_um - self._ref
        if abs(change) >= self.evidence_um:
            # cos²φ grows with a': d(cos²φ)/dβ = −2σ u_x u_z
            self._trend = (-direction if change > 0 else direction) if turning else None
            self._ref = el.semi_major_um
        if self.in_band(el, shape):    # the sign may flip here unseen: forget it, learn it again past the band
            self._trend, self._ref = None, el.semi_major_um
        self.sign = self._trend


class TurnTracker:
    """The X–Z angle ψ of the long axis, u = (ρ cos ψ, u_y, ρ sin ψ), as the set of angles the frames allow.

    A turn about y keeps u_y (and ρ = √(1 − u_y²)) and moves ψ one way only, with the tip's
    sense σ and never faster than the tip (the oocyte lags it, never overshoots). a' gives
    u_z² = ρ² sin²ψ, so each frame cuts the set to the ψ that explain a' (within `tol_um`,
    over a ∈ [a_lo, a_hi]) and are reachable from the last set by a turn of 0 … `max_turn`
    with sense σ. The wrong sign dies as soon as a' moves (its mirror would have to turn
    against σ), and the set follows the axis through the vertical, where the sign flips unseen
    (`AxisTracker` must forget it there). If no angle is left (the model or a frame is off),
    the set falls back to every angle a' allows: both signs, safe. `bounds` gives the least and
    largest zona radius along an X–Z direction over the set.
    """

    STEP_RAD = math.radians(0.5)
    U_Y_MARGIN_UM = 0.1         # u_y is estimated from the first section (its angle is not quite the axis's)
    SPAN_RAD = 2.0 * math.pi

    def __init__(self, el: Ellipse, shape: ZonaShape, tol_um: float, psi_max_rad: float) -> None:
        self._np = np
        self.tol_um = tol_um
        n = int(round(self.SPAN_RAD / self.STEP_RAD))
        self.psi = np.arange(-n, n + 1) * self.STEP_RAD
        c2 = min(max(cos2_elevation(el, shape.a_lo_um, shape.b_um), 0.0), 1.0)
        self.u_y = math.sqrt(c2) * math.sin(el.theta_rad)
        self.rho = math.sqrt(max(1.0 - self.u_y ** 2, 0.0))
        self.alive = (np.abs(self.psi) <= psi_max_rad + 1e-9) & self._consistent(el, shape)
        if not self.alive.any():
            self.alive = self._fallback(el, shape)
        self.turned_rad = 0.0          # the measured turn (least turn the set has had to make)
        self.resets = 0

    def _consistent(self, el: Ellipse, shape: ZonaShape):
        np = self._np
        s2 = (self.rho * np.sin(self.psi)) ** 2
        pred = [1.0 / np.sqrt((1.0 - s2) / a ** 2 + s2 / shape.b_um ** 2) for a in (shape.a_lo_um, shape.a_hi_um)]
        return (el.semi_major_um >= pred[0] - self.tol_um) & (el.semi_major_um <= pred[1] + self.tol_um)

    def _fallback(self, el: Ellipse, shape: ZonaShape):
        """Every angle a' allows; if even none does (the frame is not as modelled), every angle: never empty."""
        np = self._np
        every = np.abs(self.psi) <= math.pi / 2 + 1e-9
        allowed = every & self._consistent(el, shape)
        return allowed if allowed.any() else every

    def shifted(self, mask, direction: int, j: int):
        """`mask` over the grid of ψ moved `j` steps with sense `direction` (the angles a turn of j steps
        reaches), nothing wrapping round the grid's ends."""
        out = self._np.roll(mask, direction * j)
        if direction > 0:
            out[:j] = False
        else:
            out[-j:] = False
        return out

    def reached(self, stay, movers, direction: int, n_steps: int):
        """`stay`, and `movers` turned by 1 … `n_steps` grid steps with sense `direction`: the angles a turn of
        0 … that reaches."""
        out = stay.copy()
        for j in range(1, n_steps + 1):
            out |= self.shifted(movers, direction, j)
        return out

    def radius_um(self, a_um: float, b_um: float, chi_rad: float):
        """The zona radius along the X–Z direction χ for every angle of the grid (long axis a)."""
        np = self._np
        k = self.rho * np.cos(self.psi - chi_rad)
        return 1.0 / np.sqrt(k * k / a_um ** 2 + (1.0 - k * k) / b_um ** 2)

    def update(self, el: Ellipse, shape: ZonaShape, direction: int, max_turn_rad: float,
               tip: tuple[float, float] | None = None) -> None:
        """After a frame: the set turned by 0 … `max_turn_rad` with sense `direction`, cut to what a' allows.
        `tip` (χ, r_tip): only the angles that put the zona round the tip can have turned (no contact, no turn)."""
        before = self.psi[self.alive]
        movers = self.alive.copy()
        if tip is not None:
            movers &= self.radius_um(shape.a_hi_um, shape.b_um, tip[0]) > tip[1]
        reach = self.reached(self.alive, movers, direction, int(math.ceil(max_turn_rad / self.STEP_RAD)))
        alive = reach & self._consistent(el, shape)
        if not alive.any():
            self.resets += 1
            alive = self._fallback(el, shape)
            self.alive = alive
            return
        self.alive = alive
        mid = lambda v: 0.5 * float(v.min() + v.max())   # noqa: E731
        self.turned_rad += max(0.0, direction * (mid(self.psi[alive]) - mid(before)))

    def restrict(self, psi_rad: float, tol_rad: float) -> bool:
        """ψ measured (the focus sweep's fit, zona3d.py) within `tol_rad`: the set cut to it (the sign of u_z
        with it, where |ψ| > `tol_rad`). Returns whether it did (not when it would leave nothing)."""
        kept = self.alive & (self._np.abs(self.psi - psi_rad) <= tol_rad + 1e-9)
        if not kept.any():
            return False
        self.alive = kept
        return True

    def within_surface(self, shape: ZonaShape, chi_rad: float, r_um: float, tol_um: float) -> bool:
        """The zona's surface seen at (χ, r) (surface_focus.py): the angles whose least radius along χ (over the
        shape's a) lies beyond r + `tol_um` are not the truth. One-sided: where the surface is steep the section
        seen is wide of the true one (+0.2 to +1.5 µm on seed 1's 1 4 and 9 8, once −0.66 µm on 10 1), so it can
        only say how far out the zona is not, that bound being the one the tip goes inside; `tol_um` covers the
        narrow case. Returns whether the set changed (not when it would leave nothing: the section is not as
        modelled)."""
        np = self._np
        r1, r2 = (self.radius_um(a, shape.b_um, chi_rad) for a in (shape.a_lo_um, shape.a_hi_um))
        kept = self.alive & (np.minimum(r1, r2) <= r_um + tol_um)
        if not kept.any() or kept.sum() == self.alive.sum():
            return False
        self.alive = kept
        return True

    def rule_out_short(self, shape: ZonaShape, probes: list[tuple[float, float]], turns_um: float,
                       unseen: tuple[int, float, float] | None = None) -> bool:
        """The tip at (χ, r_tip) for each probe did not turn the oocyte, though `turns_um` of indentation did
        before: the axis angles that put the zona `turns_um` or more outside the tip there are not the truth.
        `unseen` (σ, slack, χ at the cycle's end): the oocyte may have turned unseen since a probe (a' is flat
        with the axis near the focal plane): an angle of the set now is ruled out only if every angle it can
        have turned from since that probe (0 … slack × the tip's turn since, with sense σ) put the zona that far
        outside the tip there. Without it, 2 6 at settle 0.06 (turned 12° unseen) lost its true ψ and the tip
        went 6.4 µm deep. Returns whether the set changed (not when it would leave nothing: the model is off)."""
        np = self._np
        out = np.zeros_like(self.alive)
        for chi, r_tip in probes:
            short = self.radius_um(shape.a_lo_um, shape.b_um, chi) - r_tip >= turns_um
            if unseen is not None:
                direction, slack, chi_end = unseen
                n = int(math.ceil(slack * abs(chi_end - chi) / self.STEP_RAD))
                from_all = short.copy()
                for j in range(1, n + 1):        # ψ now came from ψ − σ·j·step: all of them short
                    from_all &= self.shifted(short, direction, j)
                short = from_all
            out |= short
        kept = self.alive & ~out
        if not kept.any() or kept.sum() == self.alive.sum():
            return False
        self.alive = kept
        return True

    def bounds(self, el: Ellipse, shape: ZonaShape, chi_rad: float, sign: int | None) -> tuple[float, float]:
        """(least, largest) distance from the centre to the zona along the X–Z direction χ: over the set and a,
        within `surface_bounds` for the sign `AxisTracker` holds (each bounds the truth; together tighter)."""
        radii = [self.radius_um(a, shape.b_um, chi_rad)[self.alive] for a in (shape.a_lo_um, shape.a_hi_um)]
        lo = float(min(r.min() for r in radii))
        hi = float(max(r.max() for r in radii)) + self.U_Y_MARGIN_UM
        lo_s, hi_s = surface_bounds(el, shape, chi_rad, sign)
        if max(lo, lo_s) > min(hi, hi_s):      # they disagree: the frames are not as modelled, the wider one
            return min(lo, lo_s), max(hi, hi_s)
        return max(lo, lo_s), min(hi, hi_s)


def visible_change_um(el: Ellipse, shape: ZonaShape, direction: int, turn_rad: float) -> float:
    """The least change of a' that a turn `turn_rad` with sense σ would show, over the axes not told apart."""
    least = math.inf
    for u in axis_candidates(el, shape.a_lo_um, shape.b_um, None):
        chi = math.atan2(u[2], u[0]) + direction * turn_rad
        rho = math.hypot(u[0], u[2])
        turned = (rho * math.cos(chi), u[1], rho * math.sin(chi))
        a_now, a_then = (1.0 / math.sqrt((v[0] ** 2 + v[1] ** 2) / shape.a_lo_um ** 2
                                         + (1.0 - v[0] ** 2 - v[1] ** 2) / shape.b_um ** 2) for v in (u, turned))
        least = min(least, abs(a_then - a_now))
    return least

"""The simulated bench: the hidden truth the controller discovers through camera and ports.

Frames and units (µm, s, rad inside):
- Bench frame: origin at the holding pipette tip at the start, x towards 3 o'clock (the
  injection side), y towards 12 o'clock, z up out of the dish. The image is x right,
  y down: image (px) = holding_tip_px + (x, −y) / um_per_px.
- The camera and both pipettes are fixed to the microscope; the stage moves the dish:
  a stage move of (dx, dy) µm moves the dish content (debris, a free oocyte) by
  (dx, dy) in the bench frame. A held oocyte stays on the holding pipette.
- Suction is positive for aspiration (pressure below ambient), in Pa.

Physics (quasi-static, fixed 2 ms substeps, deterministic):
- Holding: aspiration force Fh = suction · π r² (see `holding`). Below the true minimum
  (G − Fb)/μH the oocyte is lost and drifts with the dish, and so it is (latched) once the
  tip's force pulls it away from the pipette mouth harder than Fh; above the damage length the
  zona is sucked in (latched `damaged`). The holding friction μH·(Fh + push) grows with the
  suction (below), so less suction turns the oocyte with less indentation.
- Contact: indentation d = penetration of the tip into the undeformed zona along the
  normal; normal force from the true law (`contact`, not Hertz). The tip grips a
  material point of the zona through a tangential spring of travel
  `tangential_compliance_um` with static friction μs·N; past it the tip slips with
  kinetic friction μk·N < μs·N and re-sticks only when the relative motion stops.
  The grip vanishes as the surface turns tangent to the pipette axis (cycle limit).
- Rotation about the oocyte's centre (it sits in the holding pipette's mouth): the
  zona slides over the pipette mouth. The tip's force along that slide (its grip, and
  its normal force once the grip is mobilised) must exceed μH·(Fh + push towards the
  pipette) (+ net weight for a vertical slide): method.md's force balance, eqs. 3–5,
  with the TRUE parameters, static μH at rest and kinetic once moving. The excess drives
  a viscous rotation (D ω = excess · lever), so the oocyte lags a moving tip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from firmware_emulator.bench.contact import grip_factor, normal_force_nn
from firmware_emulator.bench.holding import (
    HoldState,
    aspirated_length_um,
    aspiration_force_nn,
    hold_state,
    min_suction_pa,
    net_weight_nn,
)
from firmware_emulator.bench.oocyte import Oocyte, section
from firmware_emulator.bench.scenario import Scenario, draw_scenario, load_scenario_file

X_HAT = np.array([1.0, 0.0, 0.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a 3-vector (what np.linalg.norm computes, without its overhead)."""
    return math.sqrt(float(v @ v))


@runtime_checkable
class BenchInputs(Protocol):
    """What the world reads from the emulated devices (implemented by the wiring module).

    - `injection_tip_um()`: the injection pipette tip (x, y, z) in the bench frame, from
      the injection manipulator's emulated axes;
    - `holding_tip_um()`: the holding pipette tip (x, y, z), bench frame ((0, 0, 0) at start);
    - `stage_um()`: the stage (x, y) position; the dish moves with it;
    - `suction_pa()`: the holding line's suction (positive = aspiration);
    - optionally `focus_um()`: the microscope's focus drive (µm, + raises the focal plane;
      read as 0 when an inputs object has no such method, i.e. no focus drive).
    """

    def injection_tip_um(self) -> tuple[float, float, float]: ...

    def holding_tip_um(self) -> tuple[float, float, float]: ...

    def stage_um(self) -> tuple[float, float]: ...

    def suction_pa(self) -> float: ...


@dataclass
class StaticInputs:
    """Settable inputs: for stills (`render`), tests, and scripted runs."""

    injection_tip: tuple[float, float, float] = (200.0, 0.0, 0.0)
    holding_tip: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stage: tuple[float, float] = (0.0, 0.0)
    suction: float = 40.0
    focus: float = 0.0

    def injection_tip_um(self) -> tuple[float, float, float]:
        return self.injection_tip

    def holding_tip_um(self) -> tuple[float, float, float]:
        return self.holding_tip

    def stage_um(self) -> tuple[float, float]:
        return self.stage

    def suction_pa(self) -> float:
        return self.suction

    def focus_um(self) -> float:
        return self.focus


class World:
    """One oocyte on the bench, integrated on the simulated clock.

    `World(scenario, seed, clock, inputs)`: scenario is a `Scenario`, a raw dict (from a
    TOML file), a TOML path or packaged name ("default", "soft_slippery", ...), or None
    (all drawn from the seed). `inputs=None` holds the tip away and the suction at the
    scenario's `holding.suction_pa`. `advance_to(t_s)` integrates in fixed
    substeps up to `t_s` (positions are sampled at the call and interpolated linearly
    over the interval since the last call; the suction is taken as sampled); `truth()` is the ground truth, for the emulator and evaluation only.
    """

    SUBSTEP_S = 0.002
    IN_FOCUS_UM = 4.0  # |defocus| of the polar body centre at which it counts as in focus
    VISIBLE_UM = 12.0  # |defocus| beyond which a person would not see it

    def __init__(self, scenario: Scenario | dict | str | Path | None, seed: int, clock: Any, inputs: BenchInputs | None = None) -> None:
        if isinstance(scenario, (str, Path)):
            scenario = load_scenario_file(scenario)
        self.scenario = scenario if isinstance(scenario, Scenario) else draw_scenario(scenario, seed)
        self.seed = int(seed)
        self.clock = clock
        sc = self.scenario
        self.oocyte = Oocyte(sc)
        m = sc.mechanics
        self.E_kpa = m.young_modulus_kpa
        self.lam_rad = math.radians(sc.injection.half_apex_deg)
        ax = math.radians(sc.injection.axis_deg)
        self.inj_axis = np.array([math.cos(ax), math.sin(ax), 0.0])  # direction the tip points
        self.volume_um3 = 4.0 / 3.0 * math.pi * float(np.prod(self.oocyte.semi_axes_um))
        self._weight_nn = net_weight_nn(self.volume_um3, sc.oocyte.density_contrast_kg_m3)
        self.min_suction_pa = min_suction_pa(
            self.volume_um3, sc.oocyte.density_contrast_kg_m3, m.mu_holding_static, sc.holding.inner_radius_um
        )
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xD41F]))
        ang = rng.uniform(-math.pi / 2, math.pi / 2)  # drift: away from the holding pipette
        self._drift_v = rng.uniform(2.0, 6.0) * np.array([math.cos(ang), math.sin(ang), 0.0])
        if inputs is None:
            tip0 = sc.injection.start_um or (self.oocyte.a_um * 2 + 60.0, 0.0, 0.0)
            inputs = StaticInputs(injection_tip=tuple(tip0), suction=sc.holding.suction_pa)  # type: ignore[arg-type]
        self.inputs = inputs
        self.t_s = float(clock.now()) if clock is not None else 0.0
        self._sample = self._read_inputs()
        self.hold = HoldState.HELD
        self.damaged = False
        self.contact = "none"
        self._anchor_body: np.ndarray | None = None
        self._omega = np.zeros(3)
        self._rest = True
        self._last: dict[str, float] = {}
        self._aspirated_um = 0.0
        self._place_on_holder(np.asarray(self._sample["holding"]))
        self._update_hold(self._sample)
        self._place_on_holder(np.asarray(self._sample["holding"]))
        self._forces: dict[str, float] = {}
        self._indent: float = 0.0
        self._contact_pt: np.ndarray | None = None
        self._max_indent = 0.0

    # --- inputs --------------------------------------------------------------------
    def _read_inputs(self) -> dict[str, Any]:
        inp = self.inputs
        return {
            "tip": self._as_array("tip", inp.injection_tip_um()),
            "holding": self._as_array("holding", inp.holding_tip_um()),
            "stage": self._as_array("stage", inp.stage_um()),
            "suction": float(inp.suction_pa()),
            "focus": float(inp.focus_um()) if hasattr(inp, "focus_um") else 0.0,
        }

    def _as_array(self, key: str, value: Any) -> np.ndarray:
        """An input as a 3-vector; the same array again while the input is unchanged (read every substep)."""
        cache = self.__dict__.setdefault("_input_arrays", {})
        last = cache.get(key)
        if last is not None and type(value) is tuple and value is last[2]:   # the very same (immutable) tuple
            return last[1]
        raw, value = value, tuple(float(v) for v in value)
        if last is not None and last[0] == value:
            cache[key] = (value, last[1], raw)
            return last[1]
        arr = np.asarray(value + (0.0,), dtype=float)[:3] if key == "stage" else np.asarray(value, dtype=float)
        arr.flags.writeable = False
        cache[key] = (value, arr, raw)
        return arr

    def effective_suction_pa(self, suction_pa: float, t_s: float) -> float:
        """The suction at the pipette mouth, after faults (a leak drops it)."""
        for f in self.scenario.faults:
            if f.kind == "suction_drop" and t_s >= f.at_s:
                suction_pa *= f.factor
        return suction_pa

    def focal_plane_z_um(self, t_s: float | None = None) -> float:
        """The focal plane's z (bench µm): the scenario's offset, the focus drive (as sampled
        at the last `advance_to`) and any focus drift."""
        t = self.t_s if t_s is None else t_s
        z = self.scenario.camera.focus_offset_um + self._sample.get("focus", 0.0)
        for f in self.scenario.faults:
            if f.kind == "focus_drift" and t >= f.at_s:
                z += f.rate_um_s * (t - f.at_s)
        return z

    # --- integration ---------------------------------------------------------------
    def advance_to(self, t_s: float) -> None:
        """Integrate the bench up to `t_s` in fixed substeps (deterministic)."""
        end = self._read_inputs()
        start = self._sample
        t0 = self.t_s
        span = max(t_s - t0, 1e-12)
        dt = self.SUBSTEP_S
        while self.t_s + dt <= t_s + 1e-9:
            self.t_s += dt
            w = (self.t_s - t0) / span
            # positions move continuously: interpolate; the pump's pressure is taken as is
            if w >= 1.0:
                cur = end
            else:
                cur = {k: (start[k] + (end[k] - start[k]) * w if k != "suction" and start[k] is not end[k] else end[k])
                       for k in end}   # an input that has not moved (the same array) is taken as it is
            self._step(cur, dt)
        self._sample = end

    def _place_on_holder(self, holding: np.ndarray) -> None:
        ooc = self.oocyte
        r_x = ooc.extent_back_um()
        ooc.centre_um = holding + X_HAT * (r_x - self._aspirated_um)

    def _update_hold(self, inp: dict[str, Any]) -> None:
        suction = self.effective_suction_pa(inp["suction"], self.t_s)
        h = self.scenario.holding
        self._aspirated_um = aspirated_length_um(suction, h.inner_radius_um, self.E_kpa)
        state = hold_state(suction, self.min_suction_pa, self._aspirated_um, h.damage_aspiration_um)
        released = any(f.kind == "release" and self.t_s >= f.at_s for f in self.scenario.faults)
        if released or getattr(self, "_pulled_off", False):
            state = HoldState.DRIFTING
        if self.hold == HoldState.DRIFTING and state != HoldState.DRIFTING:
            # recapture only when the oocyte is still at the pipette mouth
            gap = float(np.linalg.norm(inp["holding"] - self.oocyte.surface_under(inp["holding"]).point_um))
            if gap > 15.0:
                state = HoldState.DRIFTING
        if state == HoldState.SUCKED_IN:
            self.damaged = True
        self.hold = state
        self._suction_eff = suction

    def _step(self, inp: dict[str, Any], dt: float) -> None:
        prev_stage = getattr(self, "_stage_prev", inp["stage"])
        self._stage_prev = inp["stage"]
        self._update_hold(inp)
        ooc = self.oocyte
        sc = self.scenario
        m = sc.mechanics
        if self.hold == HoldState.DRIFTING:
            ooc.centre_um = ooc.centre_um + self._drift_v * dt + (inp["stage"] - prev_stage)
        else:
            self._place_on_holder(inp["holding"])
        tip = inp["tip"]
        sp = ooc.surface_under(tip)
        d = sp.indentation_um
        self._indent = d
        self._max_indent = max(self._max_indent, d)
        fh = aspiration_force_nn(self._suction_eff, sc.holding.inner_radius_um) if self.hold != HoldState.DRIFTING else 0.0
        if d <= 0.0:
            self.contact = "none"
            self._anchor_body = None
            self._omega[:] = 0.0
            self._rest = True
            self._contact_pt = None
            self._forces = {"normal_nn": 0.0, "tangential_nn": 0.0, "holding_nn": fh, "holding_normal_nn": fh}
            return
        self._contact_pt = sp.point_um
        N = normal_force_nn(d, self.E_kpa, m.poisson_ratio, self.lam_rad, m.contact_exponent, m.contact_stiffening, sc.oocyte.zona_thickness_um)
        n = sp.normal
        if self.hold == HoldState.DRIFTING:
            # a free oocyte is pushed away instead of rotated
            push = max(0.0, d - 0.3)
            ooc.centre_um = ooc.centre_um - n * push
            self.contact = "push"
            self._anchor_body = None
            self._forces = {"normal_nn": N, "tangential_nn": 0.0, "holding_nn": 0.0, "holding_normal_nn": 0.0}
            return
        incidence = math.acos(max(-1.0, min(1.0, float(self.inj_axis @ (-n)))))
        g = grip_factor(incidence, self.lam_rad)
        mu_s, mu_k = g * m.mu_injection_static, g * m.mu_injection_kinetic
        c_t = m.tangential_compliance_um
        if self._anchor_body is None:
            self._anchor_body = ooc.rot.T @ (sp.point_um - ooc.centre_um)
            self.contact = "stick"
        anchor = ooc.centre_um + ooc.rot @ self._anchor_body
        v = sp.point_um - anchor
        delta = v - (v @ n) * n
        dl = _norm(delta)
        if self.contact == "slip":
            moved = dl - getattr(self, "_slip_dl", dl)
            if abs(moved) < 3.0 * dt and mu_s > 0:  # relative motion (< 3 µm/s) stopped: stick again
                self.contact = "stick"
        if self.contact == "stick" and dl > c_t:
            self.contact = "slip"
        if self.contact == "slip":
            keep = c_t * (m.mu_injection_kinetic / m.mu_injection_static)
            if dl > keep:  # the anchor slides along with the tip
                new_anchor = sp.point_um - delta * (keep / dl)
                q = ooc.rot.T @ (new_anchor - ooc.centre_um)
                self._anchor_body = q / math.sqrt(float(q @ (q / ooc.semi_axes_um**2)))
                delta = delta * (keep / dl)
                dl = keep
            self._slip_dl = dl
            ft_mag = mu_k * N
        else:
            ft_mag = mu_s * N * min(dl / c_t, 1.0)
        ft = delta * (ft_mag / dl) if dl > 1e-12 else np.zeros(3)
        f_tip = ft - N * n  # force of the tip on the oocyte
        if float(f_tip @ X_HAT) > fh:  # the tip pulls it off the mouth harder than the suction holds it
            self._pulled_off = True
        r = sp.point_um - ooc.centre_um
        # the tip sits in its own dent, which turns the contact force towards the tip's
        # push: only part of the undeformed ellipse's off-centre normal moment acts
        fn_h = fh + max(0.0, -float(f_tip @ X_HAT))
        mu_h = m.mu_holding_static if self._rest else m.mu_holding_kinetic
        r_h = -X_HAT * ooc.extent_back_um()  # holding contact, from the centre
        lever_perp = _norm(r_h)
        lever_par = sc.holding.inner_radius_um
        D = m.rotational_damping_nn_um_s
        omega = np.zeros(3)
        # The rotation the tip's grip asks for: about r × ft. Perpendicular to the holding
        # axis, it makes the zona slide over the pipette mouth along s = ê × r_h; the
        # criterion is method.md's force balance (eqs. 3–5) with the TRUE parameters:
        # the tip's force along s (its grip, and its normal force once the grip is
        # mobilised) against μH (Fh + push towards the pipette) and the net weight for a
        # vertical slide. Spinning about the holding axis is resisted at the mouth's rim.
        tau = _cross(r, ft)
        drive_f = resist_f = 0.0
        tau_par = float(tau @ X_HAT) * X_HAT
        tau_perp = tau - tau_par
        mag = _norm(tau_perp)
        if mag > 1e-12:
            e_hat = tau_perp / mag
            s_hat = _cross(e_hat, r_h)
            s_hat /= max(_norm(s_hat), 1e-12)
            w_grip = min(1.0, ft_mag / (m.mu_injection_static * N)) if N > 0 else 0.0
            drive_f = float(ft @ s_hat) + w_grip * float(-N * n @ s_hat)
            resist_f = mu_h * fn_h + self._weight_nn * float(s_hat[2])  # sliding up costs weight
            excess = drive_f - resist_f
            if excess > 0:
                omega += e_hat * (excess * lever_perp / D)
        mag = _norm(tau_par)
        if mag > 1e-12:
            excess = mag - mu_h * fn_h * lever_par
            if excess > 0:
                omega += tau_par / mag * (excess / D)
        # never turn past the point where the tip's spring is relaxed (no overshoot)
        wmag = _norm(omega)
        if wmag > 0 and self.contact == "stick":
            w_max = 0.5 * dl / max(_norm(r), 1e-9) / dt
            if wmag > w_max:
                omega *= w_max / wmag
                wmag = w_max
        self._omega = omega
        self._rest = wmag == 0.0
        if wmag > 0:
            ooc.rotate(omega * dt)
            self._place_on_holder(inp["holding"])
        self._forces = {
            "normal_nn": N,
            "tangential_nn": ft_mag,
            "holding_nn": fh,
            "holding_normal_nn": fn_h,
            "drive_nn": drive_f,
            "resisting_nn": resist_f,
            "grip": g,
        }

    # --- truth -----------------------------------------------------------------------
    def polar_body_defocus_um(self) -> float:
        return float(self.oocyte.polar_body_um()[2] - self.focal_plane_z_um())

    def truth(self) -> dict[str, Any]:
        """Ground truth of the bench now (emulator and evaluation only; never the controller)."""
        az, el = self.oocyte.polar_body_angles_rad()
        sc = self.scenario
        dz = self.polar_body_defocus_um()
        return {
            "t_s": self.t_s,
            "orientation_deg": math.degrees(az),
            "elevation_deg": math.degrees(el),
            "polar_body_um": [float(v) for v in self.oocyte.polar_body_um()],
            "polar_body_defocus_um": dz,
            "polar_body_in_focus": abs(dz) <= self.IN_FOCUS_UM,
            "oocyte_centre_um": [float(v) for v in self.oocyte.centre_um],
            "rotation": [[float(v) for v in row] for row in self.oocyte.rot],
            "indentation_um": max(0.0, self._indent),
            "max_indentation_um": max(0.0, self._max_indent),
            "deformation_um": max(0.0, self._indent) + self._aspirated_um,
            "aspirated_um": self._aspirated_um,
            "contact": self.contact,
            "contact_point_um": None if self._contact_pt is None else [float(v) for v in self._contact_pt],
            "hold": self.hold.value,
            "damaged": self.damaged,
            "suction_pa": self._suction_eff,
            "min_suction_pa": self.min_suction_pa,
            "forces": dict(self._forces),
            "net_weight_nn": net_weight_nn(self.volume_um3, sc.oocyte.density_contrast_kg_m3),
            "mechanics": {
                "young_modulus_kpa": sc.mechanics.young_modulus_kpa,
                "mu_injection_static": sc.mechanics.mu_injection_static,
                "mu_injection_kinetic": sc.mechanics.mu_injection_kinetic,
                "mu_holding_static": sc.mechanics.mu_holding_static,
                "mu_holding_kinetic": sc.mechanics.mu_holding_kinetic,
            },
            "semi_axes_um": [float(v) for v in self.oocyte.semi_axes_um],
            "focal_plane_z_um": self.focal_plane_z_um(),
        }

    def zona_section(self):
        """The zona's outer contour in the focal plane (bench), or None."""
        return section(self.oocyte.shape_matrix(), self.oocyte.centre_um, self.focal_plane_z_um())

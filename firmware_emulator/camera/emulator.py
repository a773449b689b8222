"""The camera emulator: frames of a `World` at 30 frames/s of simulated time, with truth.

`CameraEmulator(world, clock, fps=30).grab()` waits on the clock until the next frame
time, advances the world to it, renders, and returns `(image, t_s, truth)`.
`render_still(seed, raw, **overrides)` draws a world with a varied pipette placement and
returns one frame and its truth (training data for the polar-body detector).

Truth in image terms (px, x right, y down):
- `polar_body_px` [x, y] or None when it is not visible at all (too far out of focus or
  out of the frame); `polar_body_projected_px` is always given;
- `polar_body_in_focus` (|defocus| ≤ 4 µm), `polar_body_visible` (≤ 12 µm and in frame),
  `polar_body_radius_px`;
- `zona` {cx_px, cy_px, a_px, b_px, angle_deg}: the outer zona contour in the focal
  plane, a ≥ b, angle of the major axis from image +x towards image +y (the cv2.ellipse
  convention, clockwise on screen), in [0, 180);
- `cytoplasm` {cx_px, cy_px, r_px (= sqrt(a b)), a_px, b_px, angle_deg};
- `orientation_deg`: in-plane angle of the polar body about the zona centre,
  counter-clockwise on screen from 3 o'clock: 12 o'clock = +90, 9 = 180, 6 = −90,
  in (−180, 180]; `elevation_deg` above the focal plane;
- `indentation_um`, `um_per_px`, `t_s`, `frame_index`, and the world's physics truth
  under `bench`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_emulator.bench.oocyte import section
from firmware_emulator.bench.scenario import Scenario, draw_scenario
from firmware_emulator.bench.world import StaticInputs, World
from firmware_emulator.camera.render import Dent, EllipsePx, Renderer, Scene, SolidPx, defocus_contrast


class _NullClock:
    def now(self) -> float:
        return 0.0

    def sleep(self, dt_s: float) -> None:  # pragma: no cover - stills never wait
        pass


class SceneBuilder:
    """Turns a world's state into the renderer's `Scene` and the frame's truth."""

    def __init__(self, world: World) -> None:
        self.world = world
        cam = world.scenario.camera
        self.s = cam.um_per_px
        self.x0, self.y0 = cam.holding_tip_px
        self.W, self.H = cam.width_px, cam.height_px
        # the one bench → image transform: scale s, and the camera turned by `rot` (ccw on screen)
        self.rot = math.radians(cam.rotation_deg)
        self._cos, self._sin = math.cos(self.rot), math.sin(self.rot)

    def offset_px(self, x_um: float, y_um: float) -> tuple[float, float]:
        """A bench displacement (µm) as an image displacement (px)."""
        if self.rot == 0.0:
            return x_um / self.s, -y_um / self.s
        c, s = self._cos, self._sin
        return (c * x_um - s * y_um) / self.s, -(s * x_um + c * y_um) / self.s

    def px(self, p_um: np.ndarray) -> tuple[float, float]:
        dx, dy = self.offset_px(float(p_um[0]), float(p_um[1]))
        return self.x0 + dx, self.y0 + dy

    def _ellipse_px(self, shape: np.ndarray, centre: np.ndarray, z: float) -> EllipsePx | None:
        e = section(shape, centre, z)
        if e is None:
            return None
        cx, cy = self.px(np.array([e.cx, e.cy]))
        return EllipsePx(cx, cy, e.a / self.s, e.b / self.s, (-(e.angle_rad + self.rot)) % math.pi)

    def _solid_px(self) -> SolidPx:
        """The oocyte's zona as a solid in image terms (debris cannot lie inside it)."""
        ooc = self.world.oocyte
        cx, cy = self.px(ooc.centre_um)
        rot = tuple(tuple(float(v) for v in row) for row in ooc.rot)
        return SolidPx(cx, cy, float(ooc.centre_um[2]), rot, tuple(float(v) for v in ooc.semi_axes_um))  # type: ignore[arg-type]

    def _dents(self, zf: float) -> list[Dent]:
        """The zona's visible dents: the injection tip's indentation (fading out of focus) and the aspiration."""
        w = self.world
        ooc = w.oocyte
        dents: list[Dent] = []
        if w._contact_pt is not None and w._indent > 0:
            cp = w._contact_pt
            fade = math.exp(-(((cp[2] - zf) / 6.0) ** 2))
            if fade > 0.05:
                x, y = self.px(cp)
                d_um = w._indent * fade
                dents.append(Dent(x, y, d_um / self.s, (3.0 + 1.5 * w._indent) / self.s))
        if w.hold.value != "drifting" and w._aspirated_um > 0.05:
            hp = ooc.centre_um - np.array([ooc.extent_along_um(np.array([-1.0, 0, 0])), 0, 0])
            x, y = self.px(hp)
            dents.append(Dent(x, y, -w._aspirated_um / self.s, 0.6 * w.scenario.holding.inner_radius_um / self.s))
        return dents

    def build(self, frame_index: int) -> tuple[Scene, dict[str, Any]]:
        w = self.world
        ooc = w.oocyte
        zf = w.focal_plane_z_um()
        inp = w._sample
        zona = self._ellipse_px(ooc.shape_matrix(), ooc.centre_um, zf)
        cyto = self._ellipse_px(ooc.shape_matrix(ooc.cyto_semi_axes_um), ooc.cytoplasm_centre_um(), zf)
        yaw = ooc.in_plane_angle_rad() + self.rot
        dents = self._dents(zf)
        truth_b = w.truth()
        pb = ooc.polar_body_um()
        pb_dz = float(pb[2] - zf)
        pbx, pby = self.px(pb)
        tip = inp["tip"]
        ax = w.inj_axis
        hold = inp["holding"]
        stage = inp["stage"]
        scene = Scene(
            zona=zona,
            cytoplasm=cyto,
            texture_angle_rad=yaw,
            dents=dents,
            pb_px=(pbx, pby),
            pb_defocus_um=pb_dz,
            pb_angle_rad=yaw,
            injection_tip_px=self.px(tip),
            injection_axis_rad=math.atan2(float(ax[1]), float(-ax[0])) - self.rot,
            injection_defocus_um=float(tip[2] - zf),
            holding_tip_px=self.px(hold),
            holding_defocus_um=float(hold[2] - zf),
            holding_axis_rad=-self.rot,
            stage_px=self.offset_px(float(stage[0]), float(stage[1])),
            debris_defocus_um=-zf,
            frame_index=frame_index,
            oocyte=self._solid_px(),
        )
        in_frame = -5 <= pbx < self.W + 5 and -5 <= pby < self.H + 5
        visible = in_frame and abs(pb_dz) <= World.VISIBLE_UM and defocus_contrast(pb_dz) > 0.3
        truth: dict[str, Any] = {
            "t_s": w.t_s,
            "frame_index": frame_index,
            "um_per_px": self.s,
            "rotation_deg": math.degrees(self.rot),
            "polar_body_px": [pbx, pby] if visible else None,
            "polar_body_projected_px": [pbx, pby],
            "polar_body_in_focus": bool(visible and abs(pb_dz) <= World.IN_FOCUS_UM),
            "polar_body_visible": bool(visible),
            "polar_body_radius_px": ooc.pb_radius_um / self.s,
            "polar_body_defocus_um": pb_dz,
            "zona": None,
            "cytoplasm": None,
            "indentation_um": truth_b["indentation_um"],
            "orientation_deg": None,
            "elevation_deg": truth_b["elevation_deg"],
            "injection_tip_px": list(self.px(tip)),
            "holding_tip_px": list(self.px(hold)),
            "bench": truth_b,
        }
        if zona is not None:
            truth["zona"] = {"cx_px": zona.cx, "cy_px": zona.cy, "a_px": zona.a, "b_px": zona.b, "angle_deg": math.degrees(zona.angle_rad) % 180.0}
            truth["orientation_deg"] = math.degrees(math.atan2(-(pby - zona.cy), pbx - zona.cx))
        if cyto is not None:
            truth["cytoplasm"] = {
                "cx_px": cyto.cx,
                "cy_px": cyto.cy,
                "r_px": math.sqrt(cyto.a * cyto.b),
                "a_px": cyto.a,
                "b_px": cyto.b,
                "angle_deg": math.degrees(cyto.angle_rad) % 180.0,
            }
        return scene, truth


class CameraEmulator:
    """Frames of a world at `fps` frames per second of simulated time."""

    def __init__(self, world: World, clock: Any, fps: float = 30.0, renderer: Renderer | None = None) -> None:
        self.world = world
        self.clock = clock
        self.fps = float(fps)
        self.period_s = 1.0 / self.fps
        self.renderer = renderer or Renderer(world.scenario, world.seed)
        self.builder = SceneBuilder(world)
        self.frame_index = int(math.floor(clock.now() * self.fps + 1e-9))

    def grab(self) -> tuple[np.ndarray, float, dict[str, Any]]:
        """Wait (on the clock) for the next frame time, advance the world, render it."""
        self.frame_index += 1
        t = self.frame_index * self.period_s
        now = self.clock.now()
        if t > now:
            self.clock.sleep(t - now)
        else:  # late: the frame of the current time
            self.frame_index = int(math.floor(now * self.fps + 1e-9))
            t = now
        self.world.advance_to(t)
        return self.render_now()

    def render_now(self) -> tuple[np.ndarray, float, dict[str, Any]]:
        """The frame of the world as it is (no waiting, no advancing)."""
        scene, truth = self.builder.build(self.frame_index)
        return self.renderer.render(scene), self.world.t_s, truth


STILL_TIP_REACH_DEG = 65.0   # a still frame's injection tip: within this of 3 o'clock, where the pipette reaches


def _still_tip(world: World, rng: np.random.Generator) -> tuple[float, float, float]:
    """A varied injection tip placement: near the 3 o'clock side, touching or not."""
    ooc = world.oocyte
    reach = math.radians(STILL_TIP_REACH_DEG)
    alpha = rng.uniform(-reach, reach)
    elev = rng.uniform(-math.radians(25), math.radians(25)) if rng.random() < 0.3 else 0.0
    u = np.array([math.cos(elev) * math.cos(alpha), math.cos(elev) * math.sin(alpha), math.sin(elev)])
    r = ooc.extent_along_um(u)
    if rng.random() < 0.6:
        depth = rng.uniform(0.3, 5.0)
    else:
        depth = -rng.uniform(2.0, 60.0)
    sp_pt = ooc.centre_um + u * r
    n = ooc.surface_under(sp_pt).normal
    tip = sp_pt - n * depth
    return float(tip[0]), float(tip[1]), float(tip[2])


def _still_tip_near_polar_body(world: World, rng: np.random.Generator, spread_deg: float) -> tuple[float, float, float]:
    """The injection tip pressing the zona (or just short of it) within `spread_deg` of the polar body's
    in-plane angle, on the side the pipette reaches (STILL_TIP_REACH_DEG): the closed loop's last pushes, which
    turn the body onto its target with the tip beside it."""
    ooc = world.oocyte
    centre = np.asarray(ooc.centre_um, float)
    body = np.asarray(ooc.polar_body_um(), float)
    reach, spread = math.radians(STILL_TIP_REACH_DEG), math.radians(spread_deg)
    alpha = math.atan2(body[1] - centre[1], body[0] - centre[0]) + rng.uniform(-spread, spread)
    alpha = float(np.clip(alpha, -reach, reach))
    u = np.array([math.cos(alpha), math.sin(alpha), 0.0])
    depth = rng.uniform(0.3, 4.0) if rng.random() < 0.8 else -rng.uniform(1.0, 10.0)
    sp_pt = centre + u * ooc.extent_along_um(u)
    tip = sp_pt - ooc.surface_under(sp_pt).normal * depth
    return float(tip[0]), float(tip[1]), float(tip[2])


def render_still(seed: int, scenario: Scenario | dict | None = None, **overrides: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """One frame and its truth for a seed: the oocyte, focus and pipette placement all vary.

    `overrides` are scenario sections merged over `scenario`
    (e.g. `polar_body={"elevation_deg": 0}`), plus `injection_tip_um=(x, y, z)`,
    `suction_pa=...`, `stage_um=(x, y)`, `frame_index=...`, `tip_near_polar_body_deg=...` (the tip placed
    beside the polar body instead, within that many degrees of it: `_still_tip_near_polar_body`) and `style=...`
    (the render style, bench_style.STYLES: "schematic", the default and the closed loop's, or "bench"; the truth's
    `render` says which, and for "bench" what was drawn).
    """
    from firmware_emulator.camera.bench_style import make_renderer

    style = str(overrides.pop("style", "schematic"))
    tip = overrides.pop("injection_tip_um", None)
    suction = overrides.pop("suction_pa", None)
    stage = overrides.pop("stage_um", (0.0, 0.0))
    frame_index = int(overrides.pop("frame_index", 0))
    near_deg = overrides.pop("tip_near_polar_body_deg", None)
    if tip is not None and near_deg is not None:
        raise ValueError("render_still: injection_tip_um and tip_near_polar_body_deg both given; one places the tip")
    if isinstance(scenario, Scenario):
        raw: dict[str, Any] = scenario.to_dict()
        raw.pop("seed", None)
    else:
        raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in (scenario or {}).items()}
    for key, val in overrides.items():
        if isinstance(val, dict):
            raw[key] = {**(raw.get(key) or {}), **val}
        else:
            raw[key] = val
    sc = draw_scenario(raw, seed)
    inputs = StaticInputs(suction=sc.holding.suction_pa if suction is None else float(suction), stage=tuple(stage))  # type: ignore[arg-type]
    world = World(sc, seed, _NullClock(), inputs)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x571]))
    if tip is not None:
        inputs.injection_tip = tuple(tip)  # type: ignore[assignment]
    elif near_deg is not None:
        inputs.injection_tip = _still_tip_near_polar_body(world, rng, float(near_deg))  # type: ignore[assignment]
    else:
        inputs.injection_tip = _still_tip(world, rng)  # type: ignore[assignment]
    world._sample = world._read_inputs()
    world.advance_to(World.SUBSTEP_S)  # one substep: contact state and forces of the placement
    renderer = make_renderer(sc, seed, style)
    cam = CameraEmulator(world, _NullClock(), fps=sc.camera.fps, renderer=renderer)
    cam.frame_index = frame_index
    image, _, truth = cam.render_now()
    look = getattr(renderer, "look", None)
    truth["render"] = {"style": style, **({"look": look.to_dict()} if look is not None else {})}
    truth["seed"] = int(seed)
    truth["scenario"] = sc.name
    return image, truth

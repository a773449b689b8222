"""The "bench" render style: frames randomised over what real benches show, for training and stills.

The schematic style (render.Renderer) stays the closed loop's camera. This one draws the same
scene (same truth: zona, cytoplasm, polar body, pipettes, debris) with the look of real frames,
every knob drawn from the seed (BenchLook):
- optics: bright-field, DIC or Hoffman relief (a shear of the transmittance along a direction),
  a phase halo (unsharp mask) of varied strength;
- illumination: 35-180 DN, vignetting, a linear gradient and sometimes a circular field stop;
- sensor noise 0.3-1.5 DN (the reference frames show 0.4-1.2 DN of high-pass noise; the schematic
  style ~4 DN); the cytoplasm's texture fine and low (Laplacian std 4-13 DN on the bright-field
  reference at 0.45 um/px, against ~26 DN in the schematic style);
- inside the cytoplasm: granules of varied size, and look-alikes: a nucleus (germinal vesicle,
  with a nucleolus) or a cluster of bright granules;
- outside: cumulus cells and fragments about the dish, 0-2 neighbouring oocytes at the frame's edge;
- polar bodies with a strong rim and a bright inner halo, sometimes fragmented in two;
- zonae of varied thickness contrast (inner and outer edge, band, halo).
What was drawn is in `look.to_dict()` (rig truth: `truth["render"]`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from firmware_emulator.bench.scenario import Scenario
from firmware_emulator.camera.render import F32, Debris, Renderer, Scene, Sprite, _band_noise, _tri

STYLES = ("schematic", "bench")


@dataclass(frozen=True)
class BenchLook:
    """The seeded look of one bench-style world."""

    modality: str            # brightfield | dic | hoffman
    relief: float            # shear strength (0 for bright-field)
    relief_angle_rad: float
    halo: float              # unsharp-mask gain
    halo_sigma_px: float
    brightness_dn: float
    vignetting: float
    gradient: tuple[float, float]
    field_stop: bool
    noise_dn: float
    grain_size_px: float
    grain_contrast: float
    cyto_darkness: float
    nucleus: bool
    granule_cluster: bool
    cumulus: int
    neighbours: int
    pb_fragmented: bool
    zona_edge: float

    def to_dict(self) -> dict:
        return asdict(self)


def draw_look(seed: int) -> BenchLook:
    """The look of a world, from its seed (independent of the scenario's draws)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xBE5C]))
    u = rng.uniform
    modality = str(rng.choice(["brightfield", "dic", "hoffman"], p=[0.5, 0.25, 0.25]))
    return BenchLook(
        modality=modality,
        relief=0.0 if modality == "brightfield" else float(u(0.6, 1.6)),
        relief_angle_rad=float(u(0, 2 * math.pi)),
        halo=float(u(0.0, 0.8)), halo_sigma_px=float(u(2.0, 6.0)),
        brightness_dn=float(u(35.0, 180.0)), vignetting=float(u(0.05, 0.6)),
        gradient=(float(u(-0.25, 0.25)), float(u(-0.25, 0.25))), field_stop=bool(rng.random() < 0.3),
        noise_dn=float(u(0.3, 1.5)),
        grain_size_px=float(u(1.0, 3.0)), grain_contrast=float(u(0.03, 0.12)), cyto_darkness=float(u(-0.05, 0.25)),
        nucleus=bool(rng.random() < 0.5), granule_cluster=bool(rng.random() < 0.25),
        cumulus=int(rng.integers(0, 14)), neighbours=int(rng.integers(0, 3)),
        pb_fragmented=bool(rng.random() < 0.2), zona_edge=float(u(0.4, 1.6)),
    )


class BenchRenderer(Renderer):
    """Renderer with the bench look (module docstring); the scene and its truth are the schematic style's."""

    def __init__(self, scenario: Scenario, seed: int) -> None:
        super().__init__(scenario, seed)
        self.look = lk = draw_look(seed)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xBE5D]))
        self._bench_illumination(rng)
        self._bench_noise(rng)
        o = scenario.oocyte
        self._bench_cytoplasm(rng, (o.radius_um / math.sqrt(1 - o.ellipticity)) / self.s,
                              (o.radius_um - o.zona_thickness_um - o.perivitelline_um) / self.s)
        self.pb_sprite = self._bench_polar_body(rng, scenario)
        self._bench_cumulus(rng)
        self._neighbours = self._neighbour_layer(rng, o.radius_um / self.s, o.zona_thickness_um / self.s)
        e = lk.zona_edge
        self.k_edge_out *= e
        self.k_edge_in *= e
        self.k_halo *= 0.5
        self.k_cyto_dark = lk.cyto_darkness
        self.k_cyto_grain = 1.0            # the texture is in transmittance units (_bench_cytoplasm)
        self.k_cyto_edge *= e

    # --- static layers --------------------------------------------------------------
    def _bench_illumination(self, rng: np.random.Generator) -> None:
        lk, H, W = self.look, self.H, self.W
        y, x = np.mgrid[0:H, 0:W].astype(F32)
        cx, cy = W * rng.uniform(0.35, 0.65), H * rng.uniform(0.35, 0.65)
        r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (0.25 * (W * W + H * H))
        illum = np.clip(1.0 - lk.vignetting * r2, 0.05, None)
        illum *= 1.0 + lk.gradient[0] * (x / W - 0.5) + lk.gradient[1] * (y / H - 0.5)
        if lk.field_stop:   # the illuminated field's round edge, the corners dark
            r = np.sqrt((x - cx) ** 2 + (y - cy) ** 2)
            r_stop = rng.uniform(0.55, 0.8) * math.hypot(W, H) / 2
            illum *= np.clip(0.5 - (r - r_stop) / rng.uniform(15.0, 60.0), 0.04, 1.0)
        self.illum = (lk.brightness_dn * illum).astype(F32)

    def _bench_noise(self, rng: np.random.Generator) -> None:
        pool = rng.standard_normal((self.H + self.noise_pad, self.W + self.noise_pad), dtype=F32)
        pool = 0.8 * pool + 0.6 * cv2.GaussianBlur(pool, (0, 0), 0.8) / 0.4   # a little correlated, as real sensors
        self.noise_pool = (pool * (self.look.noise_dn / pool.std())).astype(F32)

    def _bench_cytoplasm(self, rng: np.random.Generator, a_px: float, r_cyto_px: float) -> None:
        """Granular texture plus the look-alikes inside, in transmittance units, in the oocyte's frame."""
        lk = self.look
        n = self.cyto_tex.shape[0]
        c = (n - 1) / 2
        t = lk.grain_contrast * (0.7 * _band_noise(rng, (n, n), lk.grain_size_px)
                                 + 0.4 * _band_noise(rng, (n, n), 3.0 * lk.grain_size_px))
        k = int(n * n / rng.uniform(150, 600))
        gran = np.zeros((n, n), F32)
        for x, y, r, v in zip(rng.uniform(0, n, k), rng.uniform(0, n, k), rng.uniform(0.6, 1.6, k) / self.s * 0.36,
                              np.where(rng.random(k) < 0.7, -1.0, 1.0)):
            cv2.circle(gran, (int(x), int(y)), max(1, int(r)), float(v), -1, lineType=cv2.LINE_AA)
        t += 1.5 * lk.grain_contrast * cv2.GaussianBlur(gran, (0, 0), 0.8)
        y, x = np.mgrid[0:n, 0:n].astype(F32)
        if lk.nucleus:       # germinal vesicle: a smooth round body with a rim and a nucleolus
            rn = rng.uniform(7.0, 13.0) / self.s
            off, ang = rng.uniform(0.0, max(0.0, r_cyto_px - rn - 4 / self.s)), rng.uniform(0, 2 * math.pi)
            nx, ny = c + off * math.cos(ang), c + off * math.sin(ang)
            d = np.sqrt((x - nx) ** 2 + (y - ny) ** 2) - rn
            inside = np.clip(0.5 - d / 1.5, 0, 1)
            t = t * (1 - 0.8 * inside) + inside * rng.uniform(0.0, 0.08) - 0.12 * _tri(d, 2.5) + 0.08 * _tri(d + 3.0, 2.5)
            rl = rng.uniform(1.5, 3.5) / self.s
            dl = np.sqrt((x - nx - rng.uniform(-0.4, 0.4) * rn) ** 2 + (y - ny - rng.uniform(-0.4, 0.4) * rn) ** 2) - rl
            t += -0.15 * _tri(dl, 1.8) + 0.06 * np.clip(0.5 - dl, 0, 1)
        if lk.granule_cluster:   # a cluster of bright refractile granules
            gx, gy = c + rng.uniform(-0.4, 0.4) * r_cyto_px, c + rng.uniform(-0.4, 0.4) * r_cyto_px
            blob = np.zeros((n, n), F32)
            for _ in range(int(rng.integers(15, 60))):
                px, py = gx + rng.normal(0, 5.0 / self.s), gy + rng.normal(0, 3.0 / self.s)
                cv2.circle(blob, (int(px), int(py)), int(rng.uniform(0.8, 2.0) / self.s), 1.0, -1, cv2.LINE_AA)
            blob = cv2.GaussianBlur(blob, (0, 0), 1.0)
            t += rng.uniform(0.15, 0.4) * blob - 0.2 * np.clip(cv2.Laplacian(blob, cv2.CV_32F), 0, None)
        self.cyto_tex = t.astype(F32)
        self._textures = cv2.merge([self.cyto_tex, self.zona_tex])

    def _bench_polar_body(self, rng: np.random.Generator, sc: Scenario) -> Sprite:
        """A round body with a strong dark rim and a bright inner halo; sometimes fragmented in two."""
        pb = sc.polar_body
        r = pb.radius_um / self.s
        size = int(2 * r * pb.aspect + 14) | 1
        c = (size - 1) / 2
        y, x = np.mgrid[0:size, 0:size].astype(F32)
        phi = np.arctan2(y - c, x - c)
        rr = np.sqrt((x - c) ** 2 + (y - c) ** 2)
        d = rr - r * (1 + 0.15 * (pb.aspect - 1) * np.cos(2 * phi) + 0.5 * pb.lobes * np.cos(3 * phi + rng.uniform(0, 6.3)))
        if self.look.pb_fragmented:   # two fragments: a second, smaller body beside the first
            ang, r2 = rng.uniform(0, 2 * math.pi), r * rng.uniform(0.45, 0.7)
            fx, fy = c + 0.75 * r * math.cos(ang), c + 0.75 * r * math.sin(ang)
            d = np.minimum(d * 1.0, np.sqrt((x - fx) ** 2 + (y - fy) ** 2) - r2)
        alpha = np.maximum(np.clip(0.5 - d / 1.2, 0.0, 1.0), 0.95 * _tri(d, 2.2))
        tex = 0.05 * (0.3 + pb.texture) * _band_noise(rng, (size, size), 1.2)
        val = 1.02 - 0.18 * pb.darkness + tex
        val -= rng.uniform(0.3, 0.55) * _tri(d + 0.6, 2.2)         # the membrane's dark rim
        val += rng.uniform(0.08, 0.25) * _tri(d + 2.8, 2.2)        # the refractile inner halo
        return Sprite(alpha, val)

    def _bench_cumulus(self, rng: np.random.Generator) -> None:
        """Cumulus cells and fragments about the dish (they are debris: kept out of the oocyte's volume)."""
        for _ in range(self.look.cumulus):
            rad_um = rng.uniform(2.5, 6.0)
            rad = rad_um / self.s
            size = int(2 * rad + 12) | 1
            c = (size - 1) / 2
            y, x = np.mgrid[0:size, 0:size].astype(F32)
            d = np.sqrt((x - c) ** 2 + ((y - c) * rng.uniform(0.8, 1.2)) ** 2) - rad
            alpha = np.maximum(np.clip(0.5 - d, 0.0, 1.0), 0.9 * _tri(d, 2.0))
            val = 1.05 + 0.05 * _band_noise(rng, (size, size), 1.0) - 0.35 * _tri(d + 0.6, 1.8) + 0.12 * _tri(d + 2.5, 2.0)
            self.debris.append(Debris(rng.uniform(0.02, 0.98) * self.W, rng.uniform(0.02, 0.98) * self.H,
                                      Sprite(alpha, val), rng.uniform(-5.0, 5.0), rng.uniform(0, 2 * math.pi),
                                      rad_um * 1.2, rad_um >= 4.5))

    def _neighbour_layer(self, rng: np.random.Generator, r_px: float, t_px: float) -> np.ndarray:
        """Transmittance of neighbouring oocytes cut by the frame's edges."""
        T = np.ones((self.H, self.W), F32)
        y, x = np.mgrid[0:self.H, 0:self.W].astype(F32)
        for _ in range(self.look.neighbours):
            side = int(rng.integers(0, 4))
            r = r_px * rng.uniform(0.9, 1.1)
            out = r * rng.uniform(0.2, 0.8)
            along = rng.uniform(0.15, 0.85)
            cx, cy = [(-out, along * self.H), (self.W + out, along * self.H),
                      (along * self.W, -out), (along * self.W, self.H + out)][side]
            s = np.sqrt((x - cx) ** 2 + (y - cy) ** 2) - r
            tex = 0.06 * _band_noise(rng, (self.H, self.W), 1.5)
            inside = np.clip(0.5 - (s + t_px + 3.0 / self.s), 0, 1)
            T += inside * (tex - 0.08) - 0.25 * _tri(s, 3.0) - 0.18 * _tri(s + t_px, 2.5) + 0.06 * _tri(s - 5.0, 4.0)
        return T

    def _holding_layer(self, tip: tuple[float, float], defocus_um: float, axis_rad: float = 0.0) -> np.ndarray:
        T = super()._holding_layer(tip, defocus_um, axis_rad)
        nb = getattr(self, "_neighbours", None)
        return T if nb is None else T * nb

    # --- the frame ------------------------------------------------------------------
    def render(self, scene: Scene) -> np.ndarray:
        """The scene's transmittance with relief and halo over the whole frame, lit, with the sensor's noise."""
        T, _ = self.transmittance(scene)
        T = T.copy()
        lk = self.look
        if lk.relief > 0:
            b = cv2.GaussianBlur(T, (0, 0), 1.0 if lk.modality == "dic" else 2.0)
            gx = cv2.Sobel(b, cv2.CV_32F, 1, 0, ksize=3) / 8.0
            gy = cv2.Sobel(b, cv2.CV_32F, 0, 1, ksize=3) / 8.0
            shear = math.cos(lk.relief_angle_rad) * gx + math.sin(lk.relief_angle_rad) * gy
            T += F32(lk.relief * (4.0 if lk.modality == "dic" else 2.5)) * shear
        if lk.halo > 0:
            T += F32(lk.halo) * (T - cv2.GaussianBlur(T, (0, 0), lk.halo_sigma_px))
        I = cv2.add(cv2.multiply(self.illum, T), self.frame_noise(scene.frame_index))
        return cv2.convertScaleAbs(I)


def make_renderer(scenario: Scenario, seed: int, style: str = "schematic") -> Renderer:
    """The renderer of a render style (STYLES)."""
    if style == "schematic":
        return Renderer(scenario, seed)
    if style == "bench":
        return BenchRenderer(scenario, seed)
    raise ValueError(f"unknown render style {style!r}; known: {', '.join(STYLES)}")

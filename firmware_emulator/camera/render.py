"""Bright-field frames of the bench, as the paper's 20x camera would see them.

The image model is transmitted light: `frame = illumination × transmittance + noise`,
with the transmittance 1 on clear medium and every object a small change of it (dark
edges, bright halos, granular cytoplasm). Static layers are built once per world
(illumination with vignetting, the holding pipette, textures, sprites, a pool of noise);
each frame only recomputes the oocyte's region of interest, the injection pipette's
strip and the debris sprites, and adds noise: vectorised numpy/OpenCV only.

`Scene` is the renderer's whole input, in image pixels (x right, y down); the world
builds it from its truth (see `firmware_emulator.camera.emulator.SceneBuilder`). Debris
floats in the dish about the oocyte's middle; the scene's `oocyte` solid keeps it out of
the oocyte's volume (`debris_depth_um`: beyond its surface, under or over it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from firmware_emulator.bench.scenario import Scenario

F32 = np.float32


def kernels():
    """The compiled per-pixel layers (render_kernels), imported on first use: Numba loads only with a renderer."""
    from firmware_emulator.camera import render_kernels

    return render_kernels


@dataclass(frozen=True)
class EllipsePx:
    """An ellipse in image pixels: centre, semi-axes a ≥ b, angle of a from +x towards +y (rad)."""

    cx: float
    cy: float
    a: float
    b: float
    angle_rad: float

    def quadratic(self) -> tuple[float, float, float]:
        """(qxx, qxy, qyy) with qxx x² + 2 qxy x y + qyy y² = 1 on the contour (offsets from centre)."""
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        ia, ib = 1.0 / self.a**2, 1.0 / self.b**2
        return c * c * ia + s * s * ib, c * s * (ia - ib), s * s * ia + c * c * ib


@dataclass(frozen=True)
class Dent:
    """A local displacement of the zona contour: depth > 0 pushes it in, < 0 bulges it out."""

    x_px: float
    y_px: float
    depth_px: float
    width_px: float


@dataclass(frozen=True)
class SolidPx:
    """The oocyte as a solid (its zona's outer surface, an ellipsoid), for what must stay outside it.

    Centre in image pixels and its depth on the dish's z scale (µm: the z that debris depths are
    counted on, the bench's), pose `rot` (body → bench) and semi-axes (µm) as in
    `firmware_emulator.bench.oocyte.Oocyte`. Image y is bench −y."""

    cx: float
    cy: float
    z_um: float
    rot: tuple[tuple[float, float, float], ...]
    semi_axes_um: tuple[float, float, float]

    def z_span_um(self, x_px: float, y_px: float, margin_um: float, um_per_px: float) -> tuple[float, float] | None:
        """(bottom, top) z (µm) of the solid grown by `margin_um`, on the vertical line through image (x, y); None off it."""
        ux, uy = (x_px - self.cx) * um_per_px, -(y_px - self.cy) * um_per_px
        reach = max(self.semi_axes_um) + margin_um
        if ux * ux + uy * uy >= reach * reach:
            return None
        r = np.asarray(self.rot, dtype=float)
        m = r @ np.diag(1.0 / (np.asarray(self.semi_axes_um) + margin_um) ** 2) @ r.T
        qa = m[2, 2]
        qb = 2.0 * (m[0, 2] * ux + m[1, 2] * uy)
        qc = m[0, 0] * ux * ux + 2.0 * m[0, 1] * ux * uy + m[1, 1] * uy * uy - 1.0
        disc = qb * qb - 4.0 * qa * qc
        if disc <= 0.0:
            return None
        h = math.sqrt(disc)
        return self.z_um + (-qb - h) / (2.0 * qa), self.z_um + (-qb + h) / (2.0 * qa)


@dataclass(frozen=True)
class Debris:
    """One particle in the dish: image position at stage 0 (px), depth z (µm, bench), sprite, turn, radius."""

    x_px: float
    y_px: float
    sprite: "Sprite"
    z_um: float
    angle_rad: float
    radius_um: float  # its largest semi-axis: how close its centre may come to the oocyte
    lookalike: bool


DEBRIS_DEPTH_STEP_UM = 0.5  # a particle moved out of the oocyte sits at its surface rounded to this


def debris_depth_um(d: Debris, x_px: float, y_px: float, oocyte: SolidPx | None, um_per_px: float) -> float:
    """The particle's depth z (µm) where it can physically be: its own, unless that puts it inside the oocyte.

    Debris is drawn in the dish at ±6 µm about the oocyte's middle, anywhere in the image. Where
    that would put it inside the oocyte's volume (the zona's solid grown by the particle's radius),
    it lies instead just beyond the oocyte's surface on that vertical line, on the nearer side
    (under or over it), so its defocus at any focal plane is that of a particle there: a faint
    blur at the working plane, in focus only where the focus reaches the oocyte's bottom or top.
    The nearer side keeps the depth continuous as the dish moves a particle in from outside; the
    surface depth is rounded outwards to `DEBRIS_DEPTH_STEP_UM` so a turning oocyte does not
    re-blur the sprite every frame."""
    if oocyte is None:
        return d.z_um
    span = oocyte.z_span_um(x_px, y_px, d.radius_um, um_per_px)
    if span is None or not span[0] < d.z_um < span[1]:
        return d.z_um
    lo, hi = span
    step = DEBRIS_DEPTH_STEP_UM
    return math.floor(lo / step) * step if d.z_um - lo <= hi - d.z_um else math.ceil(hi / step) * step


@dataclass
class Scene:
    """What is in front of the camera at one instant, in image pixels."""

    zona: EllipsePx | None
    cytoplasm: EllipsePx | None
    texture_angle_rad: float = 0.0  # on-screen counter-clockwise turn of the oocyte
    dents: list[Dent] = field(default_factory=list)
    pb_px: tuple[float, float] | None = None
    pb_defocus_um: float = 0.0
    pb_angle_rad: float = 0.0
    injection_tip_px: tuple[float, float] | None = None
    injection_axis_rad: float = 0.0  # direction from the tip towards the shaft (image)
    injection_defocus_um: float = 0.0
    holding_tip_px: tuple[float, float] = (0.0, 0.0)
    holding_defocus_um: float = 0.0
    holding_axis_rad: float = 0.0  # the holding pipette's turn in the image (from +x towards +y; 0 = level)
    stage_px: tuple[float, float] = (0.0, 0.0)  # dish shift in the image
    debris_defocus_um: float = 0.0  # extra defocus of the dish (focal plane moved)
    frame_index: int = 0
    oocyte: SolidPx | None = None  # the oocyte's solid, which debris cannot be inside (None: not checked)


def defocus_sigma_px(dz_um: float, um_per_px: float) -> float:
    """Gaussian blur (px) of an object `dz_um` from the focal plane (NA ≈ 0.4, DOF ≈ 3 µm)."""
    return math.sqrt(0.3**2 + (0.35 * dz_um) ** 2) / um_per_px


def defocus_blur(t: np.ndarray, sigma_px: float, fine_sigma_px: float = 3.0) -> np.ndarray:
    """Gaussian blur by `sigma_px` (of each channel); a wide one on a grid coarsened to keep it `fine_sigma_px` wide.

    A pipette 40–60 µm out of focus blurs by ~50 px: the full-resolution kernel cost ~20 ms a
    frame, two thirds of an out-of-plane search's rendering. Such a blur leaves nothing finer
    than its width, so the area-averaged copy is blurred and interpolated back, at ~1 ms: on
    rendered frames with the pipette 10–60 µm out of focus that is at most 1 grey level from
    the full-resolution blur (up to ~0.03 of the transmission within 3σ of a box's edge, where
    the coarse grid reflects the border at another place)."""
    if sigma_px <= 2.0 * fine_sigma_px:
        return cv2.GaussianBlur(t, (0, 0), sigma_px)
    f = int(sigma_px // fine_sigma_px)
    h, w = t.shape[:2]
    hp, wp = -(-h // f) * f, -(-w // f) * f          # padded to whole blocks, so the grids align exactly
    padded = cv2.copyMakeBorder(t, 0, hp - h, 0, wp - w, cv2.BORDER_REFLECT_101) if (hp, wp) != (h, w) else t
    small = cv2.resize(padded, (wp // f, hp // f), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / f)
    return cv2.resize(small, (wp, hp), interpolation=cv2.INTER_LINEAR)[:h, :w]


def defocus_contrast(dz_um: float) -> float:
    """Fraction of an object's contrast left at `dz_um` from focus (vanishes far out)."""
    return math.exp(-((dz_um / 14.0) ** 2))


def _band_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    n = rng.standard_normal(shape).astype(F32)
    n = cv2.GaussianBlur(n, (0, 0), sigma)
    return n / (n.std() + 1e-6)


def _tri(x: np.ndarray, w: float) -> np.ndarray:
    """Compact bump 1 at 0, 0 beyond |x| ≥ w (squared triangle, cheap)."""
    t = np.clip(1.0 - np.abs(x) * (1.0 / w), 0.0, 1.0)
    return t * t


def _clip_box(x0: int, y0: int, w: int, h: int, W: int, H: int) -> tuple[int, int, int, int, int, int] | None:
    """Intersect a box with the frame: (fx0, fy0, fx1, fy1, px0, py0) or None."""
    fx0, fy0, fx1, fy1 = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    if fx1 <= fx0 or fy1 <= fy0:
        return None
    return fx0, fy0, fx1, fy1, fx0 - x0, fy0 - y0


class Sprite:
    """A small object image: alpha and premultiplied transmittance (alpha × value)."""

    BLUR_SIGMA_STEP_PX = 0.01   # a defocus blur is drawn at its sigma rounded to this
    CONTRAST_STEP = 0.001

    def __init__(self, alpha: np.ndarray, value: np.ndarray) -> None:
        self.alpha = alpha.astype(F32)
        self.premul = (alpha * value).astype(F32)
        self._both = cv2.merge([self.alpha, self.premul])  # turned and blurred together
        self.size = alpha.shape[0]
        self.cache: dict = {}
        self._blurred: tuple[tuple[int, int], np.ndarray] | None = None

    def blurred(self, sigma_px: float, contrast: float) -> np.ndarray:
        """The upright sprite, padded by 3σ, blurred by `sigma_px` and faded: (n, n, 2) alpha and premul.

        A Gaussian blur commutes with turning and moving, so the blur is done once per defocus
        (the last one kept) and each frame only resamples it; sigma and contrast are rounded
        (BLUR_SIGMA_STEP_PX, CONTRAST_STEP) so the image never depends on what was drawn before."""
        key = (round(sigma_px / self.BLUR_SIGMA_STEP_PX), round(contrast / self.CONTRAST_STEP))
        if self._blurred is not None and self._blurred[0] == key:
            return self._blurred[1]
        sigma, fade = key[0] * self.BLUR_SIGMA_STEP_PX, key[1] * self.CONTRAST_STEP
        pad = int(math.ceil(3.0 * sigma)) + 2
        both = cv2.copyMakeBorder(self._both, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=(0.0, 0.0, 0.0, 0.0))
        if sigma > 0.5:
            both = defocus_blur(both, sigma)
        if fade < 1.0:
            both = both * F32(fade)
        self._blurred = (key, both)
        return both

    def placed(self, x: float, y: float, angle_rad: float, sigma_px: float, contrast: float) -> tuple[int, int, np.ndarray, np.ndarray]:
        """Sprite turned, blurred and faded, resampled at sub-pixel position (x, y): (x0, y0, alpha, premul)."""
        both = self.blurred(sigma_px, contrast)
        n = both.shape[0]
        x0, y0 = int(math.floor(x)) - n // 2, int(math.floor(y)) - n // 2
        c = (n - 1) / 2.0
        # patch pixel (u, v) shows blurred-sprite point R(-angle)·((u, v) - (x - x0, y - y0)) + c
        ca, sa = math.cos(angle_rad), math.sin(angle_rad)
        ox, oy = x - x0, y - y0
        m = np.array([[ca, -sa, c - ca * ox + sa * oy], [sa, ca, c - sa * ox - ca * oy]], dtype=np.float64)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        out = cv2.warpAffine(both, m, (n, n), flags=flags, borderValue=(0.0, 0.0, 0.0, 0.0))
        return x0, y0, out[:, :, 0], out[:, :, 1]


def _composite(dst: np.ndarray, ox: int, oy: int, x0: int, y0: int, alpha: np.ndarray, premul: np.ndarray) -> None:
    """dst = dst (1 − α) + α V over the overlap; (ox, oy) is dst's own origin in the frame."""
    h, w = alpha.shape
    H, W = dst.shape
    box = _clip_box(x0 - ox, y0 - oy, w, h, W, H)
    if box is None:
        return
    fx0, fy0, fx1, fy1, px, py = box
    a = alpha[py : py + fy1 - fy0, px : px + fx1 - fx0]
    p = premul[py : py + fy1 - fy0, px : px + fx1 - fx0]
    region = dst[fy0:fy1, fx0:fx1]
    region *= 1.0 - a
    region += p


def _holding_box(tip: tuple[float, float], ro: float, axis_rad: float, W: int, H: int) -> tuple[int, int, int, int] | None:
    """The frame box (x0, y0, x1, y1) the holding pipette covers: from the tip to the left edge, turned by `axis_rad`."""
    hx, hy = tip
    slope = abs(math.tan(axis_rad)) * max(hx, 0.0)
    x0, x1 = 0, int(min(W, max(0, hx + 8 + ro * abs(math.sin(axis_rad)))))
    y0 = int(max(0, hy - ro - 8 - (slope if axis_rad > 0 else 0.0)))
    y1 = int(min(H, hy + ro + 8 + (slope if axis_rad < 0 else 0.0)))
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def _along_across(dx: np.ndarray, dy: np.ndarray, axis_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance back from the holding tip along its pipette, and from its axis, for offsets (dx, dy) from the tip."""
    if axis_rad == 0.0:
        return -dx, np.abs(dy)
    c, s = F32(math.cos(axis_rad)), F32(math.sin(axis_rad))
    return -(dx * c + dy * s), np.abs(dy * c - dx * s)


class DishTexture:
    """A faint texture fixed to the dish (fine grain and sparse specks on its floor), moving with the stage.

    What a camera calibration tracks: it covers the whole frame, so every bench has something
    that moves with the stage (debris alone is 2 to 8 particles). Built from its own stream of
    the seed (the other layers are drawn as before); a canvas `margin_px` larger than the frame
    on each side, wrapped beyond."""

    def __init__(self, W: int, H: int, seed: int, margin_px: int = 256) -> None:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD15C]))
        self.W, self.H, self.margin = W, H, margin_px
        h, w = H + 2 * margin_px, W + 2 * margin_px
        tex = 0.012 * _band_noise(rng, (h, w), 2.0) + 0.008 * _band_noise(rng, (h, w), 6.0)
        specks = np.zeros((h, w), F32)
        k = int(h * w / 1800)
        xs, ys = rng.uniform(0, w, k), rng.uniform(0, h, k)
        for x, y, r, v in zip(xs, ys, rng.uniform(1.0, 2.5, k), rng.uniform(-0.10, 0.05, k)):
            cv2.circle(specks, (int(x), int(y)), int(round(r)), float(v), -1, lineType=cv2.LINE_AA)
        self.canvas = (1.0 + tex + cv2.GaussianBlur(specks, (0, 0), 1.0)).astype(F32)
        self._key: tuple | None = None
        self._layer: np.ndarray | None = None

    def layer(self, stage_px: tuple[float, float]) -> np.ndarray:
        """The dish's transmittance over the frame with the stage at `stage_px` (the image shift of the dish)."""
        key = (round(stage_px[0] * 64), round(stage_px[1] * 64))
        if key != self._key:
            m = np.array([[1.0, 0.0, self.margin - stage_px[0]], [0.0, 1.0, self.margin - stage_px[1]]])
            self._layer = cv2.warpAffine(self.canvas, m, (self.W, self.H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                         borderMode=cv2.BORDER_WRAP)
            self._key = key
        return self._layer  # type: ignore[return-value]


class Renderer:
    """Renders `Scene`s of one world. Static layers and textures come from (scenario, seed)."""

    def __init__(self, scenario: Scenario, seed: int) -> None:
        cam = scenario.camera
        self.cam = cam
        self.s = cam.um_per_px
        self.W, self.H = int(cam.width_px), int(cam.height_px)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCA3E]))
        self._rng_seed = int(seed)
        self._build_illumination(rng)
        self._build_noise(rng)
        o = scenario.oocyte
        self.zona_t_px = o.zona_thickness_um / self.s
        self._build_cytoplasm_texture(rng, (o.radius_um / math.sqrt(1 - o.ellipticity)) / self.s)
        self.pb_sprite = self._polar_body_sprite(rng, scenario)
        self._build_debris(rng, scenario)
        inj = scenario.injection
        self.inj_tip_px = inj.tip_radius_um / self.s
        self.inj_shaft_px = inj.shaft_radius_um / self.s
        self.inj_tan = math.tan(math.radians(inj.half_apex_deg))
        self.hold_ri_px = scenario.holding.inner_radius_um / self.s
        self.hold_ro_px = scenario.holding.outer_radius_um / self.s
        self.dish = DishTexture(self.W, self.H, seed) if scenario.mounting.dish_texture else None
        self._static_key: tuple | None = None
        # the frame's transmittance, kept between frames: equal to the static layer except in
        # the boxes the last frame drew into, which the next frame restores first
        self._T: np.ndarray | None = None
        self._dirty: list[tuple[int, int, int, int]] = []
        self._tex_key: tuple | None = None
        self._static_T: np.ndarray | None = None
        self._static_I: np.ndarray | None = None
        self._static_floor_dn = -1.0
        # look of the oocyte: per oocyte, from the camera parameters
        zc, pol, halo = cam.zona_contrast, cam.zona_polarity, cam.halo
        self.k_edge_out = 0.12 + 0.30 * zc
        self.k_edge_in = 0.08 + 0.22 * zc
        self.k_band = 0.07 * pol * (0.5 + zc)
        self.k_halo = 0.10 * halo
        self.k_cyto_dark = 0.06 + 0.22 * cam.cytoplasm_darkness
        self.k_cyto_grain = 0.07 + 0.17 * cam.cytoplasm_granularity
        self.k_cyto_edge = 0.05 + 0.12 * zc
        grids = np.mgrid[0 : self.H, 0 : self.W].astype(F32)
        self._gy, self._gx = grids[0], grids[1]

    # --- static layers -------------------------------------------------------------
    def _build_illumination(self, rng: np.random.Generator) -> None:
        H, W = self.H, self.W
        y, x = np.mgrid[0:H, 0:W].astype(F32)
        cx = W / 2 + rng.uniform(-0.12, 0.12) * W
        cy = H / 2 + rng.uniform(-0.12, 0.12) * H
        r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (0.25 * (W * W + H * H))
        vig = np.clip(1.0 - self.cam.vignetting * r2 * (1.0 + 0.3 * r2), 0.05, None)
        gx, gy = rng.uniform(-0.06, 0.06, size=2)
        grad = 1.0 + gx * (x / W - 0.5) + gy * (y / H - 0.5)
        mottle = 1.0 + 0.015 * cv2.resize(rng.standard_normal((12, 16)).astype(F32), (W, H), interpolation=cv2.INTER_CUBIC)
        self.illum = (self.cam.brightness_dn * vig * grad * mottle).astype(F32)

    def _build_noise(self, rng: np.random.Generator) -> None:
        self.noise_pad = 24
        self.noise_pool = rng.standard_normal((self.H + self.noise_pad, self.W + self.noise_pad), dtype=F32)
        g = max(self.cam.gain_e_per_dn, 0.1)
        std = np.sqrt(self.cam.read_noise_dn**2 + self.illum / g).astype(F32)
        # shot + read noise, pre-scaled by the (smooth) noise level of the illumination;
        # each frame takes the pool at a random offset of < noise_pad px
        self.noise_pool *= cv2.copyMakeBorder(std, 0, self.noise_pad, 0, self.noise_pad, cv2.BORDER_REFLECT)
        # per pixel (H × W), the least noise any frame's offset can put there: the pool's minimum over the offsets
        k = np.ones((self.noise_pad, self.noise_pad), np.uint8)   # offsets 0 .. noise_pad - 1 on each axis
        floor = cv2.erode(self.noise_pool, k, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)
        self.noise_floor = np.ascontiguousarray(floor[: self.H, : self.W])

    def _build_cytoplasm_texture(self, rng: np.random.Generator, a_px: float) -> None:
        n = int(2 * a_px + 40) | 1
        t = 0.55 * _band_noise(rng, (n, n), 0.8) + 0.5 * _band_noise(rng, (n, n), 1.8) + 0.25 * _band_noise(rng, (n, n), 6.0)
        # granules, mostly dark, 0.4-1.2 µm, some clustered
        k = int(n * n / 260)
        gx, gy = rng.uniform(0, n, k), rng.uniform(0, n, k)
        rad = rng.uniform(1.0, 3.2, k)
        sign = np.where(rng.random(k) < 0.6, -1.0, 1.3)
        gran = np.zeros((n, n), F32)
        for x, y, r, sg in zip(gx, gy, rad, sign):
            cv2.circle(gran, (int(x), int(y)), int(r), float(sg), -1, lineType=cv2.LINE_AA)
        gran = cv2.GaussianBlur(gran, (0, 0), 0.7)
        t = t + 1.6 * gran
        self.cyto_tex = ((t - t.mean()) / (t.std() + 1e-6)).astype(F32)
        self.zona_tex = _band_noise(rng, (n, n), 1.5)
        self._textures = cv2.merge([self.cyto_tex, self.zona_tex])  # both turned by one warp

    def _polar_body_sprite(self, rng: np.random.Generator, sc: Scenario) -> Sprite:
        pb = sc.polar_body
        r = pb.radius_um / self.s
        size = int(2 * r * pb.aspect + 12) | 1
        c = (size - 1) / 2
        y, x = np.mgrid[0:size, 0:size].astype(F32)
        dx, dy = x - c, y - c
        phi = np.arctan2(dy, dx)
        ph1, ph2 = rng.uniform(0, 2 * math.pi, 2)
        # outline: ellipse of aspect `aspect` with a little lobing
        ell = 1.0 / np.sqrt((np.cos(phi) / pb.aspect) ** 2 + np.sin(phi) ** 2)
        R = r * np.sqrt(pb.aspect) * ell / pb.aspect**0.5 * (1 + pb.lobes * (0.35 * np.cos(2 * phi + ph1) + 0.25 * np.cos(3 * phi + ph2)))
        rho = np.sqrt(dx * dx + dy * dy)
        d = rho - R  # < 0 inside
        alpha = np.clip(0.5 - d / 1.2, 0.0, 1.0)
        tex = 0.6 * _band_noise(rng, (size, size), 0.9) + 0.5 * _band_noise(rng, (size, size), 2.0)
        base = 1.04 - 0.30 * pb.darkness
        val = base + 0.12 * (0.3 + pb.texture) * tex
        # rim: dark membrane line and a bright inner halo (refraction of the round body)
        val -= (0.30 + 0.20 * (1 - pb.darkness)) * _tri(d + 0.8, 2.4)
        val += (0.08 + 0.10 * (1 - pb.darkness)) * _tri(d + 3.0, 2.5)
        # the rim extends the alpha a little outside (dark line straddles the edge)
        alpha = np.maximum(alpha, 0.9 * _tri(d, 2.0))
        return Sprite(alpha, val)

    def _build_debris(self, rng: np.random.Generator, sc: Scenario) -> None:
        self.debris: list[Debris] = []
        n, k = sc.debris.count, sc.debris.lookalikes
        for i in range(n + k):
            look = i >= n
            rad_um = rng.uniform(4.5, 7.0) if look else rng.uniform(0.6, 3.5)
            rad = rad_um / self.s
            size = int(2 * rad + 10) | 1
            c = (size - 1) / 2
            y, x = np.mgrid[0:size, 0:size].astype(F32)
            squash = rng.uniform(0.8, 1.2)  # y semi-axis rad / squash
            d = np.sqrt((x - c) ** 2 + ((y - c) * squash) ** 2) - rad
            alpha = np.clip(0.5 - d / 1.0, 0.0, 1.0)
            kind = rng.random()
            if look:
                val = 0.95 - 0.2 * rng.random() + 0.07 * _band_noise(rng, (size, size), 1.0) - 0.3 * _tri(d + 0.8, 2.0)
                alpha = np.maximum(alpha, 0.9 * _tri(d, 2.0))
            elif kind < 0.5:  # dark speck
                val = np.full((size, size), 0.55 + 0.3 * rng.random(), F32)
            else:  # bright refractile bead with a dark rim
                val = 1.18 - 0.5 * _tri(d + 0.5, 1.5)
                alpha = np.maximum(alpha, _tri(d, 1.5))
            dz = rng.uniform(-6.0, 6.0)
            # debris floats in the dish at ±6 µm about the oocyte's middle: position in image px
            # at stage 0; where that is inside the oocyte, `debris_depth_um` puts it beyond its surface
            x_px = rng.uniform(0.04, 0.96) * self.W
            y_px = rng.uniform(0.04, 0.96) * self.H
            self.debris.append(Debris(x_px, y_px, Sprite(alpha, val), dz, rng.uniform(0, 2 * math.pi),
                                      rad_um / min(squash, 1.0), look))

    def debris_in(self, scene: Scene) -> list[tuple[float, float, float, Debris]]:
        """Each particle as the scene shows it: (x, y) image px (the dish moved by the stage), defocus (µm)."""
        out = []
        for d in self.debris:
            x, y = d.x_px + scene.stage_px[0], d.y_px + scene.stage_px[1]
            z = debris_depth_um(d, x, y, scene.oocyte, self.s)
            out.append((x, y, z + scene.debris_defocus_um, d))
        return out

    def _holding_layer(self, tip: tuple[float, float], defocus_um: float, axis_rad: float = 0.0) -> np.ndarray:
        """Transmittance of the holding pipette (a thick glass tube from the left edge)."""
        T = np.ones((self.H, self.W), F32)
        hx, hy = tip
        ro, ri = self.hold_ro_px, self.hold_ri_px
        box = _holding_box(tip, ro, axis_rad, self.W, self.H)
        if box is None:
            return T
        x0, y0, x1, y1 = box
        l, r = _along_across(self._gx[y0:y1, x0:x1] - F32(hx), self._gy[y0:y1, x0:x1] - F32(hy), axis_rad)
        hw, rm = (ro - ri) / 2, (ro + ri) / 2
        lc = np.minimum(l - hw, 0.0)
        d = np.sqrt(lc * lc + (r - rm) ** 2) - hw  # rounded (fire-polished) wall, < 0 in glass
        inside = np.clip(0.5 - d / 1.5, 0.0, 1.0)
        t = 1.0 + inside * (0.06 - 0.10 * _tri(d + hw, hw * 0.8))  # lens shading of the wall
        t -= 0.38 * _tri(d, 3.5)  # dark edge of the glass
        t += 0.10 * _tri(d + 5.0, 3.5) * inside
        sigma = defocus_sigma_px(defocus_um, self.s)
        if sigma > 0.6:
            t = defocus_blur(t, sigma)
        T[y0:y1, x0:x1] = t
        return T

    def _static(self, scene: Scene) -> np.ndarray:
        key = (round(scene.holding_tip_px[0] * 4), round(scene.holding_tip_px[1] * 4), round(scene.holding_defocus_um, 1),
               scene.holding_axis_rad)
        if key != self._static_key:
            self._static_T = self._holding_layer(scene.holding_tip_px, scene.holding_defocus_um, scene.holding_axis_rad)
            self._static_I = cv2.multiply(self.illum, self._static_T)
            # the least static intensity plus the least noise any frame's offset can put on that pixel: >= 0
            # lets `render` skip convertScaleAbs's |x|
            self._static_floor_dn = float(cv2.add(self._static_I, self.noise_floor).min())
            self._static_key = key
            self._T = self._static_T.copy()
            self._dirty = []
        return self._static_I  # type: ignore[return-value]

    # --- per-frame layers ----------------------------------------------------------
    def _oocyte_roi(self, scene: Scene, T: np.ndarray, ox: int, oy: int) -> None:
        """Zona ring, perivitelline space, granular cytoplasm, into T (whose origin is (ox, oy))."""
        z = scene.zona
        assert z is not None
        h, w = T.shape
        qxx, qxy, qyy = z.quadratic()
        zona = np.array([z.cx, z.cy, qxx, 2 * qxy, qyy], F32)
        cy = scene.cytoplasm
        if cy is not None:
            cxx, cxy, cyy = cy.quadratic()
            cyto = np.array([cy.cx - z.cx, cy.cy - z.cy, cxx, 2 * cxy, cyy], F32)
        else:
            cyto = np.zeros(0, F32)
        dents = np.zeros((len(scene.dents), 8), F32)
        for i, dent in enumerate(scene.dents):   # each drawn in its box (frame px) of ±(3 widths + 4 px)
            wnd = int(3 * dent.width_px + 4)
            bx0, by0 = int(dent.x_px - wnd), int(dent.y_px - wnd)
            dents[i] = (dent.x_px, dent.y_px, dent.depth_px, -0.5 / dent.width_px**2, bx0, by0, bx0 + 2 * wnd, by0 + 2 * wnd)
        t_px = self.zona_t_px
        # textures turn with the oocyte
        n = self.cyto_tex.shape[0]
        c = (n - 1) / 2
        ang = scene.texture_angle_rad
        ca, sa = math.cos(ang), math.sin(ang)
        cx_roi, cy_roi = z.cx - ox, z.cy - oy
        m = np.array([[ca, -sa, c - ca * cx_roi + sa * cy_roi], [sa, ca, c - sa * cx_roi - ca * cy_roi]])
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        key = (round(ang, 5), round(cx_roi, 3), round(cy_roi, 3), w, h)
        if self._tex_key != key:
            both = cv2.warpAffine(self._textures, m, (w, h), flags=flags, borderMode=cv2.BORDER_REFLECT)
            self._tex, self._ztex = cv2.split(both)   # contiguous: the kernel's rows vectorise
            self._tex_key = key
        tex, ztex = self._tex, self._ztex
        k = np.array([t_px, self.k_band, self.k_edge_out, self.k_halo, self.k_edge_in, self.k_cyto_grain,
                      self.k_cyto_dark, self.k_cyto_edge, 0.6 * self.k_halo], F32)
        roi = T if T.flags.c_contiguous else np.ascontiguousarray(T)
        kernels().oocyte_roi(roi, ox, oy, zona, cyto, dents, tex, ztex, k)
        if roi is not T:
            T[...] = roi

    def _injection(self, scene: Scene, T: np.ndarray) -> tuple[int, int, int, int] | None:
        """The tapered injection pipette, from its tip to the frame edge, into the frame-sized T; its box."""
        tip = scene.injection_tip_px
        if tip is None:
            return None
        ux, uy = math.cos(scene.injection_axis_rad), math.sin(scene.injection_axis_rad)
        # the glass's front is the world's tip point (what touches the zona): the rounded tip's centre is its
        # radius behind it, towards the shaft
        tx, ty = tip[0] + ux * self.inj_tip_px, tip[1] + uy * self.inj_tip_px
        # length of the ray from the tip to the frame's edge (the strip to draw)
        L = 0.0
        for t_edge in ((-tx) / ux if ux < -1e-9 else (self.W - tx) / ux if ux > 1e-9 else math.inf,
                       (-ty) / uy if uy < -1e-9 else (self.H - ty) / uy if uy > 1e-9 else math.inf):
            L = min(L, t_edge) if L else t_edge
        L = max(0.0, min(L, 2.0 * (self.W + self.H))) + 4.0
        ex, ey = tx + ux * L, ty + uy * L
        R = self.inj_shaft_px + 6
        sigma = defocus_sigma_px(scene.injection_defocus_um, self.s)
        m = int(R + 3 * sigma + 2)
        x0, x1 = int(max(0, min(tx, ex) - m)), int(min(self.W, max(tx, ex) + m))
        y0, y1 = int(max(0, min(ty, ey) - m)), int(min(self.H, max(ty, ey) + m))
        if x1 <= x0 or y1 <= y0:
            return None
        t = np.ones((y1 - y0, x1 - x0), F32)
        kernels().injection(t, x0, y0, np.array([tx, ty], F32), np.array([ux, uy], F32),
                            np.array([self.inj_tip_px, self.inj_shaft_px, self.inj_tan, 0.45 / self.s], F32))
        if sigma > 0.6:
            t = defocus_blur(t, sigma)
        T[y0:y1, x0:x1] *= t
        return x0, y0, x1, y1

    def render(self, scene: Scene) -> np.ndarray:
        """One 8-bit mono frame (H × W) of the scene.

        Only the boxes that change (the oocyte's ROI, the injection pipette's strip, the
        debris) are drawn and lit; the rest of the frame is the static layer, lit once."""
        T, dirty = self.transmittance(scene)
        noise = self.frame_noise(scene.frame_index)
        if self.dish is not None:  # the dish moves under everything: the whole frame is lit
            lit = cv2.multiply(self.illum, cv2.multiply(T, self.dish.layer(scene.stage_px)))
            return cv2.convertScaleAbs(cv2.add(lit, noise))
        if self._static_floor_dn >= 0.0:   # no sum can be negative: one pass to 8 bits, the same rounding
            frame = cv2.add(self._static_I, noise, dtype=cv2.CV_8U)
        else:
            frame = cv2.convertScaleAbs(cv2.add(self._static_I, noise))
        for x0, y0, x1, y1 in dirty:  # lit as the whole frame would be: illumination × T + noise
            frame[y0:y1, x0:x1] = cv2.convertScaleAbs(cv2.add(cv2.multiply(self.illum[y0:y1, x0:x1], T[y0:y1, x0:x1]),
                                                              noise[y0:y1, x0:x1]))
        return frame

    def frame_noise(self, frame_index: int) -> np.ndarray:
        """The frame's sensor noise (H × W, DN): the pool at the frame's seeded offset."""
        rng = np.random.default_rng([self._rng_seed, 0x401E, frame_index])
        oy, ox = rng.integers(0, self.noise_pad, size=2)
        return self.noise_pool[oy : oy + self.H, ox : ox + self.W]

    def transmittance(self, scene: Scene) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
        """The frame's transmittance (H × W, kept between frames) and the boxes drawn into this frame."""
        W, H = self.W, self.H
        self._static(scene)
        T = self._T
        assert T is not None and self._static_T is not None
        for x0, y0, x1, y1 in self._dirty:  # back to the static layer where the last frame drew
            T[y0:y1, x0:x1] = self._static_T[y0:y1, x0:x1]
        dirty: list[tuple[int, int, int, int]] = []
        z = scene.zona
        if z is not None:
            ext = z.a + 16
            box = _clip_box(int(z.cx - ext), int(z.cy - ext), int(2 * ext) + 1, int(2 * ext) + 1, W, H)
            if box is not None:
                fx0, fy0, fx1, fy1, _, _ = box
                dirty.append((fx0, fy0, fx1, fy1))
                roi = T[fy0:fy1, fx0:fx1]
                self._oocyte_roi(scene, roi, fx0, fy0)
                if scene.pb_px is not None:
                    contrast = defocus_contrast(scene.pb_defocus_um)
                    if contrast > 0.02:
                        sig = defocus_sigma_px(scene.pb_defocus_um, self.s)
                        x0, y0, a, p = self.pb_sprite.placed(scene.pb_px[0], scene.pb_px[1], scene.pb_angle_rad, sig, contrast)
                        _composite(roi, fx0, fy0, x0, y0, a, p)
        strip = self._injection(scene, T)
        if strip is not None:
            dirty.append(strip)
        for x, y, dzt, deb in self.debris_in(scene):
            if -40 < x < W + 40 and -40 < y < H + 40:
                spr = deb.sprite
                key = (round(x * 8), round(y * 8), round(dzt, 2))
                placed = spr.cache.get(key)
                if placed is None:
                    placed = spr.placed(x, y, deb.angle_rad, defocus_sigma_px(dzt, self.s), defocus_contrast(dzt))
                    spr.cache = {key: placed}
                _composite(T, 0, 0, *placed)
                x0, y0, a, _ = placed
                box = _clip_box(x0, y0, a.shape[1], a.shape[0], W, H)
                if box is not None:
                    dirty.append(box[:4])
        self._dirty = dirty
        return T, dirty

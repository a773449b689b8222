"""Cytoplasm: threshold segmentation inside the zona, its centroid, and the exclusion circle.

The cytoplasm is granular: its local standard deviation, averaged over ~8 um, is high
where the perivitelline space and the zona's interior are smooth. Inside the zona
(shrunk by the zona's thickness) that map is thresholded (Otsu), opened with a disc
larger than a polar body (so a polar body touching the cytoplasm does not join it) and
the largest component kept, its holes (a nucleus) filled. Its centroid is the
cytoplasm's centre. The exclusion region, where the detector may not put a polar body,
is the component's outline fitted with an ellipse (least squares, refitted on its
inliers: the opening has already removed bumps) and shrunk by
EXCLUSION_MARGIN_UM: an in-focus polar body sits at the cytoplasm's rim, so the margin
keeps it out while the granular interior and a nucleus (which look like a polar body to
the CNN) stay in. The paper's region is a circle; the emulated and real cytoplasm is
elliptical (a/b up to 1.25), where a circle either leaves its ends open or covers the
perivitelline space, so ours is the ellipse (its inscribed circle is reported as well).

On real oocytes the texture is patchy (a nucleus, clear patches, a granule cluster) and the
thresholded component is a fraction of the cytoplasm (on the reference images its exclusion
was 30-60 % of the labelled radius, and the CNN's maxima on a nucleus fell outside it). So the
edge is also found along rays (cytoplasm_edge.py), and where that edge, shrunk by
EDGE_MARGIN_UM, covers more than WIDEN_RATIO times the texture's exclusion (the texture
segmentation has failed: on emulator frames, where it works, the two agree to ~1.2x) or the
texture finds nothing, it is the exclusion; the edge is only looked for where the texture's
exclusion is under TEXTURE_FAILED_BELOW of the zona's radius (an emulated polar body's
centre lies up to ~3 um inside the cytoplasm's edge: orbit min(r_c + 0.7 R, r_z - 0.6 R),
bench/oocyte.py; a real one lies outside it).

On still images (`work` given: orient analyze, the reference images) the edge is the cytoplasm's
dark ring (cytoplasm_ring.py), found wherever it is seen, since there the texture segmentation
can pass its own checks and still leave a granule cluster at the cytoplasm's rim outside its
exclusion (the judge image's fourth crop). A polar body lies in the perivitelline space, outside
the cytoplasm and against it: its centre is outside the ring shrunk by RING_MARGIN_UM (an emulated
one up to ~3 um inside the edge, a real one outside it) and inside the ring grown by
PB_REACH_UM (a polar body's diameter, <= 20 um, less its overlap), which keeps the search off the
zona ring and a neighbour's cytoplasm where a zona fit is too large.

On a run's frames the zona's fit is its outer contour (refined on its dark line), and where the
texture segmentation fails (the bench render style's faint grain) the ring is looked for at least
ZONA_MIN_THICKNESS_UM inside it (so it is not the zona's own outer line), with RUN_RING_MARGIN_UM.
The schematic style's texture segmentation does not fail, so its frames are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from orient.vision.geometry import WORK_UM_PER_PX, Ellipse
from orient.vision import cytoplasm_edge, cytoplasm_ring
from orient.vision.zona import refit_ellipse

ZONA_THICKNESS_UM = 6.0        # the zona is 6.5-9.5 um; the rest of the rim is left to the opening
BLUR_UM = 8.0
OPEN_UM = 8.0                  # > a polar body's radius (5-7.5 um)
EXCLUSION_MARGIN_UM = 6.0      # in-focus polar bodies sit within +-4 um of the cytoplasm's edge
SEGMENT_BIAS_UM = 1.5          # the thresholded, smoothed std map reaches ~1.5 um past the edge
EDGE_MARGIN_UM = 4.0           # the ray-found edge's exclusion: shrunk by this
WIDEN_RATIO = 1.3              # ... taken when it covers this many times the texture's exclusion
# A cytoplasm fills >= 0.65 of the zona's radius (emulator: 54-66 um zona, 6.5-9.5 um thick, 1.5-5 um
# perivitelline space; its texture exclusion >= 0.59 of the zona's radius). The edge along rays is only
# looked for where the texture's exclusion is below this fraction of the zona's (geometric mean) radius:
# there the segmentation has failed (on the bright-field reference: 0.32-0.35).
TEXTURE_FAILED_BELOW = 0.5
RING_MARGIN_UM = 1.5           # the dark ring's exclusion: the ring shrunk by this (its line's half width)
# On a run's frames (the emulator's) a polar body's centre lies up to ~3 um inside the cytoplasm's edge
# (bench/oocyte.py's orbit; a real one lies outside it): the ring's exclusion there is shrunk by this.
# Chosen on the bench style's frames of seed 7 with the 500-frame mixed detector of then (Table I, 80 frames:
# margin 2.5 um 0.938, 4 um 0.963, 6 um 0.938, 8 um 0.914).
RUN_RING_MARGIN_UM = 4.0
# ... and searched at most this far inside the zona's outer contour (a zona <= 15 um thick and a perivitelline
# space <= 10 um, with a margin): deeper, the bench style's nucleus or granule cluster is the darker ring
# (seed 7's bench frames 1070004/078/244/333: a ring at 0.52-0.65 of the cytoplasm's radius).
RUN_RING_WITHIN_UM = 28.0
RING_TEXTURE_RATIO = 1.2       # the ring's interior against the medium outside the zona (granular_inside)
PB_REACH_UM = 16.0             # a polar body's centre lies within this outside the ring


@dataclass(frozen=True)
class Cytoplasm:
    """Cytoplasm in pixels: area centroid, area and the exclusion circle."""

    cx_px: float
    cy_px: float
    area_px: float
    exclusion: Ellipse
    reach: Ellipse | None = None     # a polar body's centre lies inside it (still images' ring), if given

    def scaled(self, s: float) -> "Cytoplasm":
        return Cytoplasm((self.cx_px + 0.5) * s - 0.5, (self.cy_px + 0.5) * s - 0.5, self.area_px * s * s,
                         self.exclusion.scaled(s), None if self.reach is None else self.reach.scaled(s))

    @property
    def radius_px(self) -> float:
        """Equivalent radius sqrt(area / pi)."""
        return math.sqrt(self.area_px / math.pi)

    def excludes(self, pts: np.ndarray) -> np.ndarray:
        """True for points (N,2) where no polar body's centre can be: inside the exclusion region
        (or beyond the reach, where one is given)."""
        e = self.exclusion
        out = np.zeros(len(pts), bool) if e.a_px <= 0 or e.b_px <= 0 else e.radial(pts) < 1.0
        if self.reach is not None:
            out |= self.reach.radial(pts) >= 1.0
        return out

    def to_dict(self) -> dict:
        return {"cx_px": self.cx_px, "cy_px": self.cy_px, "area_px": self.area_px,
                "exclusion": self.exclusion.to_dict()}


def radial_profile(img: np.ndarray, zona: Ellipse, depths_px: np.ndarray, n_angles: int = 64) -> np.ndarray:
    """Median over angles of `img` on the zona's ellipse shrunk by each depth: (len(depths),)."""
    th = np.linspace(0, 2 * math.pi, n_angles, endpoint=False)
    t = math.radians(zona.angle_deg)
    ct, st = math.cos(t), math.sin(t)
    a = np.maximum(zona.a_px - depths_px, 1.0)[:, None]
    b = np.maximum(zona.b_px - depths_px, 1.0)[:, None]
    u, v = a * np.cos(th)[None, :], b * np.sin(th)[None, :]
    xs = (zona.cx_px + u * ct - v * st).astype(np.float32)
    ys = (zona.cy_px + u * st + v * ct).astype(np.float32)
    vals = cv2.remap(img if img.dtype == np.float32 else img.astype(np.float32), xs, ys, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
    # np.median where nothing fell outside (the same values as nanmedian, 7x faster)
    return np.nanmedian(vals, axis=1) if np.isnan(vals).any() else np.median(vals, axis=1)


def segment_cytoplasm(std: np.ndarray, zona: Ellipse, work: np.ndarray | None = None,
                      still: bool = False) -> Cytoplasm | None:
    """The cytoplasm inside `zona` (working pixels): the texture segmentation's, its exclusion widened to the
    ray-found edge's where that is larger (module docstring); None if neither finds one. With the image
    `work`: on a still image its dark ring wherever one is seen (cytoplasm_ring); on a run's frame, whose
    zona is its outer contour, the ring at least a zona's thickness inside it where the texture fails."""
    if work is not None and still:
        ring = cytoplasm_ring.ring_ellipse(work, zona)
        if ring is not None and granular_inside(std, zona, ring):
            return from_ring(ring)
    seg = segment_by_texture(std, zona)
    if seg is not None and math.sqrt(seg.exclusion.a_px * seg.exclusion.b_px) >= \
            TEXTURE_FAILED_BELOW * math.sqrt(zona.a_px * zona.b_px):
        return seg   # a whole cytoplasm: the edge along rays (~5 ms) could not widen it much
    if work is not None and not still:
        ring = cytoplasm_ring.ring_ellipse(work, zona, inside_um=cytoplasm_ring.ZONA_MIN_THICKNESS_UM,
                                           within_um=RUN_RING_WITHIN_UM)
        if ring is not None and granular_inside(std, zona, ring):
            return from_ring(ring, RUN_RING_MARGIN_UM)
    edge = cytoplasm_edge.edge_ellipse(std, zona, ZONA_THICKNESS_UM)
    if edge is None:
        return seg
    m = EDGE_MARGIN_UM / WORK_UM_PER_PX
    excl = Ellipse(edge.cx_px, edge.cy_px, max(0.0, edge.a_px - m), max(0.0, edge.b_px - m), edge.angle_deg)
    if seg is None:
        return Cytoplasm(edge.cx_px, edge.cy_px, math.pi * edge.a_px * edge.b_px, excl)
    if excl.a_px * excl.b_px <= WIDEN_RATIO * seg.exclusion.a_px * seg.exclusion.b_px:
        return seg
    return Cytoplasm(seg.cx_px, seg.cy_px, seg.area_px, excl)


def granular_inside(std: np.ndarray, zona: Ellipse, ring: Ellipse) -> bool:
    """A cytoplasm is granular: the median local std inside the ring is RING_TEXTURE_RATIO times the medium's
    just outside the zona (or the ring's reach) (a pipette's rounded tip has a dark ring round a smooth lumen: 1.01 on seed 0's
    frame; oocytes 1.26-13 on the reference images and emulator frames)."""
    inside = ring.mask(std.shape, grow_px=-RING_MARGIN_UM / WORK_UM_PER_PX)
    # the medium: just outside the zona, or outside the ring's reach where the zona's fit is its inner contour
    g = PB_REACH_UM / WORK_UM_PER_PX
    outer = zona if math.sqrt(zona.a_px * zona.b_px) >= math.sqrt(ring.a_px * ring.b_px) + g else \
        Ellipse(ring.cx_px, ring.cy_px, ring.a_px + g, ring.b_px + g, ring.angle_deg)
    band = outer.mask(std.shape, grow_px=10.0) & ~outer.mask(std.shape, grow_px=3.0)
    if inside.sum() < 16 or band.sum() < 16:
        return False
    return float(np.median(std[inside])) >= RING_TEXTURE_RATIO * float(np.median(std[band]))


def from_ring(ring: Ellipse, margin_um: float = RING_MARGIN_UM) -> Cytoplasm:
    """The cytoplasm inside its dark ring: exclusion the ring shrunk by margin_um, reach grown by PB_REACH_UM."""
    m, g = margin_um / WORK_UM_PER_PX, PB_REACH_UM / WORK_UM_PER_PX
    excl = Ellipse(ring.cx_px, ring.cy_px, max(0.0, ring.a_px - m), max(0.0, ring.b_px - m), ring.angle_deg)
    reach = Ellipse(ring.cx_px, ring.cy_px, ring.a_px + g, ring.b_px + g, ring.angle_deg)
    return Cytoplasm(ring.cx_px, ring.cy_px, math.pi * ring.a_px * ring.b_px, excl, reach)


def segment_by_texture(std: np.ndarray, zona: Ellipse) -> Cytoplasm | None:
    """Segment the cytoplasm inside `zona` (working pixels) from the local-std map; None if nothing plausible.

    The threshold comes from the radial profile of the (lightly smoothed) std map, going
    in from the zona: its minimum in the perivitelline space and its plateau inside the
    cytoplasm; the level lies 40 % of the way from the one to the other. The map thresholded there, inside the zona,
    opened by a disc bigger than a polar body, gives the cytoplasm's component.
    """
    h, w = std.shape
    pad = 4
    x0 = max(0, int(zona.cx_px - zona.a_px) - pad)
    y0 = max(0, int(zona.cy_px - zona.a_px) - pad)
    x1 = min(w, int(zona.cx_px + zona.a_px) + pad + 1)
    y1 = min(h, int(zona.cy_px + zona.a_px) + pad + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    # at half the working resolution (1.44 um/px): 4x fewer pixels, still ~4 px per um of margin
    f = 2
    crop = std[y0:y1, x0:x1]
    small = cv2.resize(crop, (max(1, crop.shape[1] // f), max(1, crop.shape[0] // f)), interpolation=cv2.INTER_AREA)
    sm = cv2.blur(small, (3, 3))
    local = Ellipse(zona.cx_px - x0, zona.cy_px - y0, zona.a_px, zona.b_px, zona.angle_deg).scaled(1.0 / f)
    um = 1.0 / (WORK_UM_PER_PX * f)
    depths = np.arange(0.0, min(40.0 * um, 0.8 * local.b_px), 0.5)
    prof = radial_profile(sm, local, depths)
    band = (depths >= 5.0 * um) & (depths <= 20.0 * um)
    if band.sum() < 3 or not np.isfinite(prof[band]).all():
        return None
    i_min = int(np.flatnonzero(band)[np.argmin(prof[band])])
    inside = depths >= depths[i_min] + 8.0 * um
    if inside.sum() < 2:
        return None
    p_min, p_cyt = float(prof[i_min]), float(np.nanmedian(prof[inside]))
    if not p_cyt > 1.25 * p_min:
        return None  # no granular interior stands out from the perivitelline space
    level = p_min + 0.4 * (p_cyt - p_min)
    inner = local.mask(sm.shape, grow_px=-ZONA_THICKNESS_UM * um)
    mask = ((sm > level) & inner).astype(np.uint8)
    r = max(1, round(OPEN_UM * um))
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    j = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = float(stats[j, cv2.CC_STAT_AREA])
    if area < 0.1 * inner.sum():
        return None
    comp = (labels == j).astype(np.uint8)
    # fill its holes: a smooth nucleus inside the granular cytoplasm is cytoplasm too
    # (and a polar-body look-alike the exclusion circle must cover)
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    comp = np.zeros_like(comp)
    cv2.drawContours(comp, contours, -1, 1, -1)
    area = float(comp.sum())
    m = cv2.moments(comp, binaryImage=True)
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    # the exclusion region: the component's outline, fitted robustly, shrunk by the margin
    pts = max(contours, key=len)[:, 0, :].astype(np.float64)
    e = refit_ellipse(pts, 2.0 * um) if len(pts) >= 12 else None
    if e is None:
        return None
    e = e.scaled(f)
    margin = (EXCLUSION_MARGIN_UM + SEGMENT_BIAS_UM) / WORK_UM_PER_PX
    excl = Ellipse(e.cx_px + x0, e.cy_px + y0, max(0.0, e.a_px - margin), max(0.0, e.b_px - margin), e.angle_deg)
    return Cytoplasm(float((cx + 0.5) * f - 0.5 + x0), float((cy + 0.5) * f - 0.5 + y0), area * f * f, excl)

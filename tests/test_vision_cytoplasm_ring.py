"""The cytoplasm's dark ring (orient/vision/cytoplasm_ring.py) on drawn images, and the closed path under it."""

from __future__ import annotations

import math

import cv2
import numpy as np

from orient.vision import cytoplasm as cyto
from orient.vision import cytoplasm_ring as cr
from orient.vision import zona as zn
from orient.vision.geometry import Ellipse


def test_closed_path_follows_a_ridge_all_round() -> None:
    n, m = 96, 60
    ridge = (30 + 8 * np.sin(np.linspace(0, 2 * math.pi, n, endpoint=False))).round().astype(int)
    score = np.random.default_rng(0).normal(0, 0.3, (n, m))
    score[np.arange(n), ridge] += 3.0
    assert np.abs(cr.closed_path(score) - ridge).max() <= 1


def _oocyte(granular: bool, seed: int = 0) -> tuple[np.ndarray, Ellipse]:
    """A drawn oocyte at the working resolution: medium, zona ring, a dark oolemma at radius 40 px round a
    granular (or smooth) interior; returns the image and the zona's outer ellipse."""
    rng = np.random.default_rng(seed)
    img = np.full((200, 200), 120.0)
    yy, xx = np.mgrid[:200, :200]
    r = np.hypot(xx - 100.0, yy - 96.0)
    if granular:
        img[r < 40] += cv2.GaussianBlur(rng.normal(0, 25, (200, 200)), (0, 0), 1.0)[r < 40]
    img[(r > 47) & (r < 55)] = 135.0                 # the zona
    img[np.abs(r - 40) < 1.5] = 60.0                  # the oolemma's dark line
    img += rng.normal(0, 1.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), Ellipse(100.0, 96.0, 55.0, 55.0, 0.0)


def test_ring_is_the_dark_line_round_the_cytoplasm() -> None:
    work, zona = _oocyte(granular=True)
    ring = cr.ring_ellipse(work, zona)
    assert ring is not None
    assert math.hypot(ring.cx_px - 100, ring.cy_px - 96) < 1.0, ring
    assert abs(math.sqrt(ring.a_px * ring.b_px) - 40) < 1.5, ring
    std = zn.local_std(work, 5)
    assert cyto.granular_inside(std, zona, ring)
    cp = cyto.segment_cytoplasm(std, zona, work, still=True)
    pts = np.array([[100.0, 96.0 - 35.0], [100.0, 96.0 - 44.0], [100.0, 96.0 - 70.0]])
    # inside the ring: no polar body; in the perivitelline space: allowed; beyond the reach: not
    assert list(cp.excludes(pts)) == [True, False, True]


def test_a_smooth_lumen_is_no_cytoplasm() -> None:
    work, zona = _oocyte(granular=False)
    ring = cr.ring_ellipse(work, zona)
    std = zn.local_std(work, 5)
    assert ring is None or not cyto.granular_inside(std, zona, ring)


def test_a_run_frame_whose_texture_fails_gets_the_ring_inside_its_zona() -> None:
    """The bench style's faint grain defeats the texture segmentation; the ring a zona's thickness inside the
    refined outer contour is the cytoplasm's edge (seed 1 070 000: 0.97 of the truth's radius)."""
    from orient.vision.dataset import render
    from orient.vision.pipeline import VisionPipeline

    frame, truth = render(1_070_000, style="bench")
    est = VisionPipeline().estimate(frame, float(truth["um_per_px"]))
    c, um = truth["cytoplasm"], float(truth["um_per_px"])
    assert est.cytoplasm is not None and est.cytoplasm.reach is not None
    x = est.cytoplasm.exclusion
    expected_px = math.sqrt(c["a_px"] * c["b_px"]) - cyto.RUN_RING_MARGIN_UM / um
    assert abs(math.sqrt(x.a_px * x.b_px) - expected_px) < 3.0 / um, (x, c)
    assert math.hypot(x.cx_px - c["cx_px"], x.cy_px - c["cy_px"]) < 1.0 / um, (x, c)

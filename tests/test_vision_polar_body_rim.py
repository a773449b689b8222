"""polar_body_rim on rendered frames: a large elongated body's outline centre beats the CNN's; a defocused one is left alone."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from polar_body_truth import tangential_px

from orient.vision import polar_body_rim as rim
from orient.vision.detector import DEFAULT_MODEL
from orient.vision.pipeline import VisionPipeline

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="shipped model not built yet")


@pytest.fixture(scope="module")
def oocyte4() -> dict:
    """The default experiment's oocyte 4 (seed 1): a 6.95 um polar body of aspect 1.35, 5 of the 9 LQR misses."""
    from orient.experiment.design import draw_design

    return draw_design(1).oocytes[4].trials[0].scenario


def test_in_focus_elongated_body_centre_is_closer_than_the_cnn(oocyte4: dict) -> None:
    from rig.emulated import render_frame

    cnn = VisionPipeline(refine_polar_body_rim=False, refine_polar_body_centre=False)
    full = VisionPipeline(refine_polar_body_centre=False)     # the outline on its own (the regressor: its own tests)
    err_cnn, err_rim, accepted = [], [], 0
    for az in (30, 60, 90, 120, 150, -30, -60, -120):
        frame, truth = render_frame(5100 + az, scenario=oocyte4,
                                    polar_body={"elevation_deg": 0.0, "azimuth_deg": float(az)})
        assert truth["polar_body_in_focus"]
        cnn.reset()
        full.reset()
        a, b = cnn.estimate(frame, 0.36).polar_body, full.estimate(frame, 0.36).polar_body
        assert a is not None and b is not None
        err_cnn.append(abs(tangential_px(a.x_px, a.y_px, truth)))
        err_rim.append(abs(tangential_px(b.x_px, b.y_px, truth)))
        if (a.x_px, a.y_px) != (b.x_px, b.y_px):
            accepted += 1
            assert err_rim[-1] < 2.0                      # an accepted outline lies within 2 px (0.7 um)
    # measured with the schematic-only CNN (polar_body_cnn_schematic.pt): CNN 1.4-6.1 px (median 3.7), outlines
    # accepted on 6 of 8 at 0.02-1.7 px (median 0.2). With the shipped CNN trained on both styles (session 17):
    # CNN 0.19-3.66 px (median 1.56), outlines on 8 of 8 at 0.0-1.76 px (median 0.31); the one worse than the
    # CNN is azimuth 60 (CNN 0.19, outline 1.76 px: the outline lands there from either CNN's start).
    assert accepted >= 4
    assert statistics.median(err_rim) < 0.5 * statistics.median(err_cnn)


def test_defocused_body_is_left_to_the_cnn(oocyte4: dict) -> None:
    """A body ~10 um out of focus has no clear rim: the refinement returns its input unchanged."""
    from rig.emulated import render_frame

    for el in (12.0, -12.0):
        frame, truth = render_frame(5200 + int(el), scenario=oocyte4,
                                    polar_body={"elevation_deg": el, "azimuth_deg": 60.0})
        assert not truth["polar_body_in_focus"]
        x, y = truth["polar_body_px"]
        assert rim.refine_centre(frame, x + 1.5, y - 1.0, 0.36) == (x + 1.5, y - 1.0)


def test_fit_on_a_drawn_ring_finds_its_centre_and_axes() -> None:
    """A dark elliptical line (semi-axes 9 x 7 um, turned 30 deg) on a noisy grey field."""
    import cv2

    rng = np.random.default_rng(3)
    img = np.full((300, 300), 150.0, np.float32)
    cx, cy = 151.3, 148.6
    cv2.ellipse(img, ((cx, cy), (2 * 9 / 0.36, 2 * 7 / 0.36), 30.0), 105.0, 2)
    img = np.clip(cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    fit = rim.fit_rim(img, cx + 4.0, cy - 3.0, 0.36)
    assert fit is not None and fit.accept(cx + 4.0, cy - 3.0, 0.36)
    assert math.hypot(fit.cx_px - cx, fit.cy_px - cy) < 0.5
    assert abs(fit.a_um - 9.0) < 0.5 and abs(fit.b_um - 7.0) < 0.5


def test_near_the_border_there_is_no_fit() -> None:
    img = np.full((100, 100), 128, np.uint8)
    assert rim.fit_rim(img, 10.0, 50.0, 0.36) is None
    assert rim.refine_centre(img, 10.0, 50.0, 0.36) == (10.0, 50.0)


def test_closed_path_follows_a_ridge_and_closes() -> None:
    k, n = 64, 40
    ridge = (20 + 6 * np.sin(np.arange(k) * 2 * math.pi / k)).round().astype(int)
    polar = np.zeros((k, n), np.float32)
    polar[np.arange(k), ridge] = 1.0
    path = rim.closed_path(polar, 2)
    assert (path == ridge).all()
    assert abs(int(path[0]) - int(path[-1])) <= 2


def test_the_regressed_centre_stands_where_the_regressor_is_sure() -> None:
    """As shipped, where the regressor is sure the polar body's centre is its own (no longer averaged with the
    outline traced from it: with the regressor trained on hard bodies the average did not pay); elsewhere the
    outline's. Fresh detections on in-focus frames of tuning design 3's oocyte 5 (7.38 um, aspect 1.33)."""
    from orient.experiment.design import draw_design
    from orient.vision import polar_body_centre as pbc
    from orient.vision import polar_body_refine as pbr
    from rig.emulated import render_frame

    scenario = draw_design(3).oocytes[5].trials[0].scenario
    pipe = VisionPipeline()
    seen: list[tuple[float, float]] = []
    original = pipe._refine_pb

    def spy(work, peak, stats):          # the regressor's own centre beside the result
        out = original(work, peak, stats)
        frame, um, scale = pipe._frame
        x, y = pbr.refine_centre(pipe.mapper.model, work, peak[0], peak[1], stats)
        fx, fy = (x + 0.5) / scale - 0.5, (y + 0.5) / scale - 0.5
        fit = pbc.regress(pipe.centre_model, frame, fx, fy, um)
        ox, oy = (out[0] + 0.5) / scale - 0.5, (out[1] + 0.5) / scale - 0.5
        if fit is not None and fit.accept(fx, fy, um):
            assert (ox, oy) == pytest.approx((fit.x_px, fit.y_px), abs=1e-6)
            seen.append((fit.x_px, fit.y_px))
        else:
            assert (ox, oy) == pytest.approx(rim.refine_centre(frame, fx, fy, um), abs=1e-6)
        return out

    pipe._refine_pb = spy
    for az in (20, 70, 110, 160, -40, -100):
        frame, truth = render_frame(5300 + az, scenario=scenario,
                                    polar_body={"elevation_deg": 0.0, "azimuth_deg": float(az)})
        pipe.reset()
        assert pipe.estimate(frame, 0.36).polar_body is not None
    assert seen, "the regressor was never sure"

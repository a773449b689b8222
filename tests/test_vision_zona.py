"""Zona ellipse fit and cytoplasm segmentation on drawn scenes with known ellipses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orient.vision.cytoplasm import segment_cytoplasm
from orient.vision.geometry import Ellipse, to_work, work_scale
from orient.vision.synthetic import draw_oocyte
from orient.vision.zona import find_zonae, local_std, robust_ellipse

CASES = {
    "clean": {},
    "pipette": {"pipette": True},
    "dent": {"dent": True},
    "debris": {"debris": 8},
    "vignetting": {"vignetting": 0.5},
    "polar body": {"polar_body": (100.0, 9.0)},
}


def _angle_diff(a: float, b: float) -> float:
    d = abs(a - b) % 180.0
    return min(d, 180.0 - d)


@pytest.mark.parametrize("name", list(CASES))
def test_zona_fit_survives_disturbances(name: str) -> None:
    img, truth = draw_oocyte(seed=3, **CASES[name])
    fits = find_zonae(img)
    assert fits, "no zona found"
    e = fits[0].ellipse
    assert fits[0].in_view
    assert math.hypot(e.cx_px - truth.cx_px, e.cy_px - truth.cy_px) < 2.0
    # the fitted edge is the outer edge of the thresholded ring: within a few px of the drawn one
    assert abs(e.a_px - truth.a_px) < 5.0 and abs(e.b_px - truth.b_px) < 5.0
    assert _angle_diff(e.angle_deg, truth.angle_deg) < 4.0


def test_ransac_ignores_a_straight_contamination() -> None:
    e = Ellipse(100.0, 80.0, 50.0, 40.0, 30.0)
    arc = np.array([e.point_at(p) for p in np.linspace(0, 2 * math.pi, 300, endpoint=False)])
    line = np.stack([np.linspace(0, 40, 200), np.full(200, 80.0)], 1)  # a pipette's edge
    pts = np.concatenate([arc[:150], line, arc[150:]])
    fit, inl = robust_ellipse(pts, 1.5)
    assert abs(fit.cx_px - 100) < 0.5 and abs(fit.cy_px - 80) < 0.5
    assert abs(fit.a_px - 50) < 0.5 and abs(fit.b_px - 40) < 0.5
    assert _angle_diff(fit.angle_deg, 30.0) < 1.0
    assert inl[:150].all() and not inl[150:350].any()


def test_circle_angle_and_axes_are_ordered() -> None:
    img, truth = draw_oocyte(seed=1, zona=Ellipse(320.0, 240.0, 95.0, 70.0, 120.0))
    e = find_zonae(img)[0].ellipse
    assert e.a_px >= e.b_px
    assert 0.0 <= e.angle_deg < 180.0
    assert _angle_diff(e.angle_deg, 120.0) < 3.0


def test_no_zona_in_an_empty_frame() -> None:
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(140, 2, (483, 648)), 0, 255).astype(np.uint8)
    assert find_zonae(img) == []


def test_partly_visible_zona_is_flagged() -> None:
    img, truth = draw_oocyte(seed=2, zona=Ellipse(60.0, 240.0, 100.0, 90.0, 0.0))
    fits = find_zonae(img)
    assert all(not f.in_view for f in fits if math.hypot(f.ellipse.cx_px - 60, f.ellipse.cy_px - 240) < 10)


@pytest.fixture(scope="module")
def emulator_frames() -> list[tuple[np.ndarray, dict]]:
    from rig.emulated import render_frame

    return [render_frame(seed) for seed in range(6)]


def test_zona_on_emulator_frames(emulator_frames) -> None:
    for frame, truth in emulator_frames:
        work = to_work(frame, work_scale(truth["um_per_px"]))
        fits = find_zonae(work)
        assert fits, truth["seed"]
        e = fits[0].ellipse.scaled(2.0)
        z = truth["zona"]
        assert math.hypot(e.cx_px - z["cx_px"], e.cy_px - z["cy_px"]) < 4.0
        assert abs(e.a_px - z["a_px"]) < 5.0 and abs(e.b_px - z["b_px"]) < 5.0
        if (z["a_px"] - z["b_px"]) / z["a_px"] > 0.05:
            assert _angle_diff(e.angle_deg, z["angle_deg"]) < 5.0


def test_cytoplasm_on_emulator_frames(emulator_frames) -> None:
    for frame, truth in emulator_frames:
        work = to_work(frame, work_scale(truth["um_per_px"]))
        std = local_std(work, 5)
        cp = segment_cytoplasm(std, find_zonae(work, std)[0].ellipse)
        assert cp is not None
        cp = cp.scaled(2.0)
        c = truth["cytoplasm"]
        assert math.hypot(cp.cx_px - c["cx_px"], cp.cy_px - c["cy_px"]) < 8.0
        assert cp.exclusion.b_px < c["b_px"] and cp.exclusion.a_px < c["a_px"]
        pb = truth["polar_body_px"]
        if pb is not None and truth["polar_body_in_focus"]:
            assert not cp.excludes(np.array([pb], float))[0]


def _contour_gap_um(fit: Ellipse, z: dict, s: float) -> float:
    """Largest radial distance (um) between the fitted and the true outer contour."""
    from benchmarks.bench_vision_accuracy import _radial_gap_px

    true = Ellipse(z["cx_px"], z["cy_px"], z["a_px"], z["b_px"], z["angle_deg"])
    return float(np.abs(_radial_gap_px(fit, true, np.linspace(0, 2 * math.pi, 90, endpoint=False))).max() * s)


def test_refined_contour_is_within_a_few_tenths_of_a_micrometre(emulator_frames) -> None:
    from orient.vision.zona_refine import refine_zona

    for frame, truth in emulator_frames:
        s = truth["um_per_px"]
        work = to_work(frame, work_scale(s))
        coarse = find_zonae(work)[0].ellipse.scaled(2.0)
        rz = refine_zona(frame, coarse, s)
        assert rz is not None, truth["seed"]
        assert _contour_gap_um(rz.ellipse, truth["zona"], s) < 0.3, truth["seed"]


def test_refined_contour_ignores_a_deep_dent() -> None:
    """The injection pipette pressed 4 um into the zona at 3 o'clock: the fit is the undented contour."""
    from rig.emulated import render_frame
    from orient.vision.zona_refine import refine_zona

    _, probe = render_frame(7)
    z, s = probe["zona"], probe["um_per_px"]
    cx_um, cy_um = (z["cx_px"] - probe["holding_tip_px"][0]) * s, -(z["cy_px"] - probe["holding_tip_px"][1]) * s
    tip = (cx_um + z["a_px"] * s * 0 + _right_extent_um(z, s) - 4.0, cy_um, 0.0)
    frame, truth = render_frame(7, injection_tip_um=tip)
    assert truth["indentation_um"] > 3.0
    work = to_work(frame, work_scale(s))
    rz = refine_zona(frame, find_zonae(work)[0].ellipse.scaled(2.0), s)
    assert rz is not None
    assert _contour_gap_um(rz.ellipse, truth["zona"], s) < 0.3


def _right_extent_um(z: dict, s: float) -> float:
    t = math.radians(z["angle_deg"])
    return math.hypot(z["a_px"] * math.cos(t), z["b_px"] * math.sin(t)) * s


def test_refinement_refuses_a_guess_off_the_zona() -> None:
    from rig.emulated import render_frame
    from orient.vision.zona_refine import refine_zona

    frame, truth = render_frame(3)
    z = truth["zona"]
    far = Ellipse(z["cx_px"], z["cy_px"], z["a_px"] + 60.0, z["b_px"] + 60.0, z["angle_deg"])  # in the medium
    assert refine_zona(frame, far, truth["um_per_px"]) is None

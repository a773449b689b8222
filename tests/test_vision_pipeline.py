"""VisionPipeline.estimate on emulator frames with the shipped model: what the orchestrator gets."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from orient.vision.detector import DEFAULT_MODEL
from orient.vision.pipeline import VisionPipeline

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="shipped model not built yet")


@pytest.fixture(scope="module")
def pipe() -> VisionPipeline:
    return VisionPipeline()


def _frame(seed: int, elevation_deg: float):
    from rig.emulated import render_frame

    return render_frame(seed, polar_body={"elevation_deg": elevation_deg})


@pytest.mark.parametrize("seed", [11, 12, 13, 14])
def test_finds_an_in_focus_polar_body_and_its_orientation(pipe: VisionPipeline, seed: int) -> None:
    frame, truth = _frame(seed, 0.0)
    assert truth["polar_body_in_focus"]
    pipe.reset()
    est = pipe.estimate(frame, truth["um_per_px"])
    assert est.zona is not None and est.zona_in_view
    assert est.polar_body is not None and est.polar_body.p >= 0.33
    x, y = truth["polar_body_px"]
    assert math.hypot(est.polar_body.x_px - x, est.polar_body.y_px - y) <= 10.0
    diff = (est.orientation_deg - truth["orientation_deg"] + 180) % 360 - 180
    assert abs(diff) < 5.0
    assert 0 < est.orientation_oclock <= 12
    assert est.polar_body_um == pytest.approx((est.polar_body.x_px * 0.36, est.polar_body.y_px * 0.36))


@pytest.mark.parametrize("seed", [21, 22])
def test_turned_away_polar_body_is_not_found(pipe: VisionPipeline, seed: int) -> None:
    frame, truth = _frame(seed, 60.0)
    assert not truth["polar_body_visible"]
    pipe.reset()
    est = pipe.estimate(frame, truth["um_per_px"])
    assert est.zona is not None
    assert est.polar_body is None and est.orientation_rad is None


def test_tracks_between_frames_and_falls_back_when_lost(pipe: VisionPipeline) -> None:
    frame, truth = _frame(11, 0.0)
    pipe.reset()
    first = pipe.estimate(frame, 0.36)
    assert first.polar_body is not None and not first.polar_body.tracked
    moved = cv2.warpAffine(frame, np.float32([[1, 0, 1.6], [0, 1, -1.2]]), (frame.shape[1], frame.shape[0]),
                           borderMode=cv2.BORDER_REFLECT)
    second = pipe.estimate(moved, 0.36)
    assert second.polar_body is not None and second.polar_body.tracked
    assert second.polar_body.x_px - first.polar_body.x_px == pytest.approx(1.6, abs=1.0)
    # a frame where the polar body has turned away: the track is lost, detection finds nothing
    gone, _ = _frame(11, 60.0)
    third = pipe.estimate(gone, 0.36)
    assert third.polar_body is None or not third.polar_body.tracked


def test_json_form_has_the_documented_keys(pipe: VisionPipeline) -> None:
    frame, _ = _frame(11, 0.0)
    pipe.reset()
    d = pipe.estimate(frame, 0.36).to_dict()
    assert set(d["zona"]) >= {"cx_px", "cy_px", "a_px", "b_px", "angle_deg"}
    assert set(d["polar_body"]) >= {"x_px", "y_px", "p"}
    assert d["cytoplasm"] is not None and d["orientation_deg"] is not None


def test_coarse_to_fine_agrees_with_the_full_map(pipe: VisionPipeline) -> None:
    full = VisionPipeline(coarse_to_fine=False, track=False)
    fast = VisionPipeline(coarse_to_fine=True, track=False)
    for seed in (11, 12, 31):
        frame, _ = _frame(seed, 0.0 if seed != 31 else 40.0)
        a, b = full.estimate(frame, 0.36), fast.estimate(frame, 0.36)
        if a.best_p > 0.05:  # where it matters, the same maximum
            assert b.best_p == pytest.approx(a.best_p, abs=1e-4)
            assert math.hypot(a.candidate.x_px - b.candidate.x_px, a.candidate.y_px - b.candidate.y_px) < 1.0
        assert (a.polar_body is None) == (b.polar_body is None)


def _angle_err_deg(est, truth) -> float:
    return (est.orientation_deg - truth["orientation_deg"] + 180.0) % 360.0 - 180.0


def test_orientation_and_contour_are_accurate_on_in_focus_frames(pipe: VisionPipeline) -> None:
    """What the controller stops on: orientation well under 0.5 deg, zona contour within 0.3 um."""
    from benchmarks.bench_vision_accuracy import _radial_gap_px
    from orient.vision.geometry import Ellipse

    errs = []
    for seed in (11, 12, 13, 14, 15, 16):
        frame, truth = _frame(seed, 0.0)
        pipe.reset()
        est = pipe.estimate(frame, 0.36)
        assert est.zona_refined, seed
        z = truth["zona"]
        true = Ellipse(z["cx_px"], z["cy_px"], z["a_px"], z["b_px"], z["angle_deg"])
        gap = _radial_gap_px(est.zona, true, np.linspace(0, 2 * math.pi, 90, endpoint=False))
        assert np.abs(gap).max() * 0.36 < 0.3, seed
        errs.append(abs(_angle_err_deg(est, truth)))
    assert max(errs) < 0.5 and float(np.median(errs)) < 0.25, errs


def test_zona_is_tracked_between_frames(pipe: VisionPipeline) -> None:
    frame, _ = _frame(11, 0.0)
    pipe.reset()
    first = pipe.estimate(frame, 0.36)
    assert not first.zona_tracked and first.zona_refined
    moved = cv2.warpAffine(frame, np.float32([[1, 0, 1.6], [0, 1, -1.2]]), (frame.shape[1], frame.shape[0]),
                           borderMode=cv2.BORDER_REFLECT)
    second = pipe.estimate(moved, 0.36)
    assert second.zona_tracked
    assert second.zona.cx_px - first.zona.cx_px == pytest.approx(1.6, abs=0.1)
    assert second.zona.cy_px - first.zona.cy_px == pytest.approx(-1.2, abs=0.1)
    assert second.zona.a_px == pytest.approx(first.zona.a_px, abs=0.2)


def test_tracked_polar_body_does_not_drift(pipe: VisionPipeline) -> None:
    """The polar body moving 1 deg a frame round the zona: the tracked orientation stays on the truth."""
    from rig.emulated import render_frame

    pipe.reset()
    errs = []
    for k in range(16):
        frame, truth = render_frame(11, polar_body={"elevation_deg": 0.0, "azimuth_deg": 90.0 + k})
        est = pipe.estimate(frame, 0.36)
        assert est.polar_body is not None and est.polar_body.tracked == (k > 0)
        errs.append(abs(_angle_err_deg(est, truth)))
    # LK alone drifted to 0.45 deg on average over the last five frames (0.59 at the last)
    assert float(np.mean(errs[-5:])) < 0.35 and max(errs) < 0.5, errs


@pytest.mark.parametrize("seed", [11, 12, 14])
def test_tracked_polar_body_does_not_lag_the_motion(pipe: VisionPipeline, seed: int) -> None:
    """The polar body turning 1.5 deg a frame one way, then the other, from the same start: the tracked
    orientation's error differs between the two by twice any lag behind the motion (a static bias of
    the body's centre is the same both ways). A track that trailed by 1.5 frames of motion would lag
    2.2 deg; measured 0.02-0.12 deg (experiment seed 1's "reached" runs with 1-2 deg true error are
    the detector's static bias on defocused bodies, the same tracked and detected afresh)."""
    from rig.emulated import render_frame

    mean_err = {}
    for rate in (+1.5, -1.5):
        pipe.reset()
        errs = []
        for k in range(14):
            frame, truth = render_frame(seed, polar_body={"elevation_deg": 0.0, "azimuth_deg": 90.0 + rate * k},
                                        frame_index=k)
            est = pipe.estimate(frame, 0.36)
            assert est.polar_body is not None and est.polar_body.tracked == (k > 0), (rate, k)
            errs.append(_angle_err_deg(est, truth))
        assert max(abs(e) for e in errs) < 0.75, (rate, errs)
        mean_err[rate] = float(np.mean(errs[6:]))     # once the blend has settled
    lag_deg = (mean_err[-1.5] - mean_err[+1.5]) / 2   # > 0: the estimate trails the motion
    assert abs(lag_deg) < 0.3, mean_err


def test_defocused_polar_body_centre_has_no_tangential_bias(pipe: VisionPipeline) -> None:
    """Bodies 4-6 um out of focus (faint, as in the runs that end 1-1.6 deg off): the centre's error
    along the zona's tangent (what turns into orientation error) scatters but has no direction.

    Measured (benchmarks/bench_vision_accuracy.py --pb-elevation-deg 6, 124 bodies): median signed
    tangential error +0.1 um, median |.| 0.45 um; a bias (e.g. a centroid pulled along an edge, or a
    systematic shift of the CNN's map) would move the median; the scatter is per body (its texture)."""
    tangential, orient = [], []
    for seed in range(3_100_000, 3_100_040):
        frame, truth = _frame(seed, 6.0 if seed % 2 else -6.0)
        pb = truth["polar_body_px"]
        if pb is None or not 4.0 < abs(truth["polar_body_defocus_um"]) <= 6.0:
            continue
        pipe.reset()
        est = pipe.estimate(frame, truth["um_per_px"])
        if est.polar_body is None:
            continue
        z = truth["zona"]
        ux, uy = pb[0] - z["cx_px"], pb[1] - z["cy_px"]
        n = math.hypot(ux, uy)
        dx, dy = est.polar_body.x_px - pb[0], est.polar_body.y_px - pb[1]
        tangential.append((dy * ux - dx * uy) / n * truth["um_per_px"])
        orient.append((est.orientation_deg - truth["orientation_deg"] + 180) % 360 - 180)
    assert len(tangential) >= 20
    assert abs(float(np.median(tangential))) < 0.3
    assert float(np.median(np.abs(tangential))) < 0.7
    assert float(np.median(np.abs(orient))) < 0.8


def test_an_excluded_place_is_neither_detected_nor_tracked() -> None:
    """`exclude` (the orchestrator's turn check rejected a reading there): the polar body there is not found
    again, fresh or tracked; elsewhere vision is as before."""
    frame, truth = _frame(11, 0.0)
    pipe = VisionPipeline()
    first = pipe.estimate(frame, truth["um_per_px"])
    assert first.polar_body is not None
    pipe.exclude(first.polar_body.x_px, first.polar_body.y_px, 5.0 / truth["um_per_px"])
    for _ in range(2):        # fresh (the track was dropped), then with nothing to track
        est = pipe.estimate(frame, truth["um_per_px"])
        assert est.polar_body is None or math.hypot(est.polar_body.x_px - first.polar_body.x_px,
                                                    est.polar_body.y_px - first.polar_body.y_px) > 5.0 / 0.36
    pipe.reset()
    assert pipe.excluded_px        # a run's: kept over reset

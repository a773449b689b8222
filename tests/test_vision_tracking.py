"""Lucas-Kanade tracking of the polar body on shifted emulator frames, and its loss check."""

from __future__ import annotations

import numpy as np
import pytest

from orient.vision.geometry import to_work
from orient.vision.tracking import track_point


@pytest.fixture(scope="module")
def work_frame() -> tuple[np.ndarray, tuple[float, float]]:
    from rig.emulated import render_frame

    frame, truth = render_frame(0, polar_body={"elevation_deg": 0.0})
    x, y = truth["polar_body_px"]
    return to_work(frame, 0.5), ((x + 0.5) * 0.5 - 0.5, (y + 0.5) * 0.5 - 0.5)


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    import cv2

    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize("dx,dy", [(0.0, 0.0), (1.5, -0.7), (4.0, 3.0), (-6.0, 2.5)])
def test_tracks_a_shifted_frame(work_frame, dx: float, dy: float) -> None:
    img, (x, y) = work_frame
    t = track_point(img, _shift(img, dx, dy), x, y)
    assert t.ok
    assert abs(t.x_px - (x + dx)) < 0.5 and abs(t.y_px - (y + dy)) < 0.5


def test_loses_the_track_on_an_unrelated_frame(work_frame) -> None:
    img, (x, y) = work_frame
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 255, img.shape).astype(np.uint8)
    assert not track_point(img, noise, x, y).ok


def test_point_outside_the_frame_is_lost(work_frame) -> None:
    img, _ = work_frame
    assert not track_point(img, img, -5.0, 10.0).ok

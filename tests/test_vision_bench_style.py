"""A run's frame in the bench render style: the zona's outer contour and the cytoplasm's edge, not inner rings.

Frames of Table I's tuning block (evaluation seed 7, bench style) on which the detector missed the polar body:
1070009, the zona's band is smooth and the local-std ring ended at the cytoplasm's own edge (the fit had no
cytoplasm inside, and the polar body lay outside it); 1070333, the darkest ring inside the zona was the
nucleus's, at 0.57 of the cytoplasm's radius, and the polar body was searched for inside the real cytoplasm.
"""

from __future__ import annotations

import math

import pytest

from orient.vision.dataset import render
from orient.vision.detector import DEFAULT_MODEL
from orient.vision.pipeline import VisionPipeline

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="shipped model not built yet")


def _radius(e: dict | object) -> float:
    a, b = (e["a_px"], e["b_px"]) if isinstance(e, dict) else (e.a_px, e.b_px)
    return math.sqrt(a * b)


@pytest.fixture(scope="module")
def pipe() -> VisionPipeline:
    return VisionPipeline()


def test_a_smooth_zona_band_gives_the_outer_contour_not_the_cytoplasm_edge(pipe: VisionPipeline) -> None:
    frame, truth = render(1070009, style="bench")
    pipe.reset()
    est = pipe.estimate(frame, float(truth["um_per_px"]))
    assert est.zona is not None and est.cytoplasm is not None
    assert abs(_radius(est.zona) / _radius(truth["zona"]) - 1.0) < 0.02        # was 0.80: the cytoplasm's edge
    assert math.hypot(est.zona.cx_px - truth["zona"]["cx_px"], est.zona.cy_px - truth["zona"]["cy_px"]) < 3.0


def test_the_cytoplasm_is_its_edge_not_the_nucleus_ring(pipe: VisionPipeline) -> None:
    frame, truth = render(1070333, style="bench")
    pipe.reset()
    est = pipe.estimate(frame, float(truth["um_per_px"]))
    assert est.cytoplasm is not None
    ratio = _radius(est.cytoplasm.exclusion) / _radius(truth["cytoplasm"])
    assert 0.75 < ratio < 1.0                                                   # was 0.49: the nucleus's ring

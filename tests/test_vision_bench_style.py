"""A run's frame in the bench render style: the zona's outer contour and the cytoplasm's edge, not inner rings.

Frames of Table I's tuning block (evaluation seed 7, bench style) on which the detector missed the polar body:
1070009, the zona's band is smooth and the local-std ring ended at the cytoplasm's own edge (the fit had no
cytoplasm inside, and the polar body lay outside it); 1070333, the darkest ring inside the zona was the
nucleus's, at 0.57 of the cytoplasm's radius, and the polar body was searched for inside the real cytoplasm.
"""

from __future__ import annotations

import functools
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


def test_the_shipped_detector_reads_the_bench_style_and_the_schematic_file_does_not() -> None:
    """Table I on 30 held-out bench-style frames (evaluation seed 11, never tuned on): the shipped CNN, trained on
    both render styles, scores as on 300 of them (0.977); the schematic-only file shipped before did not transfer
    (0.49 on 300). Both on the same frames, so the test fails on the old default. Measured: 0.967 (11/0/18/1)
    against 0.581 (10/11/8/2)."""
    from orient.vision.dataset import evaluation_seeds
    from orient.vision.evaluate import evaluate
    from orient.vision.metrics import table
    from orient.vision.models import pipeline

    bench = functools.lru_cache(maxsize=None)(functools.partial(render, style="bench"))   # each frame once, both files
    start = evaluation_seeds(11, 30).start
    accuracy = {}
    for name in ("polar_body_cnn.pt", "polar_body_cnn_schematic.pt"):
        res = evaluate(pipeline(name, "polar_body_centre.pt"), start, 30, renderer=bench)
        accuracy[name] = table(res.outcomes, 0.33)["accuracy"]
    assert accuracy["polar_body_cnn.pt"] >= 0.9, accuracy
    assert accuracy["polar_body_cnn_schematic.pt"] < 0.75, accuracy

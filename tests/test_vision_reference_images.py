"""The detector on real oocytes: the two hand-labelled reference images (tests/data/reference-images).

Every labelled polar body must be found within 12 px, and no polar body may be claimed inside a
labelled cytoplasm circle or on a look-alike (a nucleus, a granule cluster), at the images'
estimated scales and with each image resampled to the ends of the 0.3-0.7 um/px range the
detector must work over. The images are the judge, not training data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orient.vision.imageio import read_image
from orient.vision.pipeline import VisionPipeline
from orient.vision.reference_labels import judge, read_labels, resampled

# The detector's thresholds were tuned on emulator frames and on THREE only; FOUR is the judge (it passes
# since the cytoplasm is found as its dark ring, cytoplasm_ring.py, and a zona fit on the ring is not taken
# for the zona's outer contour).
DATA = Path(__file__).parent / "data" / "reference-images"
LABELS = {im.file: im for im in read_labels(DATA / "labels.json")}
THREE, FOUR = "three-oocytes-brightfield.png", "four-oocytes-zona-contours.png"
IMAGES = [THREE, FOUR]


@pytest.fixture(scope="module")
def pipe() -> VisionPipeline:
    return VisionPipeline()


def _claims(pipe: VisionPipeline, image: np.ndarray, um_per_px: float) -> list[tuple[float, float, float]]:
    return [(e.polar_body.x_px, e.polar_body.y_px, e.polar_body.p)
            for e in pipe.analyze_all(image, um_per_px) if e.polar_body is not None]


@pytest.mark.parametrize("name", IMAGES)
def test_reference_image_at_its_estimated_scale(pipe, name):
    lab = LABELS[name]
    image = read_image(DATA / name)
    j = judge(lab, _claims(pipe, image, lab.um_per_px_estimate))
    assert j.ok, f"{name}: missed {j.missed}; false claims {j.false_claims}; found {j.found}"


@pytest.mark.parametrize("name", IMAGES)
@pytest.mark.parametrize("um_per_px", [0.3, 0.7])
def test_reference_image_over_the_scale_range(pipe, name, um_per_px):
    lab, image = LABELS[name], read_image(DATA / name)
    img, lab = resampled(lab, image, um_per_px)
    j = judge(lab, _claims(pipe, img, um_per_px))
    assert j.ok, f"{name} at {um_per_px} um/px: missed {j.missed}; false claims {j.false_claims}; found {j.found}"


def test_judge_counts_a_nucleus_claim_as_false():
    lab = LABELS[THREE]
    j = judge(lab, [(724, 436, 1.0), (490, 240, 0.97)])
    assert j.found and not j.missed and len(j.false_claims) == 1
    assert not judge(lab, [(490, 240, 0.97)]).ok
    assert judge(lab, [(726, 440, 0.9)]).ok

"""Hand labels of real reference images (labels.json) and the judgement of a detector's claims against them.

labels.json (tests/data/reference-images/) gives, per image, an estimated scale and per oocyte its
polar body (or null), a look-alike inside the cytoplasm (a nucleus, a granule cluster) and the
cytoplasm as a circle inside which no polar body can lie, all in the image's pixels. A labelled
point is within about 6 px of the object's centre, so a polar body counts as found within
FOUND_PX of its label, and a claim within FOUND_PX of a look-alike is a false claim.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

FOUND_PX = 12.0


@dataclass(frozen=True)
class OocyteLabel:
    where: str
    polar_body: tuple[float, float] | None
    lookalike: tuple[float, float] | None
    cytoplasm_centre: tuple[float, float]
    cytoplasm_radius_px: float


@dataclass(frozen=True)
class ImageLabels:
    file: str
    um_per_px_estimate: float
    oocytes: tuple[OocyteLabel, ...]


@dataclass(frozen=True)
class Judgement:
    """Which labelled polar bodies were found, and which claims were false (with why)."""

    found: tuple[str, ...]
    missed: tuple[str, ...]
    false_claims: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.missed and not self.false_claims


def read_labels(path: str | Path) -> list[ImageLabels]:
    """The images of a labels.json, in file order."""
    doc = json.loads(Path(path).read_text())
    out = []
    for name, img in doc["images"].items():
        oocytes = []
        for o in img["oocytes"]:
            c = o["cytoplasm"]
            oocytes.append(OocyteLabel(o["where"], _point(o.get("polar_body")), _point(o.get("lookalike")),
                                       _point(c["centre"]), float(c["radius"])))
        out.append(ImageLabels(name, float(img["um_per_px_estimate"]), tuple(oocytes)))
    return out


def _point(p) -> tuple[float, float] | None:
    return None if p is None else (float(p[0]), float(p[1]))


def judge(labels: ImageLabels, claims: list[tuple[float, float, float]]) -> Judgement:
    """Claims (x_px, y_px, p) of polar bodies against an image's labels."""
    found, missed, false = [], [], []
    for o in labels.oocytes:
        if o.polar_body is None:
            continue
        near = [c for c in claims if math.dist(c[:2], o.polar_body) <= FOUND_PX]
        (found if near else missed).append(f"{o.where}: polar body {o.polar_body}"
                                           + (f" found at ({near[0][0]:.0f}, {near[0][1]:.0f}) p {near[0][2]:.2f}"
                                              if near else " missed"))
    for x, y, p in claims:
        for o in labels.oocytes:
            d = math.dist((x, y), o.cytoplasm_centre)
            if d < o.cytoplasm_radius_px:
                false.append(f"claim ({x:.0f}, {y:.0f}) p {p:.2f} inside {o.where}'s cytoplasm "
                             f"({d:.0f} px from its centre, radius {o.cytoplasm_radius_px:.0f})")
            elif o.lookalike is not None and math.dist((x, y), o.lookalike) <= FOUND_PX:
                false.append(f"claim ({x:.0f}, {y:.0f}) p {p:.2f} on {o.where}'s look-alike")
    return Judgement(tuple(found), tuple(missed), tuple(false))


def resampled(labels: ImageLabels, image: np.ndarray, um_per_px: float) -> tuple[np.ndarray, ImageLabels]:
    """The image and its labels as if taken at um_per_px (the labels' scale being the image's estimate)."""
    f = labels.um_per_px_estimate / um_per_px
    h, w = image.shape[:2]
    img = cv2.resize(image, (round(w * f), round(h * f)), interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)

    def pt(p):
        return None if p is None else ((p[0] + 0.5) * f - 0.5, (p[1] + 0.5) * f - 0.5)

    oocytes = tuple(replace(o, polar_body=pt(o.polar_body), lookalike=pt(o.lookalike),
                            cytoplasm_centre=pt(o.cytoplasm_centre), cytoplasm_radius_px=o.cytoplasm_radius_px * f)
                    for o in labels.oocytes)
    return img, replace(labels, um_per_px_estimate=um_per_px, oocytes=oocytes)

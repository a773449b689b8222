"""The detector on the real reference images: found polar bodies and false claims, per image and scale.

    .venv/bin/python benchmarks/bench_vision_reference.py [--model FILE] [--json]

Each image of tests/data/reference-images/labels.json at its estimated scale and resampled to 0.3 and
0.7 um/px (as tests/test_vision_reference_images.py), judged by orient/vision/reference_labels.py.
three-oocytes-brightfield.png was used for tuning the detector's cytoplasm edge; four-oocytes-zona-contours.png
is the judge. "other claims" are the claims the labels say nothing about (not on a labelled polar
body, outside every labelled cytoplasm and look-alike): counted apart, not as false.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "reference-images"


def _unjudged(labels, claims: list[tuple[float, float, float]]) -> list[str]:
    """Claims the labels neither confirm nor refute: not near a labelled polar body, outside every labelled
    cytoplasm and look-alike (on a zona ring, in a perivitelline space without a polar body, on a neighbour
    cut by the image's edge). Listed so that they are seen; only a human can say what they are."""
    from orient.vision.reference_labels import FOUND_PX

    out = []
    for x, y, p in claims:
        near_pb = any(o.polar_body is not None and math.dist((x, y), o.polar_body) <= FOUND_PX for o in labels.oocytes)
        judged = any(math.dist((x, y), o.cytoplasm_centre) < o.cytoplasm_radius_px
                     or (o.lookalike is not None and math.dist((x, y), o.lookalike) <= FOUND_PX) for o in labels.oocytes)
        if not near_pb and not judged:
            out.append(f"other claim ({x:.0f}, {y:.0f}) p {p:.2f}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--no-centre", action="store_true", help="without the centre regressor (polar_body_centre)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from orient.vision.imageio import read_image
    from orient.vision.pipeline import VisionPipeline
    from orient.vision.reference_labels import judge, read_labels, resampled

    pipe = VisionPipeline(args.model, refine_polar_body_centre=not args.no_centre)
    rows = []
    for lab in read_labels(DATA / "labels.json"):
        image = read_image(DATA / lab.file)
        for s in (lab.um_per_px_estimate, 0.3, 0.7):
            img, lb = (image, lab) if s == lab.um_per_px_estimate else resampled(lab, image, s)
            claims = [(e.polar_body.x_px, e.polar_body.y_px, e.polar_body.p)
                      for e in pipe.analyze_all(img, s) if e.polar_body is not None]
            j = judge(lb, claims)
            other = _unjudged(lb, claims)
            rows.append({"image": lab.file, "um_per_px": s, "found": len(j.found), "missed": len(j.missed),
                         "false_claims": len(j.false_claims), "other_claims": len(other),
                         "details": list(j.found + j.missed + j.false_claims + tuple(other))})
            print(f"{lab.file} at {s} um/px: found {len(j.found)}, missed {len(j.missed)}, "
                  f"false claims {len(j.false_claims)}, other claims {len(other)}", file=sys.stderr)
            for d in j.missed + j.false_claims + tuple(other):
                print(f"    {d}", file=sys.stderr)
    tot = {k: sum(r[k] for r in rows) for k in ("found", "missed", "false_claims", "other_claims")}
    print(f"total: found {tot['found']}, missed {tot['missed']}, false claims {tot['false_claims']}, "
          f"other claims {tot['other_claims']}", file=sys.stderr)
    if args.json:
        print(json.dumps({"rows": rows, "total": tot}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Where the emulator's polar-body look-alikes lie on cached evaluation frames, and which of them the detector takes.

    .venv/bin/python studies/lookalike_study.py --model orient/models/polar_body_cnn.pt --eval /tmp/e50.pkl /tmp/e100.pkl

The evaluation frames are those of `studies/stage2_offline.py collect --eval` (the records must
carry the pipeline's zona and cytoplasm: `zona`, `cyto`, `scale`, `um`). For every Table-I frame
with no polar body visible, the emulator's look-alike debris (firmware_emulator's renderer, the
world's own list: this is a study of the world, not something vision may read) are placed in
working px; a look-alike is "in the band" when its centre is where the pipeline lets the detector
look (outside the cytoplasm's exclusion region) and 6-22 um inside the fitted zona's outer contour.
Printed per block: how many frames have one, how many of those the detector takes (within 3 um of
it), and the false detections that are not a look-alike. Why: it tells whether the remaining false
detections are the look-alikes themselves (which the renderer draws like polar bodies, at any
position in the dish) or something the detector could learn to reject.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from lookalikes import lookalikes_px, still_camera  # noqa: E402,F401 - the world's look-alikes (tests/lookalikes.py)
from studies.stage2_offline import best_candidates  # noqa: E402

BAND_UM = (-22.0, -6.0)   # signed distance to the zona's outer contour (inside < 0)
NEAR_UM = 3.0


def depth_um(r: dict, x: float, y: float) -> float:
    """Signed distance (um) of working point (x, y) to the fitted zona's outer contour, along the ray from its centre."""
    e = r["zona"]
    rho = float(e.radial(np.array([[x, y]]))[0])
    d = math.hypot(x - e.cx_px, y - e.cy_px)
    return (d - d / rho) / r["scale"] * r["um"] if rho > 0 else -math.inf


def study(frames: list[dict], net, threshold: float = 0.33) -> dict:
    """Per none-visible frame: its look-alikes in the band, and whether the detector took one (see module doc)."""
    rows = []
    for r, best, p in best_candidates(frames, net):
        if r["kind"] != "none_visible" or r.get("zona") is None:
            continue
        s = r["scale"]
        band = []
        for x, y, dz in lookalikes_px(r["seed"]):
            xw, yw = (x + 0.5) * s - 0.5, (y + 0.5) * s - 0.5
            excluded = r["cyto"] is not None and bool(r["cyto"].excludes(np.array([[xw, yw]]))[0])
            dep = depth_um(r, xw, yw)
            if BAND_UM[0] < dep < BAND_UM[1] and not excluded:
                off = math.hypot(xw - best["x"], yw - best["y"]) / s * r["um"] if best else math.inf
                band.append({"depth_um": round(dep, 1), "defocus_um": round(dz, 1), "from_detection_um": round(off, 1)})
        hit = p >= threshold
        rows.append({"seed": r["seed"], "p": round(p, 3), "false_detection": hit, "band": band,
                     "took_lookalike": hit and any(b["from_detection_um"] <= NEAR_UM for b in band)})
    return {"none_visible": len(rows), "with_lookalike_in_band": sum(1 for x in rows if x["band"]),
            "lookalike_taken": sum(x["took_lookalike"] for x in rows),
            "false_detections": sum(x["false_detection"] for x in rows),
            "rows": [x for x in rows if x["band"] or x["false_detection"]]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="weights file whose second stage scores the candidates (default: CNN alone)")
    ap.add_argument("--eval", nargs="+", required=True, help="cached evaluation blocks (stage2_offline.py collect --eval)")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    net = None
    if args.model:
        from orient.vision.detector import load_model

        st = load_model(args.model)[0].stage2
        net = st.net if st is not None else None
    for path in args.eval:
        res = study(pickle.load(open(path, "rb")), net)
        print(f"{path}: {res['none_visible']} frames with no polar body visible; {res['with_lookalike_in_band']} with a "
              f"look-alike in the band, {res['lookalike_taken']} of them taken; {res['false_detections']} false detections")
        for x in res["rows"]:
            print(f"  {x['seed']} p {x['p']:.2f} {'FALSE DETECTION' if x['false_detection'] else 'rejected':15s} {x['band']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

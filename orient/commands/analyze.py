"""Zona ellipse, cytoplasm, polar body and in-plane orientation of microscope images.

Each image is resampled to the vision stage's working resolution using --um-per-px (the
rig: 0.36); without it the scale is estimated from the zonae's size (about 120 um across,
orient/vision/scale.py) and reported as `um_per_px_estimated`. Every oocyte whose zona is found is
analysed; the top-level fields describe the best one (a zona with a cytoplasm inside it,
wholly in view, best supported), `oocytes` lists them all. An unreadable file gets an
`error` (printed on stderr) and the others are still analysed; the exit status is then 2.
"""

from __future__ import annotations

import argparse
import json
import sys

from orient.errors import InputError

EXAMPLE = "orient analyze frame.png other.tif --um-per-px 0.36 --json"



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="PNG, TIFF (incl. 1-bit/CCITT) or JPEG files")
    parser.add_argument("--um-per-px", type=float, default=None,
                        help="image scale in micrometres per pixel (default: estimated from the zonae, ~120 um across)")
    parser.add_argument("--model", default=None, help="polar body CNN weights (default: the shipped model)")
    parser.add_argument("--threshold", type=float, default=None, help="detection threshold (default 0.33, the paper's)")
    parser.add_argument("--json", action="store_true", help="one JSON list on stdout, one object per image")


def _calibrate(d: dict, temperature: float | None) -> dict:
    """An oocyte's dict with its polar body's p_calibrated (orient/vision/calibration.py) when the model has one."""
    pb = d.get("polar_body")
    if pb is not None and temperature:
        from orient.vision.calibration import calibrated

        d["polar_body"] = {**pb, "p_calibrated": calibrated(pb["p"], temperature)}
    return d


def _record(file: str, est, others: list, error: str | None, um_per_px: float | None = None,
            estimated: bool = False, temperature: float | None = None) -> dict:
    base = {"file": file, "um_per_px": um_per_px, "um_per_px_estimated": estimated, "zona": None, "cytoplasm": None, "polar_body": None, "orientation_deg": None,
            "orientation_oclock": None, "oocytes": [], "error": error}
    if est is not None:
        d = _calibrate(est.to_dict(), temperature)
        base.update({k: d[k] for k in ("zona", "cytoplasm", "polar_body", "orientation_deg", "orientation_oclock")})
        base["best_p"] = d["best_p"]
        base["oocytes"] = [_calibrate(o.to_dict(), temperature) for o in others]
    return base


def _human(rec: dict) -> str:
    if rec["error"]:
        return f"{rec['file']}: error: {rec['error']}"
    scale = "" if rec["um_per_px"] is None else \
        f" at {rec['um_per_px']:.3f} um/px{' (estimated from the zonae)' if rec['um_per_px_estimated'] else ''}"
    lines = [f"{rec['file']}: {len(rec['oocytes'])} oocyte(s){scale}"]
    for i, o in enumerate(rec["oocytes"]):
        z = o["zona"]
        s = (f"  [{i}] zona centre ({z['cx_px']:.1f}, {z['cy_px']:.1f}) px, a {z['a_px']:.1f} b {z['b_px']:.1f} px "
             f"({z['a_um']:.1f} x {z['b_um']:.1f} um), angle {z['angle_deg']:.1f} deg"
             f"{'' if z['in_view'] else ' (partly out of view)'}")
        c = o["cytoplasm"]
        s += "; cytoplasm " + (f"centre ({c['cx_px']:.1f}, {c['cy_px']:.1f}) px, exclusion r {c['exclusion_r_px']:.1f} px"
                               if c else "not found")
        pb = o["polar_body"]
        if pb:
            cal = f" (calibrated {pb['p_calibrated']:.2f})" if "p_calibrated" in pb else ""
            s += (f"; polar body ({pb['x_px']:.1f}, {pb['y_px']:.1f}) px, p {pb['p']:.2f}{cal}, "
                  f"{o['orientation_deg']:.1f} deg = {o['orientation_oclock']:.1f} o'clock")
        else:
            s += f"; polar body not found (best p {o['best_p']:.2f})"
        lines.append(s)
    if not rec["oocytes"]:
        lines.append("  no zona found")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from orient.vision.detector import THRESHOLD
    from orient.vision.imageio import ImageReadError, read_image
    from orient.vision.pipeline import VisionPipeline

    from orient.vision.scale import estimate_um_per_px

    if args.um_per_px is not None and not (args.um_per_px > 0):
        raise InputError(f"--um-per-px must be positive, got {args.um_per_px}")
    try:
        pipe = VisionPipeline(args.model, threshold=THRESHOLD if args.threshold is None else args.threshold)
    except Exception as exc:  # a missing, truncated or foreign weights file
        raise InputError(f"cannot load the polar body model {args.model or '(shipped)'}: {exc}") from None
    records, failed = [], 0
    for f in args.images:
        try:
            image = read_image(f)
        except ImageReadError as exc:
            failed += 1
            records.append(_record(f, None, [], str(exc)))
        else:
            if args.um_per_px is None:
                scale, ests = estimate_um_per_px(pipe, image)
            else:
                scale, ests = args.um_per_px, pipe.analyze_all(image, args.um_per_px)
            records.append(_record(f, ests[0] if ests else None, ests, None, scale, args.um_per_px is None,
                                   (pipe.meta.get("calibration") or {}).get("temperature")))
        if not args.json:
            rec = records[-1]
            print(_human(rec), file=sys.stderr if rec["error"] else sys.stdout)
    if args.json:
        json.dump(records, sys.stdout, indent=1, allow_nan=False, default=float)
        sys.stdout.write("\n")
    return 2 if failed else 0

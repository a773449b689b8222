"""Write one emulated camera frame (1296×966, 8-bit mono, 0.36 µm/px) and its ground truth.

The seed draws the oocyte (size, ellipticity, orientation), the polar body (size,
shape, texture, focus), debris and the pipette placement; a scenario file (TOML, or a
packaged name: default, soft_slippery, out_of_focus, high_ellipticity) fixes any of
them. Same seed and scenario, same frame, bit for bit.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from orient.errors import InputError

EXAMPLE = "orient render --seed 3 --scenario out_of_focus --out frame.png --truth frame.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="seed of everything the scenario leaves out (default 0)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML file, or a packaged scenario name")
    parser.add_argument("--out", metavar="FRAME.png", required=True, help="where to write the frame (PNG)")
    parser.add_argument("--truth", metavar="FILE.json", help="where to write the frame's ground truth (JSON)")
    parser.add_argument("--elevation-deg", type=float, help="polar body elevation above the focal plane (overrides)")
    parser.add_argument("--azimuth-deg", type=float, help="polar body in-plane angle, 0 = 3 o'clock, 90 = 12 o'clock")
    parser.add_argument("--style", choices=("schematic", "bench"), default="schematic",
                        help="render style: schematic (the closed loop's, default) or bench (randomised over real benches)")
    parser.add_argument("--json", action="store_true", help="print the truth as one JSON document on stdout")


def run(args: argparse.Namespace) -> int:
    from rig.emulated import ScenarioError, load_scenario_file, render_frame

    raw = None
    if args.scenario:
        try:
            raw = load_scenario_file(args.scenario)
        except ScenarioError as exc:
            raise InputError(str(exc)) from exc
    overrides = {}
    pb = {}
    if args.elevation_deg is not None:
        pb["elevation_deg"] = args.elevation_deg
    if args.azimuth_deg is not None:
        pb["azimuth_deg"] = args.azimuth_deg
    if pb:
        overrides["polar_body"] = pb
    overrides["style"] = args.style
    try:
        image, truth = render_frame(args.seed, raw, **overrides)
    except ScenarioError as exc:
        raise InputError(str(exc)) from exc
    out = Path(args.out)
    if out.suffix.lower() not in {".png", ".tif", ".tiff", ".bmp", ".pgm"}:
        raise InputError(f"--out {out}: write a lossless image (.png, .tif, .bmp, .pgm)")
    import cv2

    if not out.parent.exists():
        raise InputError(f"--out {out}: folder {out.parent} does not exist")
    if not cv2.imwrite(str(out), image):
        raise InputError(f"--out {out}: could not write the image")
    text = json.dumps(truth, indent=1, default=float)
    if args.truth:
        Path(args.truth).write_text(text + "\n")
    pbx = truth["polar_body_px"]
    where = f"at ({pbx[0]:.0f}, {pbx[1]:.0f}) px" if pbx else "not visible"
    print(
        f"orient render: seed {args.seed}, scenario {truth['scenario']}: wrote {out}"
        + (f" and {args.truth}" if args.truth else "")
        + f"; polar body {where}, {'in focus' if truth['polar_body_in_focus'] else 'out of focus'},"
        f" orientation {truth['orientation_deg']:.1f}°, elevation {truth['elevation_deg']:.1f}°",
        file=sys.stderr,
    )
    if args.json:
        print(text)
    return 0

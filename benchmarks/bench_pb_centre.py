"""Polar body centre against the camera emulator's truth, with and without the outline refinement.

    .venv/bin/python benchmarks/bench_pb_centre.py [--frames 450] [--seed 3200000] [--elevation-deg 5] [--json]

Frames: rig.emulated.render_frame(seed, scenario=oocyte o's scenario of the default experiment
(draw_design(1), o = frame index mod 15), the polar body at a random azimuth and at a random
elevation within +-`--elevation-deg` of the equator) - the experiment's bodies (5-7.5 um,
aspect 1-1.35), mostly in focus. Each frame is a fresh detection (no tracking), by
VisionPipeline without the outline and the regressor ("cnn": the CNN's rotation-averaged centre,
polar_body_refine), with the outline ("rim": polar_body_rim on top) and as shipped ("centre":
polar_body_centre first). Reported per bucket (|defocus| 0-1.5, 1.5-3, 3-4 um in focus, 4-8 um visible but not in focus; the experiment's oocyte 4
alone), in full-resolution (0.36 um) px: the error along the zona's radius and tangent
(median |.|, 90th percentile |.|, mean), the total (median, p90), the fraction of frames where
the outline was accepted, and the pipeline's time per frame (median ms).
Seeds 3_200_000 on are neither training (< 1_000_000) nor evaluation seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def frames(n: int, seed0: int, elevation_deg: float):
    """(oocyte index, frame, truth) for n seeded frames over the default experiment's 15 oocytes."""
    from orient.experiment.design import draw_design
    from rig.emulated import render_frame

    scenarios = [o.trials[0].scenario for o in draw_design(1).oocytes]
    for i in range(n):
        seed = seed0 + i
        rng = np.random.default_rng([seed, 77])
        el = float(rng.uniform(-elevation_deg, elevation_deg))
        oc = i % len(scenarios)
        frame, truth = render_frame(seed, scenario=scenarios[oc],
                                    polar_body={"elevation_deg": el, "azimuth_deg": float(rng.uniform(-180, 180))})
        yield oc, frame, truth


def radial_tangential_px(x: float, y: float, truth: dict) -> tuple[float, float]:
    """Vision - truth along the zona's outward radius and its tangent (counter-clockwise on screen), px."""
    pb, z = truth["polar_body_px"], truth["zona"]
    ux, uy = pb[0] - z["cx_px"], pb[1] - z["cy_px"]
    n = math.hypot(ux, uy) or 1.0
    ux, uy = ux / n, uy / n
    dx, dy = x - pb[0], y - pb[1]
    return dx * ux + dy * uy, dy * ux - dx * uy


def bucket(truth: dict, oocyte: int) -> list[str]:
    dz = abs(truth.get("polar_body_defocus_um", 0.0))
    out = ["in_focus"] if truth["polar_body_in_focus"] else []
    if truth["polar_body_in_focus"]:
        out.append("dz_0_1.5" if dz < 1.5 else "dz_1.5_3" if dz < 3 else "dz_3_4")
        if oocyte == 4:
            out.append("oocyte_4")
    elif dz <= 8.0:
        out.append("dz_4_8_not_in_focus")
    return out


def summarise(rows: list[tuple[float, float]]) -> dict:
    a = np.array(rows)
    if len(a) == 0:
        return {"n": 0}
    r, t = np.abs(a[:, 0]), np.abs(a[:, 1])
    tot = np.hypot(a[:, 0], a[:, 1])
    return {"n": len(a), "radial_med": float(np.median(r)), "radial_p90": float(np.percentile(r, 90)),
            "radial_mean": float(a[:, 0].mean()), "tangential_med": float(np.median(t)),
            "tangential_p90": float(np.percentile(t, 90)), "tangential_mean": float(a[:, 1].mean()),
            "total_med": float(np.median(tot)), "total_p90": float(np.percentile(tot, 90))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--seed", type=int, default=3_200_000)
    ap.add_argument("--elevation-deg", type=float, default=5.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from orient.vision.pipeline import VisionPipeline

    pipes = {"cnn": VisionPipeline(refine_polar_body_rim=False, refine_polar_body_centre=False),
             "rim": VisionPipeline(refine_polar_body_centre=False), "centre": VisionPipeline()}
    errs: dict[str, dict[str, list]] = {k: {} for k in pipes}
    ms: dict[str, list[float]] = {k: [] for k in pipes}
    moved: dict[str, list[int]] = {}
    missed: dict[str, int] = {k: 0 for k in pipes}
    for oc, frame, truth in frames(args.frames, args.seed, args.elevation_deg):
        if truth["polar_body_px"] is None:
            continue
        got = {}
        for name, pipe in pipes.items():
            pipe.reset()
            t0 = time.perf_counter()
            est = pipe.estimate(frame, truth["um_per_px"])
            ms[name].append((time.perf_counter() - t0) * 1e3)
            if est.polar_body is None:
                if truth["polar_body_in_focus"]:
                    missed[name] += 1
                continue
            got[name] = (est.polar_body.x_px, est.polar_body.y_px)
            for b in bucket(truth, oc):
                errs[name].setdefault(b, []).append(radial_tangential_px(*got[name], truth))
        if "cnn" in got and "rim" in got:
            for b in bucket(truth, oc):
                moved.setdefault(b, []).append(int(got["cnn"] != got["rim"]))
    report = {"frames": args.frames, "seed": args.seed, "elevation_deg": args.elevation_deg,
              "ms_per_frame_median": {k: float(np.median(v)) for k, v in ms.items()},
              "in_focus_missed": missed,
              "buckets": {b: {name: summarise(errs[name].get(b, [])) for name in pipes}
                          | {"rim_accepted": float(np.mean(moved.get(b, [0])))}
                          for b in ("in_focus", "dz_0_1.5", "dz_1.5_3", "dz_3_4", "oocyte_4", "dz_4_8_not_in_focus")}}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    print(f"ms/frame (median): {report['ms_per_frame_median']}  in-focus missed: {missed}")
    for b, d in report["buckets"].items():
        print(f"{b}  (outline accepted on {d['rim_accepted']:.0%})")
        for name in pipes:
            s = d[name]
            if s["n"]:
                print(f"  {name}: n {s['n']:3d}  tangential |med| {s['tangential_med']:.2f} p90 {s['tangential_p90']:.2f}"
                      f" mean {s['tangential_mean']:+.2f}  radial |med| {s['radial_med']:.2f} p90 {s['radial_p90']:.2f}"
                      f" mean {s['radial_mean']:+.2f}  total med {s['total_med']:.2f} p90 {s['total_p90']:.2f} px")


if __name__ == "__main__":
    main()

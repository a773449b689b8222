"""Geometric accuracy of VisionPipeline.estimate against the camera emulator's truth.

    .venv/bin/python benchmarks/bench_vision_accuracy.py [--frames 200] [--seed 3000000] [--json]

Each frame is `rig.emulated.render_frame(seed)`: a held oocyte (the holding pipette's
mouth aspirates it at 9 o'clock), the injection pipette placed near 3 o'clock, touching
and denting the zona on ~60 % of seeds (0.3-5 um deep), or standing off. Reported, in
um and degrees, as median / mean (bias) / 95th percentile of |error| over the frames:

- zona centre (dx, dy), semi-axes (da, db), angle (ellipticity > 0.05 only), and the
  contour: the signed radial distance of the fitted ellipse from the true one, its mean
  over the contour and its largest |value|; `contour_at_tip` is that distance where the
  injection pipette points (what the contact model turns into indentation), and
  `left_extent_dx` the error of the zona's leftmost x (the holding-tip calibration);
- polar body position (in-focus frames with a detection), and the in-plane orientation
  error (deg), also split into what the centre alone and the polar body alone cause, and
  the position error along the zona's radial / tangential directions (the tangential one is
  what turns into orientation error); the same for a 4-6 um defocus bucket
  (`*_defocus_4_6um`, bodies visible but not "in focus"; `--pb-elevation-deg 6` fills it); on
  run frames also `orientation_step_deg`, the error's change from one frame to the next
  (what the orchestrator's turn/slip detection sees as noise).

Seeds default to 3_000_000 on: neither training (< 1_000_000) nor evaluation
(1_000_000 + block * 10_000) seeds. The truth zona is the undeformed outer contour.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def _wrap_deg(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


def _radial_gap_px(fit, true, phis: np.ndarray) -> np.ndarray:
    """Signed distance (px, > 0 outside) from the true ellipse to the fit along rays from the true centre."""
    out = []
    for phi in phis:
        dx, dy = math.cos(phi), math.sin(phi)
        out.append(_ray_hit(fit, true.cx_px, true.cy_px, dx, dy) - _ray_hit(true, true.cx_px, true.cy_px, dx, dy))
    return np.array(out)


def _ray_hit(e, x0: float, y0: float, dx: float, dy: float) -> float:
    """Distance along (dx, dy) from (x0, y0) (inside e) to e's contour."""
    t = math.radians(e.angle_deg)
    c, s = math.cos(t), math.sin(t)
    px, py = x0 - e.cx_px, y0 - e.cy_px
    u0, v0 = c * px + s * py, -s * px + c * py
    du, dv = c * dx + s * dy, -s * dx + c * dy
    A = (du / e.a_px) ** 2 + (dv / e.b_px) ** 2
    B = 2 * (u0 * du / e.a_px ** 2 + v0 * dv / e.b_px ** 2)
    C = (u0 / e.a_px) ** 2 + (v0 / e.b_px) ** 2 - 1
    return (-B + math.sqrt(max(B * B - 4 * A * C, 0.0))) / (2 * A)


def _left_x(e) -> float:
    t = math.radians(e.angle_deg)
    return e.cx_px - math.hypot(e.a_px * math.cos(t), e.b_px * math.sin(t))


def still_frames(seeds: range, pb_elevation_deg: float | None = None):
    """(frame, truth) of render_frame(seed) for each seed; with `pb_elevation_deg`, the polar body
    that far above (odd seeds) / below (even seeds) the focal plane (6 deg: |defocus| ~4-6 um)."""
    from rig.emulated import render_frame

    for seed in seeds:
        if pb_elevation_deg is None:
            yield render_frame(seed)
        else:
            yield render_frame(seed, polar_body={"elevation_deg": pb_elevation_deg * (1 if seed % 2 else -1)})


def _radial_tangential_um(p, pb, te, s: float) -> tuple[float, float]:
    """Polar body error (vision - truth) along the zona's radial (outward) and tangential directions, um."""
    ux, uy = pb[0] - te.cx_px, pb[1] - te.cy_px
    n = math.hypot(ux, uy) or 1.0
    ux, uy = ux / n, uy / n
    dx, dy = p.x_px - pb[0], p.y_px - pb[1]
    return (dx * ux + dy * uy) * s, (dy * ux - dx * uy) * s


def _defocused_rows(put, est, truth, te, s: float) -> None:
    """The 4-6 um defocus bucket (not "in focus" for the truth, yet visible and detected in runs)."""
    pb = truth["polar_body_px"]
    dz = abs(truth.get("polar_body_defocus_um", 0.0))
    if pb is None or not 4.0 < dz <= 6.0:
        return
    if est.polar_body is None:
        put("pb_defocus_4_6um_missed", 1)
        return
    put("pb_defocus_4_6um_missed", 0)
    rad, tan = _radial_tangential_um(est.polar_body, pb, te, s)
    put("pb_radial_defocus_4_6um", rad)
    put("pb_tangential_defocus_4_6um", tan)
    put("orientation_deg_defocus_4_6um", _wrap_deg(est.orientation_deg - truth["orientation_deg"]))


def run_frames(seeds: list[int], keep_every: int = 1):
    """(frame, truth) of the frames closed-loop runs (`orient run --seed N`, shipped vision) saw."""
    from orient.orchestrator import run_emulated
    from orient.vision.pipeline import VisionPipeline

    out: list = []
    for seed in seeds:
        vision = VisionPipeline()

        def tap(bench, vision=vision):
            camera = bench.rig.camera
            grab = camera.grab

            def tapped():
                frame = grab()
                out.append((frame.image.copy(), frame.truth))
                return frame

            camera.grab = tapped
            return vision

        run_emulated(seed, estimator=tap)
    return out[::keep_every]


def measure(pipe, frames, track: bool = False) -> dict[str, list[float]]:
    """Per-frame errors (um, deg) of pipe.estimate on each (frame, truth); `track`: frames are a sequence."""
    from orient.vision.geometry import Ellipse
    from orient.vision.orientation import orientation_rad

    rows: dict[str, list[float]] = {}

    def put(k: str, v: float) -> None:
        rows.setdefault(k, []).append(float(v))

    phis = np.linspace(0, 2 * math.pi, 180, endpoint=False)
    prev_err = None
    for frame, truth in frames:
        s = truth["um_per_px"]
        if not track:
            pipe.reset()
        est = pipe.estimate(frame, s)
        z = truth["zona"]
        if z is None:
            continue
        te = Ellipse(z["cx_px"], z["cy_px"], z["a_px"], z["b_px"], z["angle_deg"])
        if est.zona is None:
            put("zona_missed", 1)
            continue
        e = est.zona
        put("zona_missed", 0)
        put("zona_unrefined", 0 if getattr(est, "zona_refined", False) else 1)
        put("cx", (e.cx_px - te.cx_px) * s)
        put("cy", (e.cy_px - te.cy_px) * s)
        put("centre", math.hypot(e.cx_px - te.cx_px, e.cy_px - te.cy_px) * s)
        put("a", (e.a_px - te.a_px) * s)
        put("b", (e.b_px - te.b_px) * s)
        if (te.a_px - te.b_px) / te.a_px > 0.05:
            d = (e.angle_deg - te.angle_deg + 90.0) % 180.0 - 90.0
            put("angle_deg", d)
        gap = _radial_gap_px(e, te, phis) * s
        put("contour_mean", float(gap.mean()))
        put("contour_max", float(np.abs(gap).max()))
        put("left_extent_dx", (_left_x(e) - _left_x(te)) * s)
        tip = truth["injection_tip_px"]
        phi_tip = math.atan2(tip[1] - te.cy_px, tip[0] - te.cx_px)
        put("contour_at_tip", float(_radial_gap_px(e, te, np.array([phi_tip]))[0] * s))
        if truth["indentation_um"] > 0.2:
            put("contour_at_tip_dented", float(_radial_gap_px(e, te, np.array([phi_tip]))[0] * s))
        _defocused_rows(put, est, truth, te, s)
        pb = truth["polar_body_px"]
        if pb is None or not truth["polar_body_in_focus"] or est.polar_body is None:
            prev_err = None
        if pb is None or not truth["polar_body_in_focus"]:
            continue
        if est.polar_body is None:
            put("pb_missed", 1)
            continue
        put("pb_missed", 0)
        p = est.polar_body
        put("pb_dx", (p.x_px - pb[0]) * s)
        put("pb_dy", (p.y_px - pb[1]) * s)
        put("pb", math.hypot(p.x_px - pb[0], p.y_px - pb[1]) * s)
        rad, tan = _radial_tangential_um(p, pb, te, s)
        put("pb_radial", rad)
        put("pb_tangential", tan)
        t_deg = truth["orientation_deg"]
        err = _wrap_deg(est.orientation_deg - t_deg)
        put("orientation_deg", err)
        if track and prev_err is not None:
            put("orientation_step_deg", err - prev_err)   # frame-to-frame jitter of the error
        prev_err = err
        put("orientation_from_centre_deg",
            _wrap_deg(math.degrees(orientation_rad(pb[0], pb[1], e.cx_px, e.cy_px)) - t_deg))
        put("orientation_from_pb_deg",
            _wrap_deg(math.degrees(orientation_rad(p.x_px, p.y_px, te.cx_px, te.cy_px)) - t_deg))
    return rows


def summary(rows: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    out = {}
    for k, v in rows.items():
        a = np.array(v)
        if k.endswith("missed") or k.endswith("unrefined"):
            out[k] = {"rate": float(a.mean()), "n": len(a)}
            continue
        out[k] = {"bias": float(a.mean()), "median_abs": float(np.median(np.abs(a))),
                  "p95_abs": float(np.percentile(np.abs(a), 95)), "max_abs": float(np.abs(a).max()), "n": len(a)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=3_000_000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--runs", default=None, help="comma-separated run seeds: measure on the frames of "
                    "closed-loop runs instead of stills (tracking between frames, as in a run)")
    ap.add_argument("--save", default=None, help="with --runs: save the frames and truth to this .npz")
    ap.add_argument("--load", default=None, help="measure on frames saved by --save")
    ap.add_argument("--pb-elevation-deg", type=float, default=None, help="stills: the polar body this far "
                    "above/below the focal plane (6: |defocus| 4-6 um, filling the *_defocus_4_6um rows)")
    args = ap.parse_args()
    import torch

    from orient.vision.pipeline import VisionPipeline

    torch.set_num_threads(1)
    pipe = VisionPipeline()
    if args.load or args.runs:
        if args.load:
            z = np.load(args.load, allow_pickle=True)
            frames = list(zip(z["images"], z["truths"]))
        else:
            frames = run_frames([int(x) for x in args.runs.split(",")])
            if args.save:
                np.savez_compressed(args.save, images=np.stack([f for f, _ in frames]),
                                    truths=np.array([t for _, t in frames], dtype=object))
        what = f"{len(frames)} run frames"
        res = summary(measure(pipe, frames, track=True))
    else:
        what = f"stills, seeds {args.seed}..{args.seed + args.frames - 1}"
        if args.pb_elevation_deg is not None:
            what += f", polar body at +-{args.pb_elevation_deg} deg elevation"
        res = summary(measure(pipe, still_frames(range(args.seed, args.seed + args.frames), args.pb_elevation_deg)))
    if args.json:
        json.dump(res, sys.stdout, indent=1)
        print()
        return 0
    print(f"vision accuracy vs emulator truth, {what} (um, deg)")
    for k, v in res.items():
        if "rate" in v:
            print(f"  {k:<28} rate {v['rate']:.3f}  (n={v['n']})")
        else:
            print(f"  {k:<28} bias {v['bias']:+7.3f}  median|e| {v['median_abs']:6.3f}  p95|e| {v['p95_abs']:6.3f}"
                  f"  max|e| {v['max_abs']:6.3f}  (n={v['n']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

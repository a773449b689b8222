"""`orient calibrate` against the hidden truth on emulated benches (figures printed, never asserted).

Per seed: the emulated bench with its mounting hidden (scenario `hidden_mounting`: the camera's
scale ±5 % and rotation ±3°, each manipulator's axes turned ±3°, the injection's start ±30 µm and
its approach axis ±3°), calibrated as `orient calibrate all --seed N` does (simulated clock): the
camera's scale and rotation errors, each tip's error (the holding's: its pixel, in µm; the
injection's: its origin in the bench frame) and the worst axis error of each manipulator, against
the issue's bounds (1 %, 0.5°, 2 µm, 1°).

With `--closed-loop-seeds`, each of those benches is also run (`orient run`'s emulated path, LQR,
target 12 o'clock, or each of `--targets-deg`: more runs on the same benches) three ways (`--arms`):
with the calibration measured here, with the truth written as a calibration, and with the rig
file's nominal values only.

    python -m benchmarks.bench_calibration [--seeds 1 2 ... 10] [--closed-loop-seeds 1 2 3]
        [--arms calibrated truth nominal] [--targets-deg 90 0 180 270]

On main at aedb351 and 92c6b04 (2026-12-23, `--seeds 1 ... 30 --closed-loop-seeds 1 ... 30 --arms calibrated truth`,
then the same with `--targets-deg 0 180 270`): seeds 1-30 all within the bounds (scale max 0.029 %,
rotation max 0.014°, tips max 0.80 µm, axes max 0.52°). Closed loop at the bar, 120 runs a side
(30 benches × 4 targets): calibrated 110, truth 112 (reached 115 and 118; mean cycles 4.68 and 4.57
on the three other targets); of the runs within 1° one way only, 1 calibrated and 4 truth (McNemar
p 0.38): bench 2 fails calibrated at 0° and 90° where the truth reaches. Its injection tip is the
worst along the approach axis: the calibrated tip lies behind the true one along T on 9 of benches
1-10 (mean -0.28 µm, bench 2 -0.68 µm) and on 15 of benches 11-30 (mean -0.21 µm, worst -0.80 µm),
and on benches 1-10 the error follows the emulated tip radius (0.7-1.5 µm, drawn per bench; the
calibration takes 1.0 µm), roughly 1.2 × (r - 1 µm) - 0.25 µm (read off those ten, not checked on
others). At e39b73c, seeds 1-6: calibrated 5/6, truth 6/6, nominal 0/6.

Since 1c93940 the emulator draws the glass's front on the world's touching point (the rounded tip
was centred on it, its front a radius ahead) and the calibration takes the front's rim itself (no
assumed radius; the rim found with 0.8 px of smoothing: 1.5 px pulled it 0.28 µm back round the
tip's curve on benches 1-10, 0.8 px: 0.07), and since 6dc3fb9 Y is stepped ±30 µm (15 µm read bench
29's Y 0.99° off). Injection tip along T, benches 11-30 (not tuned on): mean -0.09 µm, worst 0.34
(was -0.21, worst 0.80). `--seeds 1 ... 30 --closed-loop-seeds 1 ... 30` (2026-12-24): 30/30 within
the bounds (scale max 0.029 %, rotation max 0.014°, tips max 0.36 µm, axes max 0.26°); closed loop
at 12 o'clock, at the bar: calibrated 29/30 (bench 11 reached 1.2° off with a 0.23 µm, 0.04°
calibration; 0.7° with Y at 15 µm), truth 30/30 (at 1c93940). The same at 1ad21b1 with `--targets-deg 0 180 270`
(2026-12-24, one process per arm): reached 88/90 a side, at the bar calibrated 85, truth 88; with 12 o'clock, 120 runs
a side: reached 118 and 118, at the bar 114 and 118 (McNemar, 4 discordant, all calibrated-worse: p 0.125). Bench 2
fails at 180° and 270° both ways (12 cycles, 55-150° off); three of the four calibrated misses are bench 11 (1.2-1.4°
off; truth 0.68-0.78° on the same targets), whose in-focus reading of the polar body (refocus.py, which decides the
verdict) sits ~1.2° from the truth in both arms while the working plane's reads ~0.3° off: both arms stop within
tolerance of a biased reading, on either side of the 1° line; the fourth is past 4 µm. Cells show the true max.

With the centre regressor retrained on hard bodies (517c1e1, session 16; `/tmp` script doing what `closed_loop` does,
both arms at once beside other jobs, `--seeds 1 ... 30`, targets 90, 0, 180, 270): 30/30 within the bounds again;
reached 118 and 118 of 120, at the bar **calibrated 117, truth 118**; one run at the bar one way only (bench 13 at
180°: calibrated 0.40° but 4.08 µm, truth 0.25° and 3.84 µm; McNemar p 1.0). Bench 11 is at the bar at every target
in both arms (calibrated 0.21-0.47°, truth 0.03-0.85°); bench 2 still fails 180° and 270° both ways.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from orient.commands.calibrate import BOUNDS, calibrate_emulated, errors_against


def truth_calibration(truth: dict):
    """The hidden truth as a rig file's [calibration] (what a perfect calibration would write)."""
    from rig.config import CalibrationConfig, CameraCalibration, PipetteCalibration

    def pipette(t: dict) -> PipetteCalibration:
        return PipetteCalibration(origin_um=list(t["origin_um"]), x_axis=list(t["x_axis"]), y_axis=list(t["y_axis"]),
                                  z_axis=list(t["z_axis"]), t_axis=list(t["t_axis"]))

    cam = truth["camera"]
    return CalibrationConfig(CameraCalibration(um_per_px=cam["um_per_px"], rotation_deg=cam["rotation_deg"]),
                             pipette(truth["holding"]), pipette(truth["injection"]))


def table(seeds: list[int]) -> dict[int, tuple]:
    rows = {}
    print("| seed | scale % | rotation ° | holding tip µm | holding axes ° | injection tip µm | injection axes ° "
          "| within | wall s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for seed in seeds:
        t0 = time.perf_counter()
        cal, _, truth = calibrate_emulated(seed, "all")
        e = errors_against(cal, truth, "all")
        worst = {n: max(e[n][f"{a}_axis_deg"] for a in "xyzt") for n in ("holding", "injection")}
        rows[seed] = (cal, truth, e, worst)
        print(f"| {seed} | {e['camera']['scale_pct']:+.3f} | {e['camera']['rotation_deg']:+.3f} | "
              f"{e['holding']['tip_um']:.2f} | {worst['holding']:.2f} | {e['injection']['tip_um']:.2f} | "
              f"{worst['injection']:.2f} | {'yes' if e['within_bounds'] else 'NO'} | {time.perf_counter() - t0:.1f} |",
              flush=True)
    errs = [r[2] for r in rows.values()]
    for label, values, bound in (
            ("|scale| %", [abs(x["camera"]["scale_pct"]) for x in errs], BOUNDS["scale_pct"]),
            ("|rotation| °", [abs(x["camera"]["rotation_deg"]) for x in errs], BOUNDS["rotation_deg"]),
            ("tip µm", [x[n]["tip_um"] for x in errs for n in ("holding", "injection")], BOUNDS["tip_um"]),
            ("axis °", [r[3][n] for r in rows.values() for n in ("holding", "injection")], BOUNDS["axis_deg"])):
        print(f"{label}: median {statistics.median(values):.3f}, max {max(values):.3f} (bound {bound})")
    print(f"within all bounds: {sum(x['within_bounds'] for x in errs)}/{len(errs)} benches")
    return rows


ARMS = ("calibrated", "truth", "nominal")


def closed_loop(rows: dict[int, tuple], seeds: list[int], arms: tuple[str, ...] = ARMS,
                targets_deg: tuple[float, ...] = (90.0,)) -> None:
    from orient.orchestrator import run_emulated
    from rig.config import CalibrationConfig, RigConfig
    from rig.emulated import load_scenario_file

    print(f"\n| seed | target ° | {' | '.join(arms)} |")
    print("| --- | --- |" + " --- |" * len(arms))
    reached = dict.fromkeys(arms, 0)
    at_bar = dict.fromkeys(arms, 0)   # the orchestrator issue's bar: reached, true error < 1°, true max < 4 µm
    cycles: dict[str, list[int]] = {a: [] for a in arms}
    runs = [(seed, target) for seed in seeds for target in targets_deg]
    for seed, target in runs:
        cal, truth = rows[seed][0], rows[seed][1]
        calibrations = {"calibrated": cal, "truth": truth_calibration(truth), "nominal": CalibrationConfig()}
        cells = []
        for label in arms:
            calibration = calibrations[label]
            config = RigConfig()
            config.calibration = calibration
            s = run_emulated(seed, scenario=load_scenario_file("hidden_mounting"), controller="lqr",
                             target_rad=math.radians(target), config=config)
            cycles[label].append(int(s["cycles"]))
            reached[label] += bool(s["reached"])
            err = s.get("truth", {}).get("final_error_deg")
            worst_um = s.get("truth", {}).get("max_deformation_um")
            at_bar[label] += bool(s["reached"] and err is not None and err < 1.0
                                  and worst_um is not None and worst_um < 4.0)
            cells.append(f"{'reached' if s['reached'] else 'not'} ({s['cycles']} cycles, "
                         f"{'–' if err is None else f'{err:.1f}°'}, {'–' if worst_um is None else f'{worst_um:.2f} µm'})")
        print(f"| {seed} | {target:g} | " + " | ".join(cells) + " |", flush=True)
    print("reached: " + ", ".join(f"{a} {reached[a]}/{len(runs)}" for a in arms))
    print("at the bar: " + ", ".join(f"{a} {at_bar[a]}/{len(runs)}" for a in arms))
    print("cycles: " + ", ".join(f"{a} mean {statistics.mean(cycles[a]):.2f}, median {statistics.median(cycles[a]):g}"
                                  for a in arms))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 11)))
    parser.add_argument("--closed-loop-seeds", type=int, nargs="*", default=[])
    parser.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS),
                        help="the closed loop's calibrations to run (default: all three)")
    parser.add_argument("--targets-deg", type=float, nargs="+", default=[90.0],
                        help="the closed loop's target orientations, each run on every bench (default 90: 12 o'clock)")
    args = parser.parse_args()
    rows = table(sorted(set(args.seeds) | set(args.closed_loop_seeds)))
    if args.closed_loop_seeds:
        closed_loop(rows, args.closed_loop_seeds, tuple(args.arms), tuple(args.targets_deg))


if __name__ == "__main__":
    main()

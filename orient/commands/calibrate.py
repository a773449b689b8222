"""Calibrate the camera against the stage, and each manipulator against the bench.

`orient calibrate camera` steps the stage by known distances and tracks the dish in the image: µm per
pixel and the camera's rotation against the stage axes, with their uncertainty
(orient/camera_calibration.py). `orient calibrate pipettes` finds each pipette's tip and steps each
manipulator's axes: the tip's place in the bench frame and the bench direction of every axis
(orient/pipette_calibration.py; it uses the camera's calibration, so calibrate the camera first).
`orient calibrate all` does both in turn.

With `--rig FILE` it works on that bench (its ports and camera, on the wall clock; `orient emulate
--link-dir DIR --hidden-geometry` serves one); `--write` puts the result into FILE's [calibration]
section (the old file kept as FILE.bak), else the section is printed. Without `--rig` it calibrates
the emulated bench of `--seed` with its mounting hidden (scenario `hidden_mounting`) on the simulated
clock, keeps the section in `--calibration FILE` (read first, if there, and rewritten) and compares
with the bench's hidden truth: camera scale within 1 % and rotation within 0.5°, each tip within
2 µm, each axis within 1°.

Exit status: 0 calibrated (and, on the emulated bench, within those bounds), 1 not (something could
not be measured, or a bound was missed), 2 bad input, 3 a device failed.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from orient.errors import InputError

EXAMPLE = ("orient calibrate all --seed 3 --calibration /tmp/cal.toml --json   # or: orient calibrate camera "
           "--rig docs/rig.emulated.toml --write")

#: the issue's bounds for a calibration against the hidden truth
BOUNDS = {"scale_pct": 1.0, "rotation_deg": 0.5, "tip_um": 2.0, "axis_deg": 1.0}
HIDDEN_SCENARIO = "hidden_mounting"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("what", choices=("camera", "pipettes", "all"), help="what to calibrate")
    parser.add_argument("--rig", metavar="FILE", help="a bench's rig file (its ports and camera, wall clock)")
    parser.add_argument("--write", action="store_true", help="with --rig: write the result into FILE "
                                                             "(keeping FILE.bak); else it is printed")
    parser.add_argument("--seed", type=int, default=None, help="the emulated bench's seed (printed when drawn)")
    parser.add_argument("--scenario", metavar="FILE", default=HIDDEN_SCENARIO,
                        help=f"the emulated bench's scenario (default {HIDDEN_SCENARIO}: its mounting hidden)")
    parser.add_argument("--calibration", metavar="FILE",
                        help="emulated bench: a rig file whose [calibration] is read first and rewritten")
    parser.add_argument("--step-um", type=float, default=20.0, help="the camera calibration's stage step (µm)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON document")


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def calibrate(rig: Any, what: str, step_um: float, estimator_factory=None) -> tuple[Any, dict]:
    """Run the asked calibrations on `rig` (its config's calibration updated in place); (calibration, report)."""
    from orient.camera_calibration import CameraCalibrationSettings, calibrate_camera
    from orient.pipette_calibration import calibrate_pipettes

    rig.initialise()
    report: dict = {}
    cal = rig.config.calibration
    if what in ("camera", "all"):
        cal.camera, report["camera"] = calibrate_camera(rig, CameraCalibrationSettings(step_um=step_um), _say)
        _say(f"camera: {cal.camera.um_per_px:.5f} ± {cal.camera.um_per_px_sd:.5f} µm/px, rotation "
             f"{cal.camera.rotation_deg:+.3f} ± {cal.camera.rotation_sd_deg:.3f}°, skew {cal.camera.skew_deg:+.3f}°, "
             f"{report['camera']['patches']} patches, rms {cal.camera.rms_px:.2f} px")
    if what in ("pipettes", "all"):
        if not cal.camera.measured:
            _say("pipettes: the camera is not calibrated: its nominal scale and rotation are used "
                 "(run `orient calibrate camera` first)")
        if estimator_factory is None:
            from orient.vision.pipeline import VisionPipeline

            estimator_factory = VisionPipeline
        pipettes, report["pipettes"] = calibrate_pipettes(rig, estimator_factory(), progress=_say)
        cal.holding, cal.injection = pipettes["holding"], pipettes["injection"]
    rig.config.calibration = cal
    return cal, report


def _angle_deg(a: list[float], b: list[float]) -> float:
    dot = sum(x * y for x, y in zip(a, b))
    na, nb = math.sqrt(sum(x * x for x in a)), math.sqrt(sum(y * y for y in b))
    return math.degrees(math.acos(max(-1.0, min(1.0, dot / (na * nb)))))


def errors_against(cal: Any, truth: dict, what: str) -> dict:
    """The calibration's errors against the hidden truth, and whether each is within BOUNDS."""
    out: dict = {}
    if what in ("camera", "all"):
        t = truth["camera"]
        out["camera"] = {"scale_pct": 100.0 * (cal.camera.um_per_px / t["um_per_px"] - 1.0),
                         "rotation_deg": cal.camera.rotation_deg - t["rotation_deg"]}
    if what in ("pipettes", "all"):
        for name in ("holding", "injection"):
            p, t = getattr(cal, name), truth[name]
            if name == "holding":  # its tip is the bench origin: its pixel is what is measured
                tip_um = math.dist(p.tip_px, t["tip_px"]) * truth["camera"]["um_per_px"]
            else:
                tip_um = math.dist(p.origin_um[:2], t["origin_um"][:2])
            out[name] = {"tip_um": tip_um, **{f"{a}_axis_deg": _angle_deg(getattr(p, f"{a}_axis"), t[f"{a}_axis"])
                                              for a in "xyzt"}}
    within = True
    for part in out.values():
        for key, value in part.items():
            bound = BOUNDS["axis_deg"] if key.endswith("_axis_deg") else BOUNDS[key]
            within &= abs(value) <= bound
    out["within_bounds"] = bool(within)
    return out


def _emulated(args: argparse.Namespace) -> tuple[Any, dict, dict]:
    from rig.config import ConfigError, load_rig_config
    from rig.emulated import load_scenario_file

    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed {args.seed}: a seed is a whole number >= 0")
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    _say(f"seed {seed}")
    try:
        scenario = load_scenario_file(args.scenario)
    except (OSError, ValueError) as exc:
        raise InputError(f"--scenario {args.scenario}: {exc}") from exc
    previous = None
    if args.calibration is not None and Path(args.calibration).exists():
        try:
            previous = load_rig_config(args.calibration).calibration
        except ConfigError as exc:
            raise InputError(f"--calibration {args.calibration}: {exc}") from exc
    return calibrate_emulated(seed, args.what, scenario, args.step_um, previous)


def calibrate_emulated(seed: int, what: str, scenario: Any = HIDDEN_SCENARIO, step_um: float = 20.0,
                       previous: Any = None) -> tuple[Any, dict, dict]:
    """Calibrate the emulated bench of `seed` (simulated clock), starting from the `previous` calibration
    (a `rig.config.CalibrationConfig`, e.g. the camera's before the pipettes); (calibration, report, truth)."""
    from rig.emulated import hidden_geometry, load_scenario_file, open_emulated_rig
    from rig.rig import config_frames

    if isinstance(scenario, str):
        scenario = load_scenario_file(scenario)
    with open_emulated_rig(seed, scenario) as bench:
        if previous is not None:
            bench.rig.config.calibration = previous
            bench.rig.frames.update(config_frames(bench.rig.config))
        cal, report = calibrate(bench.rig, what, step_um)
        truth = hidden_geometry(bench.scenario)
    truth["holding"]["tip_px"] = truth["camera"]["holding_tip_px"]
    report["seed"] = seed
    return cal, report, truth


def run(args: argparse.Namespace) -> int:
    from orient.camera_calibration import CalibrationError
    from rig.config import ConfigError, calibration_toml, load_rig_config, write_calibration

    if args.write and args.rig is None:
        raise InputError("--write writes into the --rig FILE; on the emulated bench give --calibration FILE")
    if not args.step_um > 0:
        raise InputError(f"--step-um {args.step_um}: a step is > 0 µm")
    truth = None
    try:
        if args.rig is not None:
            from rig.rig import open_rig

            try:
                config = load_rig_config(args.rig)
            except ConfigError as exc:
                raise InputError(str(exc)) from exc
            rig = open_rig(config)
            try:
                cal, report = calibrate(rig, args.what, args.step_um)
            finally:
                rig.close()
        else:
            cal, report, truth = _emulated(args)
    except CalibrationError as exc:
        _say(f"orient calibrate: {exc}")
        if args.json:
            print(json.dumps({"what": args.what, "calibrated": False, "error": str(exc)}))
        return 1
    section = calibration_toml(cal)
    written = None
    if args.rig is not None and args.write:
        backup = write_calibration(args.rig, cal)
        written = args.rig
        _say(f"written into {args.rig} (the old file is {backup})")
    elif args.calibration is not None:
        path = Path(args.calibration)
        if not path.exists():
            path.write_text("# the emulated bench's calibration (orient calibrate)\n")
        write_calibration(path, cal)
        written = str(path)
        _say(f"written into {path}")
    else:
        _say(section.rstrip())
    result: dict = {"what": args.what, "calibrated": True, "rig": args.rig, "written": written,
                    "calibration": {k: asdict(getattr(cal, k)) for k in ("camera", "holding", "injection")},
                    "report": report}
    status = 0
    if truth is not None:
        result["seed"] = report["seed"]
        result["truth"] = truth
        result["errors"] = errors_against(cal, truth, args.what)
        _tell_errors(result["errors"])
        status = 0 if result["errors"]["within_bounds"] else 1
    if args.json:
        print(json.dumps(result, default=str))
    return status


def _tell_errors(errors: dict) -> None:
    parts = []
    if "camera" in errors:
        c = errors["camera"]
        parts.append(f"camera scale {c['scale_pct']:+.3f} %, rotation {c['rotation_deg']:+.3f}°")
    for name in ("holding", "injection"):
        if name in errors:
            e = errors[name]
            axes = ", ".join(f"{a.upper()} {e[f'{a}_axis_deg']:.2f}°" for a in "xyzt")
            parts.append(f"{name} tip {e['tip_um']:.2f} µm, axes {axes}")
    verdict = "within" if errors["within_bounds"] else "NOT within"
    _say("against the hidden truth: " + "; ".join(parts) + f" ({verdict} the bounds)")

"""Orient one oocyte's polar body to the target, on the emulated bench by default.

The orchestrator (orient/orchestrator) drives the rig: aspirate, detect, out-of-plane
search if the polar body is not in focus, in-plane cycles under the chosen controller
until the target is reached. `--json` prints the run summary as one document on stdout;
the seed and human text go to stderr, live progress too when stderr is a terminal.
Exit status: 0 reached, 1 not reached, 2 bad input, 3 a fault (device, refused command,
vision) ended the run, 130 / 143 SIGINT / SIGTERM stopped it (orient/recording/signals.py:
the tip retracted, the suction held, the summary printed with `fault` naming the signal).
`--faults FILE` injects the emulators' faults (the tables of `orient emulate --faults`).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import re
import sys

from orient.commands.fault_file import load_faults
from orient.errors import InputError

EXAMPLE = "orient run --seed 7 --target 12 --controller lqr --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=None, help="seed of the emulated oocyte (printed when drawn)")
    parser.add_argument("--scenario", metavar="FILE", help="scenario TOML for the emulated bench")
    parser.add_argument("--target", default="12",
                        help="target orientation: o'clock as a whole number 1..12 (or '3h', '12oclock'), "
                             "otherwise degrees counter-clockwise from 3 o'clock ('45', '6deg'); default 12")
    parser.add_argument("--controller", choices=("lqr", "pid", "none"), default="lqr")
    parser.add_argument("--rig", metavar="FILE", help="a real bench's rig configuration (wall clock)")
    parser.add_argument("--calibration", metavar="FILE",
                        help="emulated bench: use this rig file's [calibration] (as `orient calibrate` wrote it), "
                             "e.g. with --scenario hidden_mounting")
    parser.add_argument("--faults", metavar="FILE",
                        help="fault tables as for `orient emulate --faults` (a TOML table per device: latency_s, "
                             "drop_prob, corrupt_prob, error_replies, stall_moves, disconnect_at_s, silent_at_s); recorded")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON document")
    add_settings_arguments(parser)
    from orient.recording.cli import add_record_arguments  # --record FILE / --no-record (issue 7)

    add_record_arguments(parser)


def parse_target_rad(text: str) -> float:
    """'12' / '3h' / '6oclock' → o'clock; '45' / '6deg' → degrees. Radians, counter-clockwise from 3 o'clock."""
    t = text.strip().lower().replace("’", "'")
    m = re.fullmatch(r"([-+]?\d+(?:\.\d*)?)\s*(deg|°|h|o'?clock)?", t)
    if not m:
        raise InputError(f"--target {text!r}: give degrees (e.g. 45, 6deg) or o'clock (e.g. 12, 3h)")
    value, unit = float(m.group(1)), m.group(2)
    oclock = unit in ("h", "oclock", "o'clock") or (unit is None and value.is_integer() and 1 <= value <= 12)
    if oclock:
        if not 0 < value <= 12:
            raise InputError(f"--target {text!r}: o'clock must be in (0, 12]")
        deg = (3.0 - value) * 30.0
    else:
        deg = value
    if not math.isfinite(deg):
        raise InputError(f"--target {text!r}: not a finite angle")
    return math.radians(math.remainder(deg, 360.0))


def _progress():
    if not sys.stderr.isatty():
        return None
    try:
        from rich.console import Console
    except ImportError:  # pragma: no cover
        return None
    console = Console(stderr=True)

    def on_state(state, ctx):
        err = "–" if ctx.state.last_error_rad is None else f"{math.degrees(ctx.state.last_error_rad):+.1f}°"
        console.print(f"[bold]{state:20s}[/] t={ctx.clock.now():7.2f} s  cycles={ctx.state.cycles}  "
                      f"steps={ctx.state.steps}  "
                      f"error={err}")

    return on_state


def check_scenario(path: str, seed: int) -> None:
    """`--scenario FILE` (or a packaged scenario's name) reads and draws, else bad input naming it."""
    from rig.emulated import draw_scenario, load_scenario_file

    try:
        draw_scenario(load_scenario_file(path), seed)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--scenario {path}: {exc}") from exc


def emulated_inputs(args: argparse.Namespace) -> tuple[int, dict | None]:
    """The seed (drawn and printed when not given) and the fault tables, each checked before the bench starts."""
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed {args.seed}: a seed is a whole number >= 0")
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**31)
    print(f"seed {seed}", file=sys.stderr)
    if args.scenario is not None:
        check_scenario(args.scenario, seed)
    return seed, (load_faults(args.faults) if args.faults is not None else None)


def add_settings_arguments(parser: argparse.ArgumentParser) -> None:
    """--settings FILE and --set SECTION.NAME=VALUE: a run's settings as data (orient run, orient experiment)."""
    parser.add_argument("--settings", metavar="FILE", help="the run's settings from a TOML file of [section] tables "
                                                          "(orient/orchestrator/settings.py)")
    parser.add_argument("--set", metavar="SECTION.NAME=VALUE", action="append", default=[], dest="set_values",
                        help="one setting, e.g. --set search.gain=2.0 (after --settings; repeatable)")


def run_settings(args: argparse.Namespace):
    """The run's settings: the shipped ones, `--settings FILE` over them, then each `--set`."""
    from orient.orchestrator.settings import RunSettings, SettingsError

    try:
        base = RunSettings.from_toml(args.settings) if args.settings else RunSettings()
        return base.with_overrides(args.set_values)
    except SettingsError as exc:
        raise InputError(f"--settings/--set: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    target = parse_target_rad(args.target)
    settings = run_settings(args)
    from orient.recording.cli import recording_entry_points
    from orient.recording.signals import StopSignals
    from rig.errors import RunInterrupted

    run_emulated, run_on_rig = recording_entry_points(args)  # recorded unless --no-record (issue 7)
    if args.rig is not None and args.calibration is not None:
        raise InputError(f"--calibration {args.calibration}: with --rig the rig file's own [calibration] is used")
    if args.rig is not None and args.faults is not None:
        raise InputError(f"--faults {args.faults}: faults are injected on the emulated bench only, not with --rig")
    with StopSignals() as stop:   # SIGINT/SIGTERM: safe stop, session closed as interrupted (issue 24)
        try:
            summary = _run(args, target, settings, run_emulated, run_on_rig, stop)
        except RunInterrupted as exc:
            print(f"orient run: aborted by a second {exc.signal_name} during the safe stop: the rig may not be in "
                  "its safe state (the recording says so)", file=sys.stderr)
            return stop.status or 130
        stop.finished()   # from here a signal is only noted: the summary is still printed
        if stop.first is not None:
            summary["interrupted"] = stop.first
        if args.json:
            print(json.dumps(summary, indent=2))
        _tell(summary)
    if stop.status is not None:
        return stop.status
    if summary["fault"] is not None:
        return 3
    return 0 if summary["reached"] else 1


def _run(args: argparse.Namespace, target: float, settings, run_emulated, run_on_rig, stop) -> dict:
    """One run on a real rig (`--rig`) or the emulated bench, with `stop` among its observers."""
    if args.rig is not None:
        from rig.config import ConfigError, load_rig_config
        from rig.rig import open_rig

        try:
            config = load_rig_config(args.rig)
        except (OSError, ConfigError, ValueError) as exc:
            raise InputError(f"--rig {args.rig}: {exc}") from exc
        refusal = config.calibration.refusal(args.rig)
        if refusal is not None:
            raise InputError(refusal)
        try:
            rig = open_rig(config)
        except (ConfigError, ValueError) as exc:   # an unknown camera backend, a port left 'emulated'
            raise InputError(f"--rig {args.rig}: {exc}") from exc
        try:
            return run_on_rig(rig, controller=args.controller, target_rad=target, seed=args.seed,
                              settings=settings, on_state=_progress(), observers=[stop])
        finally:
            rig.close()
    seed, faults = emulated_inputs(args)
    extra = {} if args.calibration is None else {"config": calibrated_config(args.calibration)}
    return run_emulated(seed, scenario=args.scenario, controller=args.controller, target_rad=target,
                        faults=faults, settings=settings, on_state=_progress(), observers=[stop], **extra)


def calibrated_config(path: str):
    """The emulated bench's rig configuration with the [calibration] of the rig file at `path`."""
    from rig.config import ConfigError, RigConfig, load_rig_config

    try:
        calibration = load_rig_config(path).calibration
    except (OSError, ConfigError, ValueError) as exc:
        raise InputError(f"--calibration {path}: {exc}") from exc
    config = RigConfig()
    config.calibration = calibration
    return config


def _tell(s: dict) -> None:
    def f(v, fmt="{:.2f}"):
        return "–" if v is None else fmt.format(v)

    lines = [
        f"{'reached' if s['reached'] else 'NOT reached'} target {s['target_deg']:.1f}° with {s['controller']}"
        f" in {s['cycles']} cycle(s), {s['steps']} step(s), {s['sim_time_s']:.2f} s bench time"
        f" ({s['wall_time_s']:.1f} s wall, {f(s.get('realtime_factor'), '{:.1f}')}× real time)",
        f"final error (vision) {f(s['final_error_deg'])}°, max d' {f(s['max_deformation_um'])} µm, "
        f"total d' {f(s['total_deformation_um'])} µm",
    ]
    from orient.orchestrator.summary import time_by_state_text

    by_state = time_by_state_text(s.get("bench_time_by_state_s"), " s")
    if by_state:
        lines.append(f"bench time by state: {by_state}")
    if s.get("truth"):
        t = s["truth"]
        lines.append(f"truth: final error {f(t['final_error_deg'])}°, max deformation {f(t['max_deformation_um'])} µm, "
                     f"total {f(t['total_deformation_um'])} µm, hold {t['hold']}")
    if s.get("time_to_zero_error_s") is not None:
        z = s["total_deformation_to_zero_error_um"]
        lines.append(f"slip overcome (error first 0) after {s['time_to_zero_error_s']:.2f} s, deformation until then "
                     f"{f(z['commanded'], '{:.1f}')} µm commanded, {f(z['truth'], '{:.1f}')} µm true")
    if s.get("estimated_young_modulus_kpa") is not None:
        truth = s.get("truth") or {}
        beside = f" (bench: {f(truth.get('young_modulus_kpa'), '{:.1f}')} kPa)" if truth.get("young_modulus_kpa") else ""
        lines.append(f"mechanics estimate after {s['estimated_readings']} reading(s): E {s['estimated_young_modulus_kpa']:.1f} ± "
                     f"{s['estimated_young_modulus_kpa_sd']:.1f} kPa{beside}, μI {s['estimated_mu_injection']:.3f} ± "
                     f"{s['estimated_mu_injection_sd']:.3f}, μH {s['estimated_mu_holding']:.3f} ± {s['estimated_mu_holding_sd']:.3f}")
    if s.get("slipping", {}).get("slipped"):
        sl = s["slipping"]
        lines.append(f"the pipette slipped on {sl['slip_steps']} step(s) ({sl['slipping_cycles']} cycle(s) given up)")
    if s.get("not_reached_reason"):
        lines.append(f"not reached: {s['not_reached_reason']}")
    if s["fault"]:
        lines.append(f"fault: {s['fault']}")
    print("\n".join(lines), file=sys.stderr)

"""The LQR gains K = (kp, kd) for cost weights w1 (orientation) and w2 (deformation).

Solves eq. (16) with python-control's `lqr` on the lumped plant of eq. (12) and
prints K beside the paper's (kp = 0.077, kd = 0.0091, read per degree), the
closed-loop poles, and a small sweep showing how K moves with w1 and w2:
kp = √(w1/w2) exactly; kd grows with w1/w2 too, more slowly.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from orient.control.lqr import LqrGains, lqr_gains
from orient.errors import InputError
from orient.model.plant import LumpedPlant
from orient.parameters import DEFAULT, PAPER_KD_UM2_S_PER_DEG, PAPER_KP_UM2_PER_DEG

EXAMPLE = "orient gains --w1 20 --w2 1 --json"

# multiples of the chosen w1 (w2 fixed); K depends only on w1/w2 (scaling both changes nothing)
SWEEP_FACTORS = (0.1, 0.3, 1.0, 3.0, 10.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--w1", type=float, default=DEFAULT.lqr.w1,
                        help=f"weight on the orientation state [e, ė] (default {DEFAULT.lqr.w1})")
    parser.add_argument("--w2", type=float, default=DEFAULT.lqr.w2,
                        help=f"weight on the deformation input u = d'² − d² (default {DEFAULT.lqr.w2})")
    parser.add_argument("--lag-s", type=float, default=DEFAULT.plant.lag_time_constant_s,
                        help="lumped plant lag τ = I/D in s (default: one camera frame)")
    parser.add_argument("--rate-gain", type=float, default=DEFAULT.plant.rate_gain_rad_s_per_um2,
                        help="lumped plant gain g = S/D in rad/s per µm² of extra d²")
    parser.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def _row(g: LqrGains) -> dict:
    return {
        "w1": g.w1, "w2": g.w2,
        "kp_um2_per_rad": g.kp_um2_per_rad, "kd_um2_s_per_rad": g.kd_um2_s_per_rad,
        "kp_um2_per_deg": g.kp_um2_per_deg, "kd_um2_s_per_deg": g.kd_um2_s_per_deg,
        "closed_loop_poles": [[p.real, p.imag] for p in g.closed_loop_poles],
        "stable": g.stable,
    }


def run(args: argparse.Namespace) -> int:
    try:
        plant = LumpedPlant(args.lag_s, args.rate_gain)
    except ValueError as exc:
        raise InputError(f"--lag-s/--rate-gain: {exc}") from exc
    for name in ("w1", "w2"):
        value = getattr(args, name)
        if not (math.isfinite(value) and 0.0 < value <= 1e9):
            raise InputError(f"--{name} = {value!r} must be in (0, 1e9]")
    gains = lqr_gains(plant, args.w1, args.w2)
    sweep = [lqr_gains(plant, args.w1 * r, args.w2) for r in SWEEP_FACTORS]
    doc = {
        "gains": _row(gains),
        "plant": {"lag_time_constant_s": plant.lag_time_constant_s,
                  "rate_gain_rad_s_per_um2": plant.rate_gain_rad_s_per_um2,
                  "A": plant.A.tolist(), "B": plant.B.tolist()},
        "paper": {"kp_um2_per_deg": PAPER_KP_UM2_PER_DEG, "kd_um2_s_per_deg": PAPER_KD_UM2_S_PER_DEG},
        "update": "d' = sqrt(d^2 + kp*e + kd*de/dt), e = accumulated lag theta_d - theta (rad)",
        "sweep": [_row(g) for g in sweep],
        "note": "K depends only on w1/w2; kp = sqrt(w1/w2)",
    }
    if args.json:
        print(json.dumps(doc))
        return 0
    out = sys.stderr   # human text goes to stderr (design/cli.md)
    print(f"plant: tau = {plant.lag_time_constant_s:.4g} s, g = {plant.rate_gain_rad_s_per_um2:.4g} rad/s per µm²",
          file=out)
    print(f"w1 = {gains.w1:g}, w2 = {gains.w2:g}:", file=out)
    print(f"  kp = {gains.kp_um2_per_rad:.4g} µm²/rad = {gains.kp_um2_per_deg:.4g} µm²/deg"
          f"   (paper {PAPER_KP_UM2_PER_DEG})", file=out)
    print(f"  kd = {gains.kd_um2_s_per_rad:.4g} µm²·s/rad = {gains.kd_um2_s_per_deg:.4g} µm²·s/deg"
          f"   (paper {PAPER_KD_UM2_S_PER_DEG})", file=out)
    poles = ", ".join(f"{p.real:.4g}" + (f"{p.imag:+.4g}j" if p.imag else "") for p in gains.closed_loop_poles)
    print(f"  closed-loop poles: {poles} ({'stable' if gains.stable else 'UNSTABLE'})", file=out)
    print("\nhow K moves (kp per deg, kd per deg/s):", file=out)
    print(f"  {'w1':>10} {'w2':>10} {'kp':>10} {'kd':>10}", file=out)
    for g in sweep:
        mark = "  <- chosen" if g.w1 == gains.w1 else ""
        print(f"  {g.w1:10.4g} {g.w2:10.4g} {g.kp_um2_per_deg:10.4g} {g.kd_um2_s_per_deg:10.4g}{mark}", file=out)
    print("\nK depends only on w1/w2: kp = sqrt(w1/w2) exactly, kd grows faster than kp.\n"
          "Larger w1/w2: the slip is overcome sooner, at the price of more deformation.", file=out)
    return 0

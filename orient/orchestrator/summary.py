"""The run summary (`orient run` text and `--json`), from a finished `RunContext`.

Keys: reached, fault (null or reason), final_error_deg (as the controller measured it:
|target − vision's last orientation|), max_deformation_um and total_deformation_um (the
commanded indentations d', their maximum and their sum over the orientation steps),
cycles, sim_time_s, wall_time_s, realtime_factor (simulated s per wall s: > 1 is faster
than real time), seed, controller, tip_path; on the emulated bench also
`truth` (final_error_deg, max_deformation_um, total_deformation_um from the hidden bench,
sampled after each step: for evaluation only, the run never reads it).
"""

from __future__ import annotations

import math
from typing import Any

from .steps import RunContext, wrap


def summarise(ctx: RunContext, *, seed: int | None, controller: str, sim_time_s: float, wall_time_s: float,
              final_truth: dict | None = None) -> dict[str, Any]:
    err = None if ctx.last_error_rad is None else abs(math.degrees(ctx.last_error_rad))
    summary: dict[str, Any] = {
        "reached": bool(ctx.reached and ctx.fault is None),
        "fault": ctx.fault,
        "final_error_deg": err,
        "max_deformation_um": max(ctx.commanded_um, default=0.0),
        "total_deformation_um": float(sum(ctx.commanded_um)),
        "cycles": ctx.cycles,
        "steps": ctx.steps,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "realtime_factor": sim_time_s / wall_time_s if wall_time_s > 0 else None,
        "seed": seed,
        "controller": controller,
        "target_deg": math.degrees(ctx.target_rad),
        "suction_pa": ctx.suction_pa,
        "states": ctx.states,
        "fault_cleanup": ctx.fault_cleanup,
        "observer_errors": ctx.observer_errors,
        "tip_path": ctx.tip_path,
    }
    if final_truth is not None:
        samples = [*ctx.truth_samples, final_truth]
        indents = [float(s.get("indentation_um", 0.0)) for s in samples]
        summary["truth"] = {
            "final_error_deg": abs(math.degrees(wrap(ctx.target_rad - math.radians(final_truth["orientation_deg"])))),
            "final_orientation_deg": final_truth["orientation_deg"],
            "elevation_deg": final_truth.get("elevation_deg"),
            "max_deformation_um": max(float(final_truth.get("max_indentation_um", 0.0)), max(indents, default=0.0)),
            "total_deformation_um": float(sum(indents)),
            "hold": final_truth.get("hold"),
            "damaged": final_truth.get("damaged"),
        }
    return summary

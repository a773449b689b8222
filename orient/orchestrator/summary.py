"""The run summary (`orient run` text and `--json`), from a finished `RunContext`.

Keys: reached, fault (null or reason), final_error_deg (as the controller measured it:
|target − vision's last orientation|), max_deformation_um and total_deformation_um (the
commanded indentations d', their maximum and their sum over the orientation steps),
cycles, sim_time_s, wall_time_s, realtime_factor (simulated s per wall s: > 1 is faster
than real time), seed, controller, tip_path; on the emulated bench also
`truth` (final_error_deg, max_deformation_um, total_deformation_um from the hidden bench,
sampled after each step: for evaluation only, the run never reads it).
Also: outcome (reached / not_reached / fault), not_reached_reason (e.g. "the pipette slips:
..."), slipping {slipped, slip_steps, slipping_cycles, cycles_without_turn, note},
time_to_zero_error_s and total_deformation_to_zero_error_um {commanded, truth} (from the
first push to the first step that kept up with Δθd: the paper's "until the error reaches
0"), steps_to_zero_error, gains, depth_bounded {steps, max_um} (steps whose tip was pulled out to
d' + slack inside the zona as vision sees it: the plan's contour had the tip deeper, see cycle.within_seen_zona),
polar_body_dropouts (frames that missed the polar body and were
grabbed again, `steps.observe_polar_body`), glitch_frames (in-plane frames whose polar body sat
more than `cycle.glitch_back_rad` behind the last one: not given to the controller, cycle.py), false_polar_bodies {count, note} (readings rejected because
they did not turn with the zona's axis, turn_check.py), refocus_offsets_um (where each settled
final check found the polar body sharpest, µm from the working plane; empty without a focus drive,
refocus.py), searches {count, time_s, resweeps} (the run's out-of-plane searches, their simulated time and
second sweeps: kept in each experiment record), focus_search (what the focus sweep before the first out-of-plane search found: its
z_pb/x_pb and the way it put first; None when none ran, focus_search.py), search_surface_checks (each
search cycle's look at the zona's surface at the tip's height: where, the bounds before and after,
surface_focus.py), bench_time_by_state_s (bench seconds spent in each state, summed over its entries: where an
orientation's time goes).
"""

from __future__ import annotations

import math
from typing import Any

from .context import RunContext, wrap
from .observer import jsonable


def cycle_result(ctx: RunContext, event: str, started_s: float, first_step: int) -> dict[str, Any]:
    """What one in-plane cycle did (`on_cycle`): its number, the event it ended with, its direction, steps and
    commanded d' (from `first_step` in `commanded_um`), the remaining angle as last seen, the d'/d learnt."""
    d = ctx.state.commanded_um[first_step:]
    rest = ctx.state.last_error_rad
    return {"cycle": ctx.state.cycles, "event": event, "direction": ctx.state.direction,
            "duration_s": ctx.clock.now() - started_s, "steps": len(d),
            "max_d_prime_um": max(d, default=0.0), "total_d_prime_um": float(sum(d)),
            "remaining_deg": None if rest is None else math.degrees(rest),
            "indentation_gain": ctx.state.slip.indentation_gain, "slip_steps": ctx.state.slip.slip_steps,
            "settle_checks": ctx.state.slip.settle_checks}


def search_result(ctx: RunContext, event: str | None, started_s: float, fault: str | None = None) -> dict[str, Any]:
    """What one out-of-plane search did (`on_search`): "found" or its fault, its time, the run's searches' time."""
    return {"event": event, "fault": fault, "duration_s": ctx.clock.now() - started_s,
            "searches_time_s": ctx.state.search.time_s, "found_way": ctx.state.search.found_way,
            "resweeps": len(ctx.state.search.resweep_results)}


def result_payload(summary: dict[str, Any]) -> dict[str, Any]:
    """The run's summary for `on_result`: JSON types, without the tip path (the decisions carry it)."""
    return jsonable({k: v for k, v in summary.items() if k != "tip_path"})


def slipping(ctx: RunContext) -> dict[str, Any]:
    """Whether, and how much, the pipette slipped (steps where the oocyte did not turn)."""
    return {"slipped": ctx.state.slip.slip_steps > 0, "slip_steps": ctx.state.slip.slip_steps, "slipping_cycles": ctx.state.slip.slip_cycles,
            "cycles_without_turn": ctx.state.slip.cycles_without_turn, "note": ctx.state.slip.slip_note}


def gains(ctx: RunContext) -> dict[str, Any]:
    """The controller's gains as run (LQR per rad and per degree, PID per rad) and the indentation ceiling."""
    c = ctx.controller
    out: dict[str, Any] = {"ceiling_um": ctx.params.limits.ceiling_um}
    g = getattr(c, "gains", None)
    if g is not None and hasattr(g, "kp_um2_per_rad"):
        out |= {"kp_um2_per_rad": g.kp_um2_per_rad, "kd_um2_s_per_rad": g.kd_um2_s_per_rad,
                "kp_um2_per_deg": g.kp_um2_per_deg, "kd_um2_s_per_deg": g.kd_um2_s_per_deg, "w1": g.w1, "w2": g.w2}
    elif g is not None and hasattr(g, "kp_um_per_rad"):
        out |= {"kp_um_per_rad": g.kp_um_per_rad, "ki_um_per_rad_s": g.ki_um_per_rad_s,
                "kd_um_s_per_rad": g.kd_um_s_per_rad}
    return out


def mechanics(ctx: RunContext) -> dict[str, Any]:
    """The estimate of the oocyte's E, μI, μH with their sds (None without one: `none`, or no in-plane cycle), the
    readings over the run (`mechanics_history`) and the suction the run lowered by (orient/mechanics/)."""
    m = ctx.state.mechanics
    est = m.estimator.estimate().as_summary() if m.estimator is not None else {
        k: None for k in ("estimated_young_modulus_kpa", "estimated_young_modulus_kpa_sd", "estimated_mu_injection",
                          "estimated_mu_injection_sd", "estimated_mu_holding", "estimated_mu_holding_sd",
                          "estimated_readings")}
    return {**est, "mechanics_history": list(m.estimator.history) if m.estimator is not None else [],
            "suction_lowered_by_pa": None if m.suction is None else m.suction.dropped_pa,
            "suction_topped_up_pa": None if m.suction is None else m.suction.topped_up_pa}


def bench_now_s(ctx: RunContext) -> float | None:
    """The rig's clock now (bench seconds), or None for a rig without one."""
    clock = getattr(ctx.rig, "clock", None)
    return None if clock is None else float(clock.now())


def bench_time_by_state(ctx: RunContext) -> dict[str, float]:
    """Bench seconds spent in each state (summed over its entries, until the next state's entry or now): where an
    orientation's time goes (issue 19). Empty for a rig without a clock."""
    entered, now = ctx.state.state_entered_s, bench_now_s(ctx)
    if now is None or len(entered) != len(ctx.state.states) or any(t is None for t in entered):
        return {}
    out: dict[str, float] = {}
    for name, t0, t1 in zip(ctx.state.states, entered, [*entered[1:], now]):
        out[name] = out.get(name, 0.0) + max(0.0, t1 - t0)
    return out


def time_by_state_text(seconds: dict[str, float] | None, unit: str = "") -> str:
    """'in_plane_cycle 5.1, out_of_plane_search 3.2, ...' (each followed by `unit`): the states that took time
    (0.05 s or more), longest first; empty when none did."""
    items = sorted(((v, k) for k, v in (seconds or {}).items() if v >= 0.05), reverse=True)
    return ", ".join(f"{k} {v:.1f}{unit}" for v, k in items)


def summarise(ctx: RunContext, *, seed: int | None, controller: str, sim_time_s: float, wall_time_s: float,
              final_truth: dict | None = None) -> dict[str, Any]:
    err = None if ctx.state.last_error_rad is None else abs(math.degrees(ctx.state.last_error_rad))
    summary: dict[str, Any] = {
        "reached": bool(ctx.state.reached and ctx.state.fault is None),
        "fault": ctx.state.fault,
        "final_error_deg": err,
        "max_deformation_um": max(ctx.state.commanded_um, default=0.0),
        "total_deformation_um": float(sum(ctx.state.commanded_um)),
        "cycles": ctx.state.cycles,
        "steps": ctx.state.steps,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "realtime_factor": sim_time_s / wall_time_s if wall_time_s > 0 else None,
        "seed": seed,
        "controller": controller,
        "target_deg": math.degrees(ctx.target_rad),
        "suction_pa": ctx.state.suction_pa,
        "states": ctx.state.states,
        "bench_time_by_state_s": bench_time_by_state(ctx),
        "outcome": "fault" if ctx.state.fault is not None else ("reached" if ctx.state.reached else "not_reached"),
        "not_reached_reason": None if ctx.state.reached or ctx.state.fault is not None else (
            ctx.state.not_reached_reason or "target not reached"),
        "slipping": slipping(ctx),
        "time_to_zero_error_s": None if ctx.state.zero_error is None else ctx.state.zero_error["time_s"],
        "total_deformation_to_zero_error_um": None if ctx.state.zero_error is None else {
            "commanded": ctx.state.zero_error["commanded_um"], "truth": ctx.state.zero_error["truth_um"]},
        "steps_to_zero_error": None if ctx.state.zero_error is None else ctx.state.zero_error["steps"],
        "indentation_gain": ctx.state.slip.indentation_gain,
        "depth_bounded": {"steps": ctx.state.slip.depth_bounded_steps, "max_um": ctx.state.slip.depth_bounded_max_um},
        "polar_body_dropouts": ctx.state.slip.dropouts,
        "glitch_frames": ctx.state.slip.glitch_frames,
        "false_polar_bodies": {"count": ctx.state.turn_check.false_polar_bodies, "note": ctx.state.turn_check.note},
        "refocus_offsets_um": list(ctx.state.refocus_offsets_um),
        "searches": {"count": ctx.state.states.count("out_of_plane_search"), "time_s": ctx.state.search.time_s,
                     "resweeps": len(ctx.state.search.resweep_results),
                     "suction_eased_pa": ctx.state.search.suction_eased_pa},
        "focus_search": ctx.state.search.focus_sweep_result,
        "search_resweeps": list(ctx.state.search.resweep_results),
        "search_surface_checks": list(ctx.state.search.surface_checks),
        "gains": gains(ctx),
        **mechanics(ctx),
        "fault_cleanup": ctx.state.fault_cleanup,
        "observer_errors": ctx.state.observer_errors,
        "tip_path": ctx.state.tip_path,
    }
    if final_truth is not None:
        samples = [*ctx.state.truth_samples, final_truth]
        indents = [float(s.get("indentation_um", 0.0)) for s in samples]
        summary["truth"] = {
            "final_error_deg": abs(math.degrees(wrap(ctx.target_rad - math.radians(final_truth["orientation_deg"])))),
            "final_orientation_deg": final_truth["orientation_deg"],
            "elevation_deg": final_truth.get("elevation_deg"),
            "max_deformation_um": max(float(final_truth.get("max_indentation_um", 0.0)), max(indents, default=0.0)),
            "total_deformation_um": float(sum(indents)),
            "max_deformation_from_contact_um": max(indents[ctx.state.contact["truth_index"]:], default=0.0)
            if ctx.state.contact is not None else None,
            "final_indentation_um": final_truth.get("indentation_um"),
            "hold": final_truth.get("hold"),
            "damaged": final_truth.get("damaged"),
            "young_modulus_kpa": (final_truth.get("mechanics") or {}).get("young_modulus_kpa"),
            "mu_injection": (final_truth.get("mechanics") or {}).get("mu_injection_static"),
            "mu_holding": (final_truth.get("mechanics") or {}).get("mu_holding_static"),
        }
    return summary

"""The settled final check: before a cycle says "reached", hold the tip, let the oocyte settle, look again.

Why: a cycle's estimate is taken right after the tip's move, while the oocyte still lags
the tip viscously (0.1–1.5° on the emulated bench) and while one frame's vision error
(~0.2° median, up to ~2° on defocused polar bodies) is in it. Saying "reached" on the
first frame within tolerance stopped runs short, or past the target on an overshoot (the
test `rest <= tolerance` also passes there). So the tip is held where it is for
`ctx.final_settle_s`, `ctx.final_settle_frames` frames are observed, and the decision is
taken on the median rest (in the cycle's direction) of those with a polar body (lost
only when none has one: on experiment seed 1, oocyte 0 trial 0, one frame without it
sent a run 0.9° from the target back through detection, to end 1° past it the other way):

- |rest| ≤ tolerance: "reached";
- rest > tolerance (short of the target): keep turning the same way, from the settled rest;
- rest < −tolerance (past it): end the cycle ("cycle_used_up"), so the machine re-plans
  the other way (the direction comes from the sign of the rest).

Cost: the settle time plus a few frames (~0.2 s simulated, ~0.1 s of vision) each time a
cycle's estimate first comes within tolerance; the cycle's step budget still bounds a run.
"""

from __future__ import annotations

import statistics
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .steps import Observation, RunContext


def settled_verdict(ctx: "RunContext", direction: int) -> tuple[str | None, "Observation | None", float]:
    """Hold the tip, let the oocyte settle, observe; (event or None to keep turning, last observation,
    settled rest in the cycle's direction, rad). The event is "reached", "cycle_used_up" (past the
    target) or the lost polar body's."""
    from .steps import _lost, observe, remaining_rad

    if ctx.final_settle_s > 0:
        ctx.clock.sleep(ctx.final_settle_s)
    rests: list[float] = []
    last = None
    for _ in range(max(1, ctx.final_settle_frames)):
        obs = observe(ctx)
        if obs.orientation_rad is not None and obs.ellipse is not None:
            last = obs
            rests.append(remaining_rad(ctx, obs.orientation_rad) * direction)
    if last is None:        # not one frame of them: lost (one frame without it is vision's noise)
        return _lost(ctx), None, float("nan")
    rest = statistics.median(rests)
    ctx.settle_checks += 1
    if abs(rest) <= ctx.tolerance_rad:
        return "reached", last, rest
    if rest < 0:
        return "cycle_used_up", last, rest
    return None, last, rest

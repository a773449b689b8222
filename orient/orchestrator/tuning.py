"""The parameters a run uses by default: orient/parameters.py's, with four choices made for the closed loop.

Measured on the emulated bench (TruthVision stand-in, in-focus seeds 0, 5–10, 12 — the
table in the report of issue 6, `benchmarks/bench_run.py` for the figures):

- `planning.start_margin_rad` 2° → 20°: with the literature μI = 0.2, μH = 0.15 the eq. (5)
  bound is α > 19.8°, but the bench's true μI reaches 0.35 and μH 0.2 (bound ≈ 30°, more
  while the grip is not fully mobilised). Started at the bound, a cycle sat stuck for
  ~40 steps until the tip had slid to a larger α; at 20° of margin (α ≥ 40°) the force
  eq. (5) asks for is less sensitive to μ and the slip is overcome in a few steps.
  Margins of 12° (stuck starts, max d' near the ceiling) and 28° (cycles too short, the
  run uses up its cycles) did worse.
- `lqr.w1` 20 → 200 (w2 = 1): kp = 0.247 µm²/deg, kd = 0.069 µm²·s/deg. With the paper's
  kp = 0.077 (w1 = 20) d'² rises by 0.08 µm² per degree of lag: ~30 steps to add the
  ~2 µm² a 40 % error in E·μ needs, and 4 of 8 seeds never turned. With w1 = 200 the kd
  term lifts d' at the first slipping step; w1 = 500 was as good but ran d' closer to
  the ceiling.
- `pid` gains × 5 (kP 2.0 µm/rad, kI 0.25 µm/(rad·s), kD 0.40 µm·s/rad), the paper's
  ratios kept: at the paper's magnitudes in rad (×1) PID added 0.007 µm per degree of
  lag and never overcame a slip; per degree (×57) it jumps to the ceiling at once.
- `limits.ceiling_um` the rig's safety ceiling (`rig.config.INDENTATION_CEILING_UM`, 5.0) → `CEILING_UM` 3.5 µm,
  the controller's clip (the one place it is written; the lower of it and a rig's own ceiling wins): the issue's bound on the maximum true deformation is
  4 µm (the paper's maxima were < 4 µm). With the truth stand-in for vision the true
  indentation runs ~0.2 µm under d'; with the CNN pipeline's zona fit it ran up to
  0.3 µm over (a 3.8 µm ceiling gave 4.06 µm true on seed 6). At 3.4 µm one seed in 8
  used up its cycles.
"""

from __future__ import annotations

import math
from dataclasses import replace

from orient.parameters import DEFAULT, Parameters

PID_SCALE = 5.0
CEILING_UM = 3.5   # the controller's clip (µm), below the rig's safety ceiling


def run_parameters(base: Parameters = DEFAULT) -> Parameters:
    """`base` with the closed-loop choices above."""
    return replace(
        base,
        planning=replace(base.planning, start_margin_rad=math.radians(20.0)),
        lqr=replace(base.lqr, w1=200.0, w2=1.0),
        pid=replace(base.pid, kp_um_per_rad=0.40 * PID_SCALE, ki_um_per_rad_s=0.05 * PID_SCALE,
                    kd_um_s_per_rad=0.08 * PID_SCALE),
        limits=replace(base.limits, ceiling_um=CEILING_UM),
    )


RUN_PARAMETERS = run_parameters()

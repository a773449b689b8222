"""Diagnosis: follow the truth's long-axis X–Z angle ψ through the out-of-plane search's TurnTracker.

python benchmarks/search_psi_trace.py 'JSON-overrides' OOCYTE TRIAL [--all]

At every tracker step (init, restrict, update, rule_out_short) logs whether the truth's ψ (from the hidden
bench: rotation's first column is the long axis) is in `TurnTracker.alive` and, when an update drops it, which
part did (max_turn reach, the movers filter, `_consistent`, the fallback). At every `bounds` call logs the
bound against the true zona radius along the tip's X–Z direction. For evaluation only: it reads the truth.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from orient.experiment.design import draw_design
from orient.orchestrator import api, search, steps

B: list = [None]
LOG: list[str] = []
ALL = "--all" in sys.argv
args = [a for a in sys.argv[1:] if a != "--all"]
kw = json.loads(args[0])
O, T = int(args[1]), int(args[2])


def truth_axis():
    tr = B[0].truth()
    u = np.array(tr["rotation"])[:, 0]
    return tr, u


def psi_true() -> float:
    _, u = truth_axis()
    return math.atan2(u[2], u[0])


def in_set(tr: search.TurnTracker, psi: float, mask=None) -> bool:
    mask = tr.alive if mask is None else mask
    for k in range(-2, 3):
        p = psi + k * math.pi
        j = int(round(p / tr.STEP_RAD)) + (len(tr.psi) - 1) // 2
        if 0 <= j < len(tr.psi) and mask[max(j - 1, 0):j + 2].any():
            return True
    return False


def set_str(tr: search.TurnTracker) -> str:
    a = tr.psi[tr.alive]
    if not a.size:
        return "{}"
    # runs of alive angles
    idx = np.flatnonzero(tr.alive)
    runs, s = [], idx[0]
    for p, q in zip(idx[:-1], idx[1:]):
        if q != p + 1:
            runs.append((s, p)); s = q
    runs.append((s, idx[-1]))
    return " ".join(f"[{math.degrees(tr.psi[i]):.0f},{math.degrees(tr.psi[j]):.0f}]" for i, j in runs)


def t_now() -> float:
    return B[0].truth()["t_s"]


orig_init = search.TurnTracker.__init__
orig_update = search.TurnTracker.update
orig_restrict = search.TurnTracker.restrict
orig_rule = search.TurnTracker.rule_out_short
orig_bounds = search.TurnTracker.bounds


def init(self, el, shape, tol_um, psi_max_rad):
    orig_init(self, el, shape, tol_um, psi_max_rad)
    p = psi_true()
    LOG.append(f"{t_now():7.2f} INIT psi_t={math.degrees(p):6.1f} in={in_set(self, p)} set={set_str(self)} "
               f"psi_max={math.degrees(psi_max_rad):.0f} a'={el.semi_major_um:.2f} a=[{shape.a_lo_um:.2f},{shape.a_hi_um:.2f}] b={shape.b_um:.2f}")


def update(self, el, shape, direction, max_turn_rad, tip=None):
    p = psi_true()
    was = in_set(self, p)
    before = self.alive.copy()
    # the pieces, as update computes them
    movers = before.copy()
    if tip is not None:
        movers &= self.radius_um(shape.a_hi_um, shape.b_um, tip[0]) > tip[1]
    reach_nomov, reach = before.copy(), before.copy()
    for j in range(1, int(math.ceil(max_turn_rad / self.STEP_RAD)) + 1):
        reach_nomov |= self.shifted(before, direction, j)
        reach |= self.shifted(movers, direction, j)
    cons = self._consistent(el, shape)
    resets = self.resets
    orig_update(self, el, shape, direction, max_turn_rad, tip)
    now = in_set(self, p)
    why = ""
    if was and not now:
        if self.resets > resets:
            why = "FALLBACK"
        elif not in_set(self, p, cons):
            why = "CONSISTENT(a')"
        elif not in_set(self, p, reach_nomov):
            why = "MAX_TURN"
        elif not in_set(self, p, reach):
            why = "MOVERS"
        else:
            why = "?"
    if ALL or why or (not was and now):
        LOG.append(f"{t_now():7.2f} UPD  psi_t={math.degrees(p):6.1f} was={was} now={now} {why} dir={direction} "
                   f"maxturn={math.degrees(max_turn_rad):.2f} a'={el.semi_major_um:.2f} cons_t={in_set(self, p, cons)} "
                   f"tip={None if tip is None else (round(math.degrees(tip[0]), 1), round(tip[1], 2))} set={set_str(self)}")


def restrict(self, psi_rad, tol_rad):
    p = psi_true()
    was = in_set(self, p)
    r = orig_restrict(self, psi_rad, tol_rad)
    LOG.append(f"{t_now():7.2f} RESTRICT fit={math.degrees(psi_rad):.1f}±{math.degrees(tol_rad):.1f} psi_t={math.degrees(p):.1f} "
               f"was={was} now={in_set(self, p)} set={set_str(self)}")
    return r


def rule(self, shape, probes, turns_um, *rest):
    p = psi_true()
    was = in_set(self, p)
    r = orig_rule(self, shape, probes, turns_um, *rest)
    LOG.append(f"{t_now():7.2f} RULE_OUT turns={turns_um:.2f} psi_t={math.degrees(p):.1f} was={was} now={in_set(self, p)} "
               f"changed={r} set={set_str(self)}")
    return r


def bounds(self, el, shape, chi_rad, sign):
    lo, hi = orig_bounds(self, el, shape, chi_rad, sign)
    if B[0] is not None:
        tr, u = truth_axis()
        v = np.array([math.cos(chi_rad), 0.0, math.sin(chi_rad)])
        m = B[0].world.oocyte.shape_matrix()
        r_true = 1.0 / math.sqrt(float(v @ m @ v))
        # the tracker's own pieces
        k = self.rho * np.cos(self.psi[self.alive] - chi_rad)
        hi_t = max(float((1.0 / np.sqrt(k * k / a ** 2 + (1 - k * k) / shape.b_um ** 2)).max())
                   for a in (shape.a_lo_um, shape.a_hi_um)) + self.U_Y_MARGIN_UM
        lo_s, hi_s = search.surface_bounds(el, shape, chi_rad, sign)
        sgn_t = int(np.sign(u[0] * u[2]))
        c = B[0].world.oocyte.centre_um
        short = r_true - hi
        if ALL or short > 0.3:
            LOG.append(f"{tr['t_s']:7.2f} BOUNDS chi={math.degrees(chi_rad):6.1f} lo={lo:.2f} hi={hi:.2f} r_true={r_true:.2f} "
                       f"short={short:+.2f} hi_tracker={hi_t:.2f} hi_surface={hi_s:.2f} sign={sign} sign_t={sgn_t} "
                       f"psi_t={math.degrees(math.atan2(u[2], u[0])):.1f} in={in_set(self, math.atan2(u[2], u[0]))} "
                       f"centre_t=({c[0]:.1f},{c[1]:.1f},{c[2]:.1f}) el_c=({el.centre_x_um:.1f},{el.centre_y_um:.1f}) "
                       f"ind_t={tr['indentation_um']:.2f}")
    return lo, hi


search.TurnTracker.__init__ = init
search.TurnTracker.update = update
search.TurnTracker.restrict = restrict
search.TurnTracker.rule_out_short = rule
search.TurnTracker.bounds = bounds

oc = steps.command_tip


def ct(ctx, p, ind=None):
    oc(ctx, p, ind)
    if ind is not None and B[0] is not None:
        tr = B[0].truth()
        if ALL or tr["indentation_um"] > 3.5:
            LOG.append(f"{tr['t_s']:7.2f} TIP  cmd={ind:.2f} true={tr['indentation_um']:.2f} el={tr['elevation_deg']:.1f}")


steps.command_tip = ct

d = draw_design(1)
t = {(x.oocyte, x.trial): x for x in d.trials}[(O, T)]
s = api.run_emulated(t.seed, scenario=t.scenario, controller="lqr", target_rad=d.target_rad,
                     bench_hook=lambda b: B.__setitem__(0, b), **kw)
print("\n".join(LOG))
tr = s["truth"]
print("SUMMARY", O, T, s["reached"], s["fault"], round(tr["final_error_deg"], 2), round(tr["max_deformation_um"], 2),
      s["cycles"], round(s["sim_time_s"], 1))

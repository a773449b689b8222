"""The holding-pipette line behind the emulated syringe pump: the emulator's own pressure model.

This model is not part of any protocol: a New Era pump knows only volumes and rates.
It stands for a closed line (syringe, tubing, pipette) whose tip is sealed, or almost
sealed, by the oocyte it holds.

Model. `suction_pa` is the pressure below ambient at the pipette tip (positive =
suction, the sign the simulated bench wants; `pressure_pa()` is its negative, the
gauge pressure). Withdrawing volume from the closed line raises the suction in
proportion, `pa_per_ul` pascal per microlitre of net withdrawn volume (an air-backed
line of about 1 mL at atmospheric pressure gives ~100 Pa/µL, the default). The seal
is imperfect: medium seeps in through the tip and the suction relaxes towards zero
with time constant `leak_tau_s` (math.inf: no leak). With q(t) the withdraw rate in
µL/s (negative when infusing):

    dS/dt = pa_per_ul * q(t) - S / leak_tau_s

The pump's flow is piecewise constant, so S is evaluated exactly, in closed form, at
`clock.now()`: under constant q from (t0, S0),
S(t) = S_inf + (S0 - S_inf) * exp(-(t - t0) / tau), with S_inf = pa_per_ul * q * tau.

The pump tells the line its flow with `set_flow(q_ul_s, until_s)` whenever it starts,
stops or changes rate, and asks `time_to_reach(level_pa)` to know when the suction (or,
infusing into the closed line, the over-pressure) would stall its motor.
"""

from __future__ import annotations

import math

from .clock import Scheduler


class HoldingLine:
    """Closed holding line: suction from net withdrawn volume, relaxing through a leak."""

    def __init__(self, clock: Scheduler, *, pa_per_ul: float = 100.0, leak_tau_s: float = 120.0,
                 initial_suction_pa: float = 0.0) -> None:
        if not pa_per_ul > 0:
            raise ValueError(f"HoldingLine: pa_per_ul must be > 0, got {pa_per_ul!r}")
        if not leak_tau_s > 0:
            raise ValueError(f"HoldingLine: leak_tau_s must be > 0 (math.inf for no leak), got {leak_tau_s!r}")
        self.clock = clock
        self.pa_per_ul = float(pa_per_ul)
        self.leak_tau_s = float(leak_tau_s)
        self._t0 = clock.now()
        self._s0 = float(initial_suction_pa)
        self._q = 0.0
        self._until: float = math.inf

    # -- what the bench reads ----------------------------------------------------

    def suction_pa(self, t_s: float | None = None) -> float:
        """Suction (pressure below ambient, positive = suction) at `t_s` (default clock.now())."""
        t = self.clock.now() if t_s is None else t_s
        t = max(t, self._t0)
        t_flow_end = min(t, self._until)
        s = self._under_flow(t_flow_end - self._t0)
        if t > t_flow_end:
            s = self._relax(s, t - t_flow_end)
        return s

    def pressure_pa(self, t_s: float | None = None) -> float:
        """Gauge pressure at the tip (negative = suction)."""
        return -self.suction_pa(t_s)

    @property
    def flow_ul_s(self) -> float:
        """The withdraw rate in force now (µL/s, negative when infusing)."""
        return self._q if self.clock.now() < self._until else 0.0

    # -- what the pump drives ----------------------------------------------------

    def set_flow(self, q_ul_s: float, until_s: float | None = None) -> None:
        """From now on the pump withdraws `q_ul_s` µL/s (negative: infuses), until `until_s` (then 0)."""
        now = self.clock.now()
        self._s0 = self.suction_pa(now)
        self._t0 = now
        self._q = float(q_ul_s)
        self._until = math.inf if until_s is None else max(float(until_s), now)

    def time_to_reach(self, level_pa: float) -> float | None:
        """When |suction| first reaches `level_pa` under the present flow plan, or None if it never does."""
        level = abs(level_pa)
        now = self.clock.now()
        s_now = self.suction_pa(now)
        if abs(s_now) >= level:
            return now
        if now >= self._until or self._q == 0:
            return None  # relaxing towards 0: never grows
        target = math.copysign(level, self._q)
        k, tau = self.pa_per_ul, self.leak_tau_s
        if math.isinf(tau):
            dt = (target - s_now) / (k * self._q)
        else:
            s_inf = k * self._q * tau
            if abs(s_inf) <= level:
                return None
            dt = -tau * math.log((s_inf - target) / (s_inf - s_now))
        t = now + dt
        return t if t <= self._until else None

    # -- closed forms ----------------------------------------------------------------

    def _under_flow(self, dt: float) -> float:
        k, tau, q = self.pa_per_ul, self.leak_tau_s, self._q
        if math.isinf(tau):
            return self._s0 + k * q * dt
        s_inf = k * q * tau
        return s_inf + (self._s0 - s_inf) * math.exp(-dt / tau)

    def _relax(self, s: float, dt: float) -> float:
        if math.isinf(self.leak_tau_s):
            return s
        return s * math.exp(-dt / self.leak_tau_s)

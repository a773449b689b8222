"""The experiment's design, drawn once from its seed: the oocytes and each trial's start.

As in the paper (15 oocytes × 10 trials): each oocyte has its own shape and mechanics,
held for all of its trials; between trials the oocyte is released and re-aspirated, which
randomises its orientation (polar body azimuth and elevation, major axis). Every
controller runs on exactly the same trials (same scenario dict, same run seed).

Spread (stratified so that even 3 oocytes span the ranges):
- ellipticity (a − b)/a over 0.007–0.2, round(11/15 · n) of them above 0.1 (paper: 11 of 15);
- Young's modulus over 10.2–17.3 kPa (paper's range);
- friction: holding pipette μH over 0.12–0.2, injection pipette μI over max(0.18, 1.25 μH)–0.35
  (the pipette must grip better than the holder), kinetic 80–92 % of static.

Everything else about an oocyte (radius, zona, polar body looks, camera, dish) is the
scenario module's own draw for the oocyte's seed, then fixed for its trials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

ELLIPTICITY_LOW = (0.007, 0.1)
ELLIPTICITY_HIGH = (0.1, 0.2)
HIGH_FRACTION = 11 / 15
YOUNG_MODULUS_KPA = (10.2, 17.3)
MU_HOLDING = (0.12, 0.2)
MU_INJECTION_MAX = 0.35
TARGET_RAD = math.pi / 2  # 12 o'clock


@dataclass(frozen=True)
class Trial:
    """One start of one oocyte: the scenario dict the bench is built from, and the run seed."""

    oocyte: int
    trial: int
    seed: int
    scenario: dict[str, Any]


@dataclass(frozen=True)
class OocyteDraw:
    """One oocyte's fixed properties (the design's figures, for the report) and its trials."""

    index: int
    seed: int
    ellipticity: float
    young_modulus_kpa: float
    mu_holding_static: float
    mu_injection_static: float
    trials: list[Trial] = field(default_factory=list)


@dataclass(frozen=True)
class Design:
    seed: int
    oocytes: list[OocyteDraw]
    target_rad: float = TARGET_RAD

    @property
    def trials(self) -> list[Trial]:
        return [t for o in self.oocytes for t in o.trials]

    def to_dict(self) -> dict[str, Any]:
        """The design's figures (no scenario bodies), for the JSON report."""
        return {
            "seed": self.seed,
            "target_deg": math.degrees(self.target_rad),
            "oocytes": [{"index": o.index, "seed": o.seed, "ellipticity": o.ellipticity,
                         "young_modulus_kpa": o.young_modulus_kpa, "mu_holding_static": o.mu_holding_static,
                         "mu_injection_static": o.mu_injection_static, "trials": len(o.trials)}
                        for o in self.oocytes],
        }


def _stratified(rng: np.random.Generator, n: int, lo: float, hi: float) -> np.ndarray:
    """n values, one uniform in each of n equal bins of [lo, hi], in random order."""
    if n <= 0:
        return np.zeros(0)
    edges = np.linspace(lo, hi, n + 1)
    values = edges[:-1] + rng.uniform(0.0, 1.0, n) * (edges[1:] - edges[:-1])
    return rng.permutation(values)


def _ellipticities(rng: np.random.Generator, n: int) -> np.ndarray:
    n_high = int(round(HIGH_FRACTION * n))
    if n >= 2:
        n_high = min(max(n_high, 1), n - 1)  # both sides of 0.1 whenever there are two oocytes
    values = np.concatenate([_stratified(rng, n - n_high, *ELLIPTICITY_LOW), _stratified(rng, n_high, *ELLIPTICITY_HIGH)])
    return rng.permutation(values)


def _start(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    """A re-aspirated oocyte's orientation: polar body anywhere, in focus about half the time."""
    near_focus = rng.random() < 0.5
    elevation = rng.uniform(-6.0, 6.0) if near_focus else float(rng.choice([-1.0, 1.0])) * rng.uniform(8.0, 70.0)
    return {
        "polar_body": {"azimuth_deg": float(rng.uniform(-180.0, 180.0)), "elevation_deg": float(elevation)},
        "oocyte": {"major_axis_deg": float(rng.uniform(0.0, 180.0)), "tilt_deg": float(rng.uniform(-10.0, 10.0))},
    }


def _base_scenario(oocyte_seed: int) -> dict[str, Any]:
    """The scenario module's full draw for an oocyte seed, as a plain dict (fixed for its trials)."""
    from rig.emulated import draw_scenario

    raw = draw_scenario(None, oocyte_seed).to_dict()
    raw.pop("seed", None)
    return raw


def draw_design(seed: int, n_oocytes: int = 15, n_trials: int = 10, *, target_rad: float = TARGET_RAD) -> Design:
    """The oocytes and every trial's start, from the seed and the design's size (deterministic).

    The stiffness and holding friction are stratified over `n_oocytes`: a design of 5 oocytes is not the first
    5 of a design of 15 drawn from the same seed."""
    if n_oocytes < 1 or n_trials < 1:
        raise ValueError(f"need at least one oocyte and one trial, got {n_oocytes} × {n_trials}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xE8]))
    ell = _ellipticities(rng, n_oocytes)
    e_kpa = rng.permutation(_stratified(rng, n_oocytes, *YOUNG_MODULUS_KPA))
    mu_h = _stratified(rng, n_oocytes, *MU_HOLDING)
    oocytes = []
    for i in range(n_oocytes):
        mu_i = float(rng.uniform(max(0.18, 1.25 * mu_h[i]), MU_INJECTION_MAX))
        kin_i, kin_h = rng.uniform(0.8, 0.92, 2)
        oocyte_seed = int(rng.integers(2**31))
        base = _base_scenario(oocyte_seed)
        base["name"] = f"experiment-{seed}-oocyte-{i}"
        base["oocyte"]["ellipticity"] = float(ell[i])
        base["mechanics"].update({
            "young_modulus_kpa": float(e_kpa[i]),
            "mu_holding_static": float(mu_h[i]), "mu_holding_kinetic": float(mu_h[i] * kin_h),
            "mu_injection_static": mu_i, "mu_injection_kinetic": float(mu_i * kin_i),
        })
        trials = []
        for j in range(n_trials):
            start = _start(rng)
            scenario = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
            scenario["name"] = f"{base['name']}-trial-{j}"
            for section, values in start.items():
                scenario[section] = {**scenario[section], **values}
            trials.append(Trial(oocyte=i, trial=j, seed=int(rng.integers(2**31)), scenario=scenario))
        oocytes.append(OocyteDraw(i, oocyte_seed, float(ell[i]), float(e_kpa[i]), float(mu_h[i]), mu_i, trials))
    return Design(int(seed), oocytes, target_rad)

"""A sweep's design: the values of the swept parameters at each point, and every run of it.

    axes = [parse_axis("young_modulus_kpa=8,12,16"), parse_axis("mu_injection=0.2:0.35:4")]
    sweep = grid_sweep(axes, seed=1, replicates=2)            # or random_sweep(ranges, draws=40, seed=1)
    tasks = sweep.tasks(("lqr", "pid"))                        # for runner.run_tasks, like an experiment's

A parameter is one of the design's (ALIASES: Young's modulus, friction, ellipticity, suction,
polar body elevation and azimuth), any scenario field as `SECTION.FIELD` (`mechanics.contact_exponent`),
a port fault rate as `faults.DEVICE.RATE` (`faults.pump.drop_prob`), or a controller setting over
the run's parameters as `params.SECTION.FIELD` (`params.lqr.w1`, `params.limits.ceiling_um`);
the controller kind is the `controllers` axis itself.

The oocytes and their starts are the experiment's (orient/experiment/design.py, drawn from the
seed): in a grid every point runs on the same `replicates` oocytes and starts (common random
numbers, so that a trend along an axis is the parameter's, not the oocytes'); random draws each
get their own `replicates` oocytes. A friction value sets the static coefficient and keeps the
oocyte's kinetic/static ratio.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from orient.errors import InputError

from .design import TARGET_RAD, Trial, draw_design

# the design's parameters by their short names: (scenario section, field)
ALIASES: dict[str, tuple[str, str]] = {
    "young_modulus_kpa": ("mechanics", "young_modulus_kpa"),
    "mu_injection": ("mechanics", "mu_injection_static"),
    "mu_holding": ("mechanics", "mu_holding_static"),
    "ellipticity": ("oocyte", "ellipticity"),
    "suction_pa": ("holding", "suction_pa"),
    "elevation_deg": ("polar_body", "elevation_deg"),
    "azimuth_deg": ("polar_body", "azimuth_deg"),
}
KINETIC = {"mu_injection_static": "mu_injection_kinetic", "mu_holding_static": "mu_holding_kinetic"}
# a port's fault rates (firmware_emulator/pty_port.py FaultPlan): probabilities per reply, latency per reply
FAULT_RATES = ("drop_prob", "corrupt_prob", "latency_s")
DEVICES = ("stage", "holding", "injection", "pump")   # rig.emulated.DEVICE_NAMES


@dataclass(frozen=True)
class Axis:
    """One swept parameter: its name as given and the values of a grid (None for a random range)."""

    name: str
    values: tuple[float, ...] | None = None
    low: float | None = None
    high: float | None = None


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {text!r} is not a finite number")
    return value


def parse_axis(text: str, *, random: bool = False) -> Axis:
    """`NAME=v1,v2,...` or `NAME=LOW:HIGH:N` (N values, ends included) for a grid; `NAME=LOW:HIGH` for draws."""
    option = "--range" if random else "--grid"
    name, sep, spec = text.partition("=")
    name = name.strip()
    if not sep or not name or not spec.strip():
        raise InputError(f"{option} {text!r}: give NAME=" + ("LOW:HIGH" if random else "V1,V2,... or NAME=LOW:HIGH:N"))
    check_name(name, option)
    where = f"{option} {text!r}"
    if random:
        parts = spec.split(":")
        if len(parts) != 2:
            raise InputError(f"{where}: a random range is LOW:HIGH")
        low, high = (_number(p, where) for p in parts)
        if not low < high:
            raise InputError(f"{where}: LOW must be below HIGH")
        return Axis(name, low=low, high=high)
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise InputError(f"{where}: a grid range is LOW:HIGH:N")
        low, high = _number(parts[0], where), _number(parts[1], where)
        n = int(_number(parts[2], where))
        if n < 1:
            raise InputError(f"{where}: N must be at least 1")
        return Axis(name, values=tuple(float(v) for v in np.linspace(low, high, n)))
    return Axis(name, values=tuple(_number(v, where) for v in spec.split(",")))


def check_name(name: str, option: str = "--grid") -> None:
    """An InputError naming the parameter when it is none of the sweepable kinds."""
    parts = name.split(".")
    if name in ALIASES or (len(parts) == 3 and parts[0] in ("faults", "params")) or len(parts) == 2:
        if parts[0] == "faults" and (parts[1] not in DEVICES or parts[2] not in FAULT_RATES):
            raise InputError(f"{option} {name}: a fault rate is faults.DEVICE.RATE with DEVICE one of "
                             f"{', '.join(DEVICES)} and RATE one of {', '.join(FAULT_RATES)}")
        return
    raise InputError(f"{option} {name}: not a sweep parameter; one of {', '.join(ALIASES)}, a scenario field "
                     f"SECTION.FIELD, faults.DEVICE.RATE or params.SECTION.FIELD")


@dataclass(frozen=True)
class Point:
    """One point of the sweep: the swept values, and the trials (oocyte and start) it runs on."""

    index: int
    values: dict[str, float]
    trials: tuple[Trial, ...]


@dataclass(frozen=True)
class Sweep:
    seed: int
    mode: str                       # "grid" or "random"
    axes: tuple[Axis, ...]
    points: tuple[Point, ...]
    target_rad: float = TARGET_RAD

    def tasks(self, controllers: Sequence[str]) -> list[dict[str, Any]]:
        """Every run: each point on each of its trials with each controller (point-major)."""
        return [task_of(point, trial, controller, self.target_rad)
                for point in self.points for trial in point.trials for controller in controllers]

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "mode": self.mode, "points": len(self.points),
                "axes": [{"name": a.name, "values": list(a.values) if a.values else None, "low": a.low,
                          "high": a.high} for a in self.axes]}


def grid_sweep(axes: Sequence[Axis], *, seed: int, replicates: int = 1, target_rad: float = TARGET_RAD) -> Sweep:
    """Every combination of the axes' values, each on the same `replicates` oocytes and starts."""
    _check_axes(axes, replicates)
    trials = tuple(draw_design(seed, replicates, 1, target_rad=target_rad).trials)
    combos = itertools.product(*(a.values or () for a in axes))
    points = tuple(Point(i, dict(zip((a.name for a in axes), combo)), trials) for i, combo in enumerate(combos))
    return _checked(Sweep(int(seed), "grid", tuple(axes), points, target_rad))


def random_sweep(axes: Sequence[Axis], *, draws: int, seed: int, replicates: int = 1,
                 target_rad: float = TARGET_RAD) -> Sweep:
    """`draws` points, each value uniform in its range (seeded), each point on `replicates` oocytes of its own."""
    _check_axes(axes, replicates)
    if draws < 1:
        raise InputError(f"--draws {draws}: must be at least 1")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EE9]))
    values = {a.name: rng.uniform(a.low, a.high, draws) for a in axes}
    trials = draw_design(seed, draws * replicates, 1, target_rad=target_rad).trials
    points = tuple(Point(i, {name: float(v[i]) for name, v in values.items()},
                         tuple(trials[i * replicates:(i + 1) * replicates])) for i in range(draws))
    return _checked(Sweep(int(seed), "random", tuple(axes), points, target_rad))


def _check_axes(axes: Sequence[Axis], replicates: int) -> None:
    if not axes:
        raise InputError("a sweep needs at least one parameter (--grid NAME=... or --range NAME=...)")
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise InputError(f"a parameter is swept twice: {', '.join(names)}")
    if replicates < 1:
        raise InputError(f"--replicates {replicates}: must be at least 1")


def _checked(sweep: Sweep) -> Sweep:
    """Build each point's first run, so that a wrong name or value is said before anything runs."""
    from rig.emulated import draw_scenario

    from .harness import run_parameters_with

    for point in sweep.points:
        task = task_of(point, point.trials[0], "lqr", sweep.target_rad)
        try:
            draw_scenario(task["scenario"], task["seed"])
            if task.get("params"):
                run_parameters_with(task["params"])
        except (ValueError, TypeError) as exc:
            raise InputError(f"sweep point {point.index} {point.values}: {exc}") from exc
    return sweep


def task_of(point: Point, trial: Trial, controller: str, target_rad: float) -> dict[str, Any]:
    """One run: the trial's scenario with the point's values set, its faults and parameter overrides."""
    scenario = copy.deepcopy(trial.scenario)
    faults: dict[str, dict[str, float]] = {}
    params: dict[str, dict[str, float]] = {}
    for name, value in point.values.items():
        parts = name.split(".")
        if parts[0] == "faults" and len(parts) == 3:
            faults.setdefault(parts[1], {})[parts[2]] = value
        elif parts[0] == "params" and len(parts) == 3:
            params.setdefault(parts[1], {})[parts[2]] = value
        else:
            _set_scenario(scenario, *(ALIASES.get(name) or parts), value, name)
    task: dict[str, Any] = {"point": point.index, "values": {**design_values(scenario), **point.values},
                            "oocyte": trial.oocyte, "trial": trial.trial, "seed": trial.seed,
                            "scenario": scenario, "controller": controller, "target_rad": target_rad}
    if faults:
        task["faults"] = faults
    if params:
        task["params"] = params
    return task


def _set_scenario(scenario: dict[str, Any], section: str, field: str, value: float, name: str) -> None:
    body = scenario.get(section)
    if not isinstance(body, dict) or field not in body:
        raise InputError(f"sweep parameter {name}: the scenario has no {section}.{field}")
    if field in KINETIC:  # keep the oocyte's kinetic/static ratio
        ratio = body[KINETIC[field]] / body[field] if body[field] else 1.0
        body[KINETIC[field]] = value * ratio
    body[field] = value


def design_values(scenario: dict[str, Any]) -> dict[str, float]:
    """The design's parameters of a run's scenario, by their short names (for the table, swept or not)."""
    return {name: scenario[section][field] for name, (section, field) in ALIASES.items()}

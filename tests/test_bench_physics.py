"""The physics of the simulated bench that the controller depends on.

Each test drives a real `World` on a `SimClock` through a small in-test `BenchInputs`
(the tip path a controller would command) and reads only the world's ground truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_emulator.bench.contact import normal_force_nn, sneddon_indentation_um
from firmware_emulator.bench.scenario import ScenarioError, draw_scenario, load_scenario_file
from firmware_emulator.bench.world import BenchInputs, World
from firmware_emulator.clock import SimClock

# A round oocyte with fixed, literature-like mechanics: the controller's world.
BASE = {
    "oocyte": {"radius_um": 60.0, "ellipticity": 0.0, "major_axis_deg": 0.0, "tilt_deg": 0.0},
    "mechanics": {
        "young_modulus_kpa": 13.0,
        "mu_injection_static": 0.22,
        "mu_injection_kinetic": 0.19,
        "mu_holding_static": 0.15,
        "mu_holding_kinetic": 0.13,
        "contact_stiffening": 0.15,
        "contact_exponent": 2.0,
        "rotational_damping_nn_um_s": 100.0,
    },
    "holding": {"suction_pa": 30.0, "inner_radius_um": 10.0},
    "polar_body": {"azimuth_deg": 90.0, "elevation_deg": 0.0},
}


class Inputs:
    """The smallest BenchInputs: settable tip, holding tip, stage and suction."""

    def __init__(self, suction_pa: float = 30.0) -> None:
        self.tip = (300.0, 0.0, 0.0)
        self.holding = (0.0, 0.0, 0.0)
        self.stage = (0.0, 0.0)
        self.suction = suction_pa

    def injection_tip_um(self) -> tuple[float, float, float]:
        return self.tip

    def holding_tip_um(self) -> tuple[float, float, float]:
        return self.holding

    def stage_um(self) -> tuple[float, float]:
        return self.stage

    def suction_pa(self) -> float:
        return self.suction


def make_world(raw: dict | None = None, suction_pa: float = 30.0, seed: int = 1) -> tuple[World, Inputs, SimClock]:
    clock = SimClock()
    inputs = Inputs(suction_pa)
    assert isinstance(inputs, BenchInputs)
    world = World(raw if raw is not None else BASE, seed, clock, inputs)
    return world, inputs, clock


def tip_on_contour(world: World, azimuth_deg: float, elevation_deg: float, depth_um: float) -> tuple[float, float, float]:
    """A tip `depth_um` inside the (start) contour at a direction from the centre."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    u = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    c = world.oocyte.centre_um
    r = world.oocyte.extent_along_um(u)
    return tuple(float(v) for v in c + u * (r - depth_um))


def sweep(world: World, inputs: Inputs, clock: SimClock, path, steps: int, speed_steps_per_s: float = 30.0) -> list[dict]:
    """Move the tip along path(k) for k = 0..steps at the paper's 1°/step, 30 steps/s."""
    out = []
    for k in range(steps + 1):
        inputs.tip = path(k)
        clock.sleep(1.0 / speed_steps_per_s)
        world.advance_to(clock.now())
        out.append(world.truth())
    return out


def approach(world: World, inputs: Inputs, clock: SimClock, tip: tuple[float, float, float]) -> None:
    """Bring the tip in along the surface normal (as a controller does) and let it settle."""
    sp = world.oocyte.surface_under(np.array(tip))
    inputs.tip = tuple(float(v) for v in sp.point_um + sp.normal * 15.0)
    clock.sleep(0.1)
    world.advance_to(clock.now())
    inputs.tip = tip
    clock.sleep(0.2)
    world.advance_to(clock.now())


def in_plane_run(depth_um: float, start_deg: float = 30.0, degrees: int = 30, raw: dict | None = None) -> list[dict]:
    """A cycle as the paper plans it: contact above 3 o'clock, pushed towards 12 o'clock
    (counter-clockwise on screen), 1° per step along the undeformed start contour."""
    world, inputs, clock = make_world(raw)
    centre = world.oocyte.centre_um.copy()
    r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))

    def path(k: int):
        a = math.radians(start_deg + k)
        return tuple(float(v) for v in centre + np.array([math.cos(a), math.sin(a), 0.0]) * (r - depth_um))

    approach(world, inputs, clock, path(0))
    return sweep(world, inputs, clock, path, degrees)


def test_enough_indentation_oocyte_follows_the_pipette() -> None:
    truths = in_plane_run(depth_um=2.5)
    turned = truths[-1]["orientation_deg"] - truths[0]["orientation_deg"]
    assert turned == pytest.approx(30.0, abs=2.0)  # the polar body turned with the tip
    assert all(t["contact"] == "stick" for t in truths)
    # the oocyte turns about its centre at the holding pipette: the centre stays
    c0, c1 = np.array(truths[0]["oocyte_centre_um"]), np.array(truths[-1]["oocyte_centre_um"])
    assert np.linalg.norm(c1 - c0) < 0.5
    assert truths[-1]["hold"] == "held"


def test_surface_point_under_the_tip_moves_with_the_tip() -> None:
    world, inputs, clock = make_world()
    c = world.oocyte.centre_um.copy()
    r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))

    def path(k: int):
        a = math.radians(30.0 + k)
        return tuple(float(v) for v in c + np.array([math.cos(a), math.sin(a), 0.0]) * (r - 2.5))

    approach(world, inputs, clock, path(0))
    p0 = np.array(world.truth()["contact_point_um"])
    body = world.oocyte.rot.T @ (p0 - world.oocyte.centre_um)  # material point under the tip
    sweep(world, inputs, clock, path, 20)
    material_now = world.oocyte.centre_um + world.oocyte.rot @ body
    contact_now = np.array(world.truth()["contact_point_um"])
    assert np.linalg.norm(material_now - p0) > 15.0  # it travelled ~20° of the contour
    # and the same material point is still under the tip (within the stick spring's travel)
    assert np.linalg.norm(material_now - contact_now) < 1.5


def test_too_little_indentation_slips_and_stays() -> None:
    truths = in_plane_run(depth_um=0.5, degrees=10)
    turned = truths[-1]["orientation_deg"] - truths[0]["orientation_deg"]
    assert abs(turned) < 0.5
    assert truths[-1]["contact"] == "slip"


def test_threshold_lies_between_literature_indentations() -> None:
    """The true law needs somewhat more than pure Sneddon suggests; both in µm range."""
    lam = math.radians(10.0)
    f = normal_force_nn(2.0, 13.0, 0.5, lam, 2.0, 0.15, 8.0)
    assert f > 0
    assert sneddon_indentation_um(f, 13.0, 0.5, lam) > 2.0  # stiffening: not Hertzian


def test_rotation_stops_at_the_tangent_point_of_a_cycle() -> None:
    # push counter-clockwise from 28°: the contact climbs towards 12 o'clock where the
    # pipette (axis along −x) becomes tangent; past ~90° − λ it can push no more.
    world, inputs, clock = make_world()
    centre = world.oocyte.centre_um.copy()
    r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))

    def path(k: int):
        a = math.radians(28.0 + k)
        return tuple(float(v) for v in centre + np.array([math.cos(a), math.sin(a), 0.0]) * (r - 2.5))

    approach(world, inputs, clock, path(0))
    truths = sweep(world, inputs, clock, path, 100)
    turned = [t["orientation_deg"] - truths[0]["orientation_deg"] for t in truths]
    assert turned[30] == pytest.approx(30.0, abs=2.0)  # following while far from tangent
    limit = 90.0 - 28.0  # 90° − (θ + γ)
    assert limit - 25.0 < turned[-1] < limit  # stopped before the tangent point
    assert turned[-1] - turned[-20] < 0.5  # and stays stopped while the tip goes on
    assert truths[-1]["contact"] == "slip"


def test_out_of_plane_push_brings_polar_body_into_focus() -> None:
    raw = {**BASE, "polar_body": {"azimuth_deg": 20.0, "elevation_deg": -40.0}}
    world, inputs, clock = make_world(raw)
    assert not world.truth()["polar_body_in_focus"]
    centre = world.oocyte.centre_um.copy()
    r = world.oocyte.extent_along_um(np.array([1.0, 0.0, 0.0]))

    def path(k: int):  # above the equator on the 3 o'clock side, pushed upwards (X–Z plane)
        e = math.radians(25.0 + k)
        return tuple(float(v) for v in centre + np.array([math.cos(e), 0.0, math.sin(e)]) * (r - 2.5))

    approach(world, inputs, clock, path(0))
    truths = sweep(world, inputs, clock, path, 40)
    elev = [t["elevation_deg"] for t in truths]
    assert elev[-1] > elev[0] + 30.0  # rotated out of plane (about an in-plane axis)
    assert any(t["polar_body_in_focus"] for t in truths)
    assert abs(truths[-1]["orientation_deg"] - truths[0]["orientation_deg"]) < 10.0


def test_suction_below_minimum_loses_the_oocyte() -> None:
    world, inputs, clock = make_world(suction_pa=30.0)
    assert world.truth()["hold"] == "held"
    minimum = world.min_suction_pa
    assert 0 < minimum < 30.0
    inputs.suction = 0.5 * minimum
    c0 = np.array(world.truth()["oocyte_centre_um"])
    clock.sleep(2.0)
    world.advance_to(clock.now())
    t = world.truth()
    assert t["hold"] == "drifting"
    assert np.linalg.norm(np.array(t["oocyte_centre_um"]) - c0) > 3.0  # it drifts away
    # a free oocyte moves with the dish when the stage moves
    c1 = np.array(t["oocyte_centre_um"])
    inputs.stage = (50.0, 0.0)
    clock.sleep(0.5)
    world.advance_to(clock.now())
    moved = np.array(world.truth()["oocyte_centre_um"]) - c1
    assert moved[0] > 45.0


def test_excessive_suction_sucks_in_and_counts_as_damage() -> None:
    world, inputs, clock = make_world(suction_pa=30.0)
    assert not world.truth()["damaged"]
    inputs.suction = 20000.0
    clock.sleep(0.1)
    world.advance_to(clock.now())
    t = world.truth()
    assert t["hold"] == "sucked_in" and t["damaged"]
    assert t["aspirated_um"] > 4.0 and t["deformation_um"] >= t["aspirated_um"]


def literature_indentation_um(alpha_deg: float) -> float:
    """What a controller's model gives (method.md eqs. 5-6, orient's literature values:
    E 15 kPa, μI 0.2, μH 0.15, λ 10°, 40 Pa on a 10 µm pipette), written out here."""
    fh = 40.0 * math.pi * 10.0**2 * 1e-3
    a, b = math.radians(alpha_deg), math.atan(0.2)
    fi = 0.15 * fh / (math.sin(a - b) - 0.15 * math.cos(a - b))
    k = (2 / math.pi) * math.tan(math.radians(10.0)) * 15.0 / 0.75
    return math.sqrt(fi / math.sqrt(1 + 0.2**2) / k)


def scenario_run(name: str, depth_um: float) -> float:
    raw = load_scenario_file(name)
    raw["oocyte"] = {**raw["oocyte"], "major_axis_deg": 0.0}
    raw["holding"] = {**raw.get("holding", {}), "suction_pa": 40.0}
    world, inputs, clock = make_world(raw, suction_pa=40.0)
    c = world.oocyte.centre_um.copy()

    def path(k: int):
        a = math.radians(40.0 + k)
        sp = world.oocyte.surface_under(c + 200.0 * np.array([math.cos(a), math.sin(a), 0.0]))
        return tuple(float(v) for v in sp.point_um - sp.normal * depth_um)

    approach(world, inputs, clock, path(0))
    truths = sweep(world, inputs, clock, path, 20)
    return truths[-1]["orientation_deg"] - truths[0]["orientation_deg"]


def test_literature_indentation_slips_on_soft_slippery_and_turns_the_default() -> None:
    d = literature_indentation_um(40.0)
    assert 1.2 < d < 2.0
    assert scenario_run("default", d) > 15.0  # literature ≈ truth: the model's indentation turns it
    assert abs(scenario_run("soft_slippery", d)) < 0.5  # Fig. 8(b), no update: slips, stays
    assert scenario_run("soft_slippery", d + 1.5) > 15.0  # an updated (deeper) indentation turns it


def test_same_scenario_and_seed_same_world() -> None:
    def run(seed: int) -> list[float]:
        world, inputs, clock = make_world(raw={}, seed=seed)
        out = []
        for k in range(30):
            inputs.tip = tip_on_contour(world, 10.0 - k, 0.0, 3.0)
            clock.sleep(1 / 30)
            world.advance_to(clock.now())
            out.append(world.truth()["orientation_deg"])
        return out

    assert run(7) == run(7)
    assert draw_scenario({}, 7) == draw_scenario({}, 7)
    assert draw_scenario({}, 7) != draw_scenario({}, 8)


def test_packaged_scenarios_load_and_bad_keys_are_refused() -> None:
    for name in ("default", "soft_slippery", "out_of_focus", "high_ellipticity"):
        sc = draw_scenario(load_scenario_file(name), 3)
        assert sc.name == name
    with pytest.raises(ScenarioError):
        draw_scenario({"oocyte": {"radius": 60}}, 1)
    with pytest.raises(ScenarioError):
        draw_scenario({"mechanics": {"mu_injection_static": 0.1, "mu_injection_kinetic": 0.3}}, 1)


def test_rotation_lags_a_moving_tip_and_keeps_a_small_offset() -> None:
    truths = in_plane_run(depth_um=2.5, degrees=20)
    turned = [t["orientation_deg"] - truths[0]["orientation_deg"] for t in truths]
    lag = [k - turned[k] for k in range(5, 20)]
    assert all(0.1 < x < 1.5 for x in lag)  # viscous/elastic lag behind the 1°/step tip


def test_faults_suction_drop_release_and_focus_drift() -> None:
    raw = {**BASE, "faults": [{"kind": "suction_drop", "at_s": 0.5, "factor": 0.01}]}
    world, inputs, clock = make_world(raw)
    clock.sleep(0.4)
    world.advance_to(clock.now())
    assert world.truth()["hold"] == "held"
    clock.sleep(0.6)
    world.advance_to(clock.now())
    assert world.truth()["hold"] == "drifting"

    world, inputs, clock = make_world({**BASE, "faults": [{"kind": "release", "at_s": 0.2}]})
    clock.sleep(0.3)
    world.advance_to(clock.now())
    assert world.truth()["hold"] == "drifting"

    world, inputs, clock = make_world({**BASE, "faults": [{"kind": "focus_drift", "at_s": 0.0, "rate_um_s": 5.0}]})
    assert world.truth()["polar_body_in_focus"]
    z0 = world.truth()["focal_plane_z_um"]
    clock.sleep(2.0)
    world.advance_to(clock.now())
    assert not world.truth()["polar_body_in_focus"]
    assert world.truth()["focal_plane_z_um"] - z0 == pytest.approx(10.0, abs=0.01)


def test_world_accepts_a_packaged_scenario_name() -> None:
    world = World("soft_slippery", 2, SimClock(), Inputs())
    assert world.scenario.name == "soft_slippery"
    assert world.scenario.mechanics.young_modulus_kpa == 6.0

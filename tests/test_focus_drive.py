"""The microscope's focus drive on the emulated bench: the ProScan's Z axis moves the focal
plane the camera renders (real ptys, rendered frames), and the orchestrator's refocus on the
polar body for the settled final check (orient/orchestrator/refocus.py)."""

from __future__ import annotations

import pytest

from firmware_emulator.bench.world import StaticInputs, World
from firmware_emulator.clock import SimClock
from orient.vision.sharpness import window_sharpness
from rig.emulated import open_emulated_rig

ELEVATED = {"polar_body": {"elevation_deg": 4.0}, "camera": {"focus_offset_um": 0.0}}


def test_the_world_focal_plane_follows_the_focus_drive() -> None:
    with open_emulated_rig(5, ELEVATED) as bench:
        rig = bench.rig
        assert rig.initialise()["stage"].has_focus
        z0 = bench.truth()["focal_plane_z_um"]
        rig.stage.move_focus_to(2.5)
        bench.clock.sleep(0.01)
        bench.world.advance_to(bench.clock.now())
        assert bench.truth()["focal_plane_z_um"] - z0 == pytest.approx(2.5, abs=1e-9)
        assert bench.world.inputs.focus_um() == pytest.approx(2.5)
        rig.stage.move_focus_by(-4.0)
        frame = rig.camera.grab()
        assert frame.truth["polar_body_defocus_um"] == pytest.approx(bench.truth()["polar_body_defocus_um"])
        assert bench.truth()["focal_plane_z_um"] - z0 == pytest.approx(-1.5, abs=1e-9)


def test_the_polar_body_is_sharpest_where_the_drive_brings_it_into_focus() -> None:
    with open_emulated_rig(5, ELEVATED) as bench:
        rig = bench.rig
        rig.initialise()
        dz_um = bench.truth()["polar_body_defocus_um"]      # ~4 µm above the working plane
        assert dz_um > 3.0
        scores = {}
        for z in (0.0, dz_um / 2, dz_um):
            rig.stage.move_focus_to(z)
            frame = rig.camera.grab()
            x, y = frame.truth["polar_body_px"]
            scores[z] = window_sharpness(frame.image, x, y, 9.0 / rig.config.camera.um_per_px)
        assert scores[dz_um] > scores[dz_um / 2] > scores[0.0]
        assert abs(frame.truth["polar_body_defocus_um"]) < 0.1


def test_a_bench_without_a_focus_drive_keeps_its_focal_plane() -> None:
    with open_emulated_rig(5, ELEVATED, device_options={"stage": {"focus_fitted": False}}) as bench:
        rig = bench.rig
        state = rig.initialise()["stage"]
        assert not state.has_focus and not rig.stage.has_focus
        z0 = bench.truth()["focal_plane_z_um"]
        assert rig.stage.position() == (0.0, 0.0)
        rig.camera.grab()
        assert bench.truth()["focal_plane_z_um"] == z0 == bench.world.scenario.camera.focus_offset_um


def test_static_inputs_carry_a_focus_position_and_others_read_as_none() -> None:
    clock = SimClock()
    world = World(ELEVATED, 3, clock, StaticInputs(suction=30.0, focus=1.5))
    assert world.focal_plane_z_um() == pytest.approx(1.5)

    class NoFocus:
        def injection_tip_um(self): return (200.0, 0.0, 0.0)
        def holding_tip_um(self): return (0.0, 0.0, 0.0)
        def stage_um(self): return (0.0, 0.0)
        def suction_pa(self): return 30.0

    assert World(ELEVATED, 3, SimClock(), NoFocus()).focal_plane_z_um() == pytest.approx(0.0)


def test_a_faint_polar_body_above_the_focal_plane_now_ends_within_1_degree() -> None:
    """Experiment seed 1, oocyte 4 trial 7 (LQR): the polar body 4.1° below the equator, ~3.5 µm
    out of the working plane. Without a focus drive the run ended "reached" 1.22° off (true);
    with one each settled check refocuses on it and the run ends under 1°."""
    from orient.experiment.design import draw_design
    from orient.orchestrator import run_emulated

    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"the polar body CNN cannot be loaded ({type(exc).__name__}: {exc})")
    design = draw_design(1)
    trial = next(t for t in design.trials if (t.oocyte, t.trial) == (4, 7))
    s = run_emulated(trial.seed, scenario=trial.scenario, controller="lqr", target_rad=design.target_rad)
    assert s["reached"] and s["fault"] is None
    # the settled checks refocus (before the centre regressor at ~ -4 µm; with it the run turns the body to the
    # target by another path: its one settled check refocuses at +0.25 µm and it ends 0.03° off)
    assert s["refocus_offsets_um"] and all(-5.0 < z < 5.0 for z in s["refocus_offsets_um"])
    assert s["truth"]["final_error_deg"] < 1.0 and s["truth"]["max_deformation_um"] < 4.0

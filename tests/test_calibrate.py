"""`orient calibrate` against emulated benches whose mounting is hidden, and the pieces it rests on:
the hidden geometry's draw, the one bench → image transform, the turned image map, the manipulator
frames with measured axes, and the rig file's [calibration] section."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from orient.calibration import ImageCalibration
from orient.cli import main
from orient.commands.calibrate import calibrate_emulated, errors_against
from rig.config import (CalibrationConfig, CameraCalibration, ConfigError, PipetteCalibration, load_rig_config,
                        write_calibration)
from rig.emulated import draw_scenario, hidden_geometry, load_scenario_file, render_frame
from rig.rig import ManipulatorFrame


def test_a_hidden_mounting_is_drawn_apart_from_everything_else() -> None:
    plain = draw_scenario(None, 7)
    hidden = draw_scenario(load_scenario_file("hidden_mounting"), 7)
    assert not plain.mounting.hidden and plain.camera.rotation_deg == 0.0 and plain.camera.um_per_px == 0.36
    assert hidden.mounting.hidden and hidden.mounting.dish_texture
    assert abs(hidden.camera.um_per_px / 0.36 - 1.0) <= 0.05 and 0 < abs(hidden.camera.rotation_deg) <= 3.0
    assert hidden.oocyte == plain.oocyte and hidden.polar_body == plain.polar_body and hidden.debris == plain.debris
    # a drawn scenario written back is not turned a second time
    again = draw_scenario({k: v for k, v in hidden.to_dict().items() if k != "seed"}, 7)
    assert again.camera == hidden.camera and again.injection == hidden.injection


@pytest.mark.parametrize("tip_radius_um", [0.7, 1.5])
def test_the_injection_glass_front_is_drawn_at_the_worlds_tip_point(tip_radius_um) -> None:
    """What touches the zona in the world is what the camera shows as the glass's front, whatever the tip's
    radius (drawn once as a rounded tip centred on the touching point, its front a radius ahead: the
    calibration then put the tip 1.2 x (r - 1 µm) off)."""
    from scipy import ndimage

    scenario = {"injection": {"tip_radius_um": tip_radius_um}}
    here, truth = render_frame(5, scenario, injection_tip_um=(200.0, 10.0, 0.0))
    away, _ = render_frame(5, scenario, injection_tip_um=(260.0, 10.0, 0.0))   # the glass 60 µm back
    tx, ty = truth["injection_tip_px"]
    xs = np.arange(tx - 12.0, tx + 12.0, 0.1)          # along the pipette, which points to −x here
    change = ndimage.map_coordinates(np.abs(away.astype(float) - here.astype(float)), [np.full_like(xs, ty), xs],
                                     order=1)
    assert abs(xs[int(np.argmax(change))] - tx) <= 0.5   # the dark front rim on the touching point


def test_the_frame_truth_follows_the_hidden_transform() -> None:
    """The rendered truth (zona, tips) agrees with the turned, scaled map from the bench frame."""
    scenario = load_scenario_file("hidden_mounting")
    image, truth = render_frame(5, scenario, injection_tip_um=(200.0, 10.0, 0.0))
    sc = draw_scenario(scenario, 5)
    cam = ImageCalibration(sc.camera.um_per_px, *sc.camera.holding_tip_px, math.radians(sc.camera.rotation_deg))
    assert truth["rotation_deg"] == pytest.approx(sc.camera.rotation_deg)
    assert truth["injection_tip_px"] == pytest.approx(list(cam.to_image(200.0, 10.0)), abs=1e-6)
    pb = truth["bench"]["polar_body_um"]
    assert truth["polar_body_projected_px"] == pytest.approx(list(cam.to_image(*pb[:2])), abs=1e-6)
    assert cam.to_bench(*cam.to_image(12.0, -34.0)) == pytest.approx((12.0, -34.0))
    assert image.shape == (966, 1296)


def test_a_frame_with_measured_axes_puts_the_tip_where_it_was_asked() -> None:
    yaw = math.radians(2.5)
    axes = ((math.cos(yaw), math.sin(yaw), 0.0), (-math.sin(yaw), math.cos(yaw), 0.0), (0.01, 0.0, 1.0))
    frame = ManipulatorFrame((180.0, 12.0, 0.0), (-1.0, 0.0, 0.0), axes)
    target = (130.0, -20.0, 3.0)
    assert frame.to_bench(frame.to_axes(target)) == pytest.approx(target)
    plain = ManipulatorFrame((180.0, 12.0, 0.0))
    assert plain.to_axes(target) == {"x": -50.0, "y": -32.0, "z": 3.0}


def test_the_rig_file_keeps_its_text_and_a_backup(tmp_path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("# my bench\n[camera]\num_per_px = 0.36   # nominal\n")
    cal = CalibrationConfig(camera=CameraCalibration(um_per_px=0.371, rotation_deg=-1.2))
    backup = write_calibration(rig, cal)
    assert backup.read_text() == "# my bench\n[camera]\num_per_px = 0.36   # nominal\n"
    pipettes = CalibrationConfig(injection=PipetteCalibration(origin_um=[200.0, 3.0, 0.0], x_axis=[1.0, 0.0, 0.0],
                                                              y_axis=[0.0, 1.0, 0.0], z_axis=[0.0, 0.0, 1.0]))
    write_calibration(rig, pipettes)  # the camera's, written before, stays
    text = rig.read_text()
    assert text.startswith("# my bench\n[camera]\num_per_px = 0.36   # nominal\n") and text.count("[calibration.camera]") == 1
    config = load_rig_config(rig)
    assert config.camera_um_per_px == pytest.approx(0.371) and config.camera_rotation_deg == pytest.approx(-1.2)
    assert config.calibration.injection.origin_um == [200.0, 3.0, 0.0] and not config.calibration.holding.measured
    rig.write_text(text + "[calibration.stage]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) in \[calibration\]: stage"):
        load_rig_config(rig)


@pytest.mark.parametrize("seed", [4, 7])
def test_calibration_finds_the_hidden_geometry(seed: int) -> None:
    cal, report, truth = calibrate_emulated(seed, "all")
    errors = errors_against(cal, truth, "all")
    assert abs(errors["camera"]["scale_pct"]) <= 1.0 and abs(errors["camera"]["rotation_deg"]) <= 0.5, errors
    for name in ("holding", "injection"):
        assert errors[name]["tip_um"] <= 2.0, errors
        assert all(errors[name][f"{a}_axis_deg"] <= 1.0 for a in "xyzt"), errors
    assert errors["within_bounds"] and report["camera"]["patches"] >= 20
    # what the pipettes calibration measured really is the truth's map (not the nominal one)
    assert np.linalg.norm(np.subtract(cal.injection.origin_um[:2], truth["injection"]["origin_um"][:2])) < 2.0


def test_orient_calibrate_camera_writes_its_section(tmp_path, capsys) -> None:
    out = tmp_path / "cal.toml"
    status = main(["calibrate", "camera", "--seed", "2", "--calibration", str(out), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert status == 0 and doc["errors"]["within_bounds"] and doc["seed"] == 2
    # the file holds 6 decimals (rig.config writes round(value, 6)); the JSON the full float
    assert load_rig_config(out).calibration.camera.um_per_px == pytest.approx(doc["calibration"]["camera"]["um_per_px"],
                                                                            abs=5e-7)
    assert main(["calibrate", "camera", "--write"]) == 2  # --write needs --rig


@pytest.mark.parametrize("rotation_deg", [-2.5, 1.7])
def test_the_held_zona_gives_the_holding_tip_on_a_turned_camera(rotation_deg: float) -> None:
    """On a turned camera the pipette's axis (the bench's x) is turned too: the tip is on the contour along it."""
    from types import SimpleNamespace

    zona = SimpleNamespace(cx_px=600.0, cy_px=480.0, a_px=192.4, b_px=154.1, angle_deg=40.0)
    cal = ImageCalibration.from_held_zona(zona, 0.36, math.radians(rotation_deg))
    el = cal.ellipse_to_bench(zona)
    assert el.implicit(0.0, 0.0) == pytest.approx(1.0, abs=1e-9)
    assert el.centre_y_um == pytest.approx(0.0, abs=1e-9) and el.centre_x_um > 0


def test_a_rig_file_that_requires_calibration_refuses_to_run_without(tmp_path) -> None:
    from datetime import datetime, timedelta, timezone

    rig = tmp_path / "rig.toml"
    rig.write_text("[calibration]\nrequired = true\nmax_age_days = 30\n")
    assert main(["run", "--rig", str(rig), "--no-record"]) == 2  # refused before any port is opened
    config = load_rig_config(rig)
    assert "run `orient calibrate camera --rig" in config.calibration.refusal(str(rig))
    now = datetime.now(timezone.utc)
    measured = {"x_axis": [1.0, 0.0, 0.0], "y_axis": [0.0, 1.0, 0.0], "z_axis": [0.0, 0.0, 1.0],
                "measured_at": (now - timedelta(days=40)).isoformat()}
    write_calibration(rig, CalibrationConfig(CameraCalibration(um_per_px=0.36, measured_at=now.isoformat()),
                                             PipetteCalibration(**measured), PipetteCalibration(**measured)))
    config = load_rig_config(rig)
    assert config.calibration.required and "[calibration.holding] is 40 days old" in config.calibration.refusal("r")
    assert config.calibration.refusal("r", now=now - timedelta(days=20)) is None

"""The camera emulator's frames: format, determinism, what they show, and the camera interface.

All on real rendered frames (full size); the truth each frame carries is checked
against the pixels themselves.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from firmware_emulator.bench.world import StaticInputs, World
from firmware_emulator.camera.emulator import CameraEmulator
from firmware_emulator.clock import SimClock
from orient.cli import main as orient_main
from rig.camera import Camera, Frame, ImageFileCamera, OpenCVCamera
from rig.emulated import EmulatedCamera, render_frame
from rig.errors import DeviceError

REFERENCE = Path("/work/shared/reference-images")
IN_FOCUS = {"polar_body": {"elevation_deg": 0.0}}


def ring_mean(img: np.ndarray, z: dict, offset_px: float, n: int = 720) -> float:
    """Mean grey along the truth zona ellipse grown by `offset_px` (radially)."""
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    a, b = z["a_px"] + offset_px, z["b_px"] + offset_px
    ang = math.radians(z["angle_deg"])
    x = z["cx_px"] + a * np.cos(t) * math.cos(ang) - b * np.sin(t) * math.sin(ang)
    y = z["cy_px"] + a * np.cos(t) * math.sin(ang) + b * np.sin(t) * math.cos(ang)
    ok = (x >= 0) & (x < img.shape[1] - 1) & (y >= 0) & (y < img.shape[0] - 1)
    return float(img[y[ok].round().astype(int), x[ok].round().astype(int)].mean())


def patch(img: np.ndarray, x: float, y: float, r: int) -> np.ndarray:
    return img[int(y) - r : int(y) + r + 1, int(x) - r : int(x) + r + 1].astype(float)


def test_frame_format_and_truth_keys() -> None:
    img, truth = render_frame(11)
    assert img.shape == (966, 1296) and img.dtype == np.uint8
    for key in ("um_per_px", "polar_body_px", "polar_body_in_focus", "polar_body_visible", "polar_body_radius_px",
                "zona", "cytoplasm", "indentation_um", "orientation_deg"):
        assert key in truth
    assert truth["um_per_px"] == 0.36
    z = truth["zona"]
    assert z["a_px"] >= z["b_px"] > 0 and 0 <= z["angle_deg"] < 180
    assert set(truth["cytoplasm"]) >= {"cx_px", "cy_px", "r_px"}
    json.dumps(truth)  # plain JSON


def test_same_seed_same_frame_bit_identical_and_seeds_vary() -> None:
    a, ta = render_frame(5)
    b, tb = render_frame(5)
    c, tc = render_frame(6)
    assert np.array_equal(a, b) and ta == tb
    assert not np.array_equal(a, c)


def test_seeds_vary_what_the_detector_must_generalise_over() -> None:
    truths = [render_frame(s)[1] for s in range(12)]
    radii = [t["zona"]["a_px"] for t in truths]
    orient = [t["orientation_deg"] for t in truths]
    pb_r = [t["polar_body_radius_px"] for t in truths]
    focus = [t["polar_body_in_focus"] for t in truths]
    assert max(radii) - min(radii) > 10
    assert max(orient) - min(orient) > 90
    assert max(pb_r) - min(pb_r) > 2
    assert any(focus) and not all(focus)


def test_frame_shows_grey_background_ring_granular_interior() -> None:
    img, truth = render_frame(21, **IN_FOCUS)
    z, cy = truth["zona"], truth["cytoplasm"]
    assert 80 < np.median(img) < 200  # grey background
    edge = ring_mean(img, z, 0.0)
    outside = ring_mean(img, z, 12.0)
    assert edge < outside - 8  # the zona's outer contour is a dark ring at the truth ellipse
    high = img.astype(float) - cv2.GaussianBlur(img.astype(float), (0, 0), 6.0)  # local detail
    inner = patch(high, cy["cx_px"], cy["cy_px"], 40)
    bg = patch(high, z["cx_px"], z["cy_px"] - z["a_px"] - 60, 30)  # clear medium above the oocyte
    assert inner.std() > 2.0 * bg.std()  # granular cytoplasm vs. noise-only medium


def test_polar_body_in_focus_is_a_small_round_body_and_vanishes_far_out_of_focus() -> None:
    sharp, ts = render_frame(31, polar_body={"elevation_deg": 0.0, "azimuth_deg": 120.0})
    blurred, tb = render_frame(31, polar_body={"elevation_deg": 50.0, "azimuth_deg": 120.0})
    assert ts["polar_body_in_focus"] and ts["polar_body_visible"] and ts["polar_body_px"] is not None
    assert not tb["polar_body_in_focus"] and not tb["polar_body_visible"] and tb["polar_body_px"] is None
    x, y = ts["polar_body_px"]
    r = int(ts["polar_body_radius_px"])
    here = patch(sharp, x, y, r)
    there = patch(blurred, x, y, r)  # same place, polar body moved away and out of focus
    assert np.abs(here - there).mean() > 4.0  # the body is there in one frame, not in the other
    # blur grows with the distance from the focal plane: the body's own image (frame
    # minus the frame without it: same seed, same noise) has steeper edges in focus
    soft, tsoft = render_frame(31, polar_body={"elevation_deg": 9.0, "azimuth_deg": 120.0})
    assert not tsoft["polar_body_in_focus"] and tsoft["polar_body_visible"]

    def edge_strength(frame: np.ndarray, at: list) -> float:
        diff = frame.astype(float) - blurred.astype(float)
        p = cv2.GaussianBlur(patch(diff, at[0], at[1], r + 6), (0, 0), 1.0)
        return float(np.percentile(np.hypot(*np.gradient(p)), 90))

    assert edge_strength(sharp, ts["polar_body_px"]) > 1.4 * edge_strength(soft, tsoft["polar_body_px"])


def test_indentation_dents_the_zona_where_the_tip_presses() -> None:
    kw = {"oocyte": {"ellipticity": 0.05, "major_axis_deg": 0.0}, **IN_FOCUS}
    free, tf = render_frame(41, injection_tip_um=(400.0, 0.0, 0.0), **kw)
    c = np.array(tf["bench"]["oocyte_centre_um"])
    r = tf["bench"]["semi_axes_um"][0]
    pressed, tp = render_frame(41, injection_tip_um=(float(c[0] + r - 4.0), 0.0, 0.0), **kw)
    assert tp["indentation_um"] == pytest.approx(4.0, abs=0.3) and tf["indentation_um"] == 0.0
    # along the pipette axis, the zona's dark outer edge has moved in by ~4 µm (11 px)
    z = tf["zona"]
    x_edge = z["cx_px"] + z["a_px"]
    row_f = free[int(z["cy_px"]) - 3 : int(z["cy_px"]) + 4, :].mean(axis=0)
    row_p = pressed[int(z["cy_px"]) - 3 : int(z["cy_px"]) + 4, :].mean(axis=0)
    lo, hi = int(x_edge - 20), int(x_edge + 6)
    assert np.argmin(row_p[lo:hi]) < np.argmin(row_f[lo:hi]) - 5


def test_camera_emulator_grabs_at_30_fps_of_simulated_time_through_the_rig_interface() -> None:
    clock = SimClock()
    world = World({"polar_body": {"elevation_deg": 0.0}}, 3, clock, StaticInputs(suction=30.0))
    cam = EmulatedCamera(world, clock)
    assert isinstance(cam, Camera)
    frames = [cam.grab() for _ in range(4)]
    assert all(isinstance(f, Frame) and f.image.shape == (966, 1296) for f in frames)
    assert [round(f.t_s * 30) for f in frames] == [1, 2, 3, 4]
    assert clock.now() == pytest.approx(4 / 30)
    assert frames[0].truth is not None and frames[0].truth["frame_index"] == 1
    assert not np.array_equal(frames[0].image, frames[1].image)  # fresh sensor noise
    # bit-identical replays: same scenario and seed, same frames
    clock2 = SimClock()
    cam2 = CameraEmulator(World({"polar_body": {"elevation_deg": 0.0}}, 3, clock2, StaticInputs(suction=30.0)), clock2)
    assert np.array_equal(cam2.grab()[0], frames[0].image)


def test_image_file_camera_serves_real_images_and_opencv_camera_fails_clearly(tmp_path: Path) -> None:
    paths = sorted(REFERENCE.glob("*.png"))
    if not paths:
        img, _ = render_frame(1)
        p = tmp_path / "f.png"
        cv2.imwrite(str(p), img)
        paths = [p]
    cam = ImageFileCamera(paths)
    f = cam.grab()
    assert f.image.dtype == np.uint8 and f.image.ndim == 2 and f.truth is None
    with pytest.raises(DeviceError, match="cannot open the camera"):
        OpenCVCamera(str(tmp_path / "no-such-video.avi"))
    with pytest.raises(DeviceError):
        ImageFileCamera([tmp_path / "missing.png"])


def test_orient_render_writes_frame_and_truth(tmp_path: Path) -> None:
    out, truth = tmp_path / "f.png", tmp_path / "f.json"
    rc = orient_main(["render", "--seed", "3", "--scenario", "out_of_focus", "--out", str(out), "--truth", str(truth)])
    assert rc == 0
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert img.shape == (966, 1296) and img.dtype == np.uint8
    t = json.loads(truth.read_text())
    assert t["seed"] == 3 and t["scenario"] == "out_of_focus" and not t["polar_body_in_focus"]
    assert np.array_equal(img, render_frame(3, __import__("rig.emulated", fromlist=["x"]).load_scenario_file("out_of_focus"))[0])
    assert orient_main(["render", "--seed", "1", "--scenario", str(tmp_path / "none.toml"), "--out", str(out)]) == 2


def test_a_frame_is_the_lit_transmittance_plus_noise_in_8_bits_whichever_path_renders_it() -> None:
    """`render` lights only the boxes that changed and goes to 8 bits in one pass where no sum can be negative;
    each frame must still be exactly convertScaleAbs(illumination × T + noise) over the whole frame."""
    clock = SimClock()
    world = World({"polar_body": {"elevation_deg": 0.0}}, 3, clock,
                  StaticInputs(injection_tip=(120.0, 5.0, 0.0), suction=30.0))
    cam = CameraEmulator(world, clock)
    r = cam.renderer
    for i, forced_slow in enumerate((False, False, True, True)):
        world.inputs.injection_tip = (120.0 - 15.0 * i, 5.0, 0.0)
        scene, _ = cam.builder.build(i)
        r.render(scene)                       # sets the static layer and its floor
        if forced_slow:
            r._static_floor_dn = -1.0         # as with a dark pixel: convertScaleAbs's |x| on the whole frame
        frame = r.render(scene)
        lit = cv2.add(cv2.multiply(r.illum, r._T), r.frame_noise(scene.frame_index))
        assert np.array_equal(frame, cv2.convertScaleAbs(lit)), f"frame {i}"
    floor = r.noise_floor
    assert floor.shape == frame.shape
    assert all((r.frame_noise(k) >= floor).all() for k in range(40))   # a bound on every frame's noise

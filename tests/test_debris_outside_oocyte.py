"""Debris is never drawn inside the oocyte: a look-alike is never in focus inside the zona's outline.

The renderer draws dish debris at ±6 µm about the oocyte's middle anywhere in the image; where that
would be inside the oocyte it lies beyond the oocyte's surface (render.debris_depth_um). Checked on
real rendered frames (render_frame) with six look-alikes each, against the frame's own zona truth.
"""

from __future__ import annotations

import math

import numpy as np

from lookalikes import lookalikes_px, still_camera
from firmware_emulator.bench.scenario import draw_scenario
from firmware_emulator.camera.render import Debris, SolidPx, Sprite, debris_depth_um
from rig.emulated import render_frame

SIX = {"lookalikes": 6}
IN_FOCUS_UM = 4.0   # the emulator's in-focus bound (World.IN_FOCUS_UM)
VISIBLE_UM = 12.0   # beyond this a person would not see it (World.VISIBLE_UM)


def _inside_zona(zona: dict | None, x: float, y: float) -> bool:
    """Whether image point (x, y) lies inside the frame's zona outline (the section at the focal plane)."""
    if zona is None:
        return False
    ang = math.radians(zona["angle_deg"])
    dx, dy = x - zona["cx_px"], y - zona["cy_px"]
    u = dx * math.cos(ang) + dy * math.sin(ang)
    v = -dx * math.sin(ang) + dy * math.cos(ang)
    return (u / zona["a_px"]) ** 2 + (v / zona["b_px"]) ** 2 < 1.0


def _window_diff(a: np.ndarray, b: np.ndarray, x: float, y: float) -> float:
    ix, iy = int(round(x)), int(round(y))
    return float(np.abs(a[iy - 3:iy + 4, ix - 3:ix + 4].astype(np.int16) - b[iy - 3:iy + 4, ix - 3:ix + 4]).mean())


def test_lookalikes_inside_the_outline_are_out_of_sight_at_the_working_plane() -> None:
    """At the working plane (through the oocyte's middle) every look-alike inside the zona's outline is beyond
    visibility (it lies under or over the oocyte) and leaves the frame all but unchanged there."""
    inside = 0
    for seed in range(1_500_000, 1_500_016):
        looks = [(x, y, dz) for x, y, dz in lookalikes_px(seed, debris=SIX) if 40 < x < 1256 and 40 < y < 926]
        img, truth = render_frame(seed, debris=SIX)
        here = [(x, y, dz) for x, y, dz in looks if _inside_zona(truth["zona"], x, y)]
        if not here:
            continue
        without, _ = render_frame(seed, debris={"lookalikes": 0})
        for x, y, dz in here:
            inside += 1
            assert abs(dz) > VISIBLE_UM, (seed, x, y, dz)
            assert _window_diff(img, without, x, y) < 2.0, (seed, x, y, dz)
    assert inside >= 5  # the check is not empty: look-alikes are drawn where the oocyte is


def test_lookalikes_in_focus_lie_outside_the_outline_at_any_focal_plane() -> None:
    """Through the focus drive's range, a look-alike within the in-focus bound never lies inside that plane's zona
    outline: near the working plane the dish's own, further out only those moved beyond the oocyte's surface.
    (The frames' scene and truth, unrendered: the rendering itself is checked above and below.)"""
    in_focus = {"near": 0, "far": 0}
    for seed in range(1_500_000, 1_500_024):
        cam, _, _ = still_camera(seed, debris=SIX)
        world = cam.world
        for focus_um in (-40.0, -32.0, -24.0, -16.0, -8.0, 0.0, 8.0, 16.0, 24.0, 32.0, 40.0):
            world.inputs.focus = focus_um  # the focus drive, as the runs' focus sweeps move it
            world._sample = world._read_inputs()
            scene, truth = cam.builder.build(0)
            for x, y, dz, d in cam.renderer.debris_in(scene):
                if d.lookalike and abs(dz) <= IN_FOCUS_UM:
                    in_focus["near" if abs(focus_um) < 10 else "far"] += 1
                    assert not _inside_zona(truth["zona"], x, y), (focus_um, seed, x, y, dz)
    assert in_focus["near"] >= 50 and in_focus["far"] >= 3, in_focus


def test_a_moved_lookalike_comes_into_focus_where_it_lies() -> None:
    """A look-alike moved out of the oocyte is in focus when the focus goes to its depth (below or above the
    oocyte), outside that plane's outline, and the frame shows it there."""
    seed = 1_500_014  # its look-alike at (460, 699) was drawn inside the oocyte: now ~25 um below the working plane
    x, y, dz = next((x, y, dz) for x, y, dz in lookalikes_px(seed) if abs(dz) > VISIBLE_UM)
    focus_um = draw_scenario({}, seed).camera.focus_offset_um + dz
    over = {"camera": {"focus_offset_um": focus_um}}
    (x2, y2, dz2), = [(a, b, c) for a, b, c in lookalikes_px(seed, **over) if math.hypot(a - x, b - y) < 1.0]
    assert abs(dz2) < 0.5
    img, truth = render_frame(seed, **over)
    assert not _inside_zona(truth["zona"], x2, y2)
    without, _ = render_frame(seed, debris={"lookalikes": 0}, **over)
    assert _window_diff(img, without, x2, y2) > 5.0


def test_debris_depth_is_its_own_outside_and_beyond_the_surface_inside() -> None:
    """debris_depth_um on a sphere of radius 50 um: unchanged outside, moved to the nearer surface (grown by the
    particle's radius) inside, continuous where a particle comes in from the side."""
    ball = SolidPx(500.0, 500.0, 0.0, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), (50.0, 50.0, 50.0))
    spr = Sprite(np.ones((3, 3), np.float32), np.ones((3, 3), np.float32))
    s = 0.5  # um per px
    below, above = Debris(0, 0, spr, -2.0, 0.0, 5.0, True), Debris(0, 0, spr, 3.0, 0.0, 5.0, True)
    assert debris_depth_um(below, 500 + 56 / s, 500.0, ball, s) == -2.0   # beside it: its own depth
    assert debris_depth_um(below, 500.0, 500.0, ball, s) == -55.0        # over the centre: under it
    assert debris_depth_um(above, 500.0, 500.0, ball, s) == 55.0         # nearer the top: over it
    r = 30.0
    assert debris_depth_um(below, 500 + r / s, 500.0, ball, s) == math.floor(-math.sqrt(55.0**2 - r**2) / 0.5) * 0.5
    edge = debris_depth_um(below, 500 + 54.9 / s, 500.0, ball, s)
    assert -4.0 < edge <= -2.0
    assert debris_depth_um(below, 500.0, 500.0, None, s) == -2.0

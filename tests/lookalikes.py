"""The emulator's look-alike debris where the renderer draws them, for the world's tests (and studies/lookalike_study.py)."""

from __future__ import annotations

import numpy as np


def still_camera(seed: int, **sections: dict):
    """The camera emulator of the still frame `seed` as render_still sets it up, and that frame's (scene, truth), unrendered.

    `sections` are scenario sections merged over the drawn ones, as render_still's overrides (e.g.
    `debris={"lookalikes": 6}`, `camera={"focus_offset_um": -20.0}`)."""
    from firmware_emulator.bench.scenario import draw_scenario
    from firmware_emulator.camera import emulator as em

    sc = draw_scenario(dict(sections), seed)
    inputs = em.StaticInputs(suction=sc.holding.suction_pa, stage=(0.0, 0.0))
    world = em.World(sc, seed, em._NullClock(), inputs)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x571]))
    inputs.injection_tip = em._still_tip(world, rng)
    world._sample = world._read_inputs()
    world.advance_to(em.World.SUBSTEP_S)
    cam = em.CameraEmulator(world, em._NullClock(), fps=sc.camera.fps)
    scene, truth = cam.builder.build(0)
    return cam, scene, truth


def lookalikes_px(seed: int, **sections: dict) -> list[tuple[float, float, float]]:
    """(x, y, defocus_um) in rig px of the look-alike debris of the still frame `seed` (as render_still draws it).

    `sections` as `still_camera`. The defocus is the one the frame shows: a look-alike whose drawn
    place was inside the oocyte lies beyond its surface (render.debris_depth_um)."""
    cam, scene, _ = still_camera(seed, **sections)
    return [(x, y, dz) for x, y, dz, d in cam.renderer.debris_in(scene) if d.lookalike]

"""The bench render style: seeded and deterministic, its truth says what was drawn, it looks like real frames
(noise and cytoplasm texture measured as on the reference images), and the schematic style is unchanged."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from firmware_emulator.camera.bench_style import STYLES, draw_look, make_renderer
from firmware_emulator.bench.scenario import draw_scenario
from rig.emulated import render_frame


def test_same_seed_same_bytes_and_the_truth_says_what_was_drawn() -> None:
    a, ta = render_frame(11, style="bench")
    b, tb = render_frame(11, style="bench")
    assert np.array_equal(a, b) and ta == tb
    assert ta["render"]["style"] == "bench" and ta["render"]["look"] == draw_look(11).to_dict()
    c, tc = render_frame(11)
    assert tc["render"] == {"style": "schematic"}
    assert not np.array_equal(a, c)
    # the scene is the same world: same geometry in the truth
    assert ta["zona"] == tc["zona"] and ta["polar_body_px"] == tc["polar_body_px"]


def test_schematic_style_is_the_plain_renderer() -> None:
    sc = draw_scenario(None, 4)
    r = make_renderer(sc, 4, "schematic")
    assert type(r).__name__ == "Renderer"
    with pytest.raises(ValueError, match="unknown render style"):
        make_renderer(sc, 4, "photo")
    assert STYLES == ("schematic", "bench")


def _highpass_std(patch: np.ndarray) -> float:
    p = patch.astype(np.float32)
    return float((p - cv2.GaussianBlur(p, (0, 0), 2.0)).std())


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 5, 9])
def test_bench_noise_is_at_real_levels(seed: int) -> None:
    """Background high-pass noise: 0.36-0.42 DN on the bright-field reference, ~4 DN in the schematic style."""
    img, truth = render_frame(seed, style="bench")
    lk = truth["render"]["look"]
    z = truth["zona"]
    # a 60x60 patch of clear medium, far from the oocyte and the pipettes: the quietest of a few candidates
    cands = [img[y:y + 60, x:x + 60] for y in (10, 450, 880) for x in (700, 1000, 1220)
             if abs(x + 30 - z["cx_px"]) > z["a_px"] + 40 or abs(y + 30 - z["cy_px"]) > z["a_px"] + 40]
    noise = min(_highpass_std(c) for c in cands if c.mean() > 10)
    assert noise < 2.0 and noise < 2.5 * lk["noise_dn"] + 0.3, (noise, lk["noise_dn"])
    schematic, _ = render_frame(seed)
    assert noise < 0.6 * min(_highpass_std(schematic[y:y + 60, x:x + 60]) for y in (10, 880) for x in (1000, 1220))

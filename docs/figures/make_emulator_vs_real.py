"""docs/figures/emulator-vs-real.png: a bench-style emulator frame beside the real bright-field reference.

    .venv/bin/python docs/figures/make_emulator_vs_real.py

Left: the real reference (tests/data/reference-images/three-oocytes-brightfield.png, MIT, its
right oocyte with its polar body at ~6 o'clock). Right: the first emulator seed from 0 whose
bench look is bright-field, with a nucleus, and whose polar body is in focus, rendered at
0.36 um/px and resampled to the reference's estimated 0.45 um/px, cropped about the oocyte
to the same size. Both at their own grey levels, unprocessed.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "data" / "reference-images" / "three-oocytes-brightfield.png"
OUT = Path(__file__).with_name("emulator-vs-real.png")
REAL_UM_PER_PX = 0.45
HALF = 170   # crop half-size, px at 0.45 um/px (153 um across)


def _pick_seed() -> int:
    from firmware_emulator.camera.bench_style import draw_look
    from rig.emulated import render_frame

    for seed in range(200):
        lk = draw_look(seed)
        if lk.modality == "brightfield" and lk.nucleus and render_frame(seed)[1]["polar_body_in_focus"]:
            return seed
    raise RuntimeError("no seed below 200 fits")


def main() -> None:
    from rig.emulated import render_frame

    real = cv2.imread(str(REAL), cv2.IMREAD_GRAYSCALE)
    rx, ry = 735, 360                                      # the right oocyte, polar body included
    padded = cv2.copyMakeBorder(real, HALF, HALF, HALF, HALF, cv2.BORDER_REPLICATE)
    real_crop = padded[ry:ry + 2 * HALF, rx:rx + 2 * HALF]
    seed = _pick_seed()
    img, truth = render_frame(seed, style="bench")
    f = truth["um_per_px"] / REAL_UM_PER_PX
    small = cv2.resize(img, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    z = truth["zona"]
    cx, cy = int(round(z["cx_px"] * f)), int(round(z["cy_px"] * f))
    pad = cv2.copyMakeBorder(small, HALF, HALF, HALF, HALF, cv2.BORDER_REPLICATE)
    emu_crop = pad[cy:cy + 2 * HALF, cx:cx + 2 * HALF]
    gap = np.full((2 * HALF, 8), 255, np.uint8)
    pic = np.hstack([real_crop, gap, emu_crop])
    label = np.full((26, pic.shape[1]), 255, np.uint8)
    cv2.putText(label, "real (reference, bright-field)", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 0, 1, cv2.LINE_AA)
    cv2.putText(label, f"emulator, bench style (seed {seed})", (2 * HALF + 14, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, 0,
                1, cv2.LINE_AA)
    cv2.imwrite(str(OUT), np.vstack([label, pic]))
    print(f"wrote {OUT} (emulator seed {seed})")


if __name__ == "__main__":
    main()

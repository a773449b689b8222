"""Robust reading of microscope images (PNG, TIFF incl. 1-bit and CCITT, JPEG) to 8-bit grey.

Why: `orient analyze` is pointed at whatever a user has; every failure must become a
clear, per-file message instead of a traceback, so the other files are still analysed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageSequence, UnidentifiedImageError

from orient.errors import InputError

Image.MAX_IMAGE_PIXELS = 200_000_000  # large stitched scans are fine; decompression bombs are not


class ImageReadError(InputError):
    """A file could not be read as an image (missing, empty, truncated, not an image)."""


def to_gray_u8(array: np.ndarray) -> np.ndarray:
    """Any numeric image array (bool, uint8/16, float; grey, RGB, RGBA) to 2-D uint8 grey."""
    a = np.asarray(array)
    if a.ndim == 3:
        if a.shape[2] == 1:
            a = a[:, :, 0]
        else:
            rgb = a[:, :, :3].astype(np.float64)
            a = rgb @ np.array([0.299, 0.587, 0.114])
    if a.ndim != 2:
        raise ValueError(f"image has shape {a.shape}, expected 2-D grey or 3-D colour")
    if a.dtype == np.bool_:
        return (a.astype(np.uint8) * 255)
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    f = a.astype(np.float64)
    finite = np.isfinite(f)
    if not finite.any():
        return np.zeros(a.shape, np.uint8)
    if np.issubdtype(a.dtype, np.integer) and f[finite].min() >= 0 and f[finite].max() <= 255:
        return f.clip(0, 255).astype(np.uint8)
    lo, hi = np.percentile(f[finite], [0.1, 99.9])
    if hi <= lo:
        hi = lo + 1.0
    out = (np.where(finite, f, lo) - lo) * (255.0 / (hi - lo))
    return out.clip(0, 255).astype(np.uint8)


def _pil_to_array(img: Image.Image) -> np.ndarray:
    if img.mode == "1":
        return np.array(img, dtype=bool)
    if img.mode in ("P", "PA", "LA", "CMYK", "YCbCr", "HSV", "LAB"):
        img = img.convert("RGB" if "A" not in img.mode else "RGBA")
    if img.mode.startswith("I;16"):
        return np.array(img, dtype=np.uint16)
    return np.array(img)


def read_image(path: str | Path) -> np.ndarray:
    """Read the first frame of an image file as 2-D uint8 grey; ImageReadError naming why not."""
    p = Path(path)
    if not p.exists():
        raise ImageReadError(f"{p}: no such file")
    if p.is_dir():
        raise ImageReadError(f"{p}: is a directory, not an image")
    if p.stat().st_size == 0:
        raise ImageReadError(f"{p}: empty file")
    try:
        with Image.open(p) as img:
            frame = next(iter(ImageSequence.Iterator(img)))
            frame.load()
            array = _pil_to_array(frame)
    except UnidentifiedImageError:
        raise ImageReadError(f"{p}: not a readable PNG, TIFF or JPEG image") from None
    except (OSError, SyntaxError, ValueError, EOFError) as exc:
        raise ImageReadError(f"{p}: cannot decode image ({exc})") from None
    if array.size == 0 or min(array.shape[:2]) < 1:
        raise ImageReadError(f"{p}: image has no pixels")
    try:
        return to_gray_u8(array)
    except ValueError as exc:
        raise ImageReadError(f"{p}: {exc}") from None

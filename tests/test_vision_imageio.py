"""Reading PNG, TIFF (8/16-bit, 1-bit, CCITT G3/G4), JPEG; clear errors for unreadable files."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from orient.vision.imageio import ImageReadError, read_image, to_gray_u8


@pytest.fixture
def grey() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (40, 60)).astype(np.uint8)


def test_png_and_tiff_round_trip(tmp_path, grey) -> None:
    for name in ("a.png", "a.tif"):
        Image.fromarray(grey).save(tmp_path / name)
        assert np.array_equal(read_image(tmp_path / name), grey)


@pytest.mark.parametrize("compression", [None, "group3", "group4", "tiff_ccitt", "packbits"])
def test_one_bit_tiff_masks(tmp_path, compression) -> None:
    bits = np.zeros((30, 50), bool)
    bits[5:20, 10:40] = True
    Image.fromarray(bits).convert("1").save(tmp_path / "m.tif", compression=compression)
    out = read_image(tmp_path / "m.tif")
    assert out.dtype == np.uint8 and set(np.unique(out)) <= {0, 255}
    assert np.array_equal(out > 0, bits)


def test_sixteen_bit_tiff_is_rescaled(tmp_path) -> None:
    a = (np.arange(40 * 60).reshape(40, 60) * 20).astype(np.uint16)
    Image.fromarray(a).save(tmp_path / "w.tif")
    out = read_image(tmp_path / "w.tif")
    assert out.dtype == np.uint8 and out.min() == 0 and out.max() == 255


def test_jpeg_and_colour(tmp_path, grey) -> None:
    rgb = np.stack([grey] * 3, axis=2)
    Image.fromarray(rgb).save(tmp_path / "c.jpg", quality=95)
    out = read_image(tmp_path / "c.jpg")
    assert out.shape == grey.shape and np.abs(out.astype(int) - grey).mean() < 12


@pytest.mark.parametrize("content,why", [(b"", "empty"), (b"not an image at all", "not a readable"),
                                         (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "cannot decode")])
def test_bad_files_give_clear_errors(tmp_path, content: bytes, why: str) -> None:
    p = tmp_path / "bad.png"
    p.write_bytes(content)
    with pytest.raises(ImageReadError, match=why):
        read_image(p)


def test_missing_file_and_directory(tmp_path) -> None:
    with pytest.raises(ImageReadError, match="no such file"):
        read_image(tmp_path / "nope.png")
    with pytest.raises(ImageReadError, match="directory"):
        read_image(tmp_path)


def test_to_gray_handles_floats_and_bools() -> None:
    assert to_gray_u8(np.array([[0.0, 0.5], [1.0, np.nan]])).dtype == np.uint8
    assert to_gray_u8(np.array([[True, False]])).tolist() == [[255, 0]]

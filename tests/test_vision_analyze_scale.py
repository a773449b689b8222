"""`orient analyze` without a calibration: the scale from the zonae, the oocyte ranked first, errors on stderr."""

from __future__ import annotations

import json
import math

import cv2
import pytest

from orient.cli import main
from orient.vision.scale import zona_scale


@pytest.fixture(scope="module")
def seed0_frame(tmp_path_factory) -> tuple[str, dict]:
    from rig.emulated import render_frame

    frame, truth = render_frame(0)     # the holding pipette's rounded tip is in view: a zona-like ring
    p = tmp_path_factory.mktemp("frames") / "seed0.png"
    cv2.imwrite(str(p), frame)
    return str(p), truth


def test_analyze_estimates_the_scale_and_puts_the_oocyte_before_the_pipette_tip(seed0_frame, capsys) -> None:
    path, truth = seed0_frame
    assert main(["analyze", path, "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)[0]
    assert rec["um_per_px_estimated"] and abs(rec["um_per_px"] - 0.36) < 0.036, rec["um_per_px"]
    z, tz = rec["oocytes"][0]["zona"], truth["zona"]
    assert math.hypot(z["cx_px"] - tz["cx_px"], z["cy_px"] - tz["cy_px"]) < 10, (z, tz)
    assert rec["oocytes"][0]["cytoplasm"] is not None
    assert all(o["cytoplasm"] is None for o in rec["oocytes"][1:])


def test_analyze_at_the_rig_scale_ranks_the_oocyte_first(seed0_frame, capsys) -> None:
    path, truth = seed0_frame
    assert main(["analyze", path, "--um-per-px", "0.36", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)[0]
    assert not rec["um_per_px_estimated"] and rec["um_per_px"] == 0.36
    z, tz = rec["zona"], truth["zona"]
    assert math.hypot(z["cx_px"] - tz["cx_px"], z["cy_px"] - tz["cy_px"]) < 10, (z, tz)


def test_analyze_prints_errors_on_stderr(seed0_frame, tmp_path, capsys) -> None:
    missing = tmp_path / "missing.png"
    assert main(["analyze", str(missing), "--um-per-px", "0.36"]) == 2
    out, err = capsys.readouterr()
    assert "missing.png" in err and "error" in err and "error" not in out


def test_zona_scale_is_none_without_a_zona() -> None:
    assert zona_scale([], 0.5) is None


def test_scale_of_the_bright_field_reference_from_its_zonae() -> None:
    """labels.json estimates 0.45 um/px from the zonae by eye; the estimator (0.49) is within 12 % of it."""
    from pathlib import Path

    from orient.vision.imageio import read_image
    from orient.vision.pipeline import VisionPipeline
    from orient.vision.scale import estimate_um_per_px

    img = read_image(Path(__file__).parent / "data" / "reference-images" / "three-oocytes-brightfield.png")
    s, ests = estimate_um_per_px(VisionPipeline(), img)
    assert s is not None and abs(s - 0.45) < 0.12 * 0.45, s
    assert len(ests) == 2 and all(e.cytoplasm is not None for e in ests)

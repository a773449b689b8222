"""`orient report` (issue 7): the Fig. 8 panels of a recorded session are written, and are real images."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from orient.recording.report import PANELS, summary_rows, write_report
from recording_cases import record_case
from rig.replay import read_recording

ROOT = Path(__file__).resolve().parents[1]


def reference() -> Path | None:
    path = ROOT / "recordings" / "lqr_seed5.mcap"
    return path if path.is_file() else None


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    ref = reference()
    if ref is not None:
        return ref
    path = tmp_path_factory.mktemp("report") / "lqr_seed5.mcap"
    record_case("lqr_seed5", path)
    return path


def non_trivial(path: Path) -> None:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img is not None, f"{path} is not a readable PNG"
    assert img.shape[0] > 200 and img.shape[1] > 400
    assert np.count_nonzero(img < 250) > 0.01 * img.size, f"{path} is (nearly) blank"
    assert len(np.unique(img)) > 20, f"{path} has too few grey levels to be a plot"


def test_orient_report_writes_every_panel_and_a_summary(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "figs"
    p = subprocess.run([sys.executable, "-m", "orient", "report", str(session), "--out", str(out), "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert set(doc["figures"]) == set(PANELS)
    for name in PANELS:
        non_trivial(out / f"{name}.png")
    assert "session summary" in p.stderr and "controller" in p.stderr
    assert doc["summary"]["recording"] == "complete"


def test_a_truncated_recording_is_drawn_as_far_as_it_goes(session: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = session.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    figures = write_report(cut, tmp_path / "cut")
    for path in figures.values():
        non_trivial(path)
    rows = dict(summary_rows(read_recording(cut)))
    assert rows["recording"].startswith("truncated at t = ")


def test_an_unreadable_recording_is_exit_2_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "empty.mcap"
    bad.write_bytes(b"")
    p = subprocess.run([sys.executable, "-m", "orient", "report", str(bad)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and str(bad) in p.stderr

"""`orient analyze`, `orient train-detector`, `orient eval-detector` end to end on emulator frames."""

from __future__ import annotations

import json

import cv2
import pytest

from orient.cli import main


@pytest.fixture(scope="module")
def frame_file(tmp_path_factory) -> tuple[str, dict]:
    from rig.emulated import render_frame

    frame, truth = render_frame(3)
    p = tmp_path_factory.mktemp("frames") / "frame.png"
    cv2.imwrite(str(p), frame)
    return str(p), truth


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> str:
    out = tmp_path_factory.mktemp("models") / "tiny.pt"
    assert main(["train-detector", "--images", "12", "--seed", "5", "--epochs", "2", "--threads", "1",
                 "--out", str(out)]) == 0
    return str(out)


def test_analyze_json_one_object_per_file(frame_file, tiny_model, tmp_path, capsys) -> None:
    path, truth = frame_file
    empty = tmp_path / "empty.tif"
    empty.write_bytes(b"")
    rc = main(["analyze", path, str(empty), "--um-per-px", "0.36", "--model", tiny_model, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 2  # one file could not be read; the other was still analysed
    assert [r["file"] for r in out] == [path, str(empty)]
    good, bad = out
    assert good["error"] is None and bad["error"] and "empty" in bad["error"]
    z = good["zona"]
    assert set(z) >= {"cx_px", "cy_px", "a_px", "b_px", "angle_deg"}
    assert abs(z["cx_px"] - truth["zona"]["cx_px"]) < 4 and abs(z["a_px"] - truth["zona"]["a_px"]) < 5
    assert good["cytoplasm"] is not None
    assert good["polar_body"] is None or set(good["polar_body"]) >= {"x_px", "y_px", "p"}
    assert bad["zona"] is None and bad["polar_body"] is None


def test_analyze_human_output(frame_file, tiny_model, capsys) -> None:
    assert main(["analyze", frame_file[0], "--model", tiny_model]) == 0
    assert "zona centre" in capsys.readouterr().out


def test_analyze_rejects_bad_scale(frame_file, tiny_model) -> None:
    assert main(["analyze", frame_file[0], "--um-per-px", "0", "--model", tiny_model]) == 2


def test_eval_detector_json(tiny_model, capsys) -> None:
    rc = main(["eval-detector", "--images", "6", "--seed", "3", "--model", tiny_model,
               "--ablation-model", tiny_model, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    keys = {"accuracy", "precision", "sensitivity", "specificity", "f1", "roc_auc", "pr_auc", "threshold",
            "n_images", "ms_per_frame"}
    assert keys <= set(out) and keys <= set(out["ablation"])
    assert out["n_images"] == 6 and out["seeds"][0] >= 1_000_000
    kinds = out["frame_kinds"]
    assert kinds.get("in_focus", 0) + kinds.get("none_visible", 0) == 6  # Table I: issue 4's mix only
    ap = out["apart"]
    assert ap["n"] == kinds.get("gray", 0) + kinds.get("defocused", 0)
    assert set(ap) >= {"as_negatives", "as_positives", "alone"} and isinstance(out["errors"], list)


def test_train_detector_mines_lookalikes_and_keeps_stage2(tiny_model, tmp_path, capsys) -> None:
    """--mine-frames goes on training --cnn-from's CNN on mined look-alike negatives; --keep-stage2 keeps its verifier."""
    import torch

    from orient.vision.detector import load_model

    calibrated = tmp_path / "calibrated.pt"           # the tiny model with a temperature fitted to its scores
    blob = torch.load(tiny_model, map_location="cpu", weights_only=False)
    blob.setdefault("meta", {})["calibration"] = {"temperature": 0.5}
    torch.save(blob, calibrated)
    out = tmp_path / "mined.pt"
    assert main(["train-detector", "--images", "6", "--seed", "5", "--epochs", "1", "--threads", "1",
                 "--cnn-from", str(calibrated), "--mine-frames", "3", "--mine-epochs", "1", "--mine-repeat", "2", "--keep-stage2",
                 "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    meta = json.loads(captured.out)
    assert "calibration" not in meta and "temperature is not carried over" in captured.err   # mined: new scores
    lm = meta["lookalike_mining"]
    assert lm["frame_seeds"] == [51_000, 51_002] and lm["patches"] % 8 == 0 and lm["patch_frames"] == 6
    assert "--mine-frames 3" in meta["command"] and "--mine-repeat 2" in meta["command"] and "--keep-stage2" in meta["command"]
    old, new = load_model(tiny_model)[0], load_model(out)[0]
    assert new.stage2 is not None and meta["stage2"]["kept_from"] == str(calibrated)
    for a, b in zip(old.stage2.net.state_dict().values(), new.stage2.net.state_dict().values()):
        assert torch.equal(a, b)                       # the second stage as it was
    assert any(not torch.equal(a, b) for a, b in zip(old.state_dict().values(), new.state_dict().values()))


def test_train_detector_mining_refuses_bad_arguments(tiny_model, tmp_path) -> None:
    from orient.cli import EXIT_BAD_INPUT
    from orient.vision.train import mining_seeds

    with pytest.raises(ValueError):
        mining_seeds(0, 4001)                          # would reach the second stage's frames
    for extra in (["--keep-stage2"], ["--mine-frames", "2", "--no-balancing"], ["--mine-frames", "4001"]):
        assert main(["train-detector", "--images", "4", "--epochs", "1", "--out", str(tmp_path / "x.pt"),
                     *extra]) == EXIT_BAD_INPUT

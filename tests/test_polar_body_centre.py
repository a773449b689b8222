"""The polar body centre regressor (orient/vision/polar_body_centre.py): views, training, the shipped weights."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from polar_body_truth import tangential_px

from orient.vision import polar_body_centre as pc


@pytest.mark.parametrize("k, flip", pc._VIEWS)
def test_an_offset_turns_with_its_view_and_back(k: int, flip: bool) -> None:
    c = (pc.CROP_PX - 1) / 2
    img = np.zeros((pc.CROP_PX, pc.CROP_PX), np.float32)
    x, y = 30, 10
    img[y, x] = 1.0
    view = pc._view(torch.from_numpy(img)[None, None], k, flip)[0, 0].numpy()
    vy, vx = np.unravel_index(view.argmax(), view.shape)
    seen = pc._rotate_target(np.float64(x - c), np.float64(y - c), k, flip)
    assert (vx - c, vy - c) == pytest.approx(seen)
    assert pc._offset_of_view(*seen, k, flip) == pytest.approx((x - c, y - c))


def test_a_crop_off_the_frame_is_none_and_a_crop_is_normalised() -> None:
    frame = (np.random.default_rng(0).random((200, 300)) * 255).astype(np.uint8)
    assert pc.crop_at(frame, 5.0, 100.0, 0.36) is None
    crop = pc.crop_at(frame, 150.0, 100.0, 0.36)
    assert crop.shape == (pc.CROP_PX, pc.CROP_PX)
    assert abs(float(crop.mean())) < 1e-3 and abs(float(crop.std()) - 1.0) < 1e-2


def test_training_learns_from_crops_and_the_weights_round_trip(tmp_path) -> None:
    from rig.emulated import render_frame

    frames = [render_frame(s, polar_body={"elevation_deg": 0.0}) for s in (11, 12)]
    crops, targets = pc.training_samples(frames, 8, np.random.default_rng(0))
    assert len(crops) == 16 and np.all(np.hypot(targets[:, 0], targets[:, 1]) <= pc.START_OFF_UM + 1e-6)
    model = pc.train(crops, targets, epochs=1, seed=0)
    path = tmp_path / "centre.pt"
    pc.save(model, path, {"test": True})
    again = pc.load(path)
    x = torch.from_numpy(crops[:2])[:, None]
    assert torch.allclose(model(x), again(x))
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.pt: not a polar body centre model"):
        pc.load(tmp_path / "junk.pt")


def test_the_shipped_regressor_finds_the_centre_better_than_the_cnn_on_fresh_frames() -> None:
    """Evaluation seeds (never trained on), large bodies in focus: the regressed centre's tangential error is below
    the CNN's refined centre's (the orientation's error is the tangential one)."""
    from orient.vision.pipeline import VisionPipeline
    from rig.emulated import render_frame

    cnn = VisionPipeline(refine_polar_body_rim=False, refine_polar_body_centre=False)
    model = pc.load()
    errs: dict[str, list[float]] = {"cnn": [], "regressed": []}
    for seed in range(1_900_000, 1_900_024):
        rng = np.random.default_rng(seed)
        frame, truth = render_frame(seed, polar_body={"elevation_deg": 0.0, "radius_um": 7.2, "aspect": 1.33,
                                                      "azimuth_deg": float(rng.uniform(-180, 180))})
        cnn.reset()
        est = cnn.estimate(frame, truth["um_per_px"])
        if est.polar_body is None or truth["polar_body_px"] is None:
            continue
        x, y = est.polar_body.x_px, est.polar_body.y_px
        fx, fy = pc.refine_centre(model, frame, x, y, truth["um_per_px"])
        assert type(fx) is float and type(fy) is float        # plain floats: summaries and recordings are JSON
        errs["cnn"].append(abs(tangential_px(x, y, truth)))
        errs["regressed"].append(abs(tangential_px(fx, fy, truth)))
    assert len(errs["cnn"]) >= 18
    assert np.median(errs["regressed"]) < 0.8 * np.median(errs["cnn"])
    assert np.percentile(errs["regressed"], 90) < np.percentile(errs["cnn"], 90)


def test_train_centre_refuses_impossible_settings_with_a_clear_error(tmp_path, capsys) -> None:
    from orient.cli import main

    assert main(["train-centre", "--images", "1", "--out", str(tmp_path / "x.pt")]) == 2
    assert "--images must be >= 2" in capsys.readouterr().err
    assert main(["train-centre", "--seed", "99", "--images", "20000", "--out", str(tmp_path / "x.pt")]) == 2
    assert "training seeds must stay" in capsys.readouterr().err
    assert main(["train-centre", "--images", "4", "--out", str(tmp_path / "no" / "such" / "x.pt")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "no/such" in err


def test_training_frames_draw_hard_bodies_and_a_tip_beside_them_on_their_shares() -> None:
    """`training_polar_body`: nothing but the elevation at shares 0 (the frames of the earlier recipe), the HARD_BODY
    corner and a body within reach of the tip at shares 1; the tip then presses within the spread of the body."""
    from rig.emulated import render_frame

    plain, near = pc.training_polar_body(np.random.default_rng(3), 0.0, 0.0)
    assert set(plain) == {"elevation_deg"} and not near and abs(plain["elevation_deg"]) <= 6.0
    for seed in range(5):
        body, near = pc.training_polar_body(np.random.default_rng(seed), 1.0, 1.0)
        assert near and abs(body["azimuth_deg"]) <= pc.NEAR_TIP_AZIMUTH_DEG
        assert all(lo <= body[k] <= hi for k, (lo, hi) in pc.HARD_BODY.items())
        _, truth = render_frame(600_000 + seed, polar_body=body, tip_near_polar_body_deg=pc.NEAR_TIP_SPREAD_DEG)
        z, (bx, by), (tx, ty) = truth["zona"], truth["polar_body_px"], truth["injection_tip_px"]
        body_deg = math.degrees(math.atan2(by - z["cy_px"], bx - z["cx_px"]))
        tip_deg = math.degrees(math.atan2(ty - z["cy_px"], tx - z["cx_px"]))
        assert abs(tip_deg - body_deg) <= pc.NEAR_TIP_SPREAD_DEG + 3.0      # the zona's ellipse bends angles a little
        assert abs(tip_deg) <= 65.0 + 3.0
    with pytest.raises(ValueError, match="one places the tip"):
        render_frame(1, injection_tip_um=(0.0, 0.0, 0.0), tip_near_polar_body_deg=30.0)


def test_train_centre_refuses_a_share_outside_0_1(tmp_path, capsys) -> None:
    from orient.cli import main

    assert main(["train-centre", "--images", "4", "--hard-fraction", "1.5", "--out", str(tmp_path / "x.pt")]) == 2
    assert "--hard-fraction 1.5: a share of the frames, 0..1" in capsys.readouterr().err


def test_the_shipped_regressor_reads_the_hard_bodies_centre() -> None:
    """Evaluation seeds, bodies from the HARD_BODY corner (large, elongated, lobed) in focus at random azimuths: the
    regressed centre's tangential error has median < 0.35 px and p90 < 1.0 px (full resolution). The regressor trained
    without them (session 15's file) read the same frames at a median of 0.49 px and a p90 of 1.06 px."""
    from orient.vision.pipeline import VisionPipeline
    from rig.emulated import render_frame

    cnn = VisionPipeline(refine_polar_body_rim=False, refine_polar_body_centre=False)
    model = pc.load()
    errs: list[float] = []
    for seed in range(1_950_000, 1_950_024):
        rng = np.random.default_rng(seed)
        body = {"elevation_deg": 0.0, "azimuth_deg": float(rng.uniform(-180, 180))}
        body.update({k: float(rng.uniform(lo, hi)) for k, (lo, hi) in pc.HARD_BODY.items()})
        frame, truth = render_frame(seed, polar_body=body)
        cnn.reset()
        est = cnn.estimate(frame, truth["um_per_px"])
        if est.polar_body is None or truth["polar_body_px"] is None:
            continue
        fx, fy = pc.refine_centre(model, frame, est.polar_body.x_px, est.polar_body.y_px, truth["um_per_px"])
        errs.append(abs(tangential_px(fx, fy, truth)))
    assert len(errs) >= 20
    assert np.median(errs) < 0.35 and np.percentile(errs, 90) < 1.0


def test_inference_folds_each_batch_norm_into_its_convolution_and_refolds_after_the_weights_change() -> None:
    net = pc.load()
    x = torch.from_numpy(np.random.default_rng(3).standard_normal((8, 1, pc.CROP_PX, pc.CROP_PX)).astype(np.float32))
    with torch.inference_mode():
        assert not any(isinstance(layer, torch.nn.BatchNorm2d) for layer in net._inference_features())
        assert torch.allclose(net.infer(x), net(x), atol=1e-4)
    with torch.no_grad():                         # as a training step or load_state_dict would
        net.features[1].running_mean.add_(0.5)
    with torch.inference_mode():
        assert torch.allclose(net.infer(x), net(x), atol=1e-4)

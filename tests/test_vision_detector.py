"""The polar body CNN: patch classifier and fully convolutional map agree; training on real emulator patches."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from orient.vision.detector import HALF, PATCH_PX, PolarBodyNet, ProbabilityMapper, load_model, pick_maximum, save_model

torch.set_num_threads(1)


def test_patch_gives_one_logit() -> None:
    net = PolarBodyNet()
    assert net(torch.zeros(3, 1, PATCH_PX, PATCH_PX)).shape == (3, 1, 1, 1)


def test_dense_map_equals_patch_classifier_on_its_grid() -> None:
    torch.manual_seed(0)
    net = PolarBodyNet(channels=4, hidden1=8, hidden2=4).eval()
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (80, 90)).astype(np.uint8)
    stats = (100.0, 40.0)
    with torch.inference_mode():
        dense = torch.sigmoid(net(torch.from_numpy((img.astype(np.float32) - 100) / 40)[None, None]))[0, 0].numpy()
    mapper = ProbabilityMapper(net)
    for i, j in [(0, 0), (3, 7), (dense.shape[0] - 1, dense.shape[1] - 1)]:
        y, x = 2 * i + HALF, 2 * j + HALF  # grid cell (i, j) is the patch centred here
        patch = img[y - HALF:y + HALF + 1, x - HALF:x + HALF + 1]
        p = mapper.patch_probability(patch[None], stats)[0]
        assert p == pytest.approx(float(dense[i, j]), abs=1e-5)


def test_probability_map_peaks_where_the_model_fires() -> None:
    # a hand-made "detector" that responds to a bright centre: its map peaks on the bright spot
    net = PolarBodyNet(channels=1, hidden1=1, hidden2=1).eval()
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net.conv.weight[0, 0, 2:4, 2:4] = 1.0          # conv sees the 2x2 centre of its 6x6 window
        net.fc1.weight[0, 0, 5, 5] = 1.0               # fc1 takes the pooled cell at the patch centre
        net.fc2.weight[0, 0] = 1.0
        net.fc3.weight[0, 0] = 4.0
        net.fc3.bias[0] = -6.0
    img = np.full((120, 140), 50, np.uint8)
    img[60:64, 80:84] = 250
    prob, x0, y0 = ProbabilityMapper(net).probability_map(img, (0, 0, 140, 120), stats=(50.0, 50.0))
    d = pick_maximum(prob, x0, y0, None, 0.33)
    assert d.found and abs(d.x_px - 81.5) <= 2.5 and abs(d.y_px - 61.5) <= 2.5
    quiet = pick_maximum(np.zeros_like(prob), x0, y0, None, 0.33)
    assert not quiet.found


def test_save_and_load_round_trip(tmp_path) -> None:
    net = PolarBodyNet(channels=4, hidden1=8, hidden2=4)
    save_model(net, tmp_path / "m.pt", {"seed": 3})
    back, meta = load_model(tmp_path / "m.pt")
    assert meta == {"seed": 3}
    x = torch.randn(2, 1, PATCH_PX, PATCH_PX)
    with torch.inference_mode():
        assert torch.allclose(back(x), net.eval()(x))


def test_training_on_emulator_patches_learns_something() -> None:
    from orient.vision.dataset import build_patch_set, training_seeds
    from orient.vision.train import train_model

    data = build_patch_set(training_seeds(7, 24), seed=7)
    assert 0 < data.labels.sum() < len(data.labels)
    assert data.patches.shape[1:] == (PATCH_PX, PATCH_PX)
    res = train_model(data, epochs=2, seed=0, config={"channels": 4, "hidden1": 8, "hidden2": 8})
    assert res.val_accuracy > 0.8


def test_balancing_rotates_positives_and_drops_background() -> None:
    from rig.emulated import render_frame

    from orient.vision.dataset import frame_patches, truth_to_work
    from orient.vision.geometry import to_work

    frame, truth = render_frame(0, polar_body={"elevation_deg": 0.0})
    ft = truth_to_work(truth)
    assert ft.positive
    work = to_work(frame, ft.scale)
    rng = np.random.default_rng(0)
    pb, lb, stats = frame_patches(work, ft, rng, balanced=True)
    pu, lu, _ = frame_patches(work, ft, np.random.default_rng(0), balanced=False)
    n_pos = int(lb.sum())               # the ~13 pixels within 2 px, 8 rotations/reflections each
    assert n_pos % 8 == 0 and 9 <= n_pos // 8 <= 16
    assert lu.sum() == 1               # centre pixel only
    neg_std = pb[lb == 0].reshape(int((lb == 0).sum()), -1).std(axis=1)
    assert (neg_std >= 0.2 * stats[1]).all()


def _quiet_verifier(bias: float):
    """A verifier whose q is sigmoid(bias) everywhere (all weights zero)."""
    from orient.vision.verifier import CandidateVerifier, VerifierNet

    v = VerifierNet(channels=2, hidden=4)
    with torch.no_grad():
        for p in v.parameters():
            p.zero_()
        v.head[2].bias[0] = bias
    return CandidateVerifier(v)


def test_crop_is_square_at_the_image_edge() -> None:
    from orient.vision.verifier import CROP_PX, crop_at

    img = np.arange(60 * 70, dtype=np.int64).reshape(60, 70).astype(np.uint8)
    for x, y in [(0.0, 0.0), (69.4, 59.6), (35.0, 30.0)]:
        assert crop_at(img, x, y).shape == (CROP_PX, CROP_PX)
    c = crop_at(img, 35.0, 30.0)
    assert c[20, 20] == img[30, 35]


def test_second_stage_rescores_and_can_veto() -> None:
    from rig.emulated import render_frame

    from orient.vision.pipeline import VisionPipeline

    frame, _ = render_frame(0, polar_body={"elevation_deg": 0.0})
    model, _ = load_model()
    model.stage2 = None
    plain = VisionPipeline(model).estimate(frame, 0.36)
    assert plain.polar_body is not None and plain.best_p > 0.9
    keep = VisionPipeline(model)
    keep.fast.stage2 = _quiet_verifier(12.0)        # q ~ 1: same answer
    e = keep.estimate(frame, 0.36)
    assert e.polar_body is not None and e.best_p == pytest.approx(plain.best_p, abs=1e-4)
    veto = VisionPipeline(model)
    veto.fast.stage2 = _quiet_verifier(-3.0)        # q ~ 0.047: min(p_cnn, sqrt(q)) = 0.22 < 0.33, nothing found
    e = veto.estimate(frame, 0.36)
    assert e.polar_body is None and e.best_p == pytest.approx((1 / (1 + np.exp(3.0))) ** 0.5, rel=1e-3)


def test_second_stage_survives_save_and_load(tmp_path) -> None:
    from orient.vision.verifier import CROP_PX, VerifierNet

    net = PolarBodyNet(channels=4, hidden1=8, hidden2=4)
    v = VerifierNet(channels=2, hidden=4)
    save_model(net, tmp_path / "m.pt", {}, stage2=v)
    back, _ = load_model(tmp_path / "m.pt")
    assert back.stage2 is not None
    img = np.random.default_rng(0).integers(0, 255, (80, 80)).astype(np.uint8)
    q = back.stage2.q(img, (120.0, 50.0), [(40.0, 40.0, 0.5), (2.0, 3.0, 0.9)])
    from orient.vision.verifier import CandidateVerifier

    assert np.allclose(q, CandidateVerifier(v).q(img, (120.0, 50.0), [(40.0, 40.0, 0.5), (2.0, 3.0, 0.9)]))
    assert CROP_PX % 2 == 1


def test_verifier_learns_from_real_candidates() -> None:
    from orient.vision.train import collect_candidates, train_verifier, verifier_seeds

    model, _ = load_model()
    model.stage2 = None
    cands = collect_candidates(model, verifier_seeds(7, 30))
    assert 0 < cands.labels.sum() < len(cands.labels)
    net, info = train_verifier(cands, epochs=15, seed=0, lr=5e-3, config={"channels": 4, "hidden": 8})
    base = max(cands.labels.mean(), 1 - cands.labels.mean())
    from orient.vision.verifier import inputs

    with torch.inference_mode():
        z = net(*inputs(cands.crops, cands.stats, cands.p_cnn))
    assert float(((z > 0).numpy() == (cands.labels > 0.5)).mean()) > base

"""Tiny overfit tests (issue 12): on a handful of toy images each family's rotation head must
learn: the RGB-D training rotation error falls, the RGB selector's top-1 viewpoint accuracy
leaves chance. Deterministic (seed, 1 thread); each runs in well under 30 s on 2 cores.
Plus unit checks of PVN-Lite's parts (local-max layer, robust mean, localiser anchor)."""

import numpy as np
import pytest
import torch

from lightlab.bop.reader import BopDataset
from lightlab.models.data import load_frames
from lightlab.models.rgbd import LocalMax, PVNLite, anchor_from_cells, knn_indices, robust_mean
from lightlab.testing.toy_pose_data import write_toy_dataset
from lightlab.models.train import TrainConfig, _model_from_checkpoint, setup_determinism, train


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toyl") / "ds", np.random.default_rng(5), n_train=8, n_test=2)


def _rgbd_train_errors(toy, steps: int) -> tuple[float, dict]:
    from lightlab.models.diagnostics import evaluate_frames

    cfg = TrainConfig(str(toy), family="rgbd", width="XS", steps=steps, batch=4, lr=3e-3, img_px=64, n_points=128,
                      crop_px=32, localiser_frames_per_step=2, train_images=4, seed=0)
    ck = train(cfg)
    model, _ = _model_from_checkpoint(ck)
    ds = BopDataset(toy)
    r = evaluate_frames(model, ck, ds, load_frames(ds, "train_L3")[:4], 100)
    return r["re_median_deg"], ck


def test_rgbd_rotation_error_falls_on_a_handful_of_images(toy):
    re_start, _ = _rgbd_train_errors(toy, 1)
    re_end, ck = _rgbd_train_errors(toy, 120)
    assert np.mean(ck["losses"][-10:]) < 0.5 * np.mean(ck["losses"][:10])
    assert re_end < 0.5 * re_start and re_end < 30.0, (re_start, re_end)


@pytest.mark.parametrize("selector", ["correlation", "classifier"])
def test_rgb_selector_top1_leaves_chance_on_a_handful_of_images(toy, selector):
    from lightlab.models.diagnostics import selector_top1

    cfg = TrainConfig(str(toy), family="rgb", width="XS", steps=60, batch=4, lr=3e-3, det_px=64, n_sel_refs=8,
                      n_det_refs=3, sel_refs_per_step=8, det_refs_per_step=3, train_images=8, seed=0,
                      selector=selector, selector_pretrain_steps=60)
    ck = train(cfg)
    model, _ = _model_from_checkpoint(ck)
    frames = load_frames(BopDataset(toy), "train_L3")[:8]
    r = selector_top1(model, ck, frames, 100)
    assert r["n"] == 8 and r["chance"] == pytest.approx(1 / 8)
    assert r["top1"] >= 0.5, r
    assert all(0.0 <= r[f"{k}_median_deg"] <= 180.0 for k in ("re_oracle", "re_nearest", "re_chosen", "inplane_err")), r


def test_local_max_equals_edgeconv_with_max_before_relu():
    torch.manual_seed(0)
    layer = LocalMax(5, 7).eval()
    with torch.no_grad():
        layer.bn.weight.uniform_(0.5, 2.0)  # positive scale: the max commutes with BN and ReLU
        layer.bn.running_mean.normal_()
        layer.bn.running_var.uniform_(0.5, 2.0)
    f = torch.randn(2, 5, 20)
    xyz = torch.randn(2, 20, 3)
    idx = knn_indices(xyz, 4)
    out = layer(f, idx)
    u, v = layer.u(f), layer.v(f)
    ref = torch.empty_like(out)
    for b in range(2):
        for i in range(20):
            edges = torch.relu(layer.bn(u[b][:, idx[b, i]].T + v[b][:, i]))  # (k, C) per neighbour
            ref[b, :, i] = edges.max(0).values
    assert torch.allclose(out, ref, atol=1e-5)
    assert (idx[:, :, 0] == torch.arange(20)).all()  # each point is its own nearest neighbour


def test_robust_mean_ignores_outliers():
    rng = np.random.default_rng(0)
    blob = rng.normal([10.0, -5.0, 400.0], 1.0, (80, 3))
    outliers = rng.uniform(-200, 200, (40, 3)) + [0, 0, 400]
    mode, inl = robust_mean(np.vstack([blob, outliers]), bandwidth=5.0)
    assert np.linalg.norm(mode - [10, -5, 400]) < 0.5
    assert inl[:80].mean() > 0.95 and inl[80:].mean() < 0.1


def test_localiser_anchor_is_the_weighted_centroid():
    prob = np.zeros((3, 4, 5))
    prob[0] = 1.0
    prob[:, 1, 2] = [0.1, 0.9, 0.0]
    prob[:, 1, 3] = [0.2, 0.8, 0.0]
    xy, cells = anchor_from_cells(prob, 1)
    assert cells.sum() == 2 and np.allclose(xy, [(0.9 * 2 + 0.8 * 3) / 1.7, 1.0])
    xy, cells = anchor_from_cells(prob, 2)  # no cell of class 2: its most probable cell
    assert cells.sum() == 1 and np.isfinite(xy).all()


@pytest.mark.parametrize("point_conv,backbone", [("mlp", "vgg"), ("odconv", "vgg"), ("mlp", "condensenet"),
                                                 ("odconv", "condensenet")])
def test_rgbd_variants_share_everything_but_the_attention(point_conv, backbone):
    """For the default network and each option (ODConv point features, CondenseNet-Lite)."""
    setup_determinism(0, 1)
    models = {}
    for kind in ("none", "eca", "simam"):
        torch.manual_seed(7)
        models[kind] = PVNLite(2, "XS", kind, img_px=64, n_points=32, crop_px=32, point_conv=point_conv,
                               backbone=backbone)
    base = models["none"].state_dict()
    for kind in ("eca", "simam"):
        sd = models[kind].state_dict()
        assert all(torch.equal(base[k], sd[k]) for k in base)
        extra = set(sd) - set(base)
        assert all(k.startswith("attn_") for k in extra) and (bool(extra) == (kind == "eca"))

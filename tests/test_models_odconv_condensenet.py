"""Seed 001's options of PVN-Lite (issue 12 item 4): ODConv in the point branch and the
CondenseNet-Lite RGB backbone -- the layers themselves, the condensation schedule, training,
checkpoints, configuration, the cost counter and a tiny overfit check."""

import dataclasses

import numpy as np
import pytest
import torch

from lightlab.errors import LightlabError
from lightlab.models.condensenet import CondenseNetLite, LearnedGroupConv, condense_stage
from lightlab.models.cost import MacCounter, measure_variants, variant_key
from lightlab.models.odconv import ODConv1d
from lightlab.models.rgbd import PVNLite
from lightlab.models.train import (TrainConfig, _model_from_checkpoint, load_checkpoint, predict, save_checkpoint,
                                   train)
from lightlab.testing.toy_pose_data import write_toy_dataset

OPTIONS = [("odconv", "vgg"), ("mlp", "condensenet"), ("odconv", "condensenet")]


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toyod") / "ds", np.random.default_rng(0), n_train=16, n_test=4)


def _cfg(ds, **kw):
    base = dict(family="rgbd", width="XS", steps=4, batch=2, img_px=64, n_points=64, crop_px=32,
                localiser_frames_per_step=1)
    base.update(kw)
    return TrainConfig(str(ds), **base)


# ---------------------------------------------------------------------------- ODConv
def test_odconv_shapes_and_input_dependent_kernels():
    torch.manual_seed(0)
    conv = ODConv1d(5, 7, kernels=4)
    assert conv.weight.shape == (4, 7, 5)
    x = torch.randn(2, 5, 20)
    x[1] = 3.0 * x[1] + 1.0  # a different cloud: other mean, so other attentions
    y = conv(x)
    assert y.shape == (2, 7, 20)
    kernel, filt, chan = conv.attentions(x)
    assert kernel.shape == (2, 4) and torch.allclose(kernel.sum(1), torch.ones(2))
    assert filt.shape == (2, 7) and chan.shape == (2, 5) and ((filt > 0) & (filt < 1)).all()
    w = conv.effective_kernel(x)
    assert w.shape == (2, 7, 5)
    assert (w[0] - w[1]).abs().max() > 1e-3 * w.abs().max()  # the kernel depends on the input
    assert not torch.allclose(kernel[0], kernel[1])  # ... through the kernel attention too
    for b in range(2):  # forward = the per-sample kernel applied to every point, plus the bias
        assert torch.allclose(y[b], w[b] @ x[b] + conv.bias[:, None], atol=1e-5)
    # the same cloud gives the same kernel whatever its batch neighbours (no batch statistics)
    assert torch.allclose(conv.effective_kernel(x[:1]), w[:1], atol=1e-6)


def test_odconv_with_one_equal_kernel_is_a_modulated_static_conv():
    """With all K kernels equal the kernel attention cancels: W_eff = a_f [outer] a_c * W."""
    torch.manual_seed(1)
    conv = ODConv1d(6, 4, bias=False)
    with torch.no_grad():
        conv.weight.copy_(conv.weight[:1].expand_as(conv.weight))
    x = torch.randn(3, 6, 10)
    _, filt, chan = conv.attentions(x)
    expect = conv.weight[0][None] * filt[:, :, None] * chan[:, None, :]
    assert torch.allclose(conv.effective_kernel(x), expect, atol=1e-6)


def test_odconv_macs_hand_computed():
    torch.manual_seed(0)
    conv = ODConv1d(5, 7)  # hidden = max(5 / 4, 16) = 16
    c = MacCounter(conv)
    with torch.no_grad():
        conv(torch.randn(1, 5, 20))
    c.close()
    linear = 5 * 16 + 16 * 4 + 16 * 7 + 16 * 5  # squeeze + kernel / filter / channel heads
    own = 4 * 35 + 2 * 35 + 20 * 35  # mixture of K kernels, two modulations, per-point product
    assert c.macs == linear + own == 1246


# ---------------------------------------------------------------------------- learned group conv
def test_condense_stage_schedule():
    # C = 4: stages 1, 2, 3 at steps 12 / 6 * s = 2, 4, 6 of 12 (the first half of training)
    assert [condense_stage(s, 12) for s in range(13)] == [0, 0, 1, 1, 2, 2, 3, 3, 3, 3, 3, 3, 3]
    assert condense_stage(0, 1) == 0 and condense_stage(1, 1) == 3


def _graded_lgc() -> LearnedGroupConv:
    """cin 16, cout 8 (G = 4 groups of 2 filters: o, o + 4): column j of group g has L1 norm
    proportional to ((j + 3 g) mod 16) + 1, so each group's weakest inputs are known."""
    lgc = LearnedGroupConv(16, 8)
    with torch.no_grad():
        for o in range(8):
            g = o % 4
            lgc.weight[o] = torch.tensor([((j + 3 * g) % 16) + 1.0 for j in range(16)]) * (-1.0) ** o
    return lgc


def test_learned_group_conv_drops_the_weakest_inputs_per_group():
    lgc = _graded_lgc()
    lgc.condense_to(1)
    for g, kept in enumerate(lgc.kept_inputs()):
        rank = [((j + 3 * g) % 16) for j in range(16)]
        dropped = {j for j in range(16) if rank[j] < 4}
        assert set(kept.tolist()) == set(range(16)) - dropped, g
    lgc.condense_to(3)
    for g, kept in enumerate(lgc.kept_inputs()):
        assert {((j + 3 * g) % 16) for j in kept.tolist()} == {12, 13, 14, 15}  # the 4 strongest remain
    assert int(lgc.stage) == 3


def test_learned_group_conv_after_the_schedule():
    torch.manual_seed(0)
    lgc = LearnedGroupConv(16, 8)
    opt = torch.optim.Adam(lgc.parameters(), lr=0.1)
    x = torch.randn(2, 16, 4, 4)
    steps = 12
    for step in range(steps):  # train while condensing, as the training loop does
        lgc.condense_to(condense_stage(step, steps))
        opt.zero_grad()
        lgc(x).square().mean().backward()
        if int(lgc.stage) == 3:  # masked weights get exactly zero gradient
            assert (lgc.weight.grad[lgc.mask == 0] == 0).all()
        opt.step()
    mask = lgc.mask
    for g in range(4):
        rows = mask[g::4]
        assert (rows == rows[0]).all() and int(rows[0].sum()) == 16 // 4  # each group keeps cin / C inputs
    assert (lgc.masked_weight()[mask == 0] == 0).all()
    assert (lgc.masked_weight()[mask == 1] != 0).all()
    # the applied conv is the masked one: equal to a dense conv with the masked weight
    ref = torch.nn.functional.conv2d(x, (lgc.weight * mask)[:, :, None, None])
    assert torch.equal(lgc(x), ref)
    c = MacCounter(lgc)
    with torch.no_grad():
        lgc(x)
    c.close()
    assert c.macs == 2 * 16 * 8 * 4  # condensed cost: B * HW * cout * cin / C


def test_condensation_is_deterministic():
    masks = []
    for _ in range(2):
        torch.manual_seed(3)
        net = CondenseNetLite("XS")
        net.condense_step(6, 12)
        masks.append([m.mask.clone() for m in net.learned_group_convs()])
    assert all(torch.equal(a, b) for a, b in zip(*masks))
    assert all(int(m.stage) == 3 for m in net.learned_group_convs())


def test_condensenet_lite_interface():
    torch.manual_seed(0)
    for width, channels in (("XS", (16, 32, 64)), ("S", (32, 64, 128))):
        net = CondenseNetLite(width)
        assert net.channels == channels
        f2, f4, f8 = net(torch.rand(1, 3, 64, 96))
        assert [f.shape[1:] for f in (f2, f4, f8)] == [(channels[0], 32, 48), (channels[1], 16, 24),
                                                       (channels[2], 8, 12)]
    assert len(CondenseNetLite("XS").learned_group_convs()) == 10  # 2 + 4 + 4 dense layers


# ---------------------------------------------------------------------------- PVN-Lite with the options
@pytest.mark.parametrize("point_conv", ["mlp", "odconv"])
def test_odconv_sits_in_the_point_branch_only(point_conv):
    model = PVNLite(2, "XS", "none", img_px=64, n_points=32, crop_px=32, point_conv=point_conv)
    n_odconv = sum(isinstance(m, ODConv1d) for m in model.modules())
    assert n_odconv == (5 if point_conv == "odconv" else 0)  # point_in + U/V of both local layers


@pytest.mark.parametrize("point_conv,backbone", OPTIONS)
def test_rgbd_option_trains_and_its_checkpoint_predicts_identically(toy, tmp_path, point_conv, backbone):
    ck = train(_cfg(toy, point_conv=point_conv, rgbd_backbone=backbone, seed=2))
    assert len(ck["losses"]) == 4 and all(np.isfinite(ck["losses"]))
    assert ck["config"]["point_conv"] == point_conv and ck["config"]["rgbd_backbone"] == backbone
    path = tmp_path / "m.pt"
    save_checkpoint(ck, path)
    model, _ = load_checkpoint(path)
    in_memory, _ = _model_from_checkpoint(ck)
    if backbone == "condensenet":  # 4 steps: the schedule reached its last stage at step 2
        for m in model.backbone.learned_group_convs():
            assert int(m.stage) == 3 and int(m.mask.sum()) == m.out_channels * m.in_channels // 4
    g = torch.Generator().manual_seed(0)
    rgb, uvn, pts = torch.rand(2, 3, 32, 32, generator=g), torch.rand(2, 64, 2, generator=g) * 2 - 1, \
        torch.rand(2, 64, 9, generator=g)
    with torch.no_grad():
        a, b = model(rgb, uvn, pts), in_memory(rgb, uvn, pts)
        assert all(torch.equal(a[k], b[k]) for k in a)
        assert torch.equal(model.localise(rgb), in_memory.localise(rgb))
    s = predict(path, toy, "test_L2", tmp_path / "x_lightlab-test-L2.csv")
    assert s["n_estimates"] == 4


def test_condensenet_training_is_deterministic(toy):
    a = train(_cfg(toy, rgbd_backbone="condensenet", seed=5, steps=3))
    b = train(_cfg(toy, rgbd_backbone="condensenet", seed=5, steps=3))
    assert a["losses"] == b["losses"]
    assert a["state_dict"].keys() == b["state_dict"].keys()
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert any(k.endswith(".mask") for k in a["state_dict"])


def test_old_checkpoint_without_the_option_keys_loads_as_vgg_mlp():
    torch.manual_seed(0)
    cfg = TrainConfig("ds", family="rgbd", width="XS", img_px=64, n_points=32, crop_px=32)
    model = PVNLite(1, "XS", img_px=64, n_points=32, crop_px=32)
    config = dataclasses.asdict(cfg)
    del config["point_conv"], config["rgbd_backbone"]
    loaded, _ = _model_from_checkpoint({"config": config, "state_dict": model.state_dict(), "objects": {1: {}}})
    assert loaded.point_conv == "mlp" and loaded.backbone_kind == "vgg"


# ---------------------------------------------------------------------------- configuration
def test_option_validation_names_the_field_and_choices():
    with pytest.raises(LightlabError) as ei:
        TrainConfig("ds", family="rgbd", point_conv="pointnet++").validate()
    assert "point_conv" in str(ei.value) and "mlp | odconv" in str(ei.value) and "pointnet++" in str(ei.value)
    with pytest.raises(LightlabError) as ei:
        TrainConfig("ds", family="rgbd", rgbd_backbone="resnet").validate()
    assert "rgbd_backbone" in str(ei.value) and "vgg | condensenet" in str(ei.value)
    with pytest.raises(LightlabError) as ei:  # an RGB model has no point branch: refused, not ignored
        TrainConfig("ds", family="rgb", point_conv="odconv").validate()
    assert "RGB-D options" in str(ei.value)


def test_study_spec_and_cli_pass_the_options():
    import argparse

    from lightlab.models import cli as models_cli
    from lightlab.models.study_spec import TrainingSpec, VariantSpec

    spec = TrainingSpec(point_conv="odconv", rgbd_backbone="condensenet")
    rgbd = spec.train_config("ds", VariantSpec(family="rgbd", attention="simam"), 0, 0)
    rgb = spec.train_config("ds", VariantSpec(family="rgb", attention="simam"), 0, 0)
    assert (rgbd.point_conv, rgbd.rgbd_backbone) == ("odconv", "condensenet")
    assert (rgb.point_conv, rgb.rgbd_backbone) == ("mlp", "vgg")
    rgb.validate()
    with pytest.raises(Exception, match="point_conv"):
        TrainingSpec(point_conv="dynamic")
    assert "ODConv" in TrainingSpec.model_fields["point_conv"].description
    parser = argparse.ArgumentParser()
    models_cli.register(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["train", "--dataset", "d", "--model", "rgbd", "--out", "x.pt", "--point-conv", "odconv",
                              "--rgbd-backbone", "condensenet"])
    assert (args.point_conv, args.rgbd_backbone) == ("odconv", "condensenet")


def test_cost_table_measures_the_options():
    variants = [("rgbd", "none"), ("rgbd", "none", {"point_conv": "odconv"}),
                ("rgbd", "none", {"rgbd_backbone": "condensenet"})]
    res = measure_variants(variants, "XS", (48, 64), runs=1, warmup=0, img_px=64, n_points=64, crop_px=32)
    assert list(res) == ["rgbd-none", "rgbd-none+odconv", "rgbd-none+condensenet"]
    assert variant_key("rgbd", "eca", {"rgbd_backbone": "condensenet", "point_conv": "odconv"}) == \
        "rgbd-eca+odconv+condensenet"
    base, od, cn = res.values()
    assert od["params"] > base["params"] and od["stages"]["network"]["macs"] > base["stages"]["network"]["macs"]
    assert od["stages"]["localiser"]["macs"] == base["stages"]["localiser"]["macs"]  # ODConv: point branch only
    assert cn["stages"]["localiser"]["macs"] < base["stages"]["localiser"]["macs"]
    assert (od["point_conv"], cn["rgbd_backbone"]) == ("odconv", "condensenet")
    with pytest.raises(ValueError, match="point_conv"):
        measure_variants([("rgbd", "none", {"point_conv": "x"})], "XS", runs=1, warmup=0)
    with pytest.raises(ValueError, match="rgbd family"):
        measure_variants([("rgb", "none", {"point_conv": "odconv"})], "XS", runs=1, warmup=0)


# ---------------------------------------------------------------------------- overfit
@pytest.fixture(scope="module")
def toy_small(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toyodl") / "ds", np.random.default_rng(5), n_train=8, n_test=2)


@pytest.mark.slow
def test_rgbd_odconv_rotation_error_falls_on_a_handful_of_images(toy_small):
    """As tests/test_models_learning.py's RGB-D check, with ODConv in the point branch."""
    from lightlab.bop.reader import BopDataset
    from lightlab.models.data import load_frames
    from lightlab.models.diagnostics import evaluate_frames

    def errors(steps):
        cfg = TrainConfig(str(toy_small), family="rgbd", width="XS", steps=steps, batch=4, lr=3e-3, img_px=64,
                          n_points=128, crop_px=32, localiser_frames_per_step=2, train_images=4, seed=0,
                          point_conv="odconv")
        ck = train(cfg)
        model, _ = _model_from_checkpoint(ck)
        ds = BopDataset(toy_small)
        return evaluate_frames(model, ck, ds, load_frames(ds, "train_L3")[:4], 100)["re_median_deg"], ck

    re_start, _ = errors(1)
    re_end, ck = errors(120)
    assert np.mean(ck["losses"][-10:]) < 0.5 * np.mean(ck["losses"][:10])
    assert re_end < 0.5 * re_start and re_end < 30.0, (re_start, re_end)

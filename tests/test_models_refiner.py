"""Refiner-Lite: the pose update round trip, the in-plane alignment of references, the head's
identity start, and training/prediction with the refiner on the toy dataset."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lightlab.models.data import CropSpec, sample_crop
from lightlab.models.geometry import look_at_rotation, rot_z
from lightlab.models.refiner import (RefinerHead, aligned_references, apply_update, estimate_crop, perturb_pose,
                                     quat_to_matrix, refine_targets, refiner_loss)
from lightlab.testing.toy_pose_data import write_toy_dataset
from lightlab.models.train import TrainConfig, load_checkpoint, predict, save_checkpoint, train

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def test_update_round_trip_reaches_ground_truth():
    rng = np.random.default_rng(0)
    c = np.array([3.0, -2.0, 10.0])
    for _ in range(20):
        R_gt = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        t_gt = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(350, 700)])
        R0, t0 = perturb_pose(R_gt, t_gt, c, K, 120.0, 64, rng)
        assert not np.allclose(t0, t_gt)
        spec = estimate_crop(K, R0, t0, c, 120.0, 64)
        dR, delta, s = refine_targets(K, R0, t0, R_gt, t_gt, c, spec)
        R1, t1 = apply_update(K, R0, t0, c, spec, dR, delta, s)
        assert np.allclose(R1, R_gt, atol=1e-9) and np.allclose(t1, t_gt, atol=1e-6)
    # the identity update keeps the pose
    R2, t2 = apply_update(K, R0, t0, c, spec, np.eye(3), np.zeros(2), 0.0)
    assert np.allclose(R2, R0) and np.allclose(t2, t0)


def test_perturbation_ranges():
    rng = np.random.default_rng(1)
    c = np.zeros(3)
    R, t = np.eye(3), np.array([20.0, -10.0, 500.0])
    for _ in range(50):
        R0, t0 = perturb_pose(R, t, c, K, 100.0, 64, rng)
        ang = np.degrees(np.arccos(np.clip((np.trace(R0.T @ R) - 1) / 2, -1, 1)))
        ratio = np.linalg.norm(t) / np.linalg.norm(t0)
        assert ang <= 15.0 + 1.0  # the look-at frames of the two centres differ by a little
        assert 2**-0.3 - 1e-9 <= ratio <= 2**0.3 + 1e-9


def test_references_are_aligned_in_plane_to_the_estimate():
    """Estimate = GT rotated in-plane by a about the centre ray; the aligned reference (the GT
    crop) must look like a crop of the image with CropSpec angle -a, and not like +a."""
    rng = np.random.default_rng(2)
    img = rng.random((96, 128, 3)).astype(np.float32)
    img = np.asarray(torch.nn.functional.avg_pool2d(torch.from_numpy(img).permute(2, 0, 1)[None], 5, 1, 2)[0]
                     .permute(1, 2, 0))  # smooth, so resampling twice stays close
    Kq = np.array([[150.0, 0, 63.5], [0, 150.0, 47.5], [0, 0, 1]])
    R, t, c = Rotation.from_euler("xyz", [20, -30, 50], degrees=True).as_matrix(), np.array([5.0, -3.0, 400.0]), np.zeros(3)
    spec = estimate_crop(Kq, R, t, c, 150.0, 64)
    L = look_at_rotation(R @ c + t)
    rec = {"images": sample_crop(img, spec)[None], "R_la": np.array([L @ R])}
    a = 0.6
    R_est = L.T @ rot_z(a) @ L @ R
    out = aligned_references(rec, np.array([0]), R_est, t, c)[0]
    want = sample_crop(img, CropSpec(spec.centre_xy, spec.side_w_px, (64, 64), -a))
    wrong = sample_crop(img, CropSpec(spec.centre_xy, spec.side_w_px, (64, 64), a))
    inner = (slice(None), slice(16, 48), slice(16, 48))  # away from the zero-padded corners
    err, err_wrong = (out - want)[inner].abs().mean(), (out - wrong)[inner].abs().mean()
    assert err < 0.02 and err_wrong > 3 * err


def test_head_starts_at_identity_and_loss_is_zero_there():
    torch.manual_seed(0)
    head = RefinerHead(16, map_px=8)
    for m in head.fc[-1:]:
        torch.nn.init.zeros_(m.weight), torch.nn.init.zeros_(m.bias)
    out = head(torch.rand(2, 16, 8, 8), torch.rand(2, 4, 16, 8, 8))
    assert torch.allclose(out["R"], torch.eye(3).expand(2, 3, 3), atol=1e-6)
    loss = refiner_loss(out, torch.eye(3).expand(2, 3, 3), torch.zeros(2, 2), torch.zeros(2))
    assert float(loss.detach()) < 1e-10
    q = torch.tensor([[np.cos(0.25), 0, 0, np.sin(0.25)]], dtype=torch.float32)  # 0.5 rad about z
    assert torch.allclose(quat_to_matrix(q)[0], torch.tensor(rot_z(0.5), dtype=torch.float32), atol=1e-6)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toyref") / "ds", np.random.default_rng(0), n_train=16, n_test=4)


def _cfg(ds, **kw):
    base = dict(family="rgb", width="XS", steps=2, batch=2, det_px=64, n_sel_refs=6, n_det_refs=3, refiner_steps=3,
                refiner_refs=2)
    base.update(kw)
    return TrainConfig(str(ds), **base)


def test_refiner_training_deterministic_and_leaves_detector_alone(toy):
    a = train(_cfg(toy, seed=3))
    b = train(_cfg(toy, seed=3))
    assert a["losses"] == b["losses"] and len(a["losses"]) == 5
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert any(k.startswith("refiner.") for k in a["state_dict"])
    plain = train(_cfg(toy, seed=3, refiner_steps=0))
    for k, v in plain["state_dict"].items():  # the refiner phase freezes everything shared
        assert torch.equal(v, a["state_dict"][k]), k


def test_refiner_added_later_gives_the_same_bytes(toy):
    """A study resumes by refining finished units: that must equal training in one go."""
    from lightlab.errors import LightlabError
    from lightlab.models.train import refine_checkpoint

    one_go = train(_cfg(toy, seed=4))
    plain = train(_cfg(toy, seed=4, refiner_steps=0))
    later = refine_checkpoint(plain, refiner_steps=3)
    assert later["losses"] == one_go["losses"] and later["config"] == one_go["config"]
    assert later["state_dict"].keys() == one_go["state_dict"].keys()
    assert all(torch.equal(later["state_dict"][k], one_go["state_dict"][k]) for k in one_go["state_dict"])
    assert later["refiner_train_time_s"] > 0 and later["train_time_s"] > plain["train_time_s"]
    with pytest.raises(LightlabError, match="already has a refiner"):
        refine_checkpoint(one_go, refiner_steps=3)
    # a checkpoint trained from another working directory (relative dataset path) is refined
    # on the dataset folder given, as the study does
    moved = {**plain, "config": {**plain["config"], "dataset": "elsewhere/relative/ds"}}
    again = refine_checkpoint(moved, refiner_steps=3, dataset=toy)
    assert all(torch.equal(again["state_dict"][k], one_go["state_dict"][k]) for k in one_go["state_dict"])


def test_predict_with_refiner_writes_finite_poses(toy, tmp_path):
    ck = train(_cfg(toy, seed=0, refine_iters=2))
    path = tmp_path / "r.pt"
    save_checkpoint(ck, path)
    model, _ = load_checkpoint(path)
    assert model.refiner is not None and model.refine_iters == 2
    out = tmp_path / "xrefine_lightlab-test-L2.csv"
    s = predict(path, toy, "test_L2", out)
    assert s["n_estimates"] == 4
    for ln in out.read_text().strip().splitlines()[1:]:
        R = np.array([float(v) for v in ln.split(",")[4].split()]).reshape(3, 3)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-5)
        assert np.all(np.isfinite([float(v) for v in ln.split(",")[5].split()]))


@pytest.mark.slow
def test_refiner_loss_decreases(toy):
    ck = train(_cfg(toy, seed=0, refiner_steps=40, batch=4, lr=2e-3))
    rl = ck["losses"][2:]
    assert np.mean(rl[-8:]) < 0.8 * np.mean(rl[:8]), (np.mean(rl[:8]), np.mean(rl[-8:]))

"""Wiring checks: ground-truth network outputs, pushed through the real data path and the
real decoding/voting/composition, must give back the GT pose."""

import numpy as np
import pytest

from lightlab.bop.reader import BopDataset
from lightlab.models.data import OBJ_SPAN, apparent_size_px, load_frames, load_objects
from lightlab.models.geometry import compose_pose, inplane_angle, look_at_rotation
from lightlab.models.rgb import build_references
from lightlab.models.rgbd import PVNLite, vote_pose
from lightlab.models.rgbd_data import InstanceMaps, crop_inputs, mask_anchor
from lightlab.testing.toy_pose_data import write_toy_dataset


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "ds", np.random.default_rng(1), n_train=12, n_test=2)


def test_rgbd_gt_offsets_vote_back_to_gt_pose(toy):
    ds = BopDataset(toy)
    frames = load_frames(ds, "train_L3")
    obj = load_objects(ds)[1]
    model = PVNLite(1, "XS", img_px=64, n_points=256, crop_px=32)
    maps = InstanceMaps(ds)
    for f in frames[:4]:
        g = f.gts[0]
        anchor_px, anchor_depth_mm = mask_anchor(f, maps.get(f), g["gt_id"])
        d = crop_inputs(model, f, f.rgb(), anchor_px, anchor_depth_mm, obj.diameter_mm, np.random.default_rng(1),
                        maps.get(f))
        sel = d["inst"] == 1
        assert sel.sum() >= 16
        xyz = d["xyz"][sel]
        kp_cam = obj.keypoints_mm @ g["R"].T + g["t"]
        c_cam = g["R"] @ obj.centre_mm + g["t"]
        R, t, n_in = vote_pose(xyz, xyz[:, None] - kp_cam[None], xyz - c_cam, obj.keypoints_mm, obj.centre_mm,
                               obj.diameter_mm)
        assert np.abs(R - g["R"]).max() < 1e-6 and np.abs(t - g["t"]).max() < 1e-4
        # the back-projected points lie on the cube surface (depth PNG quantisation 0.1 mm)
        p_obj = (xyz - g["t"]) @ g["R"]
        assert np.abs(np.abs(p_obj).max(1) - 30.0).max() < 0.3


def test_rgb_gt_composition_with_nearest_reference(toy):
    ds = BopDataset(toy)
    frames = load_frames(ds, "train_L3")
    objects = load_objects(ds)
    refs = build_references(frames, objects, n_sel=12, n_det=4, sel_px=64)[1]
    obj = objects[1]
    for f in frames[:5]:
        g = f.gts[0]
        c_cam = g["R"] @ obj.centre_mm + g["t"]
        p = (f.K @ c_cam)[:2] / c_cam[2]
        size = apparent_size_px(f.K, c_cam, obj.diameter_mm)
        qdir = -(g["R"].T @ g["t"]) / np.linalg.norm(g["t"])
        r = int(np.argmax(refs["dirs"] @ qdir))
        R_q_la = look_at_rotation(c_cam) @ g["R"]
        ang = inplane_angle(R_q_la, refs["R_la"][r])
        R, t = compose_pose(f.K, p, size / (OBJ_SPAN * 64), ang, refs["R_la"][r], refs["d_mm"][r],
                            refs["f_px"][r], obj.centre_mm)
        assert np.linalg.norm(t - g["t"]) < 1e-6  # position and distance are exact
        # this frame is itself a reference: then the rotation is exact too
        if refs["dirs"][r] @ qdir > 1 - 1e-9:
            assert np.abs(R - g["R"]).max() < 1e-9
        re = np.degrees(np.arccos(np.clip((np.trace(R @ g["R"].T) - 1) / 2, -1, 1)))
        assert re < 90  # bounded by the viewpoint discretisation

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


def test_gt_crop_rotation_errors_split_the_error_into_its_stages():
    """A query seen like the reference but turned 30 deg in-plane: the true angle gives back
    the pose exactly, a predicted angle of 0 costs exactly 30 deg, and choosing a reference
    seen from 90 deg elsewhere costs the view choice."""
    from scipy.spatial.transform import Rotation

    from lightlab.models.diagnostics import gt_crop_rotation_errors
    from lightlab.models.geometry import reference_lookat, rot_z

    K = np.array([[300.0, 0, 128], [0, 300.0, 96], [0, 0, 1]])
    centre = np.array([1.0, -2.0, 30.0])
    R_ref = Rotation.from_euler("xyz", [110, 20, -35], degrees=True).as_matrix()
    c_cam = np.array([20.0, -15.0, 400.0])
    L = look_at_rotation(c_cam)
    R_q = L.T @ rot_z(np.radians(30.0)) @ L @ R_ref     # the same view, turned in-plane about the ray
    t_q = c_cam - R_q @ centre
    R_other = R_ref @ Rotation.from_euler("z", 90, degrees=True).as_matrix()  # object turned 90 deg
    refs = [reference_lookat(K, R, c_cam) for R in (R_ref, R_other)]
    ref = {"R_la": np.array([r[0] for r in refs]), "d_mm": np.array([r[1] for r in refs]),
           "f_px": np.array([300.0, 300.0])}
    exact = gt_crop_rotation_errors(K, R_q, t_q, centre, ref, 0, 0, np.radians(30.0), np.radians(30.0))
    assert exact["re_oracle"] == pytest.approx(0.0, abs=1e-5)
    assert exact["re_nearest"] == pytest.approx(0.0, abs=1e-5) and exact["inplane_err"] == pytest.approx(0.0, abs=1e-9)
    off = gt_crop_rotation_errors(K, R_q, t_q, centre, ref, 0, 1, 0.0, np.radians(30.0))
    assert off["re_oracle"] == pytest.approx(0.0, abs=1e-5)
    assert off["re_nearest"] == pytest.approx(30.0, abs=1e-6) and off["inplane_err"] == pytest.approx(30.0, abs=1e-9)
    assert off["re_chosen"] == pytest.approx(90.0, abs=1e-5)

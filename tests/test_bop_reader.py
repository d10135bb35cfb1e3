"""BopDataset: layout discovery, typed fields, paths and errors."""

import numpy as np
import pytest

from lightlab.bop.reader import BopDataset
from lightlab.errors import DatasetError
from lightlab.testing.eval_data import write_synthetic_dataset
from lightlab.io.atomic import atomic_write_json, atomic_write_png


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    r = write_synthetic_dataset(tmp_path_factory.mktemp("r") / "synth", np.random.default_rng(0),
                                levels=(("L1", 10.0), ("L3", 1000.0)), n_scenes=2, n_images=2, detail=0)
    atomic_write_png(r / "test_L1" / "000000" / "depth" / "000001.png", np.array([[0, 10], [65535, 3]], np.uint16))
    atomic_write_json(r / "train_pbr" / "000003" / "scene_gt.json", {})
    return r


def test_missing_root(tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        BopDataset(tmp_path / "nope")


def test_layout(root):
    ds = BopDataset(root)
    assert ds.splits() == ["test_L1", "test_L3", "train_pbr"]
    assert ds.scene_ids("test_L1") == [0, 1]
    assert ds.root == root


def test_scene_files_are_typed(root):
    ds = BopDataset(root)
    cam = ds.scene_camera("test_L1", 0)
    assert sorted(cam) == [0, 1]
    assert cam[0]["cam_K"].shape == (3, 3) and cam[0]["cam_K"][2, 2] == 1.0
    assert cam[0]["depth_scale"] == 1.0
    gt = ds.scene_gt("test_L1", 0)
    assert gt[0][0]["obj_id"] == 1 and gt[0][0]["cam_R_m2c"].shape == (3, 3) and gt[0][0]["cam_t_m2c"].shape == (3,)
    assert abs(np.linalg.det(gt[0][0]["cam_R_m2c"]) - 1) < 1e-9
    assert ds.scene_gt_info("test_L1", 0)[1][0]["visib_fract"] == 0.9
    assert ds.scene_light("test_L1", 0)[0]["level"] == "L1"
    assert ds.scene_light("train_pbr", 3) is None
    assert ds.lightlab_info()["reference"] == "L3"
    assert ds.test_targets()[0] == {"scene_id": 0, "im_id": 0, "obj_id": 1, "inst_count": 1}


def test_models(root):
    ds = BopDataset(root)
    info = ds.models_info()
    assert sorted(info) == [1, 2] and "symmetries_continuous" in info[2]
    assert ds.models_info(None) == info
    V, F = ds.model_mesh_mm(1)
    assert V.shape == (8, 3) and F.shape == (12, 3)
    np.testing.assert_allclose(V.max(axis=0), [50, 35, 20])
    assert ds.model_mesh_mm(1) is ds.model_mesh_mm(1)  # cached
    with pytest.raises(DatasetError, match="obj_000009.ply"):
        ds.model_mesh_mm(9)


def test_paths_and_depth(root):
    ds = BopDataset(root)
    assert ds.image_path("test_L1", 0, 5, "rgb").name == "000005.png"
    assert ds.image_path("train_pbr", 3, 5, "rgb").suffix == ".jpg"
    assert ds.image_path("train_pbr", 3, 5, "depth").suffix == ".png"
    assert ds.mask_path("test_L1", 0, 1, 2, visib=True).as_posix().endswith("mask_visib/000001_000002.png")
    assert ds.mask_path("test_L1", 0, 1, 2, visib=False).parent.name == "mask"
    d = ds.read_depth_mm("test_L1", 0, 1)
    assert d.dtype == np.float64
    np.testing.assert_array_equal(d, [[0, 10], [65535, 3]])
    with pytest.raises(DatasetError, match="depth"):
        ds.read_depth_mm("test_L1", 0, 0)
    with pytest.raises(DatasetError):
        ds.image_path("test_L1", 0, 0, "ir")


def test_missing_files_name_path(root, tmp_path):
    ds = BopDataset(root)
    with pytest.raises(DatasetError, match="scene folder not found"):
        ds.scene_gt("test_L1", 42)
    with pytest.raises(DatasetError, match="scene_camera.json"):
        ds.scene_camera("train_pbr", 3)
    with pytest.raises(DatasetError, match="split folder not found"):
        ds.scene_ids("val")
    empty = BopDataset(tmp_path)
    with pytest.raises(DatasetError, match="test_targets_bop19.json"):
        empty.test_targets()
    assert empty.lightlab_info() is None

"""ICP refinement of RGB-D poses (PVN3D+ICP) and the study's stress-condition plumbing."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from lightlab.errors import LightlabError
from lightlab.models.icp import icp_model_from_mesh, icp_refine


def _mug_like_mesh():
    # an asymmetric object: a box with a handle-like bump, so rotation is observable
    body = trimesh.creation.box((80.0, 60.0, 100.0))
    bump = trimesh.creation.box((30.0, 20.0, 40.0))
    bump.apply_translation((55.0, 0.0, 10.0))
    return trimesh.util.concatenate([body, bump])


def _visible_points(mesh, R, t, n=600, seed=1):
    """Surface points whose normal faces the camera at the origin (a partial view), camera frame mm."""
    pts, fidx = trimesh.sample.sample_surface(mesh, 6 * n, seed=seed)
    cam = pts @ R.T + t
    normals = mesh.face_normals[fidx] @ R.T
    front = np.einsum("ij,ij->i", normals, cam) < 0
    return cam[front][:n]


def _rot_err_deg(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def test_icp_recovers_a_perturbed_pose():
    mesh = _mug_like_mesh()
    model = icp_model_from_mesh(mesh.vertices, mesh.faces)
    R_gt = Rotation.from_euler("xyz", [30, -20, 50], degrees=True).as_matrix()
    t_gt = np.array([15.0, -10.0, 400.0])
    obs = _visible_points(mesh, R_gt, t_gt)
    R0 = Rotation.from_rotvec(np.radians(12.0) * np.array([0.6, 0.8, 0.0])).as_matrix() @ R_gt
    t0 = t_gt + np.array([6.0, -4.0, 5.0])
    diameter = float(np.linalg.norm(mesh.extents))
    R, t, rms = icp_refine(obs, model, R0, t0, diameter, iters=30)
    assert _rot_err_deg(R, R_gt) < 1.5 and np.linalg.norm(t - t_gt) < 2.0  # started 12 deg / 9 mm off
    assert rms < 2.0 and abs(np.linalg.det(R) - 1) < 1e-9


def test_icp_is_deterministic_and_keeps_pose_without_points():
    mesh = _mug_like_mesh()
    a = icp_model_from_mesh(mesh.vertices, mesh.faces)
    b = icp_model_from_mesh(mesh.vertices, mesh.faces)
    assert np.array_equal(a.points_mm, b.points_mm)  # fixed sampling seed
    R0, t0 = np.eye(3), np.array([0.0, 0.0, 300.0])
    R, t, rms = icp_refine(np.zeros((3, 3)), a, R0, t0, 100.0)  # fewer points than min_points
    assert np.array_equal(R, R0) and np.array_equal(t, t0) and rms == float("inf")


def test_predict_with_icp_records_it_and_study_redoes_only_those_predictions(tmp_path):
    """Toy RGB-D unit: ICP at prediction is recorded in the sidecar; the study resume redoes
    the RGB-D predictions when training.icp_iters changes, and retrains nothing."""
    from lightlab.io.atomic import read_json
    from lightlab.models.study import run_study
    from lightlab.testing.toy_pose_data import write_toy_dataset

    toy = write_toy_dataset(tmp_path / "ds", np.random.default_rng(0), n_train=8, n_test=3)

    def recipe(extra: str):
        p = tmp_path / "study.yaml"
        p.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgbd, attention: none}}\n"
                     f"seeds: [0]\ntraining: {{width: XS, steps: 2, batch: 2, img_px: 64, n_points: 64{extra}}}\n"
                     "eval: {n_boot: 100}\ncost: {runs: 50}\n")
        return p

    out = tmp_path / "out"
    run_study(recipe(""), out, log=lambda m: None, allow_external_paths=True)
    side = out / "results" / "rgbdnones0_lightlab-test-L3.csv.gates.json"
    assert "icp_iters" not in read_json(side)
    mtime = (out / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns
    logs = []
    res = run_study(recipe(", icp_iters: 5"), out, log=logs.append, allow_external_paths=True)
    assert read_json(side)["icp_iters"] == 5
    assert (out / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns == mtime  # not retrained
    assert any("predictions to (re)do" in m for m in logs)
    assert res["study"]["training"]["icp_iters"] == 5
    assert "point-to-plane ICP" in (out / "study_report.md").read_text()
    logs.clear()
    run_study(recipe(", icp_iters: 5"), out, log=logs.append, allow_external_paths=True)
    assert any("trained and predicted (resumed)" in m for m in logs)


def test_stress_condition_needs_the_same_test_poses(tmp_path):
    from lightlab.models.study import _check_same_test_poses
    from lightlab.testing.toy_pose_data import write_toy_dataset

    a = write_toy_dataset(tmp_path / "a", np.random.default_rng(0), n_train=2, n_test=2)
    same = write_toy_dataset(tmp_path / "same", np.random.default_rng(0), n_train=2, n_test=2)
    other = write_toy_dataset(tmp_path / "other", np.random.default_rng(1), n_train=2, n_test=2)
    _check_same_test_poses(a, same, "stress.x")
    with pytest.raises(LightlabError, match="test poses differ") as e:
        _check_same_test_poses(a, other, "stress.x")
    assert "stress.x" in str(e.value) and "scene_gt.json" in str(e.value)


def test_stress_overrides_cut_the_training_splits(tmp_path):
    from lightlab.models.study import stress_render_overrides

    recipe = tmp_path / "r.yaml"
    recipe.write_text("name: x\nsplits:\n  train: {scenes: 50, images_per_scene: 3}\n  test: {scenes: 4}\n")
    got = stress_render_overrides(recipe, {"render.spp": 4}, {"camera.exposure.mode": "fixed"})
    assert got == {"render.spp": 4, "splits.train.scenes": 1, "splits.train.images_per_scene": 1,
                   "camera.exposure.mode": "fixed"}


def test_study_stress_spec_errors(tmp_path):
    from lightlab.errors import RecipeError
    from lightlab.models.study_spec import load_study

    (tmp_path / "d").mkdir()
    p = tmp_path / "s.yaml"
    p.write_text("name: t\ndataset: {dir: d}\nvariants:\n  - {family: rgbd, attention: none}\nseeds: [0]\n"
                 "stress:\n  - {name: fixed, overrides: {camera.exposure.mode: fixed}}\n")
    with pytest.raises(RecipeError, match="dataset.recipe"):
        load_study(p)
    p.write_text("name: t\ndataset: {dir: d}\nvariants:\n  - {family: rgbd, attention: none}\nseeds: [0]\n"
                 "stress:\n  - {name: 'bad name', overrides: {camera.exposure.mode: fixed}}\n")
    with pytest.raises(RecipeError, match="stress"):
        load_study(p)


def test_icp_flips_repair_a_pose_turned_180_degrees():
    """The voting's typical failure: the pose turned 180 deg about an object axis. Plain ICP
    stays there; the flip hypotheses find the right pose, and a right pose is kept as it is."""
    from lightlab.models.icp import icp_refine_flips

    mesh = _mug_like_mesh()
    model = icp_model_from_mesh(mesh.vertices, mesh.faces)
    centre = (mesh.bounds[0] + mesh.bounds[1]) / 2
    R_gt = Rotation.from_euler("xyz", [20, 10, 35], degrees=True).as_matrix()
    t_gt = np.array([5.0, 8.0, 420.0])
    obs = _visible_points(mesh, R_gt, t_gt)
    diameter = float(np.linalg.norm(mesh.extents))
    Rf = Rotation.from_euler("z", 180, degrees=True).as_matrix()
    R0 = Rotation.from_rotvec(np.radians(4.0) * np.array([1.0, 0.0, 0.0])).as_matrix() @ R_gt @ Rf
    t0 = t_gt + R_gt @ (centre - Rf @ centre)
    R_plain, _, _ = icp_refine(obs, model, R0, t0, diameter)
    assert _rot_err_deg(R_plain, R_gt) > 90  # plain ICP keeps the flip
    R, t, err = icp_refine_flips(obs, model, R0, t0, diameter, centre)
    assert _rot_err_deg(R, R_gt) < 2.0 and np.linalg.norm(t - t_gt) < 2.0 and err < 2.0
    R_keep, _, _ = icp_refine_flips(obs, model, R_gt, t_gt, diameter, centre)
    assert _rot_err_deg(R_keep, R_gt) < 1.0

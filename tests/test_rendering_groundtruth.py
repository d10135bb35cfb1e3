"""Pixel-centre ray-cast ground truth: z-depth, ids, multi-part objects, 3x canvas."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lightlab.types import (Instance, MaterialSpec, ObjectModel, RenderSettings, SceneSpec,
                                 SupportSpec)
from lightlab.rendering.scene import SceneRenderer
from lightlab.testing.simple_scene import (GREY, WHITE, box_model, look_at_view, part_from_trimesh,
                                    simple_K, sphere_model)

W, H = 64, 48
SETTINGS = RenderSettings(spp=4, max_depth=4)


def _scene(instances, views, support=None, lights=()):
    return SceneSpec(split="test", scene_id=1, instances=tuple(instances), support=support,
                     lights=tuple(lights), views=tuple(views), probe_position_m=np.zeros(3))


def test_depth_is_z_not_ray_length():
    # Camera 1 m above the support, looking straight down: Z is 1000 mm everywhere,
    # while the ray length grows towards the corners.
    K = simple_K(W, H, 40.0)
    view = look_at_view(0, (0, 0, 1.0), (0, 0, 0), K, W, H, up=(0, 1, 0))
    r = SceneRenderer(_scene([], [view], SupportSpec(4.0, WHITE)), SETTINGS, "llvm_ad_rgb", W, H)
    gt = r.ground_truth(view)
    assert gt.depth_z_mm.dtype == np.float64 and gt.depth_z_mm.shape == (H, W)
    np.testing.assert_allclose(gt.depth_z_mm, 1000.0, atol=2e-3)
    # Corner pixel (0, 0): ray length = Z * |K^-1 [0, 0, 1]|.
    corner = 1000.0 * np.linalg.norm(np.linalg.solve(K, [0.0, 0.0, 1.0]))
    assert gt.scene_dist_mm[0, 0] == pytest.approx(corner, abs=5e-3)
    assert np.all(gt.instance_index == -1)  # support counts as background
    assert gt.object_dist_3x_mm == []


@pytest.mark.parametrize("variant", ["llvm_ad_rgb", "scalar_rgb"])
def test_sphere_centre_projects_through_K(variant):
    # Sphere on the optical axis of a camera with an off-centre principal point: its
    # silhouette is a circle centred at (cx, cy) exactly; a half-pixel error shows at once.
    K = simple_K(W, H, 50.0, dx=5.0, dy=-3.0)  # cx = 36.5, cy = 20.5
    view = look_at_view(0, (0, -1.0, 0.3), (0, 0, 0.3), K, W, H)
    # Move the optical axis through the sphere centre: it lies at (0, 0, 0.3).
    inst = Instance(sphere_model(1, 0.1, subdivisions=4), np.eye(3), np.array([0, 0, 0.3]), gt_id=0)
    r = SceneRenderer(_scene([inst], [view]), SETTINGS, variant, W, H)
    gt = r.ground_truth(view)
    vv, uu = np.nonzero(gt.instance_index == 0)
    assert uu.mean() == pytest.approx(36.5, abs=0.05)
    assert vv.mean() == pytest.approx(20.5, abs=0.05)
    # Silhouette radius of a sphere (r = 0.1 m at d = 1 m): f * r / sqrt(d^2 - r^2) px.
    r_px = 50.0 * 0.1 / np.sqrt(1.0 - 0.01)
    assert len(uu) == pytest.approx(np.pi * r_px ** 2, rel=0.04)
    # On-axis depth: d - r = 900 mm (icosphere vertices lie on the sphere; faces slightly inside).
    assert gt.depth_z_mm[20, 36] == pytest.approx(900.0, abs=1.5)
    assert gt.depth_z_mm[0, 0] == 0.0 and gt.scene_dist_mm[0, 0] == 0.0


def _occlusion_scene():
    K = simple_K(W, H, 60.0)
    view = look_at_view(0, (0, -1.0, 0.2), (0, 0, 0.2), K, W, H)
    front = Instance(sphere_model(1, 0.05), np.eye(3), np.array([0, -0.3, 0.2]), gt_id=1)
    back = Instance(box_model(2, (0.3, 0.05, 0.2)), np.eye(3), np.array([0, 0.0, 0.2]), gt_id=0)
    clutter = Instance(box_model(0, (0.05, 0.05, 0.05)), np.eye(3), np.array([0.2, -0.2, 0.2]))
    return _scene([front, back, clutter], [view], SupportSpec(3.0, WHITE)), view


def test_instance_ids_with_occlusion_and_clutter():
    scene, view = _occlusion_scene()
    r = SceneRenderer(scene, SETTINGS, "llvm_ad_rgb", W, H)
    gt = r.ground_truth(view)
    ids = gt.instance_index
    assert ids.dtype == np.int32
    assert ids[23, 31] == 1  # the front sphere covers the image centre
    assert set(np.unique(ids)) == {-2, -1, 0, 1}
    # The back box, alone, covers the centre too: its own image sees through the sphere.
    back_alone = gt.object_dist_3x_mm[0][H:2 * H, W:2 * W]
    assert back_alone[23, 31] == pytest.approx(1000.0 * (1.0 - 0.025), abs=1.0)
    front_alone = gt.object_dist_3x_mm[1][H:2 * H, W:2 * W]
    assert np.array_equal(front_alone > 0, ids == 1)
    # Where the front sphere is visible, the scene distance equals its alone distance.
    m = ids == 1
    np.testing.assert_allclose(gt.scene_dist_mm[m], front_alone[m], atol=1e-3)
    # Occluded part of the box: in its alone image but not in the id image.
    occluded = (back_alone > 0) & (ids != 0)
    assert occluded.sum() > 50


def test_scalar_and_llvm_ground_truth_agree():
    scene, view = _occlusion_scene()
    a = SceneRenderer(scene, SETTINGS, "llvm_ad_rgb", W, H).ground_truth(view)
    b = SceneRenderer(scene, SETTINGS, "scalar_rgb", W, H).ground_truth(view)
    assert np.array_equal(a.instance_index, b.instance_index)
    np.testing.assert_allclose(a.depth_z_mm, b.depth_z_mm, atol=1e-2)
    for x, y in zip(a.object_dist_3x_mm, b.object_dist_3x_mm):
        np.testing.assert_allclose(x, y, atol=1e-2)


def test_multi_part_object_maps_to_one_gt_id():
    # A steel "blade" and a plastic "handle", one object.
    blade = trimesh.creation.box(extents=(0.2, 0.02, 0.04))
    blade.apply_translation((0.1, 0, 0))
    handle = trimesh.creation.box(extents=(0.1, 0.03, 0.05))
    handle.apply_translation((-0.05, 0, 0))
    steel = MaterialSpec(kind="conductor", name="steel", conductor="Cr", alpha=0.05)
    plastic = MaterialSpec(kind="plastic", name="black", base_color_rgb=(0.05, 0.05, 0.05), alpha=0.2)
    knife = ObjectModel(obj_id=3, name="knife", parts=(part_from_trimesh(blade, "blade", steel),
                                                       part_from_trimesh(handle, "handle", plastic)))
    K = simple_K(W, H, 100.0)
    view = look_at_view(0, (0.05, -0.6, 0.1), (0.05, 0, 0.1), K, W, H)
    inst = Instance(knife, np.eye(3), np.array([0, 0, 0.1]), gt_id=0)
    r = SceneRenderer(_scene([inst], [view]), SETTINGS, "llvm_ad_rgb", W, H)
    gt = r.ground_truth(view)
    ids = gt.instance_index
    # Blade spans x in [0, 0.2] m, handle x in [-0.1, 0]: columns right/left of the centre.
    # u = cx + f * x / Z with Z ~ 0.6 m (front faces at 0.585 / 0.585 m).
    u_blade = int(round(31.5 + 100 * (0.15 - 0.05) / 0.59))
    u_handle = int(round(31.5 + 100 * (-0.07 - 0.05) / 0.585))
    assert ids[23, u_blade] == 0 and ids[23, u_handle] == 0
    assert set(np.unique(ids)) == {-1, 0}
    assert np.array_equal(gt.object_dist_3x_mm[0][H:2 * H, W:2 * W] > 0, ids == 0)


def test_3x_canvas_extends_beyond_the_image():
    K = simple_K(W, H, 50.0)
    view = look_at_view(0, (0, -1.0, 0.3), (0, 0, 0.3), K, W, H)
    # Sphere centred on the right image edge: u = 31.5 + 50 * x / 1.0 = 64 -> x = 0.65 m.
    inst = Instance(sphere_model(1, 0.12), np.eye(3), np.array([0.65, 0, 0.3]), gt_id=0)
    r = SceneRenderer(_scene([inst], [view]), SETTINGS, "llvm_ad_rgb", W, H)
    gt = r.ground_truth(view)
    big = gt.object_dist_3x_mm[0]
    assert big.shape == (3 * H, 3 * W) and big.dtype == np.float32
    vv, uu = np.nonzero(big > 0)
    assert uu.max() >= 2 * W + 3  # beyond the right edge of the real image
    inside = big[H:2 * H, W:2 * W] > 0
    assert np.array_equal(inside, gt.instance_index == 0)
    assert inside.sum() < 0.6 * (big > 0).sum()
    # Centroid on the 3x canvas at the projected centre (+W, +H), ~ the right image edge.
    assert uu.mean() == pytest.approx(64.0 + W, abs=1.0)
    assert vv.mean() == pytest.approx(23.5 + H, abs=0.1)


def test_empty_scene_has_no_hits():
    K = simple_K(16, 12, 12.0)
    view = look_at_view(0, (0, -1.0, 0.2), (0, 0, 0.2), K, 16, 12)
    gt = SceneRenderer(_scene([], [view]), SETTINGS, "llvm_ad_rgb", 16, 12).ground_truth(view)
    assert np.all(gt.depth_z_mm == 0) and np.all(gt.scene_dist_mm == 0)
    assert np.all(gt.instance_index == -1)

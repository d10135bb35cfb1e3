"""scene_gt_info, depth quantisation, targets and COCO on hand-computed cases."""

import numpy as np
import pytest

from lightlab.bop.gt_info import (bbox_from_mask, coco_bbox_from_mask, coco_image_annotations,
                                  compute_gt_info, depth_from_dist, dist_from_depth,
                                  enumerate_test_targets, enumerate_test_targets_bop24, image_targets,
                                  mask_to_rle, quantize_depth, rle_to_mask, visib_mask_bop19)

W, H = 10, 8
K = np.array([[100.0, 0.0, 4.5], [0.0, 120.0, 3.5], [0.0, 0.0, 1.0]])


def canvas_rect(x0, y0, w, h, dist_mm=500.0):
    """3x-canvas distance image with a w x h rectangle whose top-left pixel is image (x0, y0)."""
    c = np.zeros((3 * H, 3 * W))
    c[H + y0:H + y0 + h, W + x0:W + x0 + w] = dist_mm
    return c


def scene_png_from_dist(dist_img_mm, depth_scale=1.0):
    """Depth PNG whose ray distance equals ``dist_img_mm`` (0 stays 0)."""
    png, _ = quantize_depth(depth_from_dist(dist_img_mm, K), depth_scale)
    return png


def test_dist_from_depth_principal_point_and_corner():
    Ki = np.array([[50.0, 0, 2.0], [0, 40.0, 1.0], [0, 0, 1]])
    depth = np.full((3, 5), 1000.0)
    dist = dist_from_depth(depth, Ki)
    assert dist[1, 2] == 1000.0
    assert dist[0, 0] == pytest.approx(1000.0 * np.sqrt((2 / 50) ** 2 + (1 / 40) ** 2 + 1), rel=1e-12)
    assert dist[2, 4] == pytest.approx(1000.0 * np.sqrt((2 / 50) ** 2 + (1 / 40) ** 2 + 1), rel=1e-12)
    assert dist_from_depth(np.zeros((3, 5)), Ki).max() == 0.0
    np.testing.assert_allclose(depth_from_dist(dist, Ki), depth, rtol=1e-12)


def test_quantize_clips_and_counts():
    d = np.array([[70000.0, 12.34, 0.0], [np.nan, -5.0, 65535.4]])
    q, n = quantize_depth(d, 1.0)
    assert q.dtype == np.uint16
    assert q.tolist() == [[65535, 12, 0], [0, 0, 65535]]
    assert n == 1  # 65535.4 rounds to 65535: not clipped
    q2, n2 = quantize_depth(np.array([[12.34, 6553.6]]), 0.1)
    assert q2.tolist() == [[123, 65535]] and n2 == 1
    with pytest.raises(ValueError):
        quantize_depth(d, 0.0)


def test_box_convention_5x4_blob():
    m = np.zeros((H, W), bool)
    m[2:6, 3:8] = True  # 5 wide, 4 tall
    assert bbox_from_mask(m) == [3, 2, 4, 3]
    assert coco_bbox_from_mask(m) == [3, 2, 5, 4]
    assert bbox_from_mask(np.zeros((H, W), bool)) == [-1, -1, -1, -1]

    obj = canvas_rect(3, 2, 5, 4)
    scene = scene_png_from_dist(obj[H:2 * H, W:2 * W])
    infos, masks, masks_visib = compute_gt_info(scene, 1.0, K, [obj], 15.0)
    assert infos[0] == {"bbox_obj": [3, 2, 4, 3], "bbox_visib": [3, 2, 4, 3], "px_count_all": 20,
                        "px_count_valid": 20, "px_count_visib": 20, "visib_fract": 1.0}
    assert all(type(infos[0][k]) is int for k in ("px_count_all", "px_count_valid", "px_count_visib"))
    assert all(type(x) is int for x in infos[0]["bbox_obj"] + infos[0]["bbox_visib"])
    assert masks[0].dtype == bool and masks[0].sum() == 20
    np.testing.assert_array_equal(masks_visib[0], m)


def test_truncated_rectangle_counts_outside_part():
    # 5 x 3 rectangle from image x = -3 .. 1, y = 2 .. 4: 15 px in all, 6 inside.
    obj = canvas_rect(-3, 2, 5, 3)
    scene = scene_png_from_dist(obj[H:2 * H, W:2 * W])
    infos, masks, masks_visib = compute_gt_info(scene, 1.0, K, [obj], 15.0)
    info = infos[0]
    assert info["px_count_all"] == 15
    assert info["px_count_valid"] == 6 and info["px_count_visib"] == 6
    assert info["visib_fract"] == pytest.approx(6 / 15)
    assert info["bbox_obj"] == [-3, 2, 4, 2]  # unclipped, negative x
    assert info["bbox_visib"] == [0, 2, 1, 2]
    assert masks[0].sum() == 6


def test_occlusion_and_missing_depth():
    obj = canvas_rect(2, 1, 6, 4)  # 24 px at 500 mm
    scene_dist = obj[H:2 * H, W:2 * W].copy()
    scene_dist[1:5, 2:4] = 400.0  # 8 px: an occluder 100 mm closer (> delta)
    scene_dist[1:5, 7] = 490.0  # 4 px: 10 mm closer, within delta -> visible
    scene_dist[1, 5] = 0.0  # 1 px: no scene depth -> visible, not valid
    scene = scene_png_from_dist(scene_dist)
    infos, masks, masks_visib = compute_gt_info(scene, 1.0, K, [obj], 15.0)
    info = infos[0]
    assert info["px_count_all"] == 24
    assert info["px_count_valid"] == 23
    assert info["px_count_visib"] == 16
    assert info["visib_fract"] == pytest.approx(16 / 24)
    assert info["bbox_obj"] == [2, 1, 5, 3]
    assert info["bbox_visib"] == [4, 1, 3, 3]
    assert not masks_visib[0][1:5, 2:4].any() and masks_visib[0][1, 5]
    assert masks[0].sum() == 24


def test_fully_occluded_gives_minus_one_boxes():
    obj = canvas_rect(3, 3, 3, 3)
    scene_dist = np.zeros((H, W))
    scene_dist[3:6, 3:6] = 300.0
    infos, masks, masks_visib = compute_gt_info(scene_png_from_dist(scene_dist), 1.0, K, [obj], 15.0)
    assert infos[0] == {"bbox_obj": [-1, -1, -1, -1], "bbox_visib": [-1, -1, -1, -1], "px_count_all": 9,
                        "px_count_valid": 9, "px_count_visib": 0, "visib_fract": 0.0}
    assert masks[0].sum() == 9 and masks_visib[0].sum() == 0
    # Entirely outside the image: nothing visible either.
    infos, _, _ = compute_gt_info(scene_png_from_dist(scene_dist), 1.0, K, [canvas_rect(-6, 0, 3, 3)], 15.0)
    assert infos[0]["px_count_all"] == 9 and infos[0]["bbox_obj"] == [-1, -1, -1, -1]
    assert infos[0]["visib_fract"] == 0.0


def test_visib_rule_delta_boundary_and_shape_check():
    gt = np.array([[515.0, 515.5, 0.0, 600.0]])
    sc = np.array([[500.0, 500.0, 0.0, 0.0]])
    assert visib_mask_bop19(sc, gt, 15.0).tolist() == [[True, False, False, True]]
    with pytest.raises(ValueError):
        compute_gt_info(np.zeros((H, W), np.uint16), 1.0, K, [np.zeros((H, W))], 15.0)


def test_uses_quantised_scene_depth():
    # depth_scale 10 mm: the object at 516 mm is 12 mm behind the exact scene (504 mm,
    # visible) but > 15 mm behind the quantised scene (Z rounds down to 500 mm) -> hidden.
    obj = canvas_rect(0, 0, 2, 2, dist_mm=516.0)
    scene_dist = np.zeros((H, W))
    scene_dist[0:2, 0:2] = 504.0
    assert visib_mask_bop19(scene_dist, obj[H:2 * H, W:2 * W], 15.0)[0:2, 0:2].all()
    png = scene_png_from_dist(scene_dist, depth_scale=10.0)
    assert set(np.unique(png[0:2, 0:2])) <= {50}
    infos, _, _ = compute_gt_info(png, 10.0, K, [obj], 15.0)
    assert infos[0]["px_count_visib"] == 0


def test_targets_bop19_and_bop24():
    infos = [{"visib_fract": 0.05}, {"visib_fract": 0.1}, {"visib_fract": 0.5}, {"visib_fract": 0.9}]
    assert image_targets([1, 1, 2, 1], infos) == [(1, 2), (2, 1)]
    gt = {2: {0: [{"obj_id": 3}, {"obj_id": 1}], 4: [{"obj_id": 1}]}, 0: {7: [{"obj_id": 5}]}}
    gi = {2: {0: [{"visib_fract": 0.2}, {"visib_fract": 0.0}], 4: [{"visib_fract": 0.099}]},
          0: {7: [{"visib_fract": 1.0}]}}
    t = enumerate_test_targets(gt, gi)
    assert t == [{"im_id": 7, "inst_count": 1, "obj_id": 5, "scene_id": 0},
                 {"im_id": 0, "inst_count": 1, "obj_id": 3, "scene_id": 2}]
    assert enumerate_test_targets_bop24(t + t) == [{"im_id": 7, "scene_id": 0}, {"im_id": 0, "scene_id": 2}]


def test_rle_column_major():
    m = np.array([[0, 1], [1, 1], [0, 0]], bool)  # columns: 0,1,0 | 1,1,0
    assert mask_to_rle(m) == {"counts": [1, 1, 1, 2, 1], "size": [3, 2]}
    assert mask_to_rle(np.array([[1], [0]], bool)) == {"counts": [0, 1, 1], "size": [2, 1]}
    rng = np.random.default_rng(3)
    r = rng.random((7, 5)) > 0.5
    np.testing.assert_array_equal(rle_to_mask(mask_to_rle(r)), r)


def test_coco_annotations_conventions():
    m = np.zeros((H, W), bool)
    m[2:6, 3:8] = True
    mv = m.copy()
    mv[2:6, 3:5] = False
    anns = coco_image_annotations(4, [7, 9], [{"visib_fract": 0.6}, {"visib_fract": 0.0}],
                                  [m, m], [mv, np.zeros_like(m)], first_ann_id=10)
    assert len(anns) == 1  # nothing visible -> no annotation
    a = anns[0]
    assert a["bbox"] == [3, 2, 5, 4] and a["area"] == 12 and a["iscrowd"] == 0
    assert a["category_id"] == 7 and a["image_id"] == 4 and a["id"] == 10 and a["ignore"] is False
    np.testing.assert_array_equal(rle_to_mask(a["segmentation"]), mv)
    a2 = coco_image_annotations(0, [7], [{"visib_fract": 0.09}], [m], [mv], 0)[0]
    assert a2["ignore"] is True

"""Tiny analytic BOP datasets with no renderer (tests, benchmarks and smoke runs).

The one place for lightlab's synthetic datasets:

- geometry: box models, any mesh as an :class:`ObjectModel`, the centred pinhole
  ``K`` (OpenCV pixel centres, ``cx = W/2 - 0.5``) and an exact ray/box
  intersection at pixel centres, so every ``scene_gt_info`` number is known
  without Mitsuba (:func:`raycast_boxes_gt` runs it on the 3x canvas too);
- writing: models, scenes and targets go through the real writer
  (:mod:`lightlab.bop.writer`) and :func:`lightlab.bop.gt_info.compute_gt_info`;
  :func:`write_lightlab_info` writes the ``lightlab_info.json`` level table.

:func:`make_box_dataset` is the box dataset of the BOP/viz tests;
:mod:`lightlab.testing.eval_data` (pose-only, for the evaluator) and
:mod:`lightlab.testing.toy_pose_data` (a textured cube, for the models) build theirs
from the same parts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lightlab.bop import layout
from lightlab.bop.gt_info import compute_gt_info, dist_from_depth, enumerate_test_targets, quantize_depth
from lightlab.bop.writer import SceneWriter, write_camera_json, write_models, write_test_targets
from lightlab.lighting.photometry import ev100_from_lux
from lightlab.plan.geometry import canvas_3x_intrinsics
from lightlab.types import MaterialSpec, ObjectModel, PartSpec

# Corner i of a box has x = +h when bit 0 is set, y when bit 1, z when bit 2.
_BOX_FACES = np.array([
    [0, 2, 3], [0, 3, 1],  # z-
    [4, 5, 7], [4, 7, 6],  # z+
    [0, 1, 5], [0, 5, 4],  # y-
    [2, 6, 7], [2, 7, 3],  # y+
    [0, 4, 6], [0, 6, 2],  # x-
    [1, 3, 7], [1, 7, 5],  # x+
], dtype=np.int64)


def box_model(obj_id: int, size_m: tuple[float, float, float], name: str | None = None) -> ObjectModel:
    """An axis-aligned box centred on its model origin (8 vertices, 12 outward triangles)."""
    half = np.asarray(size_m, dtype=np.float64) / 2.0
    bits = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=np.float64)
    verts = (bits * 2.0 - 1.0) * half
    part = PartSpec("box", verts, _BOX_FACES.copy(), MaterialSpec(kind="diffuse"))
    return ObjectModel(obj_id=obj_id, name=name or f"box{obj_id}", parts=(part,), source="synthetic:box")


def box_half_mm(model: ObjectModel) -> np.ndarray:
    """Half extents (mm) of a model's axis-aligned bounding box (a box model's half size)."""
    return np.ptp(model.merged_mesh_mm()[0], axis=0) / 2.0


def mesh_model(obj_id: int, vertices_mm: np.ndarray, faces: np.ndarray, *, name: str | None = None,
               vertex_normals: np.ndarray | None = None,
               symmetries_continuous: Sequence[Mapping] = ()) -> ObjectModel:
    """A one-part :class:`ObjectModel` from a triangle mesh in mm (e.g. a trimesh primitive),
    so that it is written like any other model by :func:`lightlab.bop.writer.write_models`.
    ``symmetries_continuous``: BOP ``{axis, offset (mm)}`` entries."""
    part = PartSpec("mesh", np.asarray(vertices_mm, dtype=np.float64) / 1000.0,
                    np.asarray(faces, dtype=np.int64), MaterialSpec(kind="diffuse"),
                    None if vertex_normals is None else np.asarray(vertex_normals, dtype=np.float64))
    return ObjectModel(obj_id=obj_id, name=name or f"mesh{obj_id}", parts=(part,),
                       symmetries_continuous=tuple(dict(s) for s in symmetries_continuous),
                       source="synthetic:mesh")


def centred_K(width: int, height: int, focal_px: float) -> np.ndarray:
    """Pinhole intrinsics (px) with fx = fy = ``focal_px`` and the principal point at the
    image centre under OpenCV's pixel-centre convention (``cx = W/2 - 0.5``)."""
    return np.array([[focal_px, 0.0, width / 2 - 0.5], [0.0, focal_px, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def raycast_box(K: np.ndarray, width: int, height: int, R_m2c: np.ndarray, t_m2c_mm: np.ndarray,
                half_size_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast a box ``|x_i| <= half_i`` (model frame, mm) posed by ``R_m2c``, ``t_m2c_mm``
    through every pixel centre of a W x H image.

    Returns ``(z_mm, p_model_mm)``: the Z-depth (H, W) in mm (0 = miss) and the first hit
    point (H, W, 3) in the model frame, mm (meaningless where ``z_mm == 0``).
    """
    K = np.asarray(K, dtype=np.float64)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    # Ray directions with unit Z, so the ray parameter is the Z-depth.
    d_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    R = np.asarray(R_m2c, dtype=np.float64)
    o_m = -R.T @ np.asarray(t_m2c_mm, dtype=np.float64)
    d_m = d_c @ R  # R^T d per pixel
    d_m = np.where(np.abs(d_m) < 1e-12, 1e-12, d_m)
    half = np.asarray(half_size_mm, dtype=np.float64)
    t1 = (-half - o_m) / d_m
    t2 = (half - o_m) / d_m
    t_near = np.minimum(t1, t2).max(axis=-1)
    t_far = np.maximum(t1, t2).min(axis=-1)
    hit = (t_far >= t_near) & (t_near > 0)
    return np.where(hit, t_near, 0.0), o_m + t_near[..., None] * d_m


def box_depth_mm(K: np.ndarray, width: int, height: int, R_m2c: np.ndarray, t_m2c_mm: np.ndarray,
                 half_size_mm: np.ndarray) -> np.ndarray:
    """Z-depth (mm, 0 = miss) of a box ``|x_i| <= half_i`` (model frame, mm) posed by
    ``R_m2c``, ``t_m2c_mm``, ray-cast through every pixel centre of a W x H image."""
    return raycast_box(K, width, height, R_m2c, t_m2c_mm, half_size_mm)[0]


@dataclass(frozen=True)
class BoxImageGT:
    """Ground truth of one ray-cast image (boxes only), ready for :meth:`SceneWriter.add_image`.

    ``depth_png``: uint16 (H, W) depth PNG values; ``infos``/``masks``/``masks_visib``
    per instance in gt_id order (see :func:`compute_gt_info`); ``points_model_mm``: per
    instance its own ray hit point (H, W, 3) in its model frame, mm (for shading).
    """

    depth_png: np.ndarray
    infos: list[dict]
    masks: list[np.ndarray]
    masks_visib: list[np.ndarray]
    points_model_mm: list[np.ndarray]


def raycast_boxes_gt(K: np.ndarray, width: int, height: int,
                     poses: Sequence[tuple[int, np.ndarray, np.ndarray]], half_mm_by_id: Mapping[int, np.ndarray],
                     depth_scale: float, delta_mm: float, background_mm: float = 0.0) -> BoxImageGT:
    """Depth PNG, masks and ``scene_gt_info`` of boxes ``(obj_id, R_m2c, t_m2c_mm)`` with half
    sizes ``half_mm_by_id`` (mm), each also ray-cast alone on the 3x canvas. Pixels that no
    box covers get ``background_mm`` Z-depth (0 = no depth; > 0 a fronto-parallel back wall).
    ``depth_scale``: mm per PNG unit; ``delta_mm``: visibility tolerance."""
    K3 = canvas_3x_intrinsics(K, width, height)
    zs, points, dist3 = [], [], []
    for obj_id, R, t in poses:
        half = half_mm_by_id[obj_id]
        z, p = raycast_box(K, width, height, R, t, half)
        zs.append(z)
        points.append(p)
        dist3.append(dist_from_depth(box_depth_mm(K3, 3 * width, 3 * height, R, t, half), K3))
    z = np.stack(zs) if zs else np.zeros((1, height, width))
    z = np.where(z > 0, z, np.inf).min(axis=0)
    z[~np.isfinite(z)] = background_mm
    depth_png, _ = quantize_depth(z, depth_scale)
    infos, masks, masks_visib = compute_gt_info(depth_png, depth_scale, K, dist3, delta_mm)
    return BoxImageGT(depth_png, infos, masks, masks_visib, points)


def write_lightlab_info(root: str | Path, levels: Sequence[Mapping], reference_level: str | None,
                        **extra) -> Path:
    """``lightlab_info.json`` with the pipeline's level table: ``levels`` are dicts with ``id``
    and optionally ``lux`` (then ``ev100`` is added) or any other keys (e.g. ``gain``);
    ``extra`` keys are written as given."""
    rows = []
    for lv in levels:
        row = dict(lv)
        if row.get("lux") is not None:
            row["ev100"] = float(ev100_from_lux(row["lux"]))
        rows.append(row)
    return layout.write_lightlab_info(root, {**extra, "levels": rows, "reference_level": reference_level})


@dataclass(frozen=True)
class SyntheticImage:
    """One image: ``poses`` are ``(obj_id, R_m2c, t_m2c_mm)`` in gt_id order."""

    im_id: int
    poses: tuple[tuple[int, np.ndarray, np.ndarray], ...]


def write_raycast_scene(root: str | Path, splits: Sequence[str], scene_id: int, images: Sequence[SyntheticImage],
                        K: np.ndarray, width: int, height: int, half_mm_by_id: Mapping[int, np.ndarray],
                        depth_scale: float, delta_mm: float, shade: Callable[[int, SyntheticImage, BoxImageGT], np.ndarray],
                        light: Callable[[int, int], Mapping | None] | None = None, background_mm: float = 0.0,
                        ) -> tuple[dict[int, list[dict]], dict[int, list[dict]]]:
    """Write scene ``scene_id`` of ray-cast boxes into every split of ``splits`` (light levels
    of one geometry: later splits hard-link the first one's depth and mask files).

    ``shade(k, image, gt)`` gives the uint8 (H, W, 3) RGB of ``image`` in split ``k``;
    ``light(k, im_id)`` its ``scene_light.json`` record (or None). The camera is the world
    frame (``R_w2c = I``, ``t_w2c = 0``); ``K`` (px) is for the W x H image. Returns ``({im_id: [{obj_id}]}, {im_id: infos})`` for
    :func:`lightlab.bop.gt_info.enumerate_test_targets`.
    """
    root = Path(root)
    writers = [SceneWriter(root, split, scene_id, geometry_from=layout.scene_dir(root, splits[0], scene_id) if k else None)
               for k, split in enumerate(splits)]
    scene_gt: dict[int, list[dict]] = {}
    scene_info: dict[int, list[dict]] = {}
    for img in images:
        gt = raycast_boxes_gt(K, width, height, img.poses, half_mm_by_id, depth_scale, delta_mm, background_mm)
        for k, w in enumerate(writers):
            w.add_image(img.im_id, K, np.eye(3), np.zeros(3), depth_scale, list(img.poses), gt.infos, gt.masks,
                        gt.masks_visib, gt.depth_png, rgb_uint8=shade(k, img, gt),
                        light_record=light(k, img.im_id) if light else None)
        scene_gt[img.im_id] = [{"obj_id": o} for o, _, _ in img.poses]
        scene_info[img.im_id] = gt.infos
    for w in writers:
        w.finish()
    return scene_gt, scene_info


def _rot(axis: str, deg: float) -> np.ndarray:
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


def default_scenes() -> dict[int, list[SyntheticImage]]:
    """Two scenes x two images: tilted boxes, one partly outside the frame, one partly
    and one fully hidden behind another box (in the 64 x 48 default camera)."""
    a = _rot("x", 25.0) @ _rot("y", -30.0)
    b = _rot("z", 40.0) @ _rot("x", -20.0)
    return {
        0: [SyntheticImage(0, ((1, a, np.array([0.0, 0.0, 400.0])),
                               (2, b, np.array([-205.0, 40.0, 500.0])))),
            SyntheticImage(1, ((1, b, np.array([30.0, 10.0, 350.0])),
                               (2, a, np.array([75.0, 30.0, 520.0]))))],
        3: [SyntheticImage(0, ((2, a, np.array([0.0, -20.0, 450.0])),
                               (1, b, np.array([60.0, 60.0, 420.0])))),
            SyntheticImage(5, ((1, np.eye(3), np.array([0.0, 0.0, 300.0])),
                               (2, np.eye(3), np.array([0.0, 0.0, 600.0]))))],
    }


def make_box_dataset(root: str | Path, *, width: int = 64, height: int = 48, focal_px: float = 80.0,
                     depth_scale: float = 0.1, delta_mm: float = 15.0, levels: tuple[str, ...] = ("L1", "L2"),
                     base_split: str = "test", scenes: dict[int, list[SyntheticImage]] | None = None,
                     models: tuple[ObjectModel, ...] | None = None) -> Path:
    """Write a complete small BOP dataset of boxes under ``root`` and return ``root``.

    Splits are ``{base_split}_{level}`` for each level (identical geometry; RGB
    brightness and ``scene_light.json`` differ), or ``base_split`` alone when
    ``levels`` is empty. ``focal_px`` fx = fy; the principal point is centred
    (``cx = W/2 - 0.5``).
    """
    root = Path(root)
    models = models or (box_model(1, (0.04, 0.04, 0.04)), box_model(2, (0.03, 0.02, 0.05)))
    scenes = scenes if scenes is not None else default_scenes()
    K = centred_K(width, height, focal_px)
    halves = {m.obj_id: box_half_mm(m) for m in models}
    write_models(root, models)
    write_camera_json(root, K, width, height, depth_scale)
    splits = [f"{base_split}_{lv}" for lv in levels] or [base_split]

    def shade(k: int, img: SyntheticImage, gt: BoxImageGT) -> np.ndarray:
        base = np.full((height, width), 40.0)
        for gt_id, mv in enumerate(gt.masks_visib):
            base[mv] = 90.0 + 60.0 * img.poses[gt_id][0]
        return np.clip(np.repeat(base[..., None], 3, axis=2) * (0.5 + 0.5 * k), 0, 255).astype(np.uint8)

    def light(k: int, im_id: int) -> dict | None:
        return {"level": levels[k], "gain": 0.5 + 0.5 * k} if levels else None

    all_gt: dict[int, dict[int, list[dict]]] = {}
    all_info: dict[int, dict[int, list[dict]]] = {}
    for sid, images in sorted(scenes.items()):
        all_gt[sid], all_info[sid] = write_raycast_scene(root, splits, sid, images, K, width, height, halves,
                                                         depth_scale, delta_mm, shade, light)
    write_test_targets(root, enumerate_test_targets(all_gt, all_info))
    return root

"""A tiny analytic BOP dataset of boxes, with no renderer (for tests and smoke runs).

Depth, masks and the 3x-canvas distance images come from an exact ray/box
intersection at pixel centres (OpenCV convention), so every ``scene_gt_info``
number is known without Mitsuba. The dataset goes through the real writer
(:mod:`lightlab.bop.writer`) and :func:`lightlab.bop.gt_info.compute_gt_info`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lightlab.bop.gt_info import compute_gt_info, dist_from_depth, enumerate_test_targets, quantize_depth
from lightlab.bop.writer import SceneWriter, write_camera_json, write_models, write_test_targets
from lightlab.plan.types import MaterialSpec, ObjectModel, PartSpec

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


def box_depth_mm(K: np.ndarray, width: int, height: int, R_m2c: np.ndarray, t_m2c_mm: np.ndarray,
                 half_size_mm: np.ndarray) -> np.ndarray:
    """Z-depth (mm, 0 = miss) of a box ``|x_i| <= half_i`` (model frame, mm) posed by
    ``R_m2c``, ``t_m2c_mm``, ray-cast through every pixel centre of a W x H image."""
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
    return np.where(hit, t_near, 0.0)


def canvas_3x_K(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Intrinsics of the 3W x 3H canvas: the principal point moves by (W, H)."""
    K3 = np.array(K, dtype=np.float64)
    K3[0, 2] += width
    K3[1, 2] += height
    return K3


@dataclass(frozen=True)
class SyntheticImage:
    """One image: ``poses`` are ``(obj_id, R_m2c, t_m2c_mm)`` in gt_id order."""

    im_id: int
    poses: tuple[tuple[int, np.ndarray, np.ndarray], ...]


def _rot(axis: str, deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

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
    by_id = {m.obj_id: m for m in models}
    scenes = scenes if scenes is not None else default_scenes()
    K = np.array([[focal_px, 0.0, width / 2 - 0.5], [0.0, focal_px, height / 2 - 0.5], [0.0, 0.0, 1.0]])
    K3 = canvas_3x_K(K, width, height)
    write_models(root, models)
    write_camera_json(root, K, width, height, depth_scale)
    splits = [f"{base_split}_{lv}" for lv in levels] or [base_split]
    R_w2c, t_w2c = np.eye(3), np.zeros(3)
    all_gt: dict[int, dict[int, list[dict]]] = {}
    all_info: dict[int, dict[int, list[dict]]] = {}
    for sid, images in sorted(scenes.items()):
        writers = []
        for k, split in enumerate(splits):
            src = root / splits[0] / f"{sid:06d}" if k else None
            writers.append(SceneWriter(root, split, sid, geometry_from=src))
        all_gt[sid], all_info[sid] = {}, {}
        for img in images:
            zs, dist3 = [], []
            for obj_id, R, t in img.poses:
                half = np.ptp(by_id[obj_id].merged_mesh_mm()[0], axis=0) / 2.0
                zs.append(box_depth_mm(K, width, height, R, t, half))
                z3 = box_depth_mm(K3, 3 * width, 3 * height, R, t, half)
                dist3.append(dist_from_depth(z3, K3))
            z = np.stack(zs)
            z = np.where(z > 0, z, np.inf).min(axis=0)
            z[~np.isfinite(z)] = 0.0
            depth_png, _ = quantize_depth(z, depth_scale)
            infos, masks, masks_visib = compute_gt_info(depth_png, depth_scale, K, dist3, delta_mm)
            base = np.full((height, width), 40.0)
            for gt_id, mv in enumerate(masks_visib):
                base[mv] = 90.0 + 60.0 * img.poses[gt_id][0]
            for k, (split, w) in enumerate(zip(splits, writers)):
                gain = 0.5 + 0.5 * k
                rgb = np.clip(np.repeat(base[..., None], 3, axis=2) * gain, 0, 255).astype(np.uint8)
                light = {"level": levels[k], "gain": gain} if levels else None
                w.add_image(img.im_id, K, R_w2c, t_w2c, depth_scale, list(img.poses), infos, masks,
                            masks_visib, depth_png, rgb_uint8=rgb, light_record=light)
            all_gt[sid][img.im_id] = [{"obj_id": o} for o, _, _ in img.poses]
            all_info[sid][img.im_id] = infos
        for w in writers:
            w.finish()
    write_test_targets(root, enumerate_test_targets(all_gt, all_info))
    return root

"""Depth images for the pose-only synthetic datasets of :mod:`lightlab.testing.eval_data`, so
that VSD can be scored on them (benchmarks, smoke runs).

Each image's depth is the nearest surface of its GT objects, ray cast at OpenCV pixel centres
with :class:`lightlab.rendering.model_depth.ModelDistanceCaster` (the renderer VSD itself uses)
over the ``models_eval`` meshes, on an empty background (depth 0 = no measurement). Kept apart
from :mod:`lightlab.testing.eval_data` because it imports Mitsuba.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lightlab.bop import layout
from lightlab.bop.gt_info import depth_from_dist, quantize_depth
from lightlab.bop.reader import BopDataset
from lightlab.errors import DatasetError
from lightlab.io.atomic import atomic_write_png, read_json
from lightlab.rendering.model_depth import ModelDistanceCaster


def scene_depth_mm(caster: ModelDistanceCaster, gts: list[dict], K: np.ndarray, width: int,
                   height: int) -> np.ndarray:
    """Z-depth (height, width) in mm of the GT objects ``gts`` (``scene_gt.json`` entries of one
    image: obj_id, cam_R_m2c, cam_t_m2c in mm) seen together; 0 where none is hit."""
    nearest = np.full((height, width), np.inf)
    for gt in gts:
        d = caster.distance(gt["obj_id"], gt["cam_R_m2c"], gt["cam_t_m2c"], K, width, height).full(width, height)
        nearest = np.where((d > 0) & (d < nearest), d, nearest)
    dist = np.where(np.isfinite(nearest), nearest, 0.0)
    return depth_from_dist(dist, K)


def write_depth_images(root: str | Path, variant: str = "auto") -> int:
    """Write ``depth/{im_id:06d}.png`` (uint16, ``depth_scale`` of ``scene_camera.json``) for every
    image of every ``test*`` split of the dataset at ``root``; image size from ``camera.json``.
    Returns the number of images written."""
    ds = BopDataset(root)
    cam_path = ds.root / layout.CAMERA_JSON
    cam = read_json(cam_path) if cam_path.is_file() else {}
    if "width" not in cam or "height" not in cam:
        raise DatasetError("camera.json gives no image size", file=str(cam_path),
                           expected="width and height (px)", found=f"keys {sorted(cam)}")
    W, H = int(cam["width"]), int(cam["height"])
    caster = ModelDistanceCaster({o: ds.model_mesh_mm(o, "eval") for o in ds.models_info("eval")}, variant)
    n = 0
    for split in (s for s in ds.splits() if s.startswith("test")):
        for sc in ds.scene_ids(split):
            cams, scene_gt = ds.scene_camera(split, sc), ds.scene_gt(split, sc)
            for im, gts in sorted(scene_gt.items()):
                depth = scene_depth_mm(caster, gts, cams[im]["cam_K"], W, H)
                png, _ = quantize_depth(depth, cams[im]["depth_scale"])
                atomic_write_png(ds.image_path(split, sc, im, "depth"), png)
                n += 1
    return n

"""A tiny synthetic BOP dataset (ray-cast textured cube) for the models' tests and smoke runs.

Not a renderer substitute: it exists so that training/prediction/study code can be exercised
without Mitsuba. Geometry is exact (OpenCV pinhole, pixel centres at integers, Z depth in mm);
"light levels" are plain gains on the nominal image with clipping at 1.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from lightlab.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_png

FACE_RGB = np.array([[0.9, 0.2, 0.2], [0.2, 0.8, 0.2], [0.2, 0.3, 0.9],
                     [0.9, 0.9, 0.2], [0.8, 0.3, 0.8], [0.2, 0.8, 0.8]])
GAINS = {1: 1 / 16, 2: 1 / 4, 3: 1.0, 4: 4.0, 5: 16.0}


def raycast_cube(K: np.ndarray, R: np.ndarray, t_mm: np.ndarray, H: int, W: int,
                 half_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb (H, W, 3) in [0, 1] with black background, Z depth mm (0 = miss), mask)."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    d_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    o = -R.T @ t_mm
    d = d_cam @ R  # rows: R^T d
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half_mm - o) / d
        t2 = (half_mm - o) / d
    tmin = np.nanmax(np.minimum(t1, t2), -1)
    tmax = np.nanmin(np.maximum(t1, t2), -1)
    hit = (tmax >= tmin) & (tmin > 0)
    p = o + tmin[..., None] * d
    axis = np.argmax(np.abs(p) / half_mm, -1)
    sign = np.take_along_axis(p, axis[..., None], -1)[..., 0] > 0
    face = axis * 2 + sign
    # a checker on every face breaks the cube's symmetry for appearance-based models
    q = np.floor((p + half_mm) / (half_mm / 1.5)).astype(int).sum(-1) % 2
    rgb = FACE_RGB[face] * (0.6 + 0.4 * q[..., None])
    rgb[~hit] = 0
    depth = np.where(hit, tmin * d_cam[..., 2], 0.0)
    return rgb, depth, hit


def write_toy_dataset(root: str | Path, rng: np.random.Generator, n_train: int = 24, n_test: int = 6,
                      H: int = 48, W: int = 64, half_mm: float = 30.0, levels=(1, 2, 3, 4, 5)) -> Path:
    """Write train_L3 and paired test_L{levels} splits (one scene each) under ``root``."""
    import trimesh

    root = Path(root)
    K = np.array([[80.0, 0, W / 2 - 0.5], [0, 80.0, H / 2 - 0.5], [0, 0, 1]])
    box = trimesh.creation.box(extents=[2 * half_mm] * 3)
    ply = box.export(file_type="ply")
    diam = float(np.sqrt(3) * 2 * half_mm)
    info = {"1": {"diameter": diam, "min_x": -half_mm, "min_y": -half_mm, "min_z": -half_mm,
                  "size_x": 2 * half_mm, "size_y": 2 * half_mm, "size_z": 2 * half_mm}}
    for sub in ("models", "models_eval"):
        atomic_write_bytes(root / sub / "obj_000001.ply", ply)
        atomic_write_json(root / sub / "models_info.json", info)

    def poses(n):
        out = []
        for _ in range(n):
            R = Rotation.from_rotvec(rng.normal(0, 1.0, 3)).as_matrix()
            t = np.array([rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(380, 480)])
            out.append((R, t))
        return out

    def write_split(split, plist, gain, bgs):
        sdir = root / split / "000000"
        cams, gts, infos = {}, {}, {}
        for im_id, ((R, t), bg) in enumerate(zip(plist, bgs)):
            rgb, depth, mask = raycast_cube(K, R, t, H, W, half_mm)
            img = np.where(mask[..., None], rgb, bg)
            img = np.clip(img * gain, 0, 1)
            depth_full = np.where(mask, depth, 900.0)  # a back wall gives background depth
            atomic_write_png(sdir / "rgb" / f"{im_id:06d}.png", (img * 255 + 0.5).astype(np.uint8))
            atomic_write_png(sdir / "depth" / f"{im_id:06d}.png", np.round(depth_full / 0.1).astype(np.uint16))
            atomic_write_png(sdir / "mask_visib" / f"{im_id:06d}_000000.png", (mask * 255).astype(np.uint8))
            atomic_write_png(sdir / "mask" / f"{im_id:06d}_000000.png", (mask * 255).astype(np.uint8))
            cams[str(im_id)] = {"cam_K": K.ravel().tolist(), "depth_scale": 0.1}
            gts[str(im_id)] = [{"obj_id": 1, "cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist()}]
            ys, xs = np.nonzero(mask)
            bb = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())] if len(xs) else [-1] * 4
            infos[str(im_id)] = [{"bbox_obj": bb, "bbox_visib": bb, "px_count_all": int(mask.sum()),
                                  "px_count_visib": int(mask.sum()), "px_count_valid": int(mask.sum()),
                                  "visib_fract": 1.0 if mask.sum() else 0.0}]
        atomic_write_json(sdir / "scene_camera.json", cams)
        atomic_write_json(sdir / "scene_gt.json", gts)
        atomic_write_json(sdir / "scene_gt_info.json", infos)

    def backgrounds(n):
        out = []
        for _ in range(n):
            base = rng.uniform(0.2, 0.6, 3)
            noise = rng.uniform(-0.1, 0.1, (H, W, 1))
            out.append(np.clip(base + noise, 0, 1))
        return out

    write_split("train_L3", poses(n_train), 1.0, backgrounds(n_train))
    test_p, test_bg = poses(n_test), backgrounds(n_test)
    for lv in levels:
        write_split(f"test_L{lv}", test_p, GAINS[lv], test_bg)
    atomic_write_json(root / "test_targets_bop19.json",
                      [{"scene_id": 0, "im_id": i, "obj_id": 1, "inst_count": 1} for i in range(n_test)])
    atomic_write_json(root / "lightlab_info.json", {
        "generator": "lightlab.models.toydata", "reference_level": "L3",
        "levels": [{"id": f"L{lv}", "gain": GAINS[lv]} for lv in levels]}, pretty=True)
    return root

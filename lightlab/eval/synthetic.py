"""A tiny BOP scenewise dataset with known geometry, for evaluator tests and benchmarks.

It holds only what the evaluator reads (models, cameras, GT, GT info, targets, the
lightlab sidecars); no images are rendered (``camera.json`` gives the image size).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist
from scipy.spatial.transform import Rotation

from lightlab.io.atomic import atomic_write_bytes, atomic_write_json

DEFAULT_LEVELS = (("L1", 10.0), ("L2", 100.0), ("L3", 1000.0), ("L4", 10000.0), ("L5", 100000.0))


def make_mesh(kind: str, size_mm: float = 100.0, detail: int = 2):
    """A trimesh test object centred at its bbox centre: ``box`` (no symmetry info written),
    ``cylinder`` (continuous symmetry about z) or ``sphere`` (icosphere; used for size)."""
    import trimesh

    if kind == "box":
        # Subdivided so ADD-S has more than 8 points to work with.
        m = trimesh.creation.box(extents=(size_mm, 0.7 * size_mm, 0.4 * size_mm))
        for _ in range(detail):
            m = m.subdivide()
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=0.3 * size_mm, height=size_mm, sections=2 ** (detail + 6))
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=detail, radius=size_mm / 2)
        m.vertices[:, 2] *= 0.6  # an ellipsoid: not symmetric in every direction
    else:
        raise ValueError(kind)
    lo, hi = m.bounds
    m.vertices -= (lo + hi) / 2.0
    return m


def models_info_entry(verts_mm: np.ndarray, symmetries_continuous=None, symmetries_discrete=None) -> dict:
    """BOP ``models_info`` entry: bbox and diameter (max vertex distance, via hull vertices)."""
    hull = verts_mm[ConvexHull(verts_mm).vertices]
    lo, hi = verts_mm.min(axis=0), verts_mm.max(axis=0)
    info = {"diameter": float(pdist(hull).max()),
            "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
            "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2])}
    if symmetries_continuous:
        info["symmetries_continuous"] = symmetries_continuous
    if symmetries_discrete:
        info["symmetries_discrete"] = symmetries_discrete
    return info


def write_synthetic_dataset(root: str | Path, rng: np.random.Generator, *, levels=DEFAULT_LEVELS,
                            reference: str = "L3", n_scenes: int = 3, n_images: int = 4,
                            objects=("box", "cylinder"), duplicate_obj: int | None = None,
                            width: int = 640, height: int = 480, detail: int = 2) -> Path:
    """Write a synthetic BOP dataset with one ``test_<level>`` split per light level (shared
    geometry). Object ids are 1..len(objects). With ``duplicate_obj`` every image holds two
    instances of that object. Returns the root."""
    root = Path(root)
    fx = fy = 600.0 * width / 640.0
    cx, cy = width / 2 - 0.5, height / 2 - 0.5
    K = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    atomic_write_json(root / "camera.json", {"width": width, "height": height, "fx": fx, "fy": fy,
                                             "cx": cx, "cy": cy, "depth_scale": 1.0})
    infos = {}
    for oi, kind in enumerate(objects, start=1):
        mesh = make_mesh(kind, detail=detail)
        sym = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}] if kind == "cylinder" else None
        infos[oi] = models_info_entry(np.asarray(mesh.vertices), sym)
        ply = mesh.export(file_type="ply", encoding="ascii")
        ply = ply.encode() if isinstance(ply, str) else ply
        for sub in ("models", "models_eval"):
            atomic_write_bytes(root / sub / f"obj_{oi:06d}.ply", ply)
    for sub in ("models", "models_eval"):
        atomic_write_json(root / sub / "models_info.json", infos)
    atomic_write_json(root / "lightlab_info.json", {
        "levels": [{"id": n, "illuminance_lux": lux, "ev100": float(np.log2(0.4 * lux))} for n, lux in levels],
        "reference": reference}, pretty=True)

    targets = []
    geometry = {}
    for sc in range(n_scenes):
        cams, gts, ginfo = {}, {}, {}
        for im in range(n_images):
            cams[str(im)] = {"cam_K": K, "depth_scale": 1.0}
            lst, inf = [], []
            obj_list = list(range(1, len(objects) + 1))
            if duplicate_obj is not None:
                obj_list.append(duplicate_obj)
            for j, obj in enumerate(obj_list):
                R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
                t = [(j - len(obj_list) / 2) * 150.0 + rng.uniform(-20, 20), rng.uniform(-60, 60),
                     rng.uniform(700, 900)]
                lst.append({"obj_id": obj, "cam_R_m2c": R.reshape(9).tolist(), "cam_t_m2c": t})
                inf.append({"bbox_obj": [0, 0, 10, 10], "bbox_visib": [0, 0, 10, 10], "px_count_all": 100,
                            "px_count_valid": 100, "px_count_visib": 90, "visib_fract": 0.9})
            gts[str(im)] = lst
            ginfo[str(im)] = inf
            for obj in sorted(set(obj_list)):
                targets.append({"scene_id": sc, "im_id": im, "obj_id": obj, "inst_count": obj_list.count(obj)})
        geometry[sc] = (cams, gts, ginfo)
    atomic_write_json(root / "test_targets_bop19.json", targets)
    for li, (name, lux) in enumerate(levels):
        for sc, (cams, gts, ginfo) in geometry.items():
            d = root / f"test_{name}" / f"{sc:06d}"
            atomic_write_json(d / "scene_camera.json", cams)
            atomic_write_json(d / "scene_gt.json", gts)
            atomic_write_json(d / "scene_gt_info.json", ginfo)
            light = {}
            for im in cams:
                light[im] = {"level": name, "target_illuminance_lux": lux,
                             "achieved_illuminance_lux": lux * (1.0 + 0.01 * rng.uniform(-1, 1)),
                             "stats": {"clip_frac": min(1.0, 0.02 * li ** 2), "dark_frac": max(0.0, 0.5 - 0.2 * li),
                                       "dr_captured_stops": 8.0}}
            atomic_write_json(d / "scene_light.json", light)
    return root

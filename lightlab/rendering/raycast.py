"""Ground truth by ray casting at OpenCV pixel centres (never Mitsuba's ``shape_index``).

Hits are mapped to labels through each scene's shape table: in JIT variants, shape pointers
reinterpreted as UInt32 and sorted (a ``searchsorted`` per ray); in scalar variants, shape ids.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from lightlab.plan.geometry import canvas_3x_intrinsics
from lightlab.rendering import frames
from lightlab.types import ViewSpec

LABEL_BACKGROUND = -1  # background and support
LABEL_CLUTTER = -2  # distractors / clutter


@dataclass
class GroundTruth:
    """Pixel-centre ray-cast ground truth of one view (OpenCV pixel centres).

    - ``depth_z_mm`` (H, W) float64: camera Z of the first hit, mm; 0 = no hit.
    - ``instance_index`` (H, W) int32: gt_id of the first-hit annotated instance,
      -1 background/support, -2 distractor.
    - ``object_dist_3x_mm``: per annotated instance (gt_id order), (3H, 3W) float32 ray
      length (mm) of the object alone on the 3x canvas (cx' = cx + W, cy' = cy + H); 0 = miss.
    - ``scene_dist_mm`` (H, W) float64: ray length (mm) of the first hit; 0 = no hit.
    """

    depth_z_mm: np.ndarray
    instance_index: np.ndarray
    object_dist_3x_mm: list[np.ndarray]
    scene_dist_mm: np.ndarray


def shape_table(scene, labels: dict[str, int], jit: bool) -> tuple:
    """How hits on ``scene`` map to labels: (sorted shape pointers, labels) in JIT variants,
    ({shape id: label},) in scalar ones."""
    if not jit:
        return ({s.id(): labels[s.id()] for s in scene.shapes()},)
    ptrs, labs = [], []
    for s in scene.shapes():
        ptrs.append(int(np.array(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))).ravel()[0]))
        labs.append(labels[s.id()])
    order = np.argsort(ptrs)
    return (np.asarray(ptrs, dtype=np.int64)[order], np.asarray(labs, dtype=np.int32)[order])


def cast_rays(scene, table: tuple, dirs: np.ndarray, origin: np.ndarray, jit: bool):
    """Ray length t (m, inf = miss) and label per ray (LABEL_BACKGROUND on a miss) for unit
    world directions ``dirs`` (N, 3) from ``origin`` (3,) m."""
    n = len(dirs)
    if jit:
        # Opaque origin: a literal would compile new kernels for every camera pose.
        o = mi.Point3f(*(dr.opaque(mi.Float, float(x)) for x in origin))
        d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, i], dtype=np.float32)) for i in range(3)))
        pi = scene.ray_intersect_preliminary(mi.Ray3f(o, d))
        valid = np.array(pi.is_valid(), dtype=bool).reshape(-1)
        if valid.size == 1 and n > 1:
            valid = np.full(n, bool(valid[0]))
        t = np.array(pi.t, dtype=np.float64).reshape(-1)
        ptr = np.array(dr.reinterpret_array(mi.UInt32, pi.shape), dtype=np.int64).reshape(-1)
        ptrs, labels = table
        lab = np.full(n, LABEL_BACKGROUND, dtype=np.int32)
        if len(ptrs):
            idx = np.clip(np.searchsorted(ptrs, ptr), 0, len(ptrs) - 1)
            hit = valid & (ptrs[idx] == ptr)
            lab[hit] = labels[idx[hit]]
            valid = hit
        else:
            valid[:] = False
        return np.where(valid, t, np.inf), lab
    (by_id,) = table
    t = np.full(n, np.inf)
    lab = np.full(n, LABEL_BACKGROUND, dtype=np.int32)
    o = mi.Point3f(*(float(x) for x in origin))
    for i in range(n):
        pi = scene.ray_intersect_preliminary(mi.Ray3f(o, mi.Vector3f(*dirs[i].tolist())))
        if pi.is_valid():
            t[i] = float(pi.t)
            lab[i] = by_id[pi.shape.id()]
    return t, lab


class GroundTruthCaster:
    """Ray casts one scene's ground truth: the whole scene (shapes, no emitters) for depth
    and instance ids, and each annotated object alone on the 3x canvas.

    ``object_scenes[gt_id]`` is (Mitsuba scene of that object's parts, its shape table);
    ``object_points_m[gt_id]`` its world vertices (m), used to cull the 3x-canvas rays."""

    def __init__(self, scene, labels: dict[str, int], object_scenes: dict[int, object],
                 object_points_m: dict[int, np.ndarray], jit: bool):
        self._jit = jit
        self._scene = scene
        self._table = shape_table(scene, labels, jit)
        self._objects = {gt_id: (sc, shape_table(sc, labels, jit)) for gt_id, sc in sorted(object_scenes.items())}
        self._points = object_points_m

    def ground_truth(self, view: ViewSpec, width: int, height: int) -> GroundTruth:
        """Depth, instance ids and distance images of ``view`` (mm) at OpenCV pixel centres."""
        W, H = width, height
        dirs, C = frames.pixel_rays_world(view.K, W, H, view.R_w2c, view.t_w2c_m)
        t, lab = cast_rays(self._scene, self._table, dirs, C, self._jit)
        hit = np.isfinite(t)
        forward = np.asarray(view.R_w2c, dtype=np.float64)[2]  # camera +Z in world
        z_m = np.where(hit, t * (dirs @ forward), 0.0)
        dist_m = np.where(hit, t, 0.0)
        obj3 = []
        K3 = canvas_3x_intrinsics(view.K, W, H)
        for gt_id, (sc, table) in self._objects.items():
            img = np.zeros((3 * H, 3 * W), dtype=np.float32)
            # Only rays inside the object's projected vertex bbox can hit it: exact culling.
            win = frames.projected_bbox_px(self._points[gt_id], K3, 3 * W, 3 * H, view.R_w2c, view.t_w2c_m)
            if win is not None:
                u0, u1, v0, v1 = win
                dirs3, _ = frames.pixel_rays_world_window(K3, win, view.R_w2c, view.t_w2c_m)
                t3, _ = cast_rays(sc, table, dirs3, C, self._jit)
                img[v0:v1, u0:u1] = np.where(np.isfinite(t3), 1000.0 * t3, 0.0).reshape(v1 - v0, u1 - u0)
            obj3.append(img)
        return GroundTruth(depth_z_mm=(1000.0 * z_m).reshape(H, W),
                           instance_index=lab.reshape(H, W).astype(np.int32),
                           object_dist_3x_mm=obj3, scene_dist_mm=(1000.0 * dist_m).reshape(H, W))

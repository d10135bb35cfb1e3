"""Distance images of one object model alone at a given pose, ray cast at OpenCV pixel centres.

The evaluator's VSD (:mod:`lightlab.eval.vsd`) needs the model rendered at the estimated and
at the GT pose (bop_toolkit renders it with OpenGL; here the same pixel-centre rays as the
dataset's ground truth, :mod:`lightlab.rendering.raycast`). Each model is one Mitsuba scene
in its own frame, in mm; a pose moves the rays (origin ``-R^T t``, direction ``R^T d``) rather
than the mesh, so no scene is rebuilt per estimate. Only the rays inside the projected bounding
box of the model's vertices are cast (a triangle projects inside the box of its vertices); with
the Dr.Jit variants, only those of each row's span of a polytope enclosing the model (about a
third fewer rays for the study's objects at 256 x 192, the distances bit for bit the same).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np
from scipy.spatial import HalfspaceIntersection, QhullError

from lightlab.errors import LightlabError
from lightlab.rendering import frames
from lightlab.rendering.backend import set_variant
from lightlab.rendering.raycast import cast_rays, shape_table
from lightlab.rendering.variants import resolve_variant

#: Rays per kernel launch when many poses are cast together (~24 MB of float32 rays and origins).
MAX_RAYS_PER_LAUNCH = 1 << 20


@dataclass(frozen=True)
class ModelDistance:
    """Ray length (mm) from the camera centre to the model's first hit, inside ``window``.

    ``window`` = (u0, u1, v0, v1): pixel columns u0..u1-1 and rows v0..v1-1 of the image;
    ``dist_mm`` (v1 - v0, u1 - u0) float64, 0 = no hit. Outside the window there is no hit.
    ``window`` None: the model projects off the image (``dist_mm`` is then (0, 0))."""

    window: tuple[int, int, int, int] | None
    dist_mm: np.ndarray

    def full(self, width: int, height: int) -> np.ndarray:
        """The whole (height, width) distance image, mm (0 = no hit)."""
        out = np.zeros((height, width))
        if self.window is not None:
            u0, u1, v0, v1 = self.window
            out[v0:v1, u0:u1] = self.dist_mm
        return out


class ModelDistanceCaster:
    """Ray casts object models alone (no scene around them) in the camera of an image.

    ``meshes_mm``: obj_id -> (vertices (V, 3) mm, faces (F, 3)) in the model frame.
    ``variant``: a Mitsuba variant, or "auto" (:func:`~lightlab.rendering.variants.resolve_variant`)."""

    def __init__(self, meshes_mm: Mapping[int, tuple[np.ndarray, np.ndarray]], variant: str = "auto"):
        if variant == "auto":
            variant = resolve_variant("auto").variant
        set_variant(variant)
        self.variant = variant
        self._jit = not variant.startswith("scalar")
        self._models: dict[int, tuple] = {}
        for obj_id, (verts, faces) in sorted(meshes_mm.items()):
            verts = np.asarray(verts, dtype=np.float64)
            faces = np.asarray(faces, dtype=np.int64)
            where = f"model obj_id={obj_id}"
            if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0 or faces.ndim != 2 \
                    or faces.shape[1] != 3 or len(faces) == 0:
                raise LightlabError("a model needs vertices (V, 3) and triangles (F, 3)", where=where,
                                    expected="non-empty (V, 3) and (F, 3) arrays",
                                    found=f"{verts.shape} and {faces.shape}")
            if faces.min() < 0 or faces.max() >= len(verts):
                raise LightlabError("face index out of range", where=where, expected=f"0..{len(verts) - 1}",
                                    found=f"{faces.min()}..{faces.max()}")
            key = f"model_{int(obj_id)}"
            mesh = mi.Mesh(key, vertex_count=len(verts), face_count=len(faces), has_vertex_normals=False,
                           has_vertex_texcoords=False)
            p = mi.traverse(mesh)
            p["vertex_positions"] = type(p["vertex_positions"])(verts.astype(np.float32).ravel())
            p["faces"] = type(p["faces"])(faces.astype(np.uint32).ravel())
            p.update()
            scene = mi.load_dict({"type": "scene", key: mesh})
            self._models[int(obj_id)] = (scene, shape_table(scene, {key: 0}, self._jit), verts,
                                         _enclosing_vertices(verts))

    def distance(self, obj_id: int, R_m2c: np.ndarray, t_m2c_mm: np.ndarray, K: np.ndarray,
                 width: int, height: int) -> ModelDistance:
        """Distance image (mm) of model ``obj_id`` posed by ``R_m2c`` (3, 3), ``t_m2c_mm`` (3,)
        in a ``width`` x ``height`` camera with intrinsics ``K`` (px), OpenCV pixel centres."""
        return self.distances(obj_id, [(R_m2c, t_m2c_mm, K)], width, height)[0]

    def distances(self, obj_id: int, poses, width: int, height: int) -> list[ModelDistance]:
        """:meth:`distance` for many ``(R_m2c, t_m2c_mm, K)`` of one model, cast together: one
        kernel launch per :data:`MAX_RAYS_PER_LAUNCH` rays instead of one per pose; the rays of
        every pose are built inside the kernel (:func:`_jit_rays`: bit-equal to
        :func:`~lightlab.rendering.frames.pixel_rays_world_window`'s, in float32)."""
        if int(obj_id) not in self._models:
            raise LightlabError("no model for this object", where=f"obj_id {obj_id}",
                                expected="one of " + ", ".join(map(str, sorted(self._models))), found=str(obj_id))
        scene, table, verts, poly = self._models[int(obj_id)]
        set_variant(self.variant)  # another renderer in this process may have switched it
        poses = [(np.asarray(R, dtype=np.float64).reshape(3, 3), np.asarray(t, dtype=np.float64).reshape(3),
                  np.asarray(K, dtype=np.float64).reshape(3, 3)) for R, t, K in poses]
        # The projected box of the vertices (any length unit: only R x + t and a projection), and
        # per row of it the span that the enclosing polytope can cover (rays outside miss).
        wins, spans = _windows(verts, poses, width, height, poly=poly if self._jit else None) if poses else ([], [])
        cams = [(win, R, t, K) for win, (R, t, K) in zip(wins, poses) if win is not None]
        ray_t = self._cast_many(scene, table, cams, [sp for win, sp in zip(wins, spans) if win is not None])
        out, pos = [], 0
        for win in wins:
            if win is None:
                out.append(ModelDistance(None, np.zeros((0, 0))))
                continue
            u0, u1, v0, v1 = win
            n = (u1 - u0) * (v1 - v0)
            seg = ray_t[pos:pos + n]
            out.append(ModelDistance(win, np.where(np.isfinite(seg), seg, 0.0).reshape(v1 - v0, u1 - u0)))
            pos += n
        return out

    def _cast_many(self, scene, table, cams: list[tuple], spans: list) -> np.ndarray:
        """Ray lengths (inf = miss) of every pixel of every ``(window, R, t, K)``, row-major per
        window, concatenated; where ``spans`` (one per cam) gives ``(lo, hi)``, only the columns
        lo[r] <= u < hi[r] of each window row r are cast (the others are inf)."""
        if not cams:
            return np.zeros(0)
        if not self._jit:
            out = []
            for win, R, t, K in cams:
                dirs, origin = frames.pixel_rays_world_window(K, win, R, t)
                out.append(cast_rays(scene, table, dirs, origin, self._jit)[0])
            return np.concatenate(out)
        out, group, gspans, n = [], [], [], 0
        for i, (cam, span) in enumerate(zip(cams, spans)):
            u0, u1, v0, v1 = cam[0]
            group.append(cam)
            gspans.append(span)
            n += (u1 - u0) * (v1 - v0) if span is None else int((span[1] - span[0]).sum())
            if n >= MAX_RAYS_PER_LAUNCH or i == len(cams) - 1:
                rows = _span_rows(group, gspans)
                buf = np.full(rows[5], np.inf)
                if n:
                    # each cast ray's place in the windows' row-major pixels
                    buf[np.repeat(rows[4] - (np.cumsum(rows[3]) - rows[3]), rows[3]) + np.arange(n)] = \
                        self._cast_jit(scene, *_jit_rays(group, gspans, rows))
                out.append(buf)
                group, gspans, n = [], [], 0
        return np.concatenate(out)

    @staticmethod
    def _cast_jit(scene, o, d, n: int) -> np.ndarray:
        # One shape: only the hit distance is read back, so one kernel runs (reading validity,
        # shape pointer and t as raycast.cast_rays does cost 2.4-10 ms per 2.7k-ray window instead
        # of 0.65-0.85 ms; 30 repeats, shared 2-core machine, llvm_ad_rgb). Per-ray origins let
        # the windows of many poses share one launch.
        pi = scene.ray_intersect_preliminary(mi.Ray3f(o, d), coherent=False)
        t = np.array(pi.t, dtype=np.float64).reshape(-1)
        if t.size == 1 and n > 1:
            t = np.full(n, t[0])
        return np.where(np.isfinite(t) & (t > 0), t, np.inf)


#: Directions of the half-planes that bound a projected polytope (offset half a step: none is vertical).
_SPAN_DIRS = 2.0 * np.pi * (np.arange(32) + 0.5) / 32


def _enclosing_vertices(verts: np.ndarray, n_dirs: int = 64) -> np.ndarray | None:
    """Vertices (M, 3) of a convex polytope that holds ``verts``: the intersection of the
    half-spaces ``n . x <= max(n . verts)`` over ``n_dirs`` directions spread on the sphere and
    the model's and its principal axes both ways, so its projection holds the model's in any
    pose with the polytope in front of the camera; ~140 points however fine the mesh (the
    study's four models). None when Qhull cannot build it (a flat model): its windows are then
    cast whole."""
    i = np.arange(n_dirs) + 0.5
    polar, azim = np.arccos(1.0 - 2.0 * i / n_dirs), np.pi * (1.0 + 5.0 ** 0.5) * i  # Fibonacci sphere
    dirs = np.stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], axis=1)
    # and the model's axes and principal axes, both ways: tight on flat and elongated models
    axes = np.linalg.svd(verts - verts.mean(axis=0), full_matrices=False)[2]
    dirs = np.concatenate([dirs, np.eye(3), -np.eye(3), axes, -axes])
    support = (verts @ dirs.T).max(axis=0)
    try:
        poly = HalfspaceIntersection(np.hstack([dirs, -support[:, None]]), verts.mean(axis=0))
    except (QhullError, ValueError):
        return None
    pts = poly.intersections
    return pts if np.all(np.isfinite(pts)) and len(pts) >= 4 else None


def _windows(verts: np.ndarray, poses, width: int, height: int, pad_px: int = 1,
             poly: np.ndarray | None = None) -> tuple[list, list]:
    """:func:`frames.projected_bbox_px` of ``verts`` for every ``(R, t, K)`` of ``poses`` (any
    length unit), projected together: one matrix product per chunk of poses. A window may
    differ from the one-pose product's by rounding; both hold every hit (1 px pad).

    With ``poly`` (the vertices (M, 3) of a convex polytope holding the model,
    :func:`_enclosing_vertices`), the box is that of the polytope's projection instead (a few
    dozen points to project, and a box at most as tight), and per pose also the columns each
    window row can hit, ``(lo, hi)`` (int arrays, one per row: lo <= u < hi): the row's extent
    in the polygon of 32 half-planes that bound the projected polytope (a superset of its
    projection, so of every projected triangle), padded by ``pad_px``. A pose with a point at
    or behind the camera gets the whole image and no spans (None). Returns ``(windows, spans)``."""
    wins: list = []
    spans: list = []
    pts = verts if poly is None else poly
    vt = np.ascontiguousarray(pts.T)
    step = max(1, (1 << 22) // (3 * len(pts)))  # ~32 MB of float64 per chunk
    dirs = np.stack([np.cos(_SPAN_DIRS), np.sin(_SPAN_DIRS)])  # (2, 32)
    right, left = dirs[0] > 0, dirs[0] < 0
    img_rows = np.arange(height, dtype=np.float64)[None, :, None]
    for c0 in range(0, len(poses), step):
        chunk = poses[c0:c0 + step]
        R = np.stack([p[0] for p in chunk])
        t = np.stack([p[1] for p in chunk])
        K = np.stack([p[2] for p in chunk])
        Xc = R @ vt + t[:, :, None]  # (P, 3, V)
        z = Xc[:, 2]
        behind = np.any(z <= 1e-9, axis=1)
        z = np.where(behind[:, None], 1.0, z)
        u = K[:, 0, 0, None] * Xc[:, 0] / z + K[:, 0, 2, None]
        v = K[:, 1, 1, None] * Xc[:, 1] / z + K[:, 1, 2, None]
        u0 = np.maximum(np.floor(u.min(axis=1)).astype(np.int64) - pad_px, 0)
        u1 = np.minimum(np.ceil(u.max(axis=1)).astype(np.int64) + pad_px + 1, width)
        v0 = np.maximum(np.floor(v.min(axis=1)).astype(np.int64) - pad_px, 0)
        v1 = np.minimum(np.ceil(v.max(axis=1)).astype(np.int64) + pad_px + 1, height)
        if poly is not None:
            # support of the projected polytope along each direction (P, 32); per image row,
            # u cos + v sin <= h bounds u above where cos > 0 and below where cos < 0: (P, height)
            # in sub-chunks of 256 poses (~32 MB at 480 rows)
            h = np.max(np.stack([u, v], axis=2) @ dirs, axis=1)
            lo_all = np.empty((len(chunk), height), dtype=np.int64)
            hi_all = np.empty((len(chunk), height), dtype=np.int64)
            for s0 in range(0, len(chunk), 256):
                bound = (h[s0:s0 + 256, None, :] - img_rows * dirs[1]) / dirs[0]
                lo_all[s0:s0 + 256] = np.ceil(bound[..., left].max(axis=2)) - pad_px
                hi_all[s0:s0 + 256] = np.floor(bound[..., right].min(axis=2)) + pad_px + 1
            lo_all = np.clip(lo_all, u0[:, None], np.maximum(u1, u0)[:, None])
            hi_all = np.maximum(np.clip(hi_all, u0[:, None], np.maximum(u1, u0)[:, None]), lo_all)
        for i in range(len(chunk)):
            if behind[i]:  # the projection is unbounded: the whole image
                wins.append((0, width, 0, height))
                spans.append(None)
                continue
            w = (int(u0[i]), int(u1[i]), int(v0[i]), int(v1[i]))
            if not (w[0] < w[1] and w[2] < w[3]):
                wins.append(None)
                spans.append(None)
                continue
            wins.append(w)
            spans.append(None if poly is None else (lo_all[i, w[2]:w[3]], hi_all[i, w[2]:w[3]]))
    return wins, spans


def _span_rows(cams: list[tuple], spans: list | None) -> tuple:
    """One entry per window row of ``cams`` (``spans`` as :func:`_jit_rays` takes them): its
    pose index, image row, first column, number of rays (uint32, uint32, uint32, int64 arrays),
    the place of its first ray in the windows' row-major pixels (int64), and their total."""
    spans = spans if spans is not None else [None] * len(cams)
    r_pose, r_v, r_lo, r_len, r_at = [], [], [], [], []
    at = 0
    for i, ((u0, u1, v0, v1), _, _, _) in enumerate(cams):
        lo, hi = (np.full(v1 - v0, u0, dtype=np.int64), np.full(v1 - v0, u1, dtype=np.int64)) \
            if spans[i] is None else spans[i]
        r_pose.append(np.full(v1 - v0, i, dtype=np.uint32))
        r_v.append(np.arange(v0, v1, dtype=np.uint32))
        r_lo.append(lo.astype(np.uint32))
        r_len.append((hi - lo).astype(np.int64))
        r_at.append(at + (u1 - u0) * np.arange(v1 - v0, dtype=np.int64) + (lo - u0))
        at += (u1 - u0) * (v1 - v0)
    return (np.concatenate(r_pose), np.concatenate(r_v), np.concatenate(r_lo), np.concatenate(r_len),
            np.concatenate(r_at), at)


def _jit_rays(cams: list[tuple], spans: list | None = None, rows: tuple | None = None):
    """Unit ray directions and origins, in the model frame, of every pixel centre of every
    ``(window, R_m2c, t_m2c, K)`` (row-major per window; where ``spans`` gives ``(lo, hi)`` for
    a cam, only columns lo[r] <= u < hi[r] of its row r), built by Dr.Jit inside the ray-cast
    kernel: ``(origins mi.Point3f, directions mi.Vector3f, N)``. Per ray the float64 operations
    of :func:`frames.pixel_rays_world_window` (``((u - cx) / fx, (v - cy) / fy, 1) R``, divided
    by its norm; origin ``-R^T t``), then float32: bit-equal to it (1.2 M rays of 400 random
    poses checked once; ``tests/test_rendering_model_depth.py`` checks a few thousand)."""

    r_pose, r_v, r_lo, lens, _, _ = rows if rows is not None else _span_rows(cams, spans)
    n = int(lens.sum())
    row = mi.UInt32(np.repeat(np.arange(len(lens), dtype=np.uint32), lens))

    def per_row(a, kind=mi.UInt32):
        return dr.gather(kind, kind(np.ascontiguousarray(a)), row)

    pose = per_row(r_pose)

    def per_ray(a, kind=mi.Float64):
        return dr.gather(kind, kind(np.ascontiguousarray(a)), pose)

    k = dr.arange(mi.UInt32, n) - per_row((np.cumsum(lens) - lens).astype(np.uint32))
    u = per_row(r_lo) + k
    v = per_row(r_v)
    K = np.stack([c[3] for c in cams])
    R = np.stack([c[1] for c in cams])
    x = (mi.Float64(u) - per_ray(K[:, 0, 2])) / per_ray(K[:, 0, 0])
    y = (mi.Float64(v) - per_ray(K[:, 1, 2])) / per_ray(K[:, 1, 1])
    d = [x * per_ray(R[:, 0, j]) + y * per_ray(R[:, 1, j]) + per_ray(R[:, 2, j]) for j in range(3)]
    norm = dr.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    C = np.stack([(-c[1].T @ c[2]).astype(np.float32) for c in cams])
    o = mi.Point3f(*(per_ray(C[:, i], mi.Float) for i in range(3)))
    return o, mi.Vector3f(*(mi.Float(dj / norm) for dj in d)), n

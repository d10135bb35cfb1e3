"""Mitsuba scenes built once per :class:`SceneSpec`, rendered per view and light group.

Layout (built once in :class:`SceneRenderer`):
- one Mitsuba mesh per object part (world-space vertices, id ``obj{gt_id}_{k}_{part}``,
  distractors ``clutter{n}_{k}_{part}``) and the support rectangle, shared by every scene;
- one render scene per light group: all shapes + only that group's emitters, so each group
  renders at unit scale and the levels are mixed linearly afterwards;
- a ground-truth scene (shapes, no emitters) and one scene per annotated object holding only
  its parts (object-alone distance images on the 3x canvas);
- probe scenes (support + white disk + the group's emitters [+ objects]) built per call, since
  Mitsuba's ``radiancemeter`` exposes no ``to_world`` to update.

Per view only the sensor changes, through ``mi.traverse`` (``sensor.to_world``, ``x_fov``,
principal point), with opaque values so one set of kernels serves every view.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

import numpy as np

from lightlab.errors import LightlabError
from lightlab.types import (Instance, LightSpec, MaterialSpec, ProbeSpec, RenderSettings,
                                 SceneSpec, ViewSpec)
from lightlab.render import frames
from lightlab.render.materials import bsdf_dict, warn_glass_depth
from lightlab.render.variants import set_variant

# Sunsky radiance carries MI_CIE_Y_NORMALIZATION = 1/106.75; x 683 lm/W gives nits.
SUNSKY_NIT_FACTOR = 72910.0
# Measured on Mitsuba 3.9.1: a projector with a unit irradiance texture and scale 1
# gives pi lux on axis at 1 m (tests/test_render_probe.py pins it).
PROJECTOR_LUX_PER_SCALE = math.pi
PROBE_METER_OFFSET_M = 0.03
PROBE_FILM_PX = 16  # probe camera film side (px); spp is spread over its pixels
LUMA_REC709 = np.array([0.2126, 0.7152, 0.0722])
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


@dataclass
class _Timer:
    seconds: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt
        self.counts[stage] = self.counts.get(stage, 0) + 1


def _safe_id(text: str) -> str:
    # Mitsuba traverse keys are '<id>.<param>': ids must not contain dots.
    return re.sub(r"[^A-Za-z0-9_]", "_", text)


def _unit(v, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not n > 0 or not np.isfinite(n):
        raise LightlabError("direction must be a non-zero finite 3-vector", where=where,
                            expected="(x, y, z) with |v| > 0", found=str(list(a)))
    return a / n


def _look_at_matrix(origin, target, where: str) -> np.ndarray:
    """4x4 local-to-world with local +Z towards ``target`` (Mitsuba's look_at convention)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    z = _unit(np.asarray(target, dtype=np.float64) - o, where)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, o
    return M


def _scale_matrix(sx: float, sy: float, sz: float) -> np.ndarray:
    return np.diag([sx, sy, sz, 1.0])


def _rgb(v) -> dict:
    return {"type": "rgb", "value": [float(x) for x in v]}


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec.709 luminance Y (cd/m^2 under lightlab's Y = 1 <=> 1 nit convention)."""
    return np.asarray(rgb, dtype=np.float64)[..., :3] @ LUMA_REC709


class SceneRenderer:
    """Renders one :class:`SceneSpec`: light groups per view, ray-cast GT and the probe.

    ``variant`` must already be resolved (see :func:`lightlab.render.variants.resolve_variant`).
    ``width``/``height`` (px) are fixed for the renderer; every view must match them.
    """

    def __init__(self, scene: SceneSpec, settings: RenderSettings, variant: str, width: int,
                 height: int):
        t0 = time.perf_counter()
        if variant == "auto":
            from lightlab.render.variants import resolve_variant

            variant = resolve_variant("auto").variant
        self.spec = scene
        self.settings = settings
        self.variant = variant
        self.width, self.height = int(width), int(height)
        self._timer = _Timer()
        set_variant(variant)
        import drjit as dr
        import mitsuba as mi

        self._mi, self._dr = mi, dr
        self.mitsuba_version = str(mi.__version__)
        self._jit = not variant.startswith("scalar")
        if settings.rfilter not in ("box", "gaussian"):
            raise LightlabError("unsupported reconstruction filter", where="render.rfilter",
                                expected="box or gaussian", found=settings.rfilter)
        mats: list[MaterialSpec] = [p.material for i in scene.instances for p in i.model.parts]
        if scene.support is not None:
            mats.append(scene.support.material)
        self.glass_warning = warn_glass_depth(mats, settings.max_depth)

        self._bitmaps: dict[str, object] = {}
        # key -> (mi shape, label); objects[gt_id] -> list of keys
        self._shapes: dict[str, object] = {}
        self._labels: dict[str, int] = {}
        self._object_keys: dict[int, list[str]] = {}
        self._object_points: dict[int, np.ndarray] = {}  # world vertices (m) per gt_id
        self._support_key: str | None = None
        self._build_shapes()

        self._groups = scene.light_groups
        first = scene.views[0] if scene.views else None
        self._sensor_dict = self._initial_sensor(first)
        self._group_scenes: dict[str, object] = {}
        self._group_params: dict[str, object] = {}
        for g in self._groups:
            d = {"type": "scene", "integrator": self._integrator_dict(),
                 "sensor": self._sensor_dict}
            d.update(self._shapes)
            d.update(self._emitters(g))
            sc = self._load(d, f"light group {g!r}")
            self._group_scenes[g] = sc
            self._group_params[g] = mi.traverse(sc)
        self._view_of: dict[str, tuple | None] = {g: None for g in self._groups}

        self._gt_scene = self._load({"type": "scene", **self._shapes}, "ground-truth scene")
        self._gt_table = self._shape_table(self._gt_scene)
        self._object_scenes: dict[int, tuple[object, tuple]] = {}
        for gt_id, keys in sorted(self._object_keys.items()):
            sc = self._load({"type": "scene", **{k: self._shapes[k] for k in keys}},
                            f"object gt_id={gt_id} scene")
            self._object_scenes[gt_id] = (sc, self._shape_table(sc))
        self._timer.add("scene_build", time.perf_counter() - t0)

    # ------------------------------------------------------------------ building
    def _load(self, d: dict, what: str):
        try:
            return self._mi.load_dict(d)
        except Exception as exc:
            raise LightlabError(f"Mitsuba could not build the {what}",
                                where=f"scene {self.spec.unit_id}", expected="a valid scene",
                                found=str(exc).splitlines()[-1] if str(exc) else repr(exc)) from exc

    def _integrator_dict(self) -> dict:
        s = self.settings
        d = {"type": s.integrator}
        if s.integrator in ("path", "volpath", "volpathmis", "ptracer", "prb", "direct_projective"):
            d["max_depth"] = int(s.max_depth)
        return d

    def _mesh(self, key: str, verts_w: np.ndarray, faces: np.ndarray,
              normals_w: np.ndarray | None, material: MaterialSpec, where: str):
        mi = self._mi
        verts_w = np.asarray(verts_w, dtype=np.float64)
        faces = np.asarray(faces)
        if verts_w.ndim != 2 or verts_w.shape[1] != 3 or len(verts_w) == 0:
            raise LightlabError("part vertices must be a non-empty (N, 3) array", where=where,
                                expected="(N, 3)", found=str(verts_w.shape))
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise LightlabError("part faces must be a non-empty (M, 3) array", where=where,
                                expected="(M, 3)", found=str(faces.shape))
        if faces.min() < 0 or faces.max() >= len(verts_w):
            raise LightlabError("face index out of range", where=where,
                                expected=f"0..{len(verts_w) - 1}",
                                found=f"{faces.min()}..{faces.max()}")
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(bsdf_dict(material))
        has_n = normals_w is not None
        mesh = mi.Mesh(key, vertex_count=len(verts_w), face_count=len(faces),
                       has_vertex_normals=has_n, has_vertex_texcoords=False, props=props)
        p = mi.traverse(mesh)
        # Flat interleaved buffers (x0 y0 z0 x1 ...) in the variant's own array types.
        p["vertex_positions"] = type(p["vertex_positions"])(verts_w.astype(np.float32).ravel())
        p["faces"] = type(p["faces"])(faces.astype(np.uint32).ravel())
        if has_n:
            n = np.asarray(normals_w, dtype=np.float64)
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            p["vertex_normals"] = type(p["vertex_normals"])(n.astype(np.float32).ravel())
        p.update()
        return mesh

    def _build_shapes(self) -> None:
        mi = self._mi
        n_clutter = 0
        for ii, inst in enumerate(self.spec.instances):
            R = np.asarray(inst.R_m2w, dtype=np.float64).reshape(3, 3)
            t = np.asarray(inst.t_m2w_m, dtype=np.float64).reshape(3)
            if inst.annotated:
                prefix, label = f"obj{inst.gt_id}", inst.gt_id
                if inst.gt_id in self._object_keys:
                    raise LightlabError("duplicate gt_id among annotated instances",
                                        where=f"scene {self.spec.unit_id}", expected="unique gt_id",
                                        found=str(inst.gt_id))
                self._object_keys[inst.gt_id] = []
            else:
                prefix, label = f"clutter{n_clutter}", LABEL_CLUTTER
                n_clutter += 1
            for k, part in enumerate(inst.model.parts):
                key = _safe_id(f"{prefix}_{k}_{part.name}")
                where = f"scene {self.spec.unit_id}: instance {ii} ({inst.model.name}) part {part.name!r}"
                v_w = np.asarray(part.vertices_m, dtype=np.float64) @ R.T + t
                n_w = None if part.vertex_normals is None else \
                    np.asarray(part.vertex_normals, dtype=np.float64) @ R.T
                self._shapes[key] = self._mesh(key, v_w, part.faces, n_w, part.material, where)
                self._labels[key] = label
                if inst.annotated:
                    self._object_keys[inst.gt_id].append(key)
                    self._object_points[inst.gt_id] = np.concatenate(
                        [self._object_points.get(inst.gt_id, np.zeros((0, 3))), v_w])
        if self.spec.support is not None:
            s = self.spec.support
            if not s.size_m > 0:
                raise LightlabError("support size must be > 0", where="support.size_m",
                                    expected="> 0 m", found=str(s.size_m))
            # rectangle spans [-1, 1]^2 with normal +Z: scale to the side length at z = 0.
            M = _scale_matrix(0.5 * s.size_m, 0.5 * s.size_m, 1.0)
            self._support_key = "support"
            self._shapes["support"] = self._load(
                {"type": "rectangle", "to_world": frames.to_mitsuba_transform(M),
                 "bsdf": bsdf_dict(s.material)}, "support plane")
            self._labels["support"] = LABEL_BACKGROUND

    def _bitmap(self, path: str, where: str):
        if path not in self._bitmaps:
            mi = self._mi
            try:
                bmp = mi.Bitmap(path)
            except Exception as exc:
                raise LightlabError("could not read image", file=path, where=where,
                                    expected="a readable EXR/PNG", found=str(exc)) from exc
            bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
            self._bitmaps[path] = bmp
        return self._bitmaps[path]

    def _emitter_dict(self, li: LightSpec) -> dict:
        mi = self._mi
        where = f"lights[{li.name}] ({li.type})"
        col = np.asarray(li.color_rgb, dtype=np.float64)
        T = frames.to_mitsuba_transform

        def need(attr: str):
            val = getattr(li, attr)
            if val is None:
                raise LightlabError(f"a {li.type} light needs {attr}", where=where,
                                    expected=attr, found="None")
            return val

        if li.type == "point":
            return {"type": "point", "position": [float(x) for x in need("position_m")],
                    "intensity": _rgb(li.intensity_cd * col)}
        if li.type == "spot":
            d = {"type": "spot", "intensity": _rgb(li.intensity_cd * col),
                 "cutoff_angle": float(li.cutoff_deg),
                 "to_world": T(_look_at_matrix(need("position_m"), need("target_m"), where))}
            if li.beam_width_deg is not None:
                d["beam_width"] = float(li.beam_width_deg)
            return d
        if li.type == "directional":
            if li.direction is not None:
                direction = _unit(li.direction, where + ".direction")
            elif li.position_m is not None and li.target_m is not None:
                direction = _unit(np.subtract(li.target_m, li.position_m), where)
            else:
                raise LightlabError("a directional light needs direction (of travel)",
                                    where=where, expected="direction", found="None")
            return {"type": "directional", "direction": direction.tolist(),
                    "irradiance": _rgb(li.irradiance_lux * col)}
        if li.type == "envmap":
            # Mitsuba's equirect map has +Y up; rotX(90) makes it Z-up, then yaw about Z.
            M = mi.ScalarTransform4f().rotate([0, 0, 1], float(li.yaw_deg)).rotate([1, 0, 0], 90.0)
            return {"type": "envmap", "bitmap": self._bitmap(need("envmap_path"), where),
                    "scale": float(li.scale), "to_world": M}
        if li.type == "sunsky":
            k = SUNSKY_NIT_FACTOR * float(li.scale)
            return {"type": "sunsky", "sun_direction": _unit(need("sun_direction"), where).tolist(),
                    "turbidity": float(li.turbidity), "albedo": float(li.ground_albedo),
                    "sun_scale": k, "sky_scale": k}
        if li.type == "projector":
            if li.pattern_path is not None:
                arr = np.array(self._bitmap(li.pattern_path, where), dtype=np.float32)[..., :3]
                irr = {"type": "bitmap", "bitmap": mi.Bitmap((arr * col).astype(np.float32)),
                       "raw": True}
            else:
                irr = _rgb(col)
            return {"type": "projector", "irradiance": irr, "fov": float(li.fov_deg),
                    "scale": float(li.irradiance_lux) / PROJECTOR_LUX_PER_SCALE,
                    "to_world": T(_look_at_matrix(need("position_m"), need("target_m"), where))}
        if li.type == "area":
            sx, sy = (float(x) for x in li.size_m)
            M = _look_at_matrix(need("position_m"), need("target_m"), where) @ \
                _scale_matrix(0.5 * sx, 0.5 * sy, 1.0)
            return {"type": "rectangle", "to_world": T(M),
                    "bsdf": {"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))},
                    "emitter": {"type": "area", "radiance": _rgb(li.radiance_nit * col)}}
        raise LightlabError("unknown light type", where=where,
                            expected="envmap, sunsky, point, spot, directional, projector or area",
                            found=str(li.type))

    def _emitters(self, group: str) -> dict:
        return {_safe_id(f"light_{i}_{li.name}"): self._emitter_dict(li)
                for i, li in enumerate(self.spec.lights) if li.group == group}

    def _initial_sensor(self, view: ViewSpec | None) -> dict:
        if view is None:
            K = np.array([[self.width, 0, self.width / 2 - 0.5],
                          [0, self.width, self.height / 2 - 0.5], [0, 0, 1.0]])
            R, t = np.eye(3), np.zeros(3)
        else:
            self._check_view(view)
            K, R, t = view.K, view.R_w2c, view.t_w2c_m
        return frames.perspective_sensor_dict(K, self.width, self.height, R, t,
                                              spp=self.settings.spp, rfilter=self.settings.rfilter)

    def _check_view(self, view: ViewSpec) -> None:
        if (view.width, view.height) != (self.width, self.height):
            raise LightlabError("view size differs from the renderer's film",
                                where=f"scene {self.spec.unit_id} view {view.im_id}",
                                expected=f"{self.width}x{self.height}",
                                found=f"{view.width}x{view.height}")
        frames.check_intrinsics(view.K, where=f"scene {self.spec.unit_id} view {view.im_id}.K")

    def _shape_table(self, scene) -> tuple:
        """(sorted shape keys, labels) for mapping hits to labels."""
        mi, dr = self._mi, self._dr
        if not self._jit:
            return ({s.id(): self._labels[s.id()] for s in scene.shapes()},)
        ptrs, labels = [], []
        for s in scene.shapes():
            ptrs.append(int(np.array(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(s))).ravel()[0]))
            labels.append(self._labels[s.id()])
        order = np.argsort(ptrs)
        return (np.asarray(ptrs, dtype=np.int64)[order], np.asarray(labels, dtype=np.int32)[order])

    # ------------------------------------------------------------------ rendering
    def _set_view(self, group: str, view: ViewSpec) -> None:
        self._check_view(view)
        key = (np.asarray(view.K, dtype=np.float64).tobytes(),
               np.asarray(view.R_w2c, dtype=np.float64).tobytes(),
               np.asarray(view.t_w2c_m, dtype=np.float64).tobytes())
        if self._view_of[group] == key:
            return
        mi, dr = self._mi, self._dr
        p = frames.perspective_params(view.K, self.width, self.height, view.R_w2c, view.t_w2c_m)
        params = self._group_params[group]
        if self._jit:
            # Opaque values: literals would make every new pose compile new kernels.
            T = mi.Transform4f(p["to_world"].tolist())
            dr.make_opaque(T)
            params["sensor.to_world"] = T
            for k_mi, k in (("sensor.x_fov", "fov"),
                            ("sensor.principal_point_offset_x", "principal_point_offset_x"),
                            ("sensor.principal_point_offset_y", "principal_point_offset_y")):
                params[k_mi] = dr.opaque(mi.Float, float(p[k]))
        else:
            params["sensor.to_world"] = frames.to_mitsuba_transform(p["to_world"])
            params["sensor.x_fov"] = float(p["fov"])
            params["sensor.principal_point_offset_x"] = float(p["principal_point_offset_x"])
            params["sensor.principal_point_offset_y"] = float(p["principal_point_offset_y"])
        params.update()
        self._view_of[group] = key

    def render_group(self, view: ViewSpec, group: str, spp: int | None = None) -> np.ndarray:
        """Linear RGB radiance (H, W, 3) float32 in cd/m^2-scaled units of ``group`` at unit
        scale, seeded with ``view.render_seed`` (the same for every group of a view)."""
        if group not in self._group_scenes:
            raise LightlabError("unknown light group", where=f"scene {self.spec.unit_id}",
                                expected=", ".join(self._groups) or "(no lights)", found=group)
        t0 = time.perf_counter()
        set_variant(self.variant)
        self._set_view(group, view)
        n = int(self.settings.spp if spp is None else spp)
        if n < 1:
            raise LightlabError("spp must be >= 1", where="render.spp", expected=">= 1", found=str(n))
        img = self._mi.render(self._group_scenes[group], seed=int(view.render_seed), spp=n)
        arr = np.asarray(np.array(img), dtype=np.float32)[..., :3]
        bad = ~np.isfinite(arr)
        if bad.any():
            raise LightlabError(
                "render produced non-finite pixels",
                where=f"scene {self.spec.unit_id} view {view.im_id} group {group!r}",
                expected="finite radiance", found=f"{int(bad.any(axis=-1).sum())} NaN/inf pixels "
                f"(variant {self.variant}, seed {view.render_seed}, spp {n})")
        self._timer.add("render", time.perf_counter() - t0)
        return np.ascontiguousarray(arr)

    # ------------------------------------------------------------------ ground truth
    def _cast(self, scene, table: tuple, dirs: np.ndarray, origin: np.ndarray):
        """Ray length t (m, inf = miss) and label per ray (LABEL_BACKGROUND on a miss)."""
        mi, dr = self._mi, self._dr
        n = len(dirs)
        if self._jit:
            # Opaque origin: a literal would compile new kernels for every camera pose.
            o = mi.Point3f(*(dr.opaque(mi.Float, float(x)) for x in origin))
            d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(dirs[:, i], dtype=np.float32))
                              for i in range(3)))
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
            t = np.where(valid, t, np.inf)
            return t, lab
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

    def ground_truth(self, view: ViewSpec) -> GroundTruth:
        """Ray-cast depth, instance ids and distance images at OpenCV pixel centres (mm)."""
        t0 = time.perf_counter()
        set_variant(self.variant)
        self._check_view(view)
        W, H = self.width, self.height
        dirs, C = frames.pixel_rays_world(view.K, W, H, view.R_w2c, view.t_w2c_m)
        t, lab = self._cast(self._gt_scene, self._gt_table, dirs, C)
        hit = np.isfinite(t)
        forward = np.asarray(view.R_w2c, dtype=np.float64)[2]  # camera +Z in world
        z_m = np.where(hit, t * (dirs @ forward), 0.0)
        dist_m = np.where(hit, t, 0.0)
        obj3 = []
        K3 = frames.canvas_3x_intrinsics(view.K, W, H)
        for gt_id in sorted(self._object_scenes):
            sc, table = self._object_scenes[gt_id]
            img = np.zeros((3 * H, 3 * W), dtype=np.float32)
            # Only rays inside the object's projected vertex bbox can hit it: exact culling.
            win = frames.projected_bbox_px(self._object_points[gt_id], K3, 3 * W, 3 * H,
                                           view.R_w2c, view.t_w2c_m)
            if win is not None:
                u0, u1, v0, v1 = win
                dirs3, _ = frames.pixel_rays_world_window(K3, win, view.R_w2c, view.t_w2c_m)
                t3, _ = self._cast(sc, table, dirs3, C)
                img[v0:v1, u0:u1] = np.where(np.isfinite(t3), 1000.0 * t3, 0.0) \
                    .reshape(v1 - v0, u1 - u0)
            obj3.append(img)
        gt = GroundTruth(depth_z_mm=(1000.0 * z_m).reshape(H, W),
                         instance_index=lab.reshape(H, W).astype(np.int32),
                         object_dist_3x_mm=obj3,
                         scene_dist_mm=(1000.0 * dist_m).reshape(H, W))
        self._timer.add("ground_truth", time.perf_counter() - t0)
        return gt

    # ------------------------------------------------------------------ probe
    def probe_group(self, view: ViewSpec, group: str, probe: ProbeSpec, position_m,
                    seed: int) -> float:
        """One probe reading (lux); see :meth:`probe_group_estimates`."""
        return self.probe_group_estimates(view, group, probe, position_m, seed, 1)[0]

    def probe_group_estimates(self, view: ViewSpec, group: str, probe: ProbeSpec, position_m,
                              seed: int, n_estimates: int = 2) -> list[float]:
        """``n_estimates`` statistically independent probe readings (lux) from one render:
        the probe film's pixels are dealt to the estimates in a checkerboard, so every
        estimate covers the whole disk (a striped projector edge crossing the disk affects
        all alike) with about ``probe.spp`` samples of its own."""
        """Illuminance (lux) of ``group`` at unit scale on a white Lambertian disk at
        ``position_m`` facing the camera of ``view``: E = pi * Y, read by a radiancemeter a
        few cm in front of the disk (works for delta lights, unlike ``irradiancemeter``)."""
        if group not in self._group_scenes:
            raise LightlabError("unknown light group", where=f"scene {self.spec.unit_id}",
                                expected=", ".join(self._groups) or "(no lights)", found=group)
        if not probe.radius_m > 0 or probe.spp < 1:
            raise LightlabError("probe needs radius_m > 0 and spp >= 1", where="probe",
                                expected="radius_m > 0, spp >= 1",
                                found=f"radius_m={probe.radius_m}, spp={probe.spp}")
        t0 = time.perf_counter()
        set_variant(self.variant)
        mi = self._mi
        p = np.asarray(position_m, dtype=np.float64).reshape(3)
        nrm = _unit(view.camera_center_m - p, "probe normal (camera centre - probe position)")
        offset = max(PROBE_METER_OFFSET_M, 2.0 * probe.radius_m)
        disk_M = _look_at_matrix(p, p + nrm, "probe") @ _scale_matrix(probe.radius_m,
                                                                      probe.radius_m, 1.0)
        meter_M = _look_at_matrix(p + offset * nrm, p, "probe meter")
        # A tiny perspective camera that sees only the disk, not a 1x1 radiancemeter: with one
        # pixel, thousands of samples are atomically added from several threads and the sum's
        # last bits vary run to run; with PROBE_FILM_PX^2 pixels and a box filter every pixel's
        # few samples are summed in a fixed order, so the probe is bit-reproducible.
        n_px = PROBE_FILM_PX
        n_est = int(n_estimates)
        if n_est < 1:
            raise LightlabError("n_estimates must be >= 1", where="probe", expected=">= 1", found=str(n_est))
        spp_px = max(1, int(math.ceil(n_est * probe.spp / (n_px * n_px))))
        sc, params = self._probe_scene(group, probe, offset, n_px, spp_px, disk_M, meter_M, n_est)
        # per-view update of the cached probe scene (opaque: no kernel recompilation)
        for key, M in (("sensor.to_world", meter_M), ("lightlab_probe_disk.to_world", disk_M)):
            if self._jit:
                T = mi.Transform4f(np.asarray(M, dtype=np.float64).tolist())
                self._dr.make_opaque(T)
                params[key] = T
            else:
                params[key] = frames.to_mitsuba_transform(M)
        params.update()
        img = np.array(mi.render(sc, seed=int(seed), spp=spp_px), dtype=np.float64)  # (n_px, n_px, 3)
        if not np.isfinite(img).all():
            raise LightlabError("probe render produced non-finite values",
                                where=f"scene {self.spec.unit_id} view {view.im_id} group {group!r}",
                                expected="finite radiance", found="NaN/inf")
        yy, xx = np.mgrid[0:n_px, 0:n_px]
        owner = (xx + yy) % n_est
        readings = [float(math.pi * luminance(img[owner == k].mean(axis=0))) for k in range(n_est)]
        self._timer.add("probe", time.perf_counter() - t0)
        return readings

    def _probe_scene(self, group: str, probe: ProbeSpec, offset: float, n_px: int, spp_px: int,
                     disk_M: np.ndarray, meter_M: np.ndarray, n_est: int = 1):
        """The probe scene of ``group``, built once per renderer and probe setting; returns
        (scene, traverse params). Callers always set the transforms through the params, so the
        first call and later ones take the same (opaque) path and agree to the last bit."""
        # A tiny perspective camera that sees only the disk, not a 1x1 radiancemeter: with one
        # pixel, thousands of samples are atomically added from several threads and the sum's
        # last bits vary run to run; with n_px^2 pixels and a box filter every pixel's few
        # samples are summed in a fixed order, so the probe is bit-reproducible.
        mi = self._mi
        key = (group, bool(probe.hide_objects), float(probe.radius_m), n_px, spp_px)
        cache = self.__dict__.setdefault("_probe_scenes", {})
        if key in cache:
            return cache[key]
        # the whole square view lies on the disk: half-diagonal 0.9 r
        half_side = 0.9 * probe.radius_m / math.sqrt(2.0)
        fov_deg = math.degrees(2.0 * math.atan(half_side / offset))
        d = {"type": "scene", "integrator": self._integrator_dict(),
             "sensor": {"type": "perspective", "to_world": frames.to_mitsuba_transform(meter_M),
                        "fov": fov_deg, "fov_axis": "y",
                        "film": {"type": "hdrfilm", "width": n_px, "height": n_px,
                                 "pixel_format": "rgb", "component_format": "float32",
                                 "rfilter": {"type": "box"}},
                        "sampler": {"type": "independent", "sample_count": spp_px}},
             "lightlab_probe_disk": {"type": "disk", "to_world": frames.to_mitsuba_transform(disk_M),
                                     "bsdf": {"type": "diffuse",
                                              "reflectance": _rgb((1.0, 1.0, 1.0))}}}
        for k, sh in self._shapes.items():
            if k == self._support_key or not probe.hide_objects:
                d[k] = sh
        d.update(self._emitters(group))
        sc = self._load(d, f"probe scene for group {group!r}")
        cache[key] = (sc, mi.traverse(sc))
        return cache[key]

    # ------------------------------------------------------------------ info
    @property
    def light_groups(self) -> tuple[str, ...]:
        return tuple(self._groups)

    def timings(self) -> dict[str, dict[str, float]]:
        """Accumulated wall time (s) and call counts per stage: scene_build, render,
        ground_truth, probe."""
        return {stage: {"seconds": self._timer.seconds[stage], "calls": self._timer.counts[stage]}
                for stage in self._timer.seconds}

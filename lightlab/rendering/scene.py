"""Mitsuba scenes built once per :class:`SceneSpec`, rendered per view and light group.

Layout (built once in :class:`SceneRenderer`):
- one Mitsuba mesh per object part (world-space vertices, id ``obj{gt_id}_{k}_{part}``,
  distractors ``clutter{n}_{k}_{part}``) and the support rectangle, shared by every scene;
- one render scene per light group: all shapes + only that group's emitters, so each group
  renders at unit scale and the levels are mixed linearly afterwards;
- a ground-truth scene (shapes, no emitters) and one scene per annotated object holding only
  its parts (object-alone distance images on the 3x canvas);
- probe scenes (support + white disk + the group's emitters [+ objects]), built once per
  group and probe setting (:mod:`lightlab.rendering.probe`).

Per view only the sensor changes, through ``mi.traverse`` (``sensor.to_world``, ``x_fov``,
principal point), with opaque values so one set of kernels serves every view. Emitters are
built by :mod:`lightlab.rendering.emitters`, ground truth cast by :mod:`lightlab.rendering.raycast`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from lightlab.errors import LightlabError
from lightlab.lighting.photometry import luminance_nit
from lightlab.rendering import frames
from lightlab.rendering.emitters import BitmapCache, group_emitters, safe_id
from lightlab.rendering.appearance import add_mesh_attributes, support_texture_slots, texture_slots
from lightlab.rendering.materials import bsdf_dict, warn_glass_depth
from lightlab.rendering.probe import GroupProbe, ViewCalibration, calibrate_groups
from lightlab.rendering.raycast import LABEL_BACKGROUND, LABEL_CLUTTER, GroundTruth, GroundTruthCaster
from lightlab.rendering.backend import render as backend_render
from lightlab.rendering.backend import set_variant
from lightlab.rendering.denoise import Denoiser
from lightlab.rendering.variants import resolve_variant
from lightlab.types import MaterialSpec, ProbeSpec, RenderSettings, SceneSpec, ViewSpec

__all__ = ["GroundTruth", "SceneRenderer"]

AUX = "\x00aux"  # key of the AOV scene among the per-scene sensor parameters (no group name has NUL)


@dataclass
class _Timer:
    seconds: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt
        self.counts[stage] = self.counts.get(stage, 0) + 1


def _same_light(a, b, ignore: tuple[str, ...] = ()) -> bool:
    """Whether lights ``a`` and ``b`` (frozen dataclasses compared by identity) have the same
    type and field values, but for the fields in ``ignore``."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        if f.name in ignore:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, (tuple, list, np.ndarray)) or isinstance(y, (tuple, list, np.ndarray)):
            if np.shape(x) != np.shape(y) or not np.array_equal(np.asarray(x), np.asarray(y)):
                return False
        elif x != y:
            return False
    return True


class SceneRenderer:
    """Renders one :class:`SceneSpec`: light groups per view, ray-cast GT and the probe.

    ``variant`` must already be resolved (see :func:`lightlab.rendering.variants.resolve_variant`).
    ``width``/``height`` (px) are fixed for the renderer; every view must match them. ``probe_from``:
    the renderer of the previous image of a replayed BOP scene (same support and lights).
    """

    def __init__(self, scene: SceneSpec, settings: RenderSettings, variant: str, width: int,
                 height: int, probe_from: "SceneRenderer | None" = None):
        t0 = time.perf_counter()
        if variant == "auto":
            variant = resolve_variant("auto").variant
        self.spec = scene
        self.settings = settings
        self.variant = variant
        self.width, self.height = int(width), int(height)
        self._timer = _Timer()
        set_variant(variant)
        self.mitsuba_version = str(mi.__version__)
        self._jit = not variant.startswith("scalar")
        if settings.rfilter not in ("box", "gaussian"):
            raise LightlabError("unsupported reconstruction filter", where="render.rfilter",
                                expected="box or gaussian", found=settings.rfilter)
        mats: list[MaterialSpec] = [p.material for i in scene.instances for p in i.model.parts]
        if scene.support is not None:
            mats.append(scene.support.material)
        self.glass_warning = warn_glass_depth(mats, settings.max_depth)

        self._bitmaps = BitmapCache()
        # key -> mi shape and its label; objects[gt_id] -> list of keys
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
        # albedo + shading-normal AOV scene for the denoiser, built on first use
        self.denoiser = Denoiser(settings.denoise)
        self._aux_scene = None

        gt_scene = self._load({"type": "scene", **self._shapes}, "ground-truth scene")
        object_scenes = {gt_id: self._load({"type": "scene", **{k: self._shapes[k] for k in keys}},
                                           f"object gt_id={gt_id} scene")
                         for gt_id, keys in sorted(self._object_keys.items())}
        self._caster = GroundTruthCaster(gt_scene, self._labels, object_scenes, self._object_points, self._jit)
        self._probe = GroupProbe(self._integrator_dict(), self._load, self._probe_shapes, self._emitters, self._jit)
        if probe_from is not None:  # same support and lights, other objects: keep its object-free probe scenes
            self._probe = probe_from._probe.carry_over(self._load, self._probe_shapes, self._emitters)
        self._timer.add("scene_build", time.perf_counter() - t0)

    # ------------------------------------------------------------------ building
    def _load(self, d: dict, what: str):
        try:
            return mi.load_dict(d)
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
              normals_w: np.ndarray | None, material: MaterialSpec, where: str, appearance=None):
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
        props["bsdf"] = mi.load_dict(bsdf_dict(material, texture_slots(appearance)))
        has_n = normals_w is not None
        uv = None if appearance is None else appearance.texcoords
        mesh = mi.Mesh(key, vertex_count=len(verts_w), face_count=len(faces),
                       has_vertex_normals=has_n, has_vertex_texcoords=uv is not None, props=props)
        p = mi.traverse(mesh)
        # Flat interleaved buffers (x0 y0 z0 x1 ...) in the variant's own array types.
        p["vertex_positions"] = type(p["vertex_positions"])(verts_w.astype(np.float32).ravel())
        p["faces"] = type(p["faces"])(faces.astype(np.uint32).ravel())
        if uv is not None:
            p["vertex_texcoords"] = type(p["vertex_positions"])(np.asarray(uv, np.float32).reshape(-1, 2).ravel())
        add_mesh_attributes(mesh, appearance, len(verts_w), type(p["vertex_positions"]))
        if has_n:
            n = np.asarray(normals_w, dtype=np.float64)
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            p["vertex_normals"] = type(p["vertex_normals"])(n.astype(np.float32).ravel())
        p.update()
        return mesh

    def _build_shapes(self) -> None:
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
                key = safe_id(f"{prefix}_{k}_{part.name}")
                where = f"scene {self.spec.unit_id}: instance {ii} ({inst.model.name}) part {part.name!r}"
                v_w = np.asarray(part.vertices_m, dtype=np.float64) @ R.T + t
                n_w = None if part.vertex_normals is None else \
                    np.asarray(part.vertex_normals, dtype=np.float64) @ R.T
                self._shapes[key] = self._mesh(key, v_w, part.faces, n_w, part.material, where,
                                               getattr(part, "appearance", None))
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
            M = frames.scale_matrix(0.5 * s.size_m, 0.5 * s.size_m, 1.0)
            self._support_key = "support"
            self._shapes["support"] = self._load(
                {"type": "rectangle", "to_world": frames.to_mitsuba_transform(M),
                 "bsdf": bsdf_dict(s.material, support_texture_slots(s.texture_srgb8))}, "support plane")
            self._labels["support"] = LABEL_BACKGROUND

    def _emitters(self, group: str) -> dict:
        return group_emitters(self.spec.lights, group, self._bitmaps)

    def _probe_shapes(self, hide_objects: bool) -> dict:
        """The shapes a probe scene holds: the support, plus the objects unless hidden."""
        return {k: sh for k, sh in self._shapes.items() if k == self._support_key or not hide_objects}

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

    # ------------------------------------------------------------------ rendering
    def _set_view(self, group: str, view: ViewSpec) -> None:
        """Point the sensor of ``group``'s scene (or the aux scene, ``AUX``) at ``view``."""
        self._check_view(view)
        key = (np.asarray(view.K, dtype=np.float64).tobytes(),
               np.asarray(view.R_w2c, dtype=np.float64).tobytes(),
               np.asarray(view.t_w2c_m, dtype=np.float64).tobytes())
        if self._view_of[group] == key:
            return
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

    def set_view_lights(self, lights) -> bool:
        """Turn this renderer's sunsky emitters to the directions of ``lights`` (a view's lights
        drawn relative to the camera, :mod:`lightlab.plan.view_lights`), in every group scene and
        probe scene, through Mitsuba's parameters (opaque, so no kernel is compiled per view).
        False, changing nothing, where ``lights`` differ otherwise (the caller builds a new
        renderer)."""
        old = self.spec.lights
        if len(lights) != len(old):
            return False
        changed = []
        for i, (a, b) in enumerate(zip(old, lights)):
            if not _same_light(a, b, ignore=("sun_direction",)):
                return False
            if not _same_light(a, b):
                changed.append((i, b))
        for i, light in changed:
            key = f"{safe_id(f'light_{i}_{light.name}')}.sun_direction"
            d = frames.unit_vector(light.sun_direction, f"scene {self.spec.unit_id} light {light.name}")
            tables = [self._group_params[light.group]] if light.group in self._group_params else []
            probe = getattr(self, "_probe", None)  # (an IR renderer has none)
            if probe is not None:
                tables += [params for _, (_, params) in probe.scenes_of(light.group)]
            for params in tables:
                value = type(params[key])(d.tolist())
                if self._jit:
                    dr.make_opaque(value)
                params[key] = value
                params.update()
        self.spec = dataclasses.replace(self.spec, lights=tuple(lights))
        return True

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
        img = backend_render(self._group_scenes[group], seed=int(view.render_seed), spp=n)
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

    def render_aux(self, view: ViewSpec) -> tuple[np.ndarray, np.ndarray]:
        """First-hit albedo (H, W, 3) and world-space shading normal (H, W, 3) of ``view`` (float32),
        from Mitsuba's ``aov`` integrator with the groups' film, sampler, spp and seed (so its
        anti-aliasing matches the colour renders); background pixels are 0."""
        t0 = time.perf_counter()
        set_variant(self.variant)
        if self._aux_scene is None:
            d = {"type": "scene", "integrator": {"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"},
                 "sensor": self._sensor_dict}
            d.update(self._shapes)
            self._aux_scene = self._load(d, "albedo/normal AOV scene")
            self._group_params[AUX] = mi.traverse(self._aux_scene)
            self._view_of[AUX] = None
        self._set_view(AUX, view)
        img = backend_render(self._aux_scene, seed=int(view.render_seed), spp=int(self.settings.spp))
        arr = np.asarray(np.array(img), dtype=np.float32)
        names = list(self._aux_scene.integrator().aov_names())
        albedo = arr[..., [names.index(f"albedo.{c}") for c in "RGB"]]
        normal = arr[..., [names.index(f"nn.{c}") for c in "XYZ"]]
        self._timer.add("aux", time.perf_counter() - t0)
        return np.nan_to_num(albedo), np.nan_to_num(normal)

    def denoise_groups(self, view: ViewSpec, images: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``images`` (group -> unit-scale render) denoised per group with :attr:`denoiser`
        guided by :meth:`render_aux`; ``images`` itself when the denoiser is off."""
        if not self.denoiser.active:
            return images
        albedo, normal = self.render_aux(view)
        t0 = time.perf_counter()
        out = self.denoiser.denoise_groups(images, albedo, normal)
        self._timer.add("denoise", time.perf_counter() - t0)
        return out

    # ------------------------------------------------------------------ ground truth
    def ground_truth(self, view: ViewSpec) -> GroundTruth:
        """Ray-cast depth, instance ids and distance images at OpenCV pixel centres (mm);
        see :class:`lightlab.rendering.raycast.GroundTruth`."""
        t0 = time.perf_counter()
        set_variant(self.variant)
        self._check_view(view)
        gt = self._caster.ground_truth(view, self.width, self.height)
        self._timer.add("ground_truth", time.perf_counter() - t0)
        return gt

    # ------------------------------------------------------------------ probe
    def probe_group(self, view: ViewSpec, group: str, probe: ProbeSpec, position_m,
                    seed: int) -> float:
        """One probe reading (lux); see :meth:`probe_group_estimates`."""
        return self.probe_group_estimates(view, group, probe, position_m, seed, 1)[0]

    def probe_group_estimates(self, view: ViewSpec, group: str, probe: ProbeSpec, position_m,
                              seed: int, n_estimates: int = 2) -> list[float]:
        """``n_estimates`` statistically independent readings (lux) of ``group`` at unit scale
        on a white Lambertian disk at ``position_m`` (m) facing the camera of ``view``
        (E = pi * Y); see :meth:`lightlab.rendering.probe.GroupProbe.estimates`."""
        if group not in self._group_scenes:
            raise LightlabError("unknown light group", where=f"scene {self.spec.unit_id}",
                                expected=", ".join(self._groups) or "(no lights)", found=group)
        t0 = time.perf_counter()
        set_variant(self.variant)
        readings = self._probe.estimates(view.camera_center_m, group, probe, position_m, seed, n_estimates,
                                         where=f"scene {self.spec.unit_id} view {view.im_id} group {group!r}")
        self._timer.add("probe", time.perf_counter() - t0)
        return readings

    def calibrate_probe(self, view: ViewSpec, weights, probe: ProbeSpec, position_m, seed: int,
                        tolerance_ev: float, scope: str = "view") -> ViewCalibration:
        """Calibration and check readings (lux at unit scale) of every light group at
        ``position_m`` (m), sampled until the estimated Monte Carlo error of the achieved level
        is ``tolerance_ev / probe.margin_sigma`` (EV); ``weights``: each group's fraction of a
        level at the probe (None without a lighting plan); ``scope``: "scene" where the readings
        serve every view (``probe.normal: up``; ``view`` then only names the error's place). See
        :func:`lightlab.rendering.probe.calibrate_groups`."""
        t0 = time.perf_counter()
        set_variant(self.variant)
        where = f"scene {self.spec.unit_id} " + ("(probe per scene)" if scope == "scene" else f"view {view.im_id}")
        center = view.camera_center_m
        rgb: dict = {}

        def moment(group: str, s: int):
            return self._probe.estimates_with_variance(center, group, probe, position_m, s, 2,
                                                       where=f"{where} group {group!r}",
                                                       rgb_out=rgb if group not in rgb else None)

        cal = calibrate_groups(moment, self._groups, weights, probe, tolerance_ev, int(seed), where)
        chroma = {g: tuple(c / y for c in v) for g, v in rgb.items() if (y := float(luminance_nit(v))) > 0}
        cal = dataclasses.replace(cal, chroma=chroma, scope=scope)
        self._timer.add("probe", time.perf_counter() - t0)
        return cal

    # ------------------------------------------------------------------ info
    @property
    def light_groups(self) -> tuple[str, ...]:
        return tuple(self._groups)

    def timings(self) -> dict[str, dict[str, float]]:
        """Accumulated wall time (s) and call counts per stage: scene_build, render,
        ground_truth, probe."""
        return {stage: {"seconds": self._timer.seconds[stage], "calls": self._timer.counts[stage]}
                for stage in self._timer.seconds}

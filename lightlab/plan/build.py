"""Recipe -> :class:`DatasetPlan`: resolve assets, draw layouts, lights and views.

Everything that can be wrong with a recipe is found here, before anything is
rendered or written: unknown library names, missing files, unusable meshes,
inconsistent lighting. Each error names the recipe file and the YAML path.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lightlab import types as T
from lightlab.assets import envmaps
from lightlab.errors import LightlabError, Problem, RecipeError
from lightlab.io.atomic import read_exr
from lightlab.io.paths import ExternalPathError, resolve_recipe_file
from lightlab.lighting.patterns import BUILTIN_PATTERNS, builtin_pattern_path
from lightlab.lighting.photometry import cct_to_linear_rgb, luminance_nit
from lightlab.plan.backgrounds import scene_support
from lightlab.plan.conditions import lighting_plan, probe_normal, scene_light_configs
from lightlab.plan.geometry import intrinsics_from_fov, plan_rounded, validate_intrinsics
from lightlab.plan.placement import place_objects, stable_poses
from lightlab.plan.replay import plan_replay
from lightlab.plan.seeding import draw_seed, draw_uniform, unit_rng
from lightlab.plan.users_objects import _load_object, _material, _suggest, load_objects
from lightlab.plan.view_lights import draw_view_offsets, relative_lights, view_lights
from lightlab.plan.views import sample_views, shell_direction
from lightlab.recipe.load import load_recipe, recipe_line_index, validate_recipe_mapping, yaml_path
from lightlab.recipe.schema import ABSOLUTE_STRENGTH_KEY, LightConfig, Recipe

class _Ctx:
    """Carries the recipe file and its line index so errors can be located."""

    def __init__(self, recipe_path: str, allow_external_paths: bool = False, overridden: tuple[tuple, ...] = (),
                 base_dir: str | Path | None = None):
        self.file = recipe_path
        self.overridden = overridden  # YAML paths set on the command line (--set, --spp, ...)
        # relative paths resolve against the recipe's folder (a dict recipe: the given base_dir)
        self.base_dir = Path(base_dir).resolve() if base_dir is not None else Path(recipe_path).resolve().parent
        self.allow_external_paths = allow_external_paths
        try:
            self.lines = recipe_line_index(recipe_path) if base_dir is None else {}
        except (OSError, RecipeError):
            self.lines = {}

    def where(self, loc: tuple) -> str:
        """``loc`` as a YAML path with the line of it (or of its nearest parent in the file);
        a key only the defaults give, or one set on the command line, says so."""
        if any(loc[:len(o)] == o for o in self.overridden):
            return f"{yaml_path(loc)} (set on the command line)"
        for cut in range(len(loc), 0, -1):
            if loc[:cut] in self.lines:
                return f"{yaml_path(loc)} (line {self.lines[loc[:cut]]})"
        return f"{yaml_path(loc)} (not in the file: the default)" if loc else yaml_path(loc)

    def error(self, loc: tuple, message: str, expected: str | None = None, found: str | None = None):
        return RecipeError(Problem(message, file=self.file, where=self.where(loc), expected=expected, found=found))

    @contextlib.contextmanager
    def located(self, loc: tuple, key_is_field: bool = False):
        """Give unlocated ``LightlabError`` s raised inside the block this recipe file and the
        YAML path ``loc`` (plus the field the problem names, with ``key_is_field``)."""
        try:
            yield
        except LightlabError as exc:
            for p in exc.problems:
                if p.file is None:
                    sub = (p.where,) if key_is_field and p.where else ()
                    p.file, p.where = self.file, self.where(loc + sub)
            raise RecipeError(exc.problems) from None

    def resolve(self, loc: tuple, value: str, what: str) -> Path:
        """A path the recipe names (relative to the recipe), inside the folders a recipe may
        read (:mod:`lightlab.io.paths`) unless the user allowed external paths."""
        try:
            return resolve_recipe_file(self.base_dir, value, (envmaps.scenes_root(),), self.allow_external_paths)
        except ExternalPathError as e:
            raise self.error(loc, f"{what} is outside the recipe's folder", expected=e.expected,
                             found=f"{value} -> {e.resolved}") from None

    def path(self, loc: tuple, value: str, what: str) -> Path:
        """A file the recipe names, resolved as :meth:`resolve`; it must exist."""
        p = self.resolve(loc, value, what)
        if not p.is_file():
            raise self.error(loc, f"{what} not found", expected="an existing file (relative to the recipe)",
                             found=str(p))
        return p




def _check_absolute_strengths(ctx: _Ctx, recipe: Recipe) -> None:
    for gname, group in recipe.lighting.groups.items():
        for i, light in enumerate(group.lights):
            key = ABSOLUTE_STRENGTH_KEY[light.type]
            if key != "scale" and getattr(light, key) is None:  # a map's scale defaults to 1
                raise ctx.error(("lighting", "groups", gname, "lights", i, key),
                                f"with `levels: null` lights render at absolute strength, so a {light.type} "
                                f"light needs `{key}`", expected=f"{key}: <number>")


def _resolve_envmap(ctx: _Ctx, loc: tuple, light: LightConfig) -> tuple[str, str]:
    if light.map is not None:
        names = envmaps.builtin_envmap_names()
        if light.map not in names:
            raise ctx.error(loc + ("map",), f"unknown builtin envmap `{light.map}`{_suggest(light.map, names)}",
                            expected="one of: " + ", ".join(names))
        return str(envmaps.envmap_path(light.map)), f"builtin:{light.map}"
    path = ctx.path(loc + ("file",), light.file, "envmap file")
    if path.suffix.lower() != ".exr":
        raise ctx.error(loc + ("file",), "envmaps must be OpenEXR files (linear float radiance)",
                        expected="a .exr file", found=path.name)
    problem = _envmap_problem(str(path), path.stat().st_mtime_ns, path.stat().st_size)
    if problem:
        raise ctx.error(loc + ("file",), "envmap file cannot be used", found=f"{path}: {problem}",
                        expected="a readable OpenEXR lat-long map with finite, non-negative RGB radiance")
    return str(path), f"file:{path.name}"


@functools.lru_cache(maxsize=16)
def _envmap_problem(path: str, mtime_ns: int, size: int) -> str | None:
    """Why a user envmap cannot be rendered (None when it can): checked while planning, so a
    damaged map fails before any file is written (cached per file version)."""
    try:
        rgb = read_exr(path)
    except Exception as exc:  # noqa: BLE001 - OpenEXR raises several types on damaged files
        return f"cannot be read ({type(exc).__name__}: {str(exc)[:200]})"
    if rgb.ndim != 3 or rgb.shape[0] < 2 or rgb.shape[1] < 2:
        return f"image of shape {rgb.shape} is not a lat-long RGB map (at least 2x2)"
    finite = np.isfinite(rgb)
    if not finite.all():
        return f"{int((~finite).sum())} NaN or infinite values"
    if (rgb < 0).any():
        return f"{int((rgb < 0).sum())} negative radiance values (min {float(rgb.min()):.3g})"
    if not (rgb > 0).any():
        return "all pixels are zero (an envmap that emits nothing cannot be scaled to a light level)"
    return None


def _resolve_pattern(ctx: _Ctx, loc: tuple, light: LightConfig) -> str | None:
    if light.pattern is None or light.pattern == "uniform":
        return None
    if light.pattern in BUILTIN_PATTERNS:
        return str(builtin_pattern_path(light.pattern))
    if "." not in light.pattern:
        raise ctx.error(loc + ("pattern",), f"unknown pattern `{light.pattern}`"
                        f"{_suggest(light.pattern, list(BUILTIN_PATTERNS))}",
                        expected="stripes, dots, checker, uniform, or an image file")
    return str(ctx.path(loc + ("pattern",), light.pattern, "projector pattern"))


def _unit_color(light: LightConfig, rng: np.random.Generator) -> tuple[tuple[float, float, float], float | None]:
    cct = None
    if light.cct_k is not None:
        cct = draw_uniform(rng, light.cct_k)
        rgb = np.asarray(cct_to_linear_rgb(cct), dtype=np.float64)
    elif light.color_rgb is not None:
        rgb = np.asarray(light.color_rgb, dtype=np.float64)
        y = float(luminance_nit(rgb))
        rgb = rgb / y if y > 0 else rgb
    else:
        rgb = np.ones(3)
    return tuple(float(c) for c in rgb), cct


@dataclass(frozen=True)
class _LightDraw:
    """What every light draws from the unit's generator, whatever its type (the draws are
    made in this order for every light, so streams never depend on light types)."""

    common: dict  # name, group, color_rgb, cct_k
    yaw_deg: float
    towards: np.ndarray  # unit vector from the objects towards the light
    position_m: tuple[float, float, float]
    target_m: tuple[float, float, float]


def _strength(lc: LightConfig, absolute: bool) -> float:
    """Unit strength (1) for calibrated levels, else the recipe's absolute strength."""
    key = ABSOLUTE_STRENGTH_KEY[lc.type]
    return (getattr(lc, key) or 1.0) if absolute else 1.0


def _envmap_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.EnvmapLight:
    key = (loc, "envmap")
    if key not in resolved:
        resolved[key] = _resolve_envmap(ctx, loc, lc)
    path, source = resolved[key]
    return T.EnvmapLight(envmap_path=path, envmap_source=source, yaw_deg=d.yaw_deg,
                         scale=_strength(lc, absolute), **d.common)


def _sunsky_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.SunskyLight:
    return T.SunskyLight(sun_direction=tuple(d.towards), yaw_deg=d.yaw_deg, turbidity=lc.turbidity,
                         ground_albedo=lc.ground_albedo, scale=_strength(lc, absolute), part=lc.part,
                         sun_aperture_deg=lc.sun_aperture_deg, **d.common)


def _directional_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.DirectionalLight:
    return T.DirectionalLight(direction=tuple(-d.towards), irradiance_lux=_strength(lc, absolute), **d.common)


def _point_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.PointLight:
    return T.PointLight(position_m=d.position_m, intensity_cd=_strength(lc, absolute), **d.common)


def _spot_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.SpotLight:
    return T.SpotLight(position_m=d.position_m, target_m=d.target_m, intensity_cd=_strength(lc, absolute),
                       cutoff_deg=lc.cutoff_deg, beam_width_deg=lc.beam_width_deg, **d.common)


def _projector_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.ProjectorLight:
    key = (loc, "pattern")
    if key not in resolved:
        resolved[key] = _resolve_pattern(ctx, loc, lc)
    return T.ProjectorLight(position_m=d.position_m, target_m=d.target_m, irradiance_lux=_strength(lc, absolute),
                            fov_deg=lc.fov_deg, pattern_path=resolved[key], **d.common)


def _area_light(ctx, loc, lc, d: _LightDraw, absolute, resolved) -> T.AreaLight:
    return T.AreaLight(position_m=d.position_m, target_m=d.target_m, radiance_nit=_strength(lc, absolute),
                       size_m=tuple(lc.size_m), **d.common)


# Recipe light type -> plan light. ``sun`` is a directional light drawn like the others.
_LIGHT_BUILDERS = {"envmap": _envmap_light, "sunsky": _sunsky_light, "sun": _directional_light,
                   "directional": _directional_light, "point": _point_light, "spot": _spot_light,
                   "projector": _projector_light, "area": _area_light}


def _lights_for_scene(ctx: _Ctx, recipe: Recipe, target_m: np.ndarray, rng: np.random.Generator, absolute: bool,
                      resolved: dict, lighting: T.LightingPlan | None = None,
                      azimuth_of: dict | None = None) -> tuple[T.LightSpec, ...]:
    """Every light of the recipe for one scene, placed around ``target_m`` (m) with draws
    from the unit's ``rng``; ``resolved`` caches file look-ups across scenes. With per-level
    lighting (``lighting``, the plan's; None: every recipe group as it is),
    the groups no level uses are drawn but not kept, the derived groups (a level's
    geometry) follow, and groups coloured per level are rendered white
    (:func:`lightlab.plan.conditions.scene_light_configs`). ``azimuth_of``: {(recipe group,
    light index): azimuth in deg} replacing the drawn azimuth (a light relative to the camera,
    :mod:`lightlab.plan.view_lights`; the draw is still made, so the stream is the same)."""
    lights, towards_of = [], {}
    for rname, gname, i, lc, emit, white in scene_light_configs(recipe, lighting):
        loc = ("lighting", "groups", gname, "lights", i)
        color, cct = _unit_color(lc, rng)
        if white:
            color, cct = (1.0, 1.0, 1.0), None
        yaw = draw_uniform(rng, lc.yaw_deg)
        dist = draw_uniform(rng, lc.distance_m)
        elev = draw_uniform(rng, lc.elevation_deg)
        azim = draw_uniform(rng, lc.azimuth_deg)
        if azimuth_of and (gname, i) in azimuth_of:
            azim = azimuth_of[(gname, i)]
        towards = shell_direction(elev, azim)
        if lc.direction_of is not None:  # e.g. a sky that follows its sun (drawn earlier)
            towards = towards_of.get(lc.direction_of, towards)
        towards_of.setdefault(rname, towards)
        draw = _LightDraw(common=dict(name=f"{rname}{i}", group=rname, color_rgb=color, cct_k=cct),
                          yaw_deg=yaw, towards=towards, position_m=tuple(target_m + dist * towards),
                          target_m=tuple(target_m))
        light = _LIGHT_BUILDERS[lc.type](ctx, loc, lc, draw, absolute, resolved)
        if emit:
            lights.append(light)
    return tuple(lights)


def _intrinsics(ctx: _Ctx, recipe: Recipe) -> np.ndarray:
    cam = recipe.camera
    if cam.intrinsics is not None:
        k = cam.intrinsics
        K = np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])
    else:
        K = intrinsics_from_fov(cam.width, cam.height, cam.fov_deg if cam.fov_deg is not None else 50.0)
    try:
        validate_intrinsics(K, cam.width, cam.height)
    except LightlabError as exc:
        for p in exc.problems:
            p.file, p.where = ctx.file, ctx.where(("camera", "intrinsics"))
        raise
    return K


def _conditions(recipe: Recipe) -> tuple[T.CameraCondition, ...]:
    """The recipe's camera conditions (empty: the single default one, with unchanged split names)."""
    conds = recipe.camera.conditions or []
    noise = recipe.camera.sensor.noise
    return tuple(T.CameraCondition(c.name, c.exposure, noise if c.noise is None else c.noise) for c in conds)


def _exposure(ctx: _Ctx, recipe: Recipe, lighting: T.LightingPlan | None) -> T.ExposureSettings:
    ex = recipe.camera.exposure
    fixed_level = ex.fixed.ev100_from_level
    uses_fixed = ex.mode == "fixed" or any(c.exposure == "fixed" for c in recipe.camera.conditions or [])
    if uses_fixed and ex.fixed.ev100 is None:
        if lighting is None:
            raise ctx.error(("camera", "exposure", "fixed"),
                            "fixed exposure without light levels needs an explicit EV100",
                            expected="camera.exposure.fixed.ev100: <number>, or mode: auto")
        fixed_level = fixed_level or lighting.reference
        if fixed_level not in [lv.name for lv in lighting.levels]:
            raise ctx.error(("camera", "exposure", "fixed", "ev100_from_level"),
                            f"level `{fixed_level}` is not a level of this recipe",
                            expected="one of: " + ", ".join(lv.name for lv in lighting.levels))
    return _settings(T.ExposureSettings, ex.auto, mode=ex.mode, fixed_ev100=ex.fixed.ev100,
                     ev100_from_level=fixed_level, metering_region=ex.auto.region)


def _settings(cls, config, **given):
    """A plan settings dataclass ``cls`` from a recipe section: every field the section has
    (same name), then ``given``. Defaults live in ``cls`` alone (the schema reads them there)."""
    names = {f.name for f in dataclasses.fields(cls)}
    values = {name: value for name, value in config if name in names}
    return cls(**{**values, **given})


def _depth_settings(ctx: _Ctx, recipe: Recipe) -> T.DepthSensorSettings:
    """``camera.depth``'s settings with each light group's NIR source type: the group's own
    ``source`` (``lighting.groups.G.source``), or the older ``camera.depth.sources: {G: type}``,
    which must name a group of the recipe and agree with the group's own."""
    settings = recipe.camera.depth.settings()
    groups = recipe.lighting.groups if recipe.lighting is not None else {}
    merged = {name: g.source for name, g in groups.items() if g.source is not None}
    for name, source in recipe.camera.depth.sources.items():
        loc = ("camera", "depth", "sources", name)
        if name not in groups:
            raise ctx.error(loc, f"camera.depth.sources names `{name}`, which is not a light group",
                            expected="one of: " + ", ".join(groups) + " (better: `source:` on the group "
                            "itself, lighting.groups.NAME.source)", found=name)
        if merged.get(name, source) != source:
            raise ctx.error(loc, f"light group `{name}` has two source types", expected=f"{merged[name]}, as "
                            f"lighting.groups.{name}.source gives (give it there alone)", found=source)
        merged[name] = source
    return dataclasses.replace(settings, sources=tuple(sorted(merged.items())))


DEPTH_PNG_MAX = 65535  # uint16


def _check_depth_range(ctx: _Ctx, recipe: Recipe, scenes: list) -> None:
    """Refuse an ``output.depth_scale`` at which the annotated objects' depth (bounding-box
    corners, every view) would not fit the uint16 depth PNG: every such pixel would be
    clipped to 65535 and the dataset's depth would be useless."""
    worst_mm = 0.0
    for scene in scenes:
        corners = []
        for inst in scene.instances:
            if inst.annotated:
                v = inst.model.merged_vertices_m()
                lo, hi = v.min(0), v.max(0)
                box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                corners.append(box @ inst.R_m2w.T + inst.t_m2w_m)
        if not corners:
            continue
        pts = np.concatenate(corners)
        for view in scene.views:
            worst_mm = max(worst_mm, float((pts @ view.R_w2c.T + view.t_w2c_m)[:, 2].max()) * 1000.0)
    limit_mm = DEPTH_PNG_MAX * recipe.output.depth_scale
    if worst_mm > limit_mm:
        raise ctx.error(("output", "depth_scale"), "depth PNGs cannot hold the objects' depth at this depth_scale",
                        expected=f"depth_scale >= {worst_mm / DEPTH_PNG_MAX:.4g} mm per unit (objects reach "
                                 f"{worst_mm:.0f} mm; 65535 x depth_scale must exceed that)",
                        found=f"{recipe.output.depth_scale:g} (max {limit_mm:.0f} mm)")


VALIDATION_SAMPLE_SCENES = 8  # scenes planned up front to check a recipe (~0.1 s each)
LAZY_CACHE_SCENES = 8  # planned scenes a LazyScenes keeps (the estimate and preview reread the first)


def validation_sample(units: tuple[T.UnitKey, ...], n: int = VALIDATION_SAMPLE_SCENES) -> list[T.UnitKey]:
    """The units planned up front: the first of every split, then ones spread evenly over the
    plan, ``n`` at most (all of them in a plan of ``n`` scenes or fewer)."""
    if len(units) <= n:
        return list(units)
    picked, seen = [], set()
    for k, u in enumerate(units):
        if u.split not in seen:
            seen.add(u.split)
            picked.append(k)
    spread = np.linspace(0, len(units) - 1, max(0, n - len(picked))).round().astype(int)
    picked = sorted(set(picked) | {int(k) for k in spread})[:n] if len(picked) < n else picked[:n]
    return [units[k] for k in sorted(picked)]


@dataclass
class ScenePlanner:
    """Plans one scene from (recipe seed, split, scene id) alone: its layout, lights and
    views, drawn from the unit's own generator (:func:`unit_rng`), so a scene planned alone,
    in any order or process, equals the one a full plan would hold. Picklable: a render
    worker plans its own unit."""

    ctx: _Ctx
    recipe: Recipe
    placed_types: tuple  # (ObjectModel, annotated) per placed instance, objects then distractors
    table: T.SupportSpec | None
    K: np.ndarray
    absolute: bool  # lights at the recipe's absolute strengths (no light levels)
    lighting: T.LightingPlan | None = None  # the levels' groups (derived and white-rendered groups)
    resolved_files: dict = dataclasses.field(default_factory=dict)  # light files, resolved once per light

    def scene(self, split: str, scene_id: int, check: bool = True) -> T.SceneSpec:
        """Scene ``scene_id`` of ``split``; ``check`` refuses a depth range its depth PNGs
        cannot hold (located RecipeError), as the up-front check does for its sample."""
        recipe, ctx = self.recipe, self.ctx
        split_cfg = recipe.splits[split]
        W, H = recipe.camera.width, recipe.camera.height
        rng = unit_rng(recipe.seed, split, scene_id)
        objs = []
        for m, _ in self.placed_types:
            vertices_m, faces = m.merged_vertices_m(), m.merged_mesh_mm()[1]
            objs.append((vertices_m, faces, stable_poses(vertices_m, faces)))
        with ctx.located(("scene", "placement_area_m")):
            placements = place_objects(objs, tuple(recipe.scene.placement_area_m), rng,
                                       min_gap_m=recipe.scene.min_gap_m)
        instances, gt = [], 0
        for (model, annotated), (R, t) in zip(self.placed_types, placements):
            instances.append(T.Instance(model=model, R_m2w=plan_rounded(R), t_m2w_m=plan_rounded(t),
                                        gt_id=gt if annotated else -1))
            gt += int(annotated)
        centres = []
        for inst in instances:
            if inst.annotated:
                v = inst.model.merged_vertices_m()
                c = 0.5 * (v.min(0) + v.max(0))
                centres.append(inst.R_m2w @ c + inst.t_m2w_m)
        target = np.mean(centres, axis=0)
        rng_lights = copy.deepcopy(rng)  # the lights' draws, replayed per view for lights relative to the camera
        lights = _lights_for_scene(ctx, recipe, target, rng, self.absolute, self.resolved_files, lighting=self.lighting)
        vc = recipe.camera.views
        with ctx.located(("camera", "views"), key_is_field=True):
            sampled = sample_views(split_cfg.images_per_scene, target, rng, distance_m=vc.distance_m,
                                   elevation_deg=vc.elevation_deg, azimuth_deg=vc.azimuth_deg,
                                   roll_deg=vc.roll_deg, look_at_jitter_m=vc.look_at_jitter_m)
        views = []
        for im_id, item in enumerate(sampled):
            R_w2c, t_w2c = item[0], item[1]
            views.append(T.ViewSpec(im_id=im_id, K=self.K, width=W, height=H, R_w2c=plan_rounded(R_w2c),
                                    t_w2c_m=plan_rounded(t_w2c), render_seed=draw_seed(rng),
                                    noise_seed=draw_seed(rng)))
        support = scene_support(self.table, recipe.scene.table, rng)  # after every other draw of the scene
        offsets = draw_view_offsets(recipe, views, rng)  # none (no draw) unless a light is relative to the camera
        per_view = view_lights(recipe, views, offsets, lambda az: _lights_for_scene(
            ctx, recipe, target, copy.deepcopy(rng_lights), self.absolute, self.resolved_files,
            lighting=self.lighting, azimuth_of=az))
        scene = T.SceneSpec(split=split, scene_id=scene_id, instances=tuple(instances), support=support,
                            lights=per_view[0] if per_view else lights, views=tuple(views), probe_position_m=target,
                            view_lights=per_view)
        if check:
            _check_depth_range(ctx, recipe, [scene])
        return scene


class LazyScenes(Sequence):
    """A plan's scenes as a read-only sequence over its unit keys: a scene is planned when it
    is read (a few recent ones are kept), so a plan of 1e5 scenes costs only its keys up front.
    Pickles without its cache."""

    def __init__(self, planner: ScenePlanner, units: tuple[T.UnitKey, ...]):
        self.planner = planner
        self.units = units
        self._index = {(u.split, u.scene_id): k for k, u in enumerate(units)}
        self._cache: OrderedDict = OrderedDict()

    def __len__(self) -> int:
        return len(self.units)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        unit = self.units[k]  # IndexError past the end ends iteration
        key = (unit.split, unit.scene_id)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        scene = self.planner.scene(unit.split, unit.scene_id)
        self._cache[key] = scene
        while len(self._cache) > LAZY_CACHE_SCENES:
            self._cache.popitem(last=False)
        return scene

    def scene_of(self, unit: T.UnitKey) -> T.SceneSpec:
        """The scene of ``unit`` (KeyError when the plan has no such unit)."""
        return self[self._index[(unit.split, unit.scene_id)]]

    def __getstate__(self):
        return {"planner": self.planner, "units": self.units}

    def __setstate__(self, state):
        self.__init__(state["planner"], state["units"])


def build_plan(recipe: Recipe, recipe_path: str, recipe_given: dict | None = None,
               allow_external_paths: bool = False, overridden: tuple[tuple, ...] = (),
               base_dir: str | Path | None = None) -> T.DatasetPlan:
    """Resolve a validated recipe into a complete, deterministic plan.

    Layouts, lights and views of scene ``s`` of split ``p`` depend only on
    (recipe seed, p, s), so plans are identical whatever subset is rendered.
    """
    ctx = _Ctx(recipe_path, allow_external_paths, overridden, base_dir)
    lighting = lighting_plan(ctx, recipe)
    if lighting is None:
        _check_absolute_strengths(ctx, recipe)
    table = None
    if recipe.scene.table is not None:
        table = T.SupportSpec(size_m=recipe.scene.table.size_m,
                              material=_material(ctx, ("scene", "table", "material"), recipe.scene.table.material))
    if recipe.scene.replay_bop is not None:  # a BOP dataset's images, re-rendered (lightlab.plan.replay)
        if relative_lights(recipe):
            g, i, _ = relative_lights(recipe)[0]
            raise ctx.error(("lighting", "groups", g, "lights", i, "azimuth_from_camera_deg"),
                            "a replayed BOP scene keeps its lights per scene: azimuth_from_camera_deg is not "
                            "supported with scene.replay_bop", expected="azimuth_deg")
        planner, units, models, K, (W, H) = plan_replay(ctx, recipe, table, lighting is None,
                                                        functools.partial(_lights_for_scene, lighting=lighting))
        return _dataset_plan(ctx, recipe, recipe_given, models, LazyScenes(planner, units), K, W, H, lighting)
    K = _intrinsics(ctx, recipe)
    W, H = recipe.camera.width, recipe.camera.height

    models, counts = load_objects(ctx, recipe)
    distractor_models = []
    for i, entry in enumerate(recipe.distractors):
        if entry.count == 0:
            continue
        m = _load_object(ctx, ("distractors", i), entry, obj_id=0)
        distractor_models.append((m, entry.count))

    has_glass = any(p.material.kind == "dielectric" for m in models for p in m.parts)
    if has_glass and recipe.render.max_depth < 8:
        warnings.warn(f"{recipe_path}: render.max_depth = {recipe.render.max_depth} is too low for glass "
                      "(use >= 8); glass will render dark", stacklevel=2)

    placed_types: list[tuple[T.ObjectModel, bool]] = []
    for model, count in zip(models, counts):
        placed_types += [(model, True)] * count
    for model, count in distractor_models:
        placed_types += [(model, False)] * count

    planner = ScenePlanner(ctx=ctx, recipe=recipe, placed_types=tuple(placed_types), table=table, K=K,
                           absolute=lighting is None, lighting=lighting)
    units = tuple(T.UnitKey(split, scene_id, split_cfg.images_per_scene)
                  for split, split_cfg in recipe.splits.items() for scene_id in range(split_cfg.scenes))
    scenes = LazyScenes(planner, units)
    # per-scene checks (placement, views, depth range, the light files) run up front on a sample,
    # and again in every unit as it is planned
    _check_depth_range(ctx, recipe, [planner.scene(u.split, u.scene_id, check=False)
                                     for u in validation_sample(units)])
    return _dataset_plan(ctx, recipe, recipe_given, models, scenes, K, W, H, lighting)


def _dataset_plan(ctx: _Ctx, recipe: Recipe, recipe_given, models, scenes, K, W, H, lighting) -> T.DatasetPlan:
    recipe_path = ctx.file
    return T.DatasetPlan(
        name=recipe.name, seed=recipe.seed, recipe_path=str(recipe_path),
        recipe_given=recipe_given if recipe_given is not None else {},
        recipe_resolved=recipe.model_dump(mode="json"), models=models, scenes=scenes,
        width=W, height=H, K=K,
        render=_settings(T.RenderSettings, recipe.render),
        probe=_settings(T.ProbeSpec, recipe.probe, normal=probe_normal(recipe)),
        lighting=lighting, exposure=_exposure(ctx, recipe, lighting),
        sensor=_settings(T.SensorSettings, recipe.camera.sensor), output=_settings(T.OutputSettings, recipe.output),
        conditions=_conditions(recipe), depth=_depth_settings(ctx, recipe),
    )


def plan_from_file(recipe_path: str | Path, overrides: dict | None = None,
                   allow_external_paths: bool = False) -> T.DatasetPlan:
    """Load, validate and plan a recipe file (raises RecipeError, exit code 2). Files the
    recipe names (meshes, envmaps, patterns) must lie inside its folder or lightlab's
    ``scenes/`` unless ``allow_external_paths``."""
    recipe, raw = load_recipe(recipe_path, overrides)
    overridden = tuple(tuple(k.split(".")) for k in (overrides or {}))
    return build_plan(recipe, str(recipe_path), raw, allow_external_paths, overridden)


def plan_from_mapping(raw: dict, base_dir: str | Path | None = None, overrides: dict | None = None,
                      allow_external_paths: bool = False, label: str = "<recipe dict>") -> T.DatasetPlan:
    """Validate and plan a recipe given as a dict (Python API). Relative paths in it resolve
    against ``base_dir`` (default: the working directory); ``label`` names it in errors."""
    recipe, given = validate_recipe_mapping(raw, label, overrides)
    overridden = tuple(tuple(k.split(".")) for k in (overrides or {}))
    return build_plan(recipe, label, given, allow_external_paths, overridden, base_dir or Path.cwd())

"""Near-infrared renders for a depth sensor: the IR camera pair under the scene's own NIR and
under the sensor's emitter.

The IR scene is the scene with every material replaced by its NIR response (a diffuse part
reflects its visible luminance as a grey albedo, plastic keeps its gloss over a grey base,
metal stays a mirror, glass stays transmissive; ``nir_albedo`` makes a named material a
diffuse one of that albedo) and every light recoloured to its in-band irradiance per lux
(:mod:`lightlab.lighting.nir`), so a light group rendered at unit scale and scaled by the
level's RGB scale gives in-band radiance in W m^-2 sr^-1. The emitter (a dot projector
half-way between the cameras, or the ToF illuminator at the camera) is one more scene whose
pose follows each view. The left IR camera is the RGB camera (same focal, principal ray and
pose, so the sensor's depth is aligned to colour) with the depth frame's extra columns on the
left (:mod:`lightlab.plan.depth_frame`: active stereo's invalid band falls there); the right
one sits ``baseline_m`` to its right.
"""

from __future__ import annotations

import dataclasses
import math
import time

import drjit as dr
import mitsuba as mi
import numpy as np

from lightlab.lighting.nir import IR_EMITTER_KEY as EMITTER
from lightlab.lighting.nir import light_nir_per_lux
from lightlab.plan.depth_frame import ir_frame, ir_view
from lightlab.rendering import frames
from lightlab.rendering.backend import set_variant
from lightlab.rendering.emitters import PROJECTOR_LUX_PER_SCALE, BitmapCache
from lightlab.rendering.scene import SceneRenderer, _Timer
from lightlab.types import DepthSensorSettings, MaterialSpec, RenderSettings, SceneSpec, ViewSpec, base_group_name

PATTERN_SEED = 415  # the dot pattern is a property of the device: one fixed pattern
_LUMA = np.array([0.2126, 0.7152, 0.0722])


def nir_material(m: MaterialSpec, albedo_override: dict[str, float]) -> MaterialSpec:
    """The NIR response of ``m`` (see the module docstring)."""
    if m.name in albedo_override:
        a = float(albedo_override[m.name])
        return MaterialSpec(kind="diffuse", name=m.name, base_color_rgb=(a, a, a))
    if m.kind in ("diffuse", "plastic", "principled"):
        y = float(np.clip(np.dot(_LUMA, m.base_color_rgb), 0.0, 1.0))
        return dataclasses.replace(m, base_color_rgb=(y, y, y))
    return m  # conductor: a mirror; dielectric: transmissive


def group_nir_ratios(scene: SceneSpec, depth: DepthSensorSettings) -> dict[str, float]:
    """Per light group the largest in-band W m^-2 per lux among its lights (0: no NIR)."""
    sources = dict(depth.sources)
    out: dict[str, float] = {}
    for light in scene.lights:
        r = light_nir_per_lux(light, sources.get(base_group_name(light.group)), depth.band_nm, depth.envmap_nir_ratio)
        out[light.group] = max(out.get(light.group, 0.0), r)
    return out


def ir_scene_spec(scene: SceneSpec, depth: DepthSensorSettings) -> SceneSpec:
    """``scene`` with NIR materials and every light at its in-band irradiance per lux."""
    override = dict(depth.nir_albedo)
    sources = dict(depth.sources)

    def model(m):
        return dataclasses.replace(m, parts=tuple(dataclasses.replace(p, material=nir_material(p.material, override))
                                                  for p in m.parts))

    instances = tuple(dataclasses.replace(i, model=model(i.model)) for i in scene.instances)
    support = None if scene.support is None else dataclasses.replace(
        scene.support, material=nir_material(scene.support.material, override))
    lights = []
    for light in scene.lights:
        r = light_nir_per_lux(light, sources.get(base_group_name(light.group)), depth.band_nm, depth.envmap_nir_ratio)
        if light.type in ("envmap", "sunsky"):
            lights.append(dataclasses.replace(light, scale=float(light.scale) * r))
        else:
            y = float(np.dot(_LUMA, light.color_rgb)) or 1.0
            lights.append(dataclasses.replace(light, color_rgb=(r / y * light.color_rgb[0], r / y * light.color_rgb[1],
                                                                r / y * light.color_rgb[2])))
    return dataclasses.replace(scene, instances=instances, support=support, lights=tuple(lights))


def dot_pattern(depth: DepthSensorSettings, f_px: float) -> np.ndarray:
    """The projector's dot texture (Ht, Wt) float32 with mean 1: Gaussian dots of
    ``dot_sigma_px`` at ``dot_density_per_px`` per camera pixel for a camera of focal length
    ``f_px`` px beside the projector, two texels per camera pixel, seeded by the device (one
    fixed pattern). The pattern is set in camera pixels, so a small test render keeps the
    texture per matching window a full-size one has."""
    hf, vf = (math.radians(a) for a in depth.projector_fov_deg)
    tex_per_px = 2.0
    wt = max(16, int(round(2.0 * math.tan(hf / 2) * f_px * tex_per_px)))
    ht = max(16, int(round(2.0 * math.tan(vf / 2) * f_px * tex_per_px)))
    rng = np.random.default_rng(PATTERN_SEED)
    n = int(round(depth.dot_density_per_px * wt * ht / tex_per_px ** 2))
    sigma = depth.dot_sigma_px * tex_per_px
    img = np.zeros((ht, wt), np.float64)
    ys, xs = rng.uniform(0, ht, n), rng.uniform(0, wt, n)
    rad = int(math.ceil(3 * sigma))
    off = np.arange(-rad, rad + 1)
    for dy in off:
        for dx in off:
            yy, xx = np.floor(ys).astype(int) + dy, np.floor(xs).astype(int) + dx
            ok = (yy >= 0) & (yy < ht) & (xx >= 0) & (xx < wt)
            w = np.exp(-((yy + 0.5 - ys) ** 2 + (xx + 0.5 - xs) ** 2) / (2 * sigma * sigma))
            np.add.at(img, (yy[ok], xx[ok]), w[ok])
    img /= max(img.mean(), 1e-12)
    return img.astype(np.float32)


class IRRenderer(SceneRenderer):
    """IR renders of one scene for a depth sensor: :meth:`render_ir` gives a light group's
    in-band radiance per lux-scale, or the emitter's (left or right camera). Images are
    (H, W + :attr:`extra_left_px`) float32, W m^-2 sr^-1 at the group's unit scale (emitter: at
    ``projector_w_m2_at_1m``); ``width`` and ``f_px`` are the colour camera's, and the IR frame
    (:attr:`frame`) follows from the first view's K (or a centred one of focal ``f_px``). It
    reuses :class:`SceneRenderer`'s shape building and per-view sensor update but builds only
    the render scenes (no ground truth, probe or denoiser), so a change to those internals must
    keep this ``__init__`` in step."""

    def __init__(self, scene: SceneSpec, settings: RenderSettings, variant: str, width: int, height: int,
                 depth: DepthSensorSettings, f_px: float):
        t0 = time.perf_counter()
        self.depth = depth
        self.ratios = group_nir_ratios(scene, depth)
        spec = ir_scene_spec(scene, depth)
        ir_settings = dataclasses.replace(settings, spp=int(depth.ir_spp), denoise="none")
        self.spec, self.settings, self.variant = spec, ir_settings, variant
        K_ref = spec.views[0].K if spec.views else np.array([[f_px, 0.0, width / 2 - 0.5],
                                                              [0.0, f_px, height / 2 - 0.5], [0.0, 0.0, 1.0]])
        self.frame = ir_frame(K_ref, int(width), depth)
        self.colour_width = int(width)
        self.width, self.height = int(width) + self.frame.extra_left_px, int(height)
        self._timer = _Timer()
        set_variant(variant)
        self.mitsuba_version = str(mi.__version__)
        self._jit = not variant.startswith("scalar")
        self._bitmaps = BitmapCache()
        self._shapes, self._labels, self._object_keys, self._object_points = {}, {}, {}, {}
        self._support_key = None
        self._build_shapes()
        # only groups with NIR are rendered (an LED group adds nothing to the IR image)
        self._groups = tuple(g for g in spec.light_groups if self.ratios.get(g, 0.0) > 0.0)
        self._sensor_dict = self._initial_sensor(self._ir_view(spec.views[0]) if spec.views else None)
        self._group_scenes, self._group_params = {}, {}
        for g in self._groups:
            d = {"type": "scene", "integrator": self._integrator_dict(), "sensor": self._sensor_dict}
            d.update(self._shapes)
            d.update(self._emitters(g))
            self._group_scenes[g] = self._load(d, f"IR light group {g!r}")
            self._group_params[g] = mi.traverse(self._group_scenes[g])
        d = {"type": "scene", "integrator": self._integrator_dict(), "sensor": self._sensor_dict,
             "ir_emitter": self._emitter_dict(f_px)}
        d.update(self._shapes)
        self._group_scenes[EMITTER] = self._load(d, "IR emitter scene")
        self._group_params[EMITTER] = mi.traverse(self._group_scenes[EMITTER])
        self._view_of = {g: None for g in self._group_scenes}
        self._emitter_of = None
        self._timer.add("scene_build", time.perf_counter() - t0)

    @property
    def extra_left_px(self) -> int:
        """Columns the IR frame holds left of the colour frame."""
        return int(self.frame.extra_left_px)

    def _ir_view(self, view: ViewSpec) -> ViewSpec:
        """The left IR camera of a colour ``view`` (its frame widened on the left)."""
        if int(view.width) != self.colour_width:
            return view  # the film check names the mismatch
        return ir_view(view, self.extra_left_px)

    @property
    def nir_groups(self) -> tuple[str, ...]:
        """The light groups with NIR (the others add nothing to the IR images)."""
        return tuple(self._groups)

    def _emitter_offset_m(self) -> float:
        return 0.5 * self.depth.baseline_m if self.depth.sensor == "active_stereo" else 0.0

    def _emitter_dict(self, f_px: float) -> dict:
        if self.depth.sensor == "active_stereo":
            tex = dot_pattern(self.depth, f_px)
            fov = max(self.depth.projector_fov_deg)
        else:  # ToF: a uniform illuminator wider than the camera
            tex = np.ones((16, 16), np.float32)
            fov = 150.0
        rgb = np.repeat(tex[..., None], 3, axis=2).astype(np.float32)
        return {"type": "projector", "irradiance": {"type": "bitmap", "bitmap": mi.Bitmap(rgb), "raw": True},
                "fov": float(fov), "scale": float(self.depth.projector_w_m2_at_1m if self.depth.sensor ==
                                                  "active_stereo" else 1.0) / PROJECTOR_LUX_PER_SCALE}

    def _place_emitter(self, view: ViewSpec) -> None:
        key = (np.asarray(view.R_w2c).tobytes(), np.asarray(view.t_w2c_m).tobytes())
        if self._emitter_of == key:
            return
        t = np.asarray(view.t_w2c_m, float) - np.array([self._emitter_offset_m(), 0.0, 0.0])
        M = frames.perspective_params(view.K, self.width, self.height, view.R_w2c, t)["to_world"]
        params = self._group_params[EMITTER]
        if self._jit:
            T = mi.Transform4f(np.asarray(M, float).tolist())
            dr.make_opaque(T)
            params["ir_emitter.to_world"] = T
        else:
            params["ir_emitter.to_world"] = frames.to_mitsuba_transform(M)
        params.update()
        self._emitter_of = key

    def _camera(self, view: ViewSpec, right: bool) -> ViewSpec:
        if not right:
            return view
        return dataclasses.replace(view, t_w2c_m=np.asarray(view.t_w2c_m, float) - np.array([self.depth.baseline_m,
                                                                                             0.0, 0.0]))

    def render_ir(self, view: ViewSpec, group: str, right: bool = False) -> np.ndarray:
        """In-band radiance (H, W + :attr:`extra_left_px`) float32 of ``group`` (or
        :data:`EMITTER`) seen by the left (``right`` False) or right IR camera of the colour
        ``view``."""
        view = self._ir_view(view)
        if group == EMITTER:
            self._place_emitter(view)
        img = self.render_group(self._camera(view, right), group)
        return np.ascontiguousarray(img @ _LUMA.astype(np.float32))

    def render_view(self, view: ViewSpec, pair: bool = True) -> dict:
        """Every IR render of ``view``: ``{"left": {group: img}, "right": {...}, "extra_left_px":
        n}`` with the emitter under :data:`EMITTER`; ``right`` only when ``pair``; the images
        hold ``n`` columns left of the colour frame."""
        sides = ("left", "right") if pair else ("left",)
        out: dict = {side: {g: self.render_ir(view, g, side == "right") for g in (*self._groups, EMITTER)}
                     for side in sides}
        out["extra_left_px"] = self.extra_left_px
        return out

"""The validated plan: pure data that every later stage reads.

Data flows one way: recipe -> :class:`DatasetPlan` -> scene -> light-group
renders -> camera/sensor -> writers. Nothing here imports Mitsuba or torch.

Frames and units (fixed across lightlab):
- **World**: right-handed, Z up, metres; the support surface is the plane z = 0.
- **Model**: the object's own frame, origin at its bbox centre, metres here
  (BOP's millimetre models are written from the same vertices x 1000).
- **Camera**: OpenCV (+X right, +Y down, +Z forward). Conversion to Mitsuba's
  camera frame happens in exactly one place, :mod:`lightlab.rendering.frames`.
- Pixel centres are at integer coordinates (OpenCV), so a centred principal
  point is ``cx = W/2 - 0.5``.
- Photometry: rendered linear luminance Y = 1 means 1 cd/m^2.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from collections.abc import Sequence
from typing import Literal

import numpy as np

# the emitters (one frozen class per light type) live in lightlab.lights; re-exported here
from lightlab.lights import (LIGHT_CLASSES, AreaLight, DirectionalLight, EnvmapLight, LightSpec,  # noqa: F401
                             PointLight, ProjectorLight, SpotLight, SunskyLight, _AimedLight, _Light)

MaterialKind = Literal["diffuse", "plastic", "conductor", "dielectric", "principled"]


def split_name(base_split: str, split_type: str | None) -> str:
    """A BOP split folder: ``("test", "L3")`` -> ``test_L3``; ``("test", None)`` -> ``test``
    (bop_toolkit joins split and split type with ``_``; a light level is a split type)."""
    return base_split if split_type is None else f"{base_split}_{split_type}"


def split_parts(split: str) -> tuple[str, str | None]:
    """Inverse of :func:`split_name`: ``test_L3`` -> ``("test", "L3")``; ``test`` -> ``("test", None)``."""
    base, sep, split_type = split.partition("_")
    return base, (split_type if sep else None)


@dataclass(frozen=True)
class MaterialSpec:
    """A resolved material (preset names already expanded to parameters).

    - ``diffuse``: ``base_color_rgb`` (linear albedo).
    - ``plastic``: ``base_color_rgb`` diffuse albedo, ``ior``, ``alpha``
      (GGX roughness; 0 = smooth ``plastic``).
    - ``conductor``: ``conductor`` (Mitsuba preset, e.g. ``"Al"``, ``"Cr"``) or
      explicit ``eta_rgb``/``k_rgb``; ``alpha`` or anisotropic ``alpha_u``/``alpha_v``
      (brushed metal); ``alpha == 0`` is a perfect polish.
    - ``dielectric``: ``ior`` (interior), ``alpha`` (0 = smooth glass, > 0 frosted).
    - ``principled``: ``base_color_rgb``, ``roughness``, ``metallic``, ``specular``.
    ``approximates`` names what a preset stands in for (e.g. "stainless steel ~ Cr").
    """

    kind: MaterialKind
    name: str = "custom"
    base_color_rgb: tuple[float, float, float] = (0.5, 0.5, 0.5)
    alpha: float = 0.0
    alpha_u: float | None = None
    alpha_v: float | None = None
    ior: float = 1.5
    conductor: str | None = None
    eta_rgb: tuple[float, float, float] | None = None
    k_rgb: tuple[float, float, float] | None = None
    roughness: float = 0.5
    metallic: float = 0.0
    specular: float = 0.5
    approximates: str | None = None


@dataclass(frozen=True, eq=False)
class PartAppearance:
    """What a mesh file says a part looks like, beyond its material's constants.

    - ``vertex_colors_rgb``: (N, 3) float32 linear RGB in [0, 1] (8-bit sRGB in the file,
      converted); rendered through a Mitsuba ``vertex_color`` mesh attribute.
    - ``texcoords``: (N, 2) float32 UVs in Mitsuba's convention (v = 0 is the image's top row:
      the files' OpenGL v is flipped on load).
    - ``base_color_texture``: (H, W, 3) uint8 sRGB; ``metallic_texture`` / ``roughness_texture``:
      (H, W) uint8 linear (glTF's blue / green channels); ``normal_texture``: (H, W, 3) uint8
      tangent-space normal map. Each needs ``texcoords``.
    ``source`` names the file (and texture) for the record.
    """

    vertex_colors_rgb: np.ndarray | None = None
    texcoords: np.ndarray | None = None
    base_color_texture: np.ndarray | None = None
    metallic_texture: np.ndarray | None = None
    roughness_texture: np.ndarray | None = None
    normal_texture: np.ndarray | None = None
    source: str = ""


@dataclass(frozen=True, eq=False)
class PartSpec:
    """One single-material piece of an object, in the object's model frame (m)."""

    name: str
    vertices_m: np.ndarray  # (N, 3) float64
    faces: np.ndarray  # (M, 3) int64
    material: MaterialSpec
    vertex_normals: np.ndarray | None = None  # (N, 3) or None for flat shading
    # colours / textures from the mesh file (None: the material's constants alone)
    appearance: PartAppearance | None = None


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object of the dataset: its parts and its BOP metadata.

    ``obj_id`` is the BOP id (>= 1) for annotated objects; distractors have
    ``obj_id = 0`` and are never written to ``models/``.
    Symmetries are in BOP's convention (mm, row-major 4x4 / axis+offset).
    """

    obj_id: int
    name: str
    parts: tuple[PartSpec, ...]
    symmetries_discrete: tuple[tuple[float, ...], ...] = ()
    symmetries_continuous: tuple[dict, ...] = ()
    source: str = ""  # "builtin:knife" or a file path
    # Shift (mm) added to the source file's coordinates to put the origin at the bbox centre.
    recentre_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # A BOP models folder's own models_info.json diameter (mm), kept as given; None: computed
    diameter_mm: float | None = None

    def merged_vertices_m(self) -> np.ndarray:
        return np.concatenate([p.vertices_m for p in self.parts], axis=0)

    def merged_mesh_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """All parts as one triangle mesh in millimetres (for ``models/``)."""
        verts, faces, off = [], [], 0
        for p in self.parts:
            verts.append(p.vertices_m * 1000.0)
            faces.append(p.faces + off)
            off += len(p.vertices_m)
        return np.concatenate(verts), np.concatenate(faces)


@dataclass(frozen=True, eq=False)
class Instance:
    """One placed copy of an object. ``R_m2w``/``t_m2w_m`` map model -> world (m).

    ``gt_id`` is the index among the scene's *annotated* instances (the order of
    ``scene_gt.json``), or -1 for distractors and clutter.
    """

    model: ObjectModel
    R_m2w: np.ndarray  # (3, 3)
    t_m2w_m: np.ndarray  # (3,)
    gt_id: int = -1

    @property
    def annotated(self) -> bool:
        return self.gt_id >= 0


@dataclass(frozen=True)
class SupportSpec:
    """The support surface: a square plane at z = 0 of side ``size_m``."""

    size_m: float
    material: MaterialSpec
    # (H, W, 3) uint8 sRGB over the whole table, drawn per scene (scene.table.texture); None: plain
    texture_srgb8: np.ndarray | None = field(default=None, compare=False, hash=False)


@dataclass(frozen=True, eq=False)
class ViewSpec:
    """One camera view of a scene. Intrinsics are OpenCV (px); extrinsics map
    world -> camera in OpenCV axes (``t`` in metres)."""

    im_id: int
    K: np.ndarray  # (3, 3)
    width: int
    height: int
    R_w2c: np.ndarray  # (3, 3)
    t_w2c_m: np.ndarray  # (3,)
    render_seed: int  # Mitsuba sampler seed, < 2**32, shared by all light groups
    noise_seed: int  # sensor-noise seed, < 2**32

    @property
    def camera_center_m(self) -> np.ndarray:
        return -self.R_w2c.T @ self.t_w2c_m


@dataclass(frozen=True)
class ProbeSpec:
    """The calibration probe: a white Lambertian disk at ``position`` facing the
    camera; E = pi * Y. ``hide_objects`` removes the objects while probing."""

    radius_m: float = 0.01
    spp: int = 8192  # samples per reading and probe render (one render per group at least, per view or per scene)
    tolerance_ev: float = 0.05
    hide_objects: bool = True
    # The probe keeps sampling until the estimated 1-sigma error of the achieved level is
    # tolerance_ev / margin_sigma (5 sigma: a within-tolerance level fails its check by
    # chance with p < 1e-6), doubling up to spp_max samples per reading.
    margin_sigma: float = 5.0
    spp_max: int = 1 << 19
    normal: Literal["camera", "up"] = "camera"  # up: the horizontal work plane (EN 12464-1)


@dataclass(frozen=True)
class RenderSettings:
    variant: str = "auto"  # resolved to a concrete variant by lightlab.rendering.variants
    spp: int = 16
    max_depth: int = 12
    rfilter: str = "box"  # bit-reproducible on LLVM; gaussian is not (atomic splat order)
    integrator: str = "path"
    denoise: str = "none"  # none | oidn: each group's render denoised (linear HDR) before mixing


@dataclass(frozen=True, eq=False)
class SceneSpec:
    """Everything needed to render one BOP scene (one ``scene_id``) and its views.

    The Mitsuba scene is built once from this and reused for every view.
    ``probe_position_m`` is where the light level is measured (the centroid of
    the annotated objects).
    """

    split: str  # base split name, e.g. "test" or "train"
    scene_id: int
    instances: tuple[Instance, ...]
    support: SupportSpec | None
    lights: tuple[LightSpec, ...]
    views: tuple[ViewSpec, ...]
    probe_position_m: np.ndarray
    # A replayed BOP scene (scene.replay_bop): each view has its own objects, at that image's
    # scene_gt poses, in a world frame of its own (so no cam_R_w2c is written), and its own probe
    # position. None: every view sees ``instances`` (a planned scene).
    view_instances: tuple[tuple[Instance, ...], ...] | None = None
    view_probe_positions_m: tuple[np.ndarray, ...] | None = None
    # Lights drawn per view relative to the camera (``azimuth_from_camera_deg``,
    # lightlab.plan.view_lights): each view's lights. None: every view sees ``lights``.
    view_lights: tuple[tuple[LightSpec, ...], ...] | None = None

    @property
    def per_view(self) -> bool:
        """Whether each view renders a scene of its own (its own objects or its own lights)."""
        return self.view_instances is not None or self.view_lights is not None

    def view_scene(self, k: int) -> "SceneSpec":
        """The scene view ``k`` renders: this scene itself, or, for a replayed scene or one with
        lights relative to the camera, one holding view ``k`` alone with its own objects and
        probe position, or its own lights."""
        if not self.per_view:
            return self
        out = replace(self, views=(self.views[k],), view_instances=None, view_probe_positions_m=None,
                      view_lights=None)
        if self.view_instances is not None:
            out = replace(out, instances=self.view_instances[k], probe_position_m=self.view_probe_positions_m[k])
        if self.view_lights is not None:
            out = replace(out, lights=self.view_lights[k])
        return out

    @property
    def annotated(self) -> tuple[Instance, ...]:
        return tuple(sorted((i for i in self.instances if i.annotated), key=lambda i: i.gt_id))

    @property
    def light_groups(self) -> tuple[str, ...]:
        seen: list[str] = []
        for light in self.lights:
            if light.group not in seen:
                seen.append(light.group)
        return tuple(seen)

    @property
    def unit_id(self) -> str:
        return f"{self.split}/{self.scene_id:06d}"


@dataclass(frozen=True)
class LightLevel:
    """A light level: the total illuminance at the probe, in lux, and the lighting condition
    it stands for in words (empty for a brightness-only level)."""

    name: str  # "L1".."L5" or any [A-Za-z0-9]+ (it becomes a BOP split type)
    illuminance_lux: float
    description: str = ""

    @property
    def ev100(self) -> float:
        """Incident-meter EV100 for this illuminance: E = 2.5 * 2^EV100 (C = 250)."""
        return float(np.log2(0.4 * self.illuminance_lux))


DERIVED_GROUP_SEP = "@"  # in a derived group's name (sun@L5); recipe group names are letters and digits


def base_group_name(group: str) -> str:
    """The recipe group a rendered group comes from: ``sun@L5`` -> ``sun``; ``sun`` -> ``sun``."""
    return group.split(DERIVED_GROUP_SEP, 1)[0]


@dataclass(frozen=True)
class GroupAtLevel:
    """One recipe light group at one level of a per-level (condition) sweep: ``rendered`` is
    the render it mixes (the group, or a derived ``sun@L5`` whose geometry the level changes:
    ``overrides``), ``share`` its fraction of the level's lux at the probe, ``rgb_gain`` its
    per-channel colour at mix time (from ``cct_k``; None: the render has its colour)."""

    group: str
    rendered: str
    share: float
    cct_k: float | None = None
    rgb_gain: tuple[float, float, float] | None = None
    overrides: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class LevelLighting:
    """The light groups that are on at one level."""

    level: str
    groups: tuple[GroupAtLevel, ...]


@dataclass(frozen=True)
class LightingPlan:
    """The photometric sweep. ``group_roles`` maps each light group to its role
    (``ambient``, ``key`` or ``projector``); the total level E splits as
    E_proj = f_p E, then the rest by the key-to-ambient ratio 2^R:
    E_key = E' 2^R / (1 + 2^R), E_amb = E' / (1 + 2^R). With ``level_lighting`` (one per
    level) each level is a lighting condition instead: its own groups, shares, colours and
    geometry (``lightlab.lighting.conditions``). ``ladder``: the shipped ladder chosen."""

    levels: tuple[LightLevel, ...]
    reference: str
    key_to_ambient_stops: float
    projector_fraction: float
    group_roles: tuple[tuple[str, str], ...]  # ((group, role), ...) of the recipe groups
    tolerance_ev: float = 0.05
    level_lighting: tuple[LevelLighting, ...] = ()
    ladder: str | None = None

    def level(self, name: str) -> LightLevel:
        for lv in self.levels:
            if lv.name == name:
                return lv
        raise KeyError(name)

    @property
    def reference_level(self) -> LightLevel:
        return self.level(self.reference)

    def lighting_of(self, name: str) -> LevelLighting | None:
        """The lighting of level ``name`` (None in a brightness-only sweep)."""
        for ll in self.level_lighting:
            if ll.level == name:
                return ll
        return None

    def role_of(self, group: str) -> str | None:
        """Role of a rendered group (a derived group has its recipe group's role)."""
        return dict(self.group_roles).get(base_group_name(group))


@dataclass(frozen=True)
class ExposureSettings:
    """Camera exposure policy.

    - ``fixed``: EV100 set once, from ``fixed_ev100`` or the incident-meter value of
      ``ev100_from_level`` (EV100 = log2(0.4 E)), identical for every image.
    - ``auto``: per image, meter the key luminance (``metering_region``: ``center``
      centre-weighted, ``matrix`` zones, ``spot`` the image centre, ``average`` log-average
      of the frame, or ``oracle_object_mask`` inside the ground-truth visible masks: an oracle no
      real camera has) and
      choose EV100 by ``metering`` (``iso``: EV100 = log2(8 L_key), K = 12.5; or
      ``target_key``: place L_key at ``target_key`` of saturation), plus ``bias_ev``;
      then spend exposure time in ``t_range_s`` first, then gain within ``iso_range``.
    Saturation luminance is L_sat = 1.2 * 2^EV100 cd/m^2 (ISO 12232 saturation speed).
    """

    mode: Literal["fixed", "auto"] = "fixed"
    fixed_ev100: float | None = None
    ev100_from_level: str | None = None
    f_number: float = 2.0
    t_range_s: tuple[float, float] = (2.0e-5, 0.033)
    iso_range: tuple[float, float] = (100.0, 6400.0)
    metering: Literal["iso", "target_key"] = "iso"
    metering_region: Literal["center", "matrix", "spot", "average", "oracle_object_mask"] = "center"
    target_key: float = 0.18
    bias_ev: float = 0.0


@dataclass(frozen=True)
class SensorSettings:
    """Sensor and output pipeline (see ``lighting-and-sensor.md`` section 6)."""

    noise: bool = True
    full_well_e: float = 10000.0
    read_noise_e: float = 2.5
    post_gain_noise: float = 0.0  # sigma_q, in units of full scale
    adc_bits: int = 12
    black_level_dn: int = 256
    prnu: float = 0.005
    # auto (from each image's raw), a fixed 5 500 K balance, or white_balance_rgb
    white_balance: Literal["grey_world", "white_patch", "daylight", "manual"] = "grey_world"
    white_balance_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    tone: Literal["srgb", "smoothstep", "reinhard", "linear"] = "srgb"
    glare_eta: float = 0.0
    glare_p: float = 2.5
    vignetting: Literal["none", "cos4"] = "none"


@dataclass(frozen=True)
class OutputSettings:
    delta_mm: float = 15.0
    depth_scale: float = 0.1  # mm per depth-PNG unit
    write_exr: bool = False
    write_coco: bool = True


@dataclass(frozen=True)
class CameraCondition:
    """One way the same light-group renders are developed into images: an exposure policy
    and sensor noise on or off. With several conditions each gets its own splits (same
    geometry and ground truth, its own images and ``scene_light.json``), so conditions pair
    up image by image as levels do."""

    name: str  # letters and digits: the split-type suffix (test_L3auto) when there are several
    exposure_mode: Literal["fixed", "auto"]
    noise: bool


def condition_split_type(level_name: str | None, condition: CameraCondition | None, several: bool) -> str | None:
    """The split type of a (level, condition) pair: the level name (``L3``) with one condition,
    ``L3auto`` with several; the condition alone (``auto``) without levels."""
    if not several or condition is None:
        return level_name
    return (level_name or "") + condition.name


@dataclass(frozen=True)
class UnitKey:
    """The identity of one work unit (one BOP scene): all a driver needs to schedule, lock,
    mark and count it. Its full :class:`SceneSpec` is planned from it where it renders
    (:meth:`DatasetPlan.scene_of`), so a driver of a huge recipe holds only these."""

    split: str  # base split name, e.g. "test"
    scene_id: int
    n_views: int  # images per scene per (level, condition)

    @property
    def unit_id(self) -> str:
        return f"{self.split}/{self.scene_id:06d}"


@dataclass(frozen=True, eq=False)
class DatasetPlan:
    """The whole validated plan for one dataset.

    Output split folders: with a lighting plan, ``{scene.split}_{level.name}`` for
    every level (identical geometry across levels); without one, ``{scene.split}``
    rendered at the lights' absolute strengths. With several camera ``conditions`` the
    condition name follows the level (``test_L3auto``, ``test_L3fixed``).
    """

    name: str
    seed: int
    recipe_path: str
    recipe_given: dict
    recipe_resolved: dict
    models: tuple[ObjectModel, ...]  # annotated objects, by obj_id
    # scenes in unit order; from the planner a lazy sequence that plans a scene when it is read
    # (lightlab.plan.build.LazyScenes), so only the unit keys exist up front
    scenes: Sequence[SceneSpec]
    width: int
    height: int
    K: np.ndarray
    render: RenderSettings
    probe: ProbeSpec
    lighting: LightingPlan | None
    exposure: ExposureSettings
    sensor: SensorSettings
    output: OutputSettings = field(default_factory=OutputSettings)
    conditions: tuple[CameraCondition, ...] = ()  # empty: the one condition of exposure.mode / sensor.noise
    # the depth sensor of depth/ (ideal: exact Z); defined below
    depth: "DepthSensorSettings" = field(default_factory=lambda: DepthSensorSettings())

    @property
    def units(self) -> tuple[UnitKey, ...]:
        """Every work unit's key, in plan order (no per-scene planning)."""
        units = getattr(self.scenes, "units", None)
        if units is not None:
            return units
        return tuple(UnitKey(s.split, s.scene_id, len(s.views)) for s in self.scenes)

    def scene_of(self, unit: UnitKey) -> SceneSpec:
        """The full scene of ``unit`` (planned now when the plan is lazy)."""
        plan_one = getattr(self.scenes, "scene_of", None)
        if plan_one is not None:
            return plan_one(unit)
        for scene in self.scenes:
            if scene.split == unit.split and scene.scene_id == unit.scene_id:
                return scene
        raise KeyError(unit.unit_id)

    def camera_conditions(self) -> tuple[CameraCondition, ...]:
        """The conditions every view is developed under (at least one)."""
        return self.conditions or (CameraCondition(self.exposure.mode, self.exposure.mode, self.sensor.noise),)

    def output_split(self, base_split: str, level_name: str | None, condition: CameraCondition) -> str:
        """The split folder of one (level, condition) of ``base_split``."""
        several = len(self.camera_conditions()) > 1
        return split_name(base_split, condition_split_type(level_name, condition, several))

    def split_names(self, base_split: str) -> list[str]:
        """Every output split of ``base_split``: levels in ladder order, conditions within."""
        levels = [lv.name for lv in self.lighting.levels] if self.lighting is not None else [None]
        return [self.output_split(base_split, lv, c) for lv in levels for c in self.camera_conditions()]


@dataclass(frozen=True)
class DepthSensorSettings:
    """The depth sensor whose measurement ``depth/`` holds (``camera.depth``; the schema is
    :mod:`lightlab.recipe.depth_schema`, the presets live there). ``ideal``: exact Z.

    ``active_stereo`` (RealSense D4xx-like): a left IR camera at the RGB camera (same K, so depth
    is aligned to colour), a right one ``baseline_m`` to its right, a dot projector half-way;
    IR renders under the pattern and the scene's own NIR, IR noise and auto exposure, then
    OpenCV StereoSGBM with its left-right check and speckle filter. ``tof`` (Azure Kinect-like):
    a photon budget on the exact depth. Radiometric units: in-band (``band_nm``) irradiance in
    W m^-2; ``sources``: ((group, source type), ...); ``nir_albedo``: ((material name, albedo),
    ...) overrides a material's NIR response with a diffuse one. ``depth_hfov_deg``: the
    horizontal field of view (deg) of the depth frame, which the IR pair renders as far as the
    matcher's left band needs (:mod:`lightlab.plan.depth_frame`)."""

    sensor: Literal["ideal", "active_stereo", "tof"] = "ideal"
    preset: str | None = None
    baseline_m: float = 0.055
    projector_w_m2_at_1m: float = 0.4
    projector_fov_deg: tuple[float, float] = (67.0, 41.0)
    depth_hfov_deg: float = 65.0
    dot_density_per_px: float = 0.06
    dot_sigma_px: float = 0.7
    band_nm: tuple[float, float] = (825.0, 875.0)
    ir_spp: int = 4
    ir_full_well_e: float = 10000.0
    ir_read_noise_e: float = 3.0
    ir_bits: int = 8
    ir_exposure_percentile: float = 95.0
    ir_exposure_target: float = 0.8
    block_size_px: int = 5
    subpixel_block_px: int = 11
    min_depth_m: float = 0.3
    max_depth_m: float = 4.0
    uniqueness_ratio: int = 10
    speckle_window_px: int = 100
    speckle_range_px: int = 2
    lr_max_diff_px: int = 1
    tof_f_mod_mhz: float = 200.0
    tof_signal_e_at_1m: float = 20000.0
    tof_e_per_w_m2_sr: float = 50000.0
    tof_full_well_e: float = 60000.0
    tof_read_noise_e: float = 10.0
    tof_min_signal_e: float = 30.0
    sources: tuple[tuple[str, str], ...] = ()
    envmap_nir_ratio: float | None = None
    nir_albedo: tuple[tuple[str, float], ...] = ()

    @property
    def active(self) -> bool:
        """True when ``depth/`` differs from the exact depth."""
        return self.sensor != "ideal"

"""The recipe schema (pydantic v2): what a recipe YAML may say.

Units are in the field names: ``_m`` metres, ``_deg`` degrees, ``_lux``, ``_cd``
(candela), ``_nit`` (cd/m^2), ``_k`` (kelvin). A "range" field takes either a
number or ``[min, max]``; a value is drawn uniformly per scene (lights) or per
view (camera) from the work unit's seeded generator.

``lightlab schema`` prints the JSON Schema generated from these classes.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, Union

from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from lightlab.recipe.depth_schema import DepthConfig
from lightlab.types import ExposureSettings, OutputSettings, ProbeSpec, RenderSettings, SensorSettings

# The plan's settings classes hold the defaults; the schema repeats none of them.
_EXPOSURE, _SENSOR, _RENDER, _PROBE, _OUTPUT = (ExposureSettings(), SensorSettings(), RenderSettings(), ProbeSpec(),
                                                OutputSettings())

from lightlab.recipe.schema_base import (MaterialRef, Number, RangeT, _as_range, _is_range_field,  # noqa: F401
                                          _Strict, _WithRanges)
# the lighting block (groups, lights, per-level conditions, ladders) lives in lighting_schema
from lightlab.recipe.lighting_schema import (ABSOLUTE_STRENGTH_KEY, LEVEL_NAME, ROLES, GroupConfig,  # noqa: F401
                                             LevelConfig, LevelGroupConfig, LightConfig, LightingConfig)




class SplitConfig(_Strict):
    """How many scenes and images a split holds."""

    scenes: int = Field(ge=1, le=100000, description="number of scenes (BOP scene folders)")
    images_per_scene: int = Field(ge=1, le=10000, description="camera views per scene")


class ObjectEntry(_Strict):
    """An annotated object type. Give exactly one of ``builtin`` or ``mesh``."""

    builtin: str | None = Field(None, description="name in lightlab's object library (see `lightlab objects`)")
    mesh: str | None = Field(None, description="mesh file trimesh reads (PLY, OBJ, GLB, STL), relative to the recipe")
    unit: Literal["m", "mm"] | None = Field(None, description="length unit of the mesh file (required with mesh)")
    name: str | None = Field(None, description="display name (defaults to the builtin name or file stem)")
    count: int = Field(1, ge=1, le=20, description="instances of this object per scene")
    material: MaterialRef | None = Field(None, description="material for every part (preset name or parameters)")
    materials: dict[str, MaterialRef] | None = Field(
        None, description="per-part materials, keyed by part name (multi-part objects)")
    symmetries_continuous: list[dict] | None = Field(
        None, description="BOP continuous symmetries [{axis: [x,y,z], offset: [x,y,z] mm}] (mesh files)")
    symmetries_discrete: list[list[float]] | None = Field(
        None, description="BOP discrete symmetries: 16-float row-major 4x4, translation in mm (mesh files)")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.builtin is None) == (self.mesh is None):
            raise ValueError("give exactly one of `builtin` (a library object name) or `mesh` (a file path)")
        if self.mesh is not None and self.unit is None:
            raise ValueError("a mesh file needs `unit: m` or `unit: mm` (lightlab will not guess the scale)")
        if self.material is not None and self.materials is not None:
            raise ValueError("give `material` (all parts) or `materials` (per part), not both")
        return self


class BopModelsEntry(_Strict):
    """A BOP models folder (``obj_XXXXXX.ply`` in mm + ``models_info.json``): its objects keep their
    ids, frames, diameters, symmetries and colours / textures."""

    bop_models: str = Field(description="BOP models folder, relative to the recipe (like every recipe path)")
    obj_ids: list[Annotated[int, Field(ge=1, le=1_000_000)]] | None = Field(
        None, min_length=1, description="the objects to use (default: every id of models_info.json)")
    count: int = Field(1, ge=1, le=20, description="instances of each object per scene (not used by replay_bop)")
    material: MaterialRef | None = Field(None, description="material of every object (default: a dielectric-coated "
                                         "diffuse, rough plastic of IOR 1.5, whose albedo is the file's colours; a "
                                         "GLB's own PBR material)")
    materials: dict[int, MaterialRef] | None = Field(None, description="materials by obj_id (a metal part, a glass "
                                                     "part), over `material`")
    file_colors: bool = Field(True, description="use the files' vertex colours / textures as albedo where the "
                                                "material has one (false: the material's own colour)")

    @field_validator("obj_ids")
    @classmethod
    def _unique_ids(cls, v):
        if v is not None and len(set(v)) != len(v):
            raise ValueError(f"obj_ids has repeated ids: {v}")
        return v


def _object_kind(v: Any) -> str:
    # an entry with `bop_models` is a models folder, anything else a single object
    if isinstance(v, dict):
        return "BopModelsEntry" if "bop_models" in v else "ObjectEntry"
    return "BopModelsEntry" if isinstance(v, BopModelsEntry) else "ObjectEntry"


ObjectsItem = Annotated[Union[Annotated[ObjectEntry, Tag("ObjectEntry")], Annotated[BopModelsEntry, Tag("BopModelsEntry")]],
                        Discriminator(_object_kind)]


class ReplayBopConfig(_Strict):
    """Re-render a BOP dataset's annotated images: each object at its scene_gt pose, each image's K."""

    dataset: str = Field(description="BOP dataset folder (relative to the recipe), with models/ and the split")
    split: str = Field("test", pattern=r"^[A-Za-z0-9_]+$", description="split folder to replay (e.g. test)")
    scenes: Literal["all"] | list[Annotated[int, Field(ge=0)]] = Field("all", description="scene ids, or all")
    images: Literal["all"] | list[Annotated[int, Field(ge=0)]] = Field(
        "all", description="image ids (in every replayed scene that has them), or all")
    up: Literal["objects", "camera"] = Field(
        "objects", description="how the table plane under the objects is found: objects (their model z axes, "
        "when they agree within 30 deg; else the camera's) or camera (the image's up direction)")
    square_pixels: Literal["refuse", "fx"] = Field(
        "refuse", description="an image whose K has fx != fy (LM-O: 572.41 / 573.57 px; Mitsuba's camera has square "
        "pixels): refuse it, or fx (render and write it with fy = fx; the written K differs from the given one)")


class DistractorEntry(_Strict):
    """Unannotated clutter: rendered and occluding, never in scene_gt."""

    builtin: str | None = Field(None, description="name in lightlab's object library (see `lightlab objects`)")
    mesh: str | None = Field(None, description="mesh file trimesh reads (PLY, OBJ, GLB, STL), relative to the recipe")
    unit: Literal["m", "mm"] | None = Field(None, description="length unit of the mesh file (required with mesh)")
    count: int = Field(1, ge=0, le=50, description="instances per scene (0 disables the entry)")
    material: MaterialRef | None = Field(None,
        description="material (preset name or parameters); default: the object's own")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.builtin is None) == (self.mesh is None):
            raise ValueError("give exactly one of `builtin` or `mesh`")
        if self.mesh is not None and self.unit is None:
            raise ValueError("a mesh file needs `unit: m` or `unit: mm`")
        return self


class TableTextureConfig(_Strict):
    """A procedural texture on the table, drawn per scene (lightlab.plan.backgrounds)."""

    pattern: Literal["checker", "stripes", "noise", "random"] = Field(
        "random", description="checker, stripes, noise, or random (one of them per scene, random colours and period)")
    period_m: float = Field(0.05, gt=0.002, le=10.0, description="pattern period on the table in m")
    colors_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = Field(
        ((0.6, 0.6, 0.6), (0.15, 0.15, 0.15)), description="the two linear RGB colours in [0, 1] (not random)")

    @field_validator("colors_rgb")
    @classmethod
    def _unit_colours(cls, v):
        if any(not 0.0 <= x <= 1.0 for c in v for x in c):
            raise ValueError(f"colours must lie in [0, 1], found {[list(c) for c in v]}")
        return v


class TableConfig(_Strict):
    size_m: float = Field(1.2, gt=0.05, le=50.0, description="side of the square support plane")
    material: MaterialRef = Field("table_grey", description="material preset or parameters")
    texture: TableTextureConfig | None = Field(None, description="a procedural texture replacing the material's "
                                               "colour (where it has one), drawn per scene; null: plain")


class SceneConfig(_Strict):
    table: TableConfig | None = Field(default_factory=TableConfig, description="support surface; null for none")
    placement_area_m: tuple[float, float] = Field(
        (0.15, 0.15), description="half-extents [x, y] of the area objects are placed in")
    min_gap_m: float = Field(0.005, ge=0.0, le=1.0, description="minimum gap between object footprints")
    replay_bop: ReplayBopConfig | None = Field(None, description="re-render a BOP dataset's annotated images "
                                               "instead of planning scenes (splits then come from the dataset)")

    @field_validator("placement_area_m", mode="before")
    @classmethod
    def _area(cls, v):
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return (float(v), float(v))
        return v


class IntrinsicsConfig(_Strict):
    fx: float = Field(gt=0, description="focal length along x in px")
    fy: float = Field(gt=0, description="focal length along y in px")
    cx: float = Field(description="principal point x in px (centred: W/2 - 0.5)")
    cy: float = Field(description="principal point y in px (centred: H/2 - 0.5)")


class ViewsConfig(_WithRanges):
    distance_m: tuple[float, float] = Field((0.45, 0.7), description="camera distance to the look-at point")
    elevation_deg: tuple[float, float] = Field((25.0, 65.0), description="above the table plane (90 = top-down)")
    azimuth_deg: tuple[float, float] = Field((0.0, 360.0),
        description="camera azimuth about world Z in deg ([min, max])")
    roll_deg: tuple[float, float] = Field((-10.0, 10.0), description="in-plane rotation about the optical axis")
    look_at_jitter_m: float = Field(0.01, ge=0.0, le=1.0, description="radius of the look-at jitter ball")


class FixedExposureConfig(_Strict):
    ev100: float | None = Field(None, ge=-10, le=25, description="explicit EV100")
    ev100_from_level: str | None = Field(None, description="meter once at this level (default: the reference level)")


class AutoExposureConfig(_Strict):
    metering: Literal["iso", "target_key"] = Field(_EXPOSURE.metering,
        description="iso: EV100 = log2(8 L_key) (ISO 2720 reflected meter, K = 12.5); target_key: place L_key at "
                    "target_key of saturation")
    region: Literal["center", "matrix", "spot", "average", "oracle_object_mask"] = Field(
        _EXPOSURE.metering_region,
        description="where L_key is metered, as a real camera does: center (centre-weighted), matrix (5 x 5 zones, "
                    "highlights discounted), spot (the central 2.5 % of the frame), average (log-average of the "
                    "frame); oracle_object_mask reads the ground-truth visible masks, which no camera has")

    @field_validator("region", mode="before")
    @classmethod
    def _renamed_region(cls, v):
        if v == "object":
            raise ValueError("`region: object` was renamed `oracle_object_mask`: it meters on the ground-truth "
                             "visible masks, which no real camera has; use `center` (the default), `matrix` or "
                             "`spot` for a camera a user has, or write `oracle_object_mask` to keep the oracle")
        return v

    target_key: float = Field(_EXPOSURE.target_key, gt=0, lt=1,
        description="with metering target_key: the metered luminance as a fraction of saturation (0-1)")
    bias_ev: float = Field(_EXPOSURE.bias_ev, ge=-10, le=10,
        description="exposure compensation in EV (stops): + brighter images")
    t_range_s: tuple[float, float] = Field(_EXPOSURE.t_range_s,
        description="shutter time limits [min, max] in s; time is spent first, then gain")
    iso_range: tuple[float, float] = Field(_EXPOSURE.iso_range, description="ISO (gain x 100) limits [min, max]")
    f_number: float = Field(_EXPOSURE.f_number, gt=0.5, le=64,
        description="aperture N (fixed), the f-number in EV = log2(N^2 / t)")


class ExposureConfig(_Strict):
    mode: Literal["fixed", "auto"] = Field(_EXPOSURE.mode, description="fixed: metered once at the reference level")
    fixed: FixedExposureConfig = Field(default_factory=FixedExposureConfig,
        description="settings of fixed exposure (one EV100 for every image)")
    auto: AutoExposureConfig = Field(default_factory=AutoExposureConfig,
        description="settings of auto exposure (metered per image)")


class ConditionConfig(_Strict):
    """A camera condition: how the same renders are developed into one more set of splits."""

    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9]*$",
        description="a letter, then letters and digits; splits become test_L3<name>")
    exposure: Literal["fixed", "auto"] = Field(description="fixed: metered once (camera.exposure.fixed); "
                                                           "auto: metered per image (camera.exposure.auto)")
    noise: bool | None = Field(None, description="sensor noise on/off (default: camera.sensor.noise)")


def _condition_entry(v):
    # shorthand: `auto` / `fixed` (noise from camera.sensor), or `autonoiseless`-style via a mapping
    return {"name": v, "exposure": v} if isinstance(v, str) else v


class SensorConfig(_Strict):
    noise: bool = Field(_SENSOR.noise, description="Poisson-Gaussian sensor noise on/off")
    full_well_e: float = Field(_SENSOR.full_well_e, gt=10, le=1e7,
        description="full-well capacity in electrons (shot noise = sqrt of the electrons collected)")
    read_noise_e: float = Field(_SENSOR.read_noise_e, ge=0, le=1000,
        description="read noise in electrons (RMS), before gain")
    adc_bits: int = Field(_SENSOR.adc_bits, ge=8, le=16, description="ADC bit depth of the raw values")
    black_level_dn: int = Field(_SENSOR.black_level_dn, ge=0, le=4096,
        description="black level offset in DN of the raw values")
    prnu: float = Field(_SENSOR.prnu, ge=0, le=0.2,
        description="photo-response non-uniformity: relative gain spread per pixel (a fixed pattern)")
    white_balance: Literal["grey_world", "white_patch", "daylight", "manual"] = Field(_SENSOR.white_balance,
        description="auto white balance from each image's raw data: grey_world (channel means equal) or white_patch "
                    "(a high percentile equal); daylight: a fixed 5 500 K balance; manual: white_balance_rgb "
                    "(the default when only white_balance_rgb is given)")
    white_balance_rgb: tuple[float, float, float] = Field(_SENSOR.white_balance_rgb,
        description="white-balance gains per channel (linear), with white_balance: manual")

    @model_validator(mode="before")
    @classmethod
    def _manual_gains(cls, v):
        # gains given without a mode mean those gains (as before white_balance existed)
        if isinstance(v, dict) and "white_balance_rgb" in v and "white_balance" not in v:
            return {**v, "white_balance": "manual"}
        return v
    tone: Literal["srgb", "smoothstep", "reinhard", "linear"] = Field(_SENSOR.tone,
        description="tone curve from linear to 8-bit: srgb, smoothstep, reinhard or linear")
    glare_eta: float = Field(_SENSOR.glare_eta, ge=0, le=0.5,
        description="veiling glare: fraction of the light spread by the lens PSF (0 = none)")
    glare_p: float = Field(_SENSOR.glare_p, gt=0, le=10,
        description="veiling glare PSF exponent p in (1 + (r/r0)^2)^(-p/2)")
    vignetting: Literal["none", "cos4"] = Field(_SENSOR.vignetting,
        description="optical vignetting: none, or cos^4 falloff of the off-axis angle")


class CameraConfig(_Strict):
    width: int = Field(640, ge=8, le=8192, description="image width in px")
    height: int = Field(480, ge=8, le=8192, description="image height in px")
    fov_deg: float | None = Field(None, gt=1, lt=170, description="horizontal field of view (or give intrinsics)")
    intrinsics: IntrinsicsConfig | None = Field(None,
        description="explicit pinhole intrinsics fx, fy, cx, cy in px (OpenCV: integer coordinates are pixel "
                    "centres)")
    views: ViewsConfig = Field(default_factory=ViewsConfig,
        description="how camera poses are sampled on a shell around the objects")
    exposure: ExposureConfig = Field(default_factory=ExposureConfig,
        description="exposure policy (fixed or auto) and its settings")
    sensor: SensorConfig = Field(default_factory=SensorConfig,
        description="sensor noise, ADC, tone curve and optics of the simulated camera")
    conditions: list[ConditionConfig] | None = Field(
        None, min_length=1, description="develop every render under several camera conditions, each into its own "
        "splits: e.g. [auto, fixed] or [{name: auto, exposure: auto}, {name: clean, exposure: auto, noise: false}] "
        "(default: one condition, camera.exposure.mode with camera.sensor.noise, splits test_L1..)")
    depth: DepthConfig = Field(default_factory=DepthConfig,
        description="the depth sensor of depth/: ideal (exact Z), active_stereo (D415-like) or tof (Azure Kinect-like)")

    @field_validator("conditions", mode="before")
    @classmethod
    def _condition_shorthand(cls, v):
        return [_condition_entry(c) for c in v] if isinstance(v, list) else v

    @field_validator("conditions")
    @classmethod
    def _unique_conditions(cls, v):
        if v is not None and len({c.name for c in v}) != len(v):
            raise ValueError("condition names must be unique")
        return v

    @model_validator(mode="after")
    def _k(self):
        if self.fov_deg is not None and self.intrinsics is not None:
            raise ValueError("give `fov_deg` or `intrinsics`, not both")
        return self


# The recipe key that gives each light type's strength when `levels: null` (absolute mode).
class RenderConfig(_Strict):
    variant: str = Field(_RENDER.variant, description="auto | llvm_ad_rgb | scalar_rgb | cuda_ad_rgb | ...spectral")
    spp: int = Field(_RENDER.spp, ge=1, le=65536, description="samples per pixel of each light-group render")
    max_depth: int = Field(_RENDER.max_depth, ge=1, le=256, description="path depth; glass needs >= 8")
    rfilter: Literal["box", "gaussian"] = Field(
        _RENDER.rfilter, description="box is bit-reproducible; gaussian splats across pixels with atomic adds whose "
        "order varies (last-bit differences between runs)")
    denoise: Literal["none", "oidn"] = Field(
        "oidn", description="oidn (the default): denoise each light group's render (Intel Open Image Denoise, "
        "linear HDR, albedo + normal guided) before mixing and the camera; the raw render stays in hdr/ (layer raw) "
        "with output.write_exr. Needs pyoidn (tools/setup.sh installs it; without it: one warning, undenoised). "
        "none turns it off (render.denoise: none, or --set render.denoise=none)")


class ProbeConfig(_Strict):
    spp: int = Field(_PROBE.spp, ge=16, le=1 << 20, description="probe samples per estimate (small film: cheap)")
    radius_m: float = Field(_PROBE.radius_m, gt=0, le=0.5,
        description="radius of the white Lambertian probe disk in m, placed at the objects' centre")
    tolerance_ev: float = Field(_PROBE.tolerance_ev, gt=0, le=2,
        description="largest accepted |achieved - target| illuminance error in EV before a level is an error")
    hide_objects: bool = Field(_PROBE.hide_objects,
        description="measure with the objects hidden (their shadows and reflections excluded)")
    margin_sigma: float = Field(_PROBE.margin_sigma, ge=1, le=10, description=(
        "the probe samples until the estimated 1-sigma error of the achieved level is tolerance_ev / margin_sigma"))
    spp_max: int = Field(_PROBE.spp_max, ge=16, le=1 << 24, description=(
        "cap on probe samples per reading (doubling from spp); past it the render stops, naming the group"))
    normal: Literal["camera", "up"] | None = Field(None, description=(
        "which way the probe disk faces: camera, or up (the horizontal work plane, on which lighting standards "
        "state illuminance; its readings then serve every view, so a planned scene is probed once); default: up "
        "with a shipped `ladder`, else camera (probed per view)"))

    @model_validator(mode="after")
    def _spp_max(self):
        if self.spp_max < self.spp:
            raise ValueError(f"spp_max ({self.spp_max}) must be >= spp ({self.spp})")
        return self


class OutputConfig(_Strict):
    delta_mm: float = Field(_OUTPUT.delta_mm, gt=0, le=1000, description="bop19 visibility tolerance")
    depth_scale: float = Field(_OUTPUT.depth_scale, gt=0, le=100,
        description="mm per depth PNG unit (0.1 -> max 6.55 m)")
    write_exr: bool = Field(_OUTPUT.write_exr, description="also write linear float32 radiance to hdr/")
    write_coco: bool = Field(_OUTPUT.write_coco,
        description="also write scene_gt_coco.json (COCO boxes and RLE masks) per scene")


class Recipe(_Strict):
    """A lightlab recipe: everything needed to render one BOP dataset."""

    name: str = Field(description="dataset name: letters and digits only (BOP file-name rules)")
    seed: int = Field(0, ge=0, lt=2**63,
        description="recipe seed: every scene's layout, lights, views and noise derive from it and the scene's id")
    splits: dict[str, SplitConfig] = Field(default_factory=dict,
        description="e.g. {test: {scenes: 2, images_per_scene: 4}} (none with scene.replay_bop)")
    objects: list[ObjectsItem] = Field(default_factory=list,
        description="annotated objects (builtin names, mesh files or BOP models folders) placed in every scene")
    distractors: list[DistractorEntry] = Field(default_factory=list,
        description="unannotated clutter objects (not in scene_gt)")
    scene: SceneConfig = Field(default_factory=SceneConfig,
        description="the support table and the placement area of the objects")
    camera: CameraConfig = Field(default_factory=CameraConfig,
        description="image size, intrinsics, view sampling, exposure, sensor and camera conditions")
    lighting: LightingConfig = Field(
        description="light groups, the levels in lux at the objects, and the key-to-ambient ratio in stops")
    render: RenderConfig = Field(default_factory=RenderConfig,
        description="Mitsuba variant, samples per pixel, path depth, pixel filter")
    probe: ProbeConfig = Field(default_factory=ProbeConfig,
        description="the calibration probe that measures each group's illuminance at the objects")
    output: OutputConfig = Field(default_factory=OutputConfig,
        description="BOP output options: visibility tolerance, depth scale, extras")

    @field_validator("name")
    @classmethod
    def _name(cls, v):
        if not re.fullmatch(r"[A-Za-z0-9]+", v):
            raise ValueError("must be letters and digits only: BOP result file names split on '_' and '-'")
        return v

    @field_validator("splits")
    @classmethod
    def _splits(cls, v):
        for name in v:
            if not re.fullmatch(r"[a-z][a-z0-9]*", name):
                raise ValueError(f"split name {name!r} must be lower-case letters and digits (e.g. test, train)")
            if name.endswith("pbr"):
                raise ValueError("BOP treats split type `pbr` specially (JPEG, 50 scenes); choose another name")
        return v

    @model_validator(mode="after")
    def _replay_or_plan(self):
        if self.scene.replay_bop is None:
            if not self.splits:
                raise ValueError("at least one split is needed (`splits`), or `scene.replay_bop`")
            if not self.objects:
                raise ValueError("at least one object is needed (`objects`), or `scene.replay_bop`")
        elif self.splits:
            raise ValueError("`scene.replay_bop` takes its splits, scenes and images from the dataset: leave out "
                             "`splits`")
        return self

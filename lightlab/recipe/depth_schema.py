"""``camera.depth``: the depth sensor whose measurement ``depth/`` holds (pydantic v2).

``sensor: ideal | active_stereo | tof``; ``preset`` picks a device's parameters (``d415``,
``d435`` for active stereo, ``azure_kinect`` for time of flight; the sensor's own preset when
omitted); any parameter given beside it overrides the preset's value. Units are in the names.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from lightlab.types import DepthSensorSettings

_D = DepthSensorSettings()
SOURCE_TYPES = ("led", "fluorescent", "halogen", "incandescent", "daylight")

#: Device presets: only the values that differ from :class:`lightlab.types.DepthSensorSettings`.
#: D415: 55 mm baseline, 850 nm dot projector, projector FOV 67 x 41 deg, depth FOV 65 x 40 deg;
#: D435: 50 mm baseline, depth FOV 87 x 58 deg (Intel RealSense D400 series datasheet, 337029).
#: Azure Kinect: 850 nm ToF (Microsoft hardware spec).
PRESETS: dict[str, dict] = {
    "d415": {"baseline_m": 0.055, "projector_fov_deg": (67.0, 41.0), "depth_hfov_deg": 65.0},
    "d435": {"baseline_m": 0.050, "projector_fov_deg": (90.0, 63.0), "depth_hfov_deg": 87.0},
    "azure_kinect": {"max_depth_m": 3.86, "min_depth_m": 0.5},
}
PRESET_SENSOR = {"d415": "active_stereo", "d435": "active_stereo", "azure_kinect": "tof"}
DEFAULT_PRESET = {"active_stereo": "d415", "tof": "azure_kinect"}


class DepthConfig(BaseModel):
    """The depth sensor of ``depth/`` (``camera.depth``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    sensor: Literal["ideal", "active_stereo", "tof"] = Field(
        "ideal", description="ideal: exact Z; active_stereo: IR pair + dot projector + SGBM (D4xx); "
                             "tof: time-of-flight photon budget (Azure Kinect)")
    preset: Literal["d415", "d435", "azure_kinect"] | None = Field(
        None, description="device parameters (default: d415 for active_stereo, azure_kinect for tof)")
    baseline_m: float | None = Field(None, gt=0.005, le=0.5, description="stereo baseline (D415: 0.055 m)")
    projector_w_m2_at_1m: float | None = Field(
        None, gt=0, le=1000, description="projector in-band irradiance at 1 m on axis, mean over the pattern "
                                          "(W m^-2)")
    projector_fov_deg: tuple[float, float] | None = Field(None, description="projector field of view [h, v] deg")
    depth_hfov_deg: float | None = Field(
        None, gt=10, lt=170, description="horizontal field of view of the active-stereo depth frame (deg; D415 65, "
        "D435 87): its reach beyond the colour frame's left edge takes SGBM's invalid band")
    dot_density_per_px: float | None = Field(None, gt=0.001, le=0.5, description="dots per camera pixel")
    dot_sigma_px: float | None = Field(None, gt=0.2, le=5, description="dot size (Gaussian sigma) in camera px")
    band_nm: tuple[float, float] | None = Field(None, description="IR band-pass [low, high] nm")
    ir_spp: int | None = Field(None, ge=1, le=4096, description="samples per pixel of each IR render")
    ir_full_well_e: float | None = Field(None, gt=10, le=1e7, description="IR camera full well (electrons)")
    ir_read_noise_e: float | None = Field(None, ge=0, le=1000, description="IR camera read noise (electrons RMS)")
    ir_bits: int | None = Field(None, ge=8, le=8, description="IR image bits (8, as the matcher takes)")
    ir_exposure_percentile: float | None = Field(None, gt=0, le=100,
        description="IR auto exposure: this percentile of the left image ...")
    ir_exposure_target: float | None = Field(None, gt=0, le=1, description="... lands at this share of full well")
    block_size_px: int | None = Field(None, ge=3, le=15, description="SGBM matching block (odd px)")
    subpixel_block_px: int | None = Field(None, ge=0, le=31, description="sub-pixel fit window (odd px; 0: "
                                                                          "SGBM's own interpolation)")
    min_depth_m: float | None = Field(None, gt=0.05, le=10, description="nearest depth measured (sets the "
                                                                         "disparity range)")
    max_depth_m: float | None = Field(None, gt=0.1, le=60, description="farther depths are invalid (0)")
    uniqueness_ratio: int | None = Field(None, ge=0, le=100, description="SGBM uniqueness margin (%)")
    speckle_window_px: int | None = Field(None, ge=0, le=10000, description="speckle filter: blobs below this "
                                                                            "size are invalid")
    speckle_range_px: int | None = Field(None, ge=0, le=64, description="speckle filter: disparity step in a blob")
    lr_max_diff_px: int | None = Field(None, ge=-1, le=16, description="left-right check tolerance (px; -1 off)")
    tof_f_mod_mhz: float | None = Field(None, gt=1, le=2000, description="ToF modulation frequency (MHz)")
    tof_signal_e_at_1m: float | None = Field(None, gt=0, le=1e8,
        description="ToF signal electrons from a white Lambertian surface at 1 m facing the camera")
    tof_e_per_w_m2_sr: float | None = Field(None, gt=0, le=1e10,
        description="ToF ambient electrons per in-band radiance (W m^-2 sr^-1)")
    tof_full_well_e: float | None = Field(None, gt=10, le=1e8, description="ToF pixel full well (electrons)")
    tof_read_noise_e: float | None = Field(None, ge=0, le=1000, description="ToF read noise (electrons RMS)")
    tof_min_signal_e: float | None = Field(None, ge=0, le=1e6, description="ToF: weaker signal is invalid (0)")
    sources: dict[str, Literal["led", "fluorescent", "halogen", "incandescent", "daylight"]] = Field(
        default_factory=dict, description="light group -> source type for its NIR (default: a CCT-only group "
        "is Planckian, sun/sunsky daylight, a shipped envmap what it depicts, other lamps white LED)")
    envmap_nir_ratio: float | None = Field(None, ge=0, le=1,
        description="in-band W m^-2 per lux of every envmap (default: per shipped map)")
    nir_albedo: dict[str, float] = Field(default_factory=dict,
        description="material name -> NIR albedo (0..1): that material is diffuse in the IR renders "
                    "(default: diffuse reflects its visible luminance, metal a mirror, glass transmissive)")

    @field_validator("projector_fov_deg", "band_nm", mode="before")
    @classmethod
    def _pair(cls, v):
        return tuple(v) if isinstance(v, list) else v

    @field_validator("nir_albedo")
    @classmethod
    def _albedo(cls, v):
        for name, a in v.items():
            if not 0.0 <= float(a) <= 1.0:
                raise ValueError(f"nir_albedo[{name}] must lie in [0, 1], found {a}")
        return v

    @model_validator(mode="after")
    def _consistent(self):
        if self.preset is not None and self.sensor != "ideal" and PRESET_SENSOR[self.preset] != self.sensor:
            raise ValueError(f"preset {self.preset} is a {PRESET_SENSOR[self.preset]} device, not {self.sensor}")
        for name in ("block_size_px", "subpixel_block_px"):
            v = getattr(self, name)
            if v is not None and v > 0 and v % 2 == 0:
                raise ValueError(f"{name} must be odd, found {v}")
        lo, hi = self.band_nm or _D.band_nm
        if not lo < hi:
            raise ValueError(f"band_nm must be [low, high] with low < high, found [{lo}, {hi}]")
        return self

    def settings(self) -> DepthSensorSettings:
        """The plan's settings: defaults, then the preset, then the values given here."""
        values: dict = {"sensor": self.sensor}
        preset = self.preset or DEFAULT_PRESET.get(self.sensor)
        if preset is not None:
            values["preset"] = preset
            values.update(PRESETS[preset])
        names = {f.name for f in dataclasses.fields(DepthSensorSettings)}
        for name, value in self.model_dump(exclude_none=True).items():
            if name in names and name not in ("sensor", "preset", "sources", "nir_albedo"):
                values[name] = tuple(value) if isinstance(value, list) else value
        values["sources"] = tuple(sorted(self.sources.items()))
        values["nir_albedo"] = tuple(sorted((k, float(a)) for k, a in self.nir_albedo.items()))
        return DepthSensorSettings(**values)

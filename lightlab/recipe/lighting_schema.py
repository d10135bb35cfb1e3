"""The recipe's `lighting` block: light groups, their lights, per-level conditions and shipped ladders
(re-exported by :mod:`lightlab.recipe.schema`). Units: lux, cd, K, metres, degrees."""

from __future__ import annotations

import re
from typing import Literal, Union

from pydantic import Field, field_validator, model_validator

from lightlab.recipe.ladders import LADDERS, ladder_lighting
from lightlab.recipe.schema_base import _as_range, _Strict, _WithRanges


ABSOLUTE_STRENGTH_KEY = {"envmap": "scale", "sunsky": "scale", "point": "intensity_cd", "spot": "intensity_cd",
                         "sun": "irradiance_lux", "directional": "irradiance_lux", "projector": "irradiance_lux",
                         "area": "radiance_nit"}


class LightConfig(_WithRanges):
    """One emitter. Placement ranges are drawn per scene around the objects."""

    type: Literal["envmap", "sunsky", "sun", "point", "spot", "directional", "projector", "area"] = Field(
        description="emitter type: envmap (HDR lat-long map), sunsky, sun, point, spot, directional, projector, "
                    "area")
    # envmap
    map: str | None = Field(None, description="envmap: builtin map name (studio, overcast, sunsky, dimroom)")
    file: str | None = Field(None, description="envmap: an equirectangular EXR file, relative to the recipe")
    yaw_deg: tuple[float, float] = Field((0.0, 360.0), description="envmap/sunsky rotation about world Z")
    # placement (point, spot, projector, area, sun/directional/sunsky use elevation+azimuth only)
    distance_m: tuple[float, float] = Field((1.0, 1.5), description="distance from the objects")
    elevation_deg: tuple[float, float] = Field((30.0, 70.0),
        description="light elevation above the table plane in deg, drawn per scene ([min, max])")
    azimuth_deg: tuple[float, float] = Field((0.0, 360.0),
        description="light azimuth about world Z in deg, drawn per scene ([min, max])")
    azimuth_from_camera_deg: tuple[float, float] | None = Field(None,
        description="instead of azimuth_deg: the light's azimuth relative to each view's viewing direction in deg, "
                    "drawn per view ([min, max]; 0 = straight ahead of the camera, i.e. against the light; "
                    "180 = behind it). Its elevation stays drawn per scene")
    # strength when the recipe has no `levels` (absolute mode); with levels it is calibrated
    intensity_cd: float | None = Field(None, gt=0, description="point/spot on-axis intensity")
    irradiance_lux: float | None = Field(None, gt=0, description="sun/directional/projector (at 1 m)")
    radiance_nit: float | None = Field(None, gt=0, description="area light radiance")
    scale: float | None = Field(None, gt=0, description="envmap/sunsky radiance multiplier")
    # colour
    cct_k: tuple[float, float] | None = Field(None, description="correlated colour temperature (lamps), K")
    color_rgb: tuple[float, float, float] | None = Field(None, description="linear RGB (normalised to Y = 1)")
    # shapes of the beam
    cutoff_deg: float = Field(25.0, gt=0.5, lt=90,
        description="spot: half angle of the cone in deg (no light outside)")
    beam_width_deg: float | None = Field(None, gt=0.1, lt=90,
        description="spot: half angle of full intensity in deg, falling off to cutoff_deg (default 3/4 of cutoff)")
    fov_deg: float = Field(30.0, gt=1, lt=170, description="projector field of view")
    pattern: str | None = Field(None, description="projector: stripes | dots | checker | a PNG/EXR file")
    size_m: tuple[float, float] = Field((0.3, 0.3), description="area light rectangle size")
    turbidity: float = Field(3.0, ge=1, le=10, description="sunsky: atmospheric turbidity (1 clear - 10 hazy)")
    ground_albedo: float = Field(0.3, ge=0, le=1, description="sunsky: ground albedo (0-1)")
    part: Literal["both", "sun", "sky"] = Field("both",
        description="sunsky: the sun disc alone (sun), the sky alone (sky) or both, so sun and sky can be two groups")
    sun_aperture_deg: float = Field(0.5358, gt=0.05, le=20,
        description="sunsky: angular diameter of the sun disc in deg (the real sun: 0.53)")
    direction_of: str | None = Field(None,
        description="take elevation and azimuth from the first light of this group (e.g. a sky follows its sun)")

    @field_validator("cct_k", mode="before")
    @classmethod
    def _cct(cls, v):
        return tuple(v) if isinstance(v, list) else _as_range(v)

    @field_validator("distance_m", "size_m")
    @classmethod
    def _positive_lengths(cls, v):
        if v[0] <= 0:
            raise ValueError(f"lengths must be > 0 m, found [{v[0]}, {v[1]}]")
        return v

    @field_validator("color_rgb")
    @classmethod
    def _colour(cls, v):
        if v is not None and (min(v) < 0 or max(v) <= 0):
            raise ValueError(f"color_rgb must be non-negative with one channel > 0, found {list(v)}")
        return v

    @model_validator(mode="after")
    def _type_fields(self):
        if self.type == "envmap":
            if (self.map is None) == (self.file is None):
                raise ValueError("an envmap needs exactly one of `map` (builtin name) or `file` (EXR path)")
        elif self.map is not None or self.file is not None:
            raise ValueError(f"`map`/`file` only apply to type envmap, not {self.type}")
        if self.pattern is not None and self.type != "projector":
            raise ValueError("`pattern` only applies to type projector")
        if self.type != "sunsky" and ("part" in self.model_fields_set or "sun_aperture_deg" in self.model_fields_set):
            raise ValueError(f"`part` and `sun_aperture_deg` only apply to type sunsky, not {self.type}")
        if self.azimuth_from_camera_deg is not None:
            if self.type == "envmap":
                raise ValueError("`azimuth_from_camera_deg` does not apply to an envmap (it turns with `yaw_deg`)")
            if "azimuth_deg" in self.model_fields_set:
                raise ValueError("give `azimuth_deg` (per scene) or `azimuth_from_camera_deg` (per view), not both")
            if self.direction_of is not None:
                raise ValueError("a light with `direction_of` follows that group's direction: "
                                 "give it no `azimuth_from_camera_deg`")
            lo, hi = self.azimuth_from_camera_deg
            if hi - lo > 360:
                raise ValueError(f"azimuth_from_camera_deg spans at most 360 deg, found [{lo}, {hi}]")
        if self.cct_k is not None:
            lo, hi = self.cct_k
            if lo > hi or lo < 1667 or hi > 25000:
                raise ValueError(f"cct_k must lie in [1667, 25000] K (Kang 2002), found [{lo}, {hi}]")
        return self


ROLES = ("ambient", "key", "projector")


class GroupConfig(_Strict):
    """A light group: rendered once at unit scale, scaled per level afterwards."""

    role: Literal["ambient", "key", "projector"] | None = Field(
        None, description="defaults to the group's name when it is ambient, key or projector")
    lights: list[LightConfig] = Field(min_length=1,
        description="the emitters of the group (rendered together at unit scale, scaled per level)")
    source: Literal["led", "fluorescent", "halogen", "incandescent", "daylight"] | None = Field(None,
        description="what the group's lamps are, for a depth sensor's NIR (camera.depth): led and fluorescent "
                    "emit about none, halogen/incandescent are Planckian at 3000/2700 K, daylight the Sun's 5772 K "
                    "(default: a CCT-only lamp is Planckian at its CCT, sun/sunsky daylight, a shipped envmap "
                    "what it depicts, other lamps white LED)")


LEVEL_NAME = re.compile(r"^[A-Za-z0-9]+$")


class LevelGroupConfig(_WithRanges):
    """One light group at one level: its share of the level's illuminance at the objects (or
    stops relative to the level's other groups), colour, and geometry. A geometry setting makes
    a different emitter, rendered once as its own group (e.g. sun@L5); a colour is applied when
    the renders are mixed (no extra render, RGB variants)."""

    share: float | None = Field(None, ge=0, le=1,
        description="fraction of the level's illuminance at the objects (the level's shares sum to 1)")
    stops: float | None = Field(None, ge=-20, le=20,
        description="instead of share: illuminance relative to the level's other groups, 2^stops")
    cct_k: float | None = Field(None, ge=1667, le=25000, description="colour temperature at this level, K")
    size_m: tuple[float, float] | None = Field(None, description="area light rectangle size at this level")
    sun_aperture_deg: float | None = Field(None, gt=0.05, le=20,
        description="sunsky: angular diameter of the sun disc at this level, deg")
    elevation_deg: tuple[float, float] | None = Field(None,
        description="light elevation range at this level (drawn per scene, as every placement)")
    azimuth_deg: tuple[float, float] | None = Field(None, description="light azimuth range at this level")

    @model_validator(mode="after")
    def _one_weight(self):
        if self.share is not None and self.stops is not None:
            raise ValueError("give `share` or `stops`, not both")
        return self


class LevelConfig(_Strict):
    """A light level that is a lighting condition: its illuminance and the groups that are on."""

    lux: float = Field(ge=1e-4, le=1e7, description="total illuminance at the objects, lux")
    description: str | None = Field(None, max_length=200, description="the condition in words (for records)")
    groups: dict[str, LevelGroupConfig | bool] | None = Field(None,
        description="the groups that are on at this level (the others are off): name -> {share | stops, cct_k, "
                    "size_m, sun_aperture_deg, elevation_deg, azimuth_deg} or true (share 1 / stops 0) or false "
                    "(off); none: every group by its role (key_to_ambient_stops, projector_fraction)")


class LightingConfig(_Strict):
    ladder: str | None = Field(None,
        description="a shipped ladder by name, which gives the groups and levels: " + "; ".join(
            f"{name}: {lad['summary']}" for name, lad in LADDERS.items()) + " (`lightlab objects --ladder NAME` "
            "prints one as YAML to copy and edit)")
    groups: dict[str, GroupConfig] = Field(
        description="light groups by name: one light (its keys directly), or {role, lights: [...]}")
    levels: dict[str, Union[float, LevelConfig]] | Literal["decade", "2k"] | None = Field(
        "decade", description="light levels by name -> lux at the objects (the groups' set-up scaled: brightness "
        "only), or -> {lux, description, groups} (a lighting condition per level); `decade` = L1..L5 10..100000 "
        "lux, brightness only; null renders the lights at their absolute strengths (one split)")
    reference: str = Field("L3", description="reference level (fixed exposure is metered here)")
    key_to_ambient_stops: float = Field(3.0, ge=-12, le=20, description="E_key / E_ambient = 2^stops at the probe")
    projector_fraction: float = Field(0.0, ge=0, lt=1, description="share of the level given to projector groups")

    @model_validator(mode="before")
    @classmethod
    def _expand_ladder(cls, v):
        if not isinstance(v, dict) or v.get("ladder") is None:
            return v
        if v["ladder"] not in LADDERS:
            return v  # reported by the field check below
        given = sorted(k for k in ("groups", "levels", "key_to_ambient_stops", "projector_fraction") if k in v)
        if given:
            raise ValueError(f"`ladder: {v['ladder']}` gives the groups and levels itself, so {', '.join(given)} "
                             "cannot be given beside it: copy the ladder (`lightlab objects --ladder "
                             f"{v['ladder']}`) into `lighting` and edit it instead")
        return {**ladder_lighting(v["ladder"]), **v}

    @field_validator("ladder")
    @classmethod
    def _ladder(cls, v):
        if v is not None and v not in LADDERS:
            raise ValueError(f"unknown ladder {v!r}: one of {', '.join(LADDERS)}")
        return v

    @field_validator("groups", mode="before")
    @classmethod
    def _single_light_groups(cls, v):
        # `key: {type: spot, ...}` is shorthand for `key: {lights: [{type: spot, ...}]}`
        if isinstance(v, dict):
            # its `source` (what the lamp is) belongs to the group: `key: {type: spot, source: halogen}`
            def one(g):
                if not (isinstance(g, dict) and "lights" not in g and "role" not in g):
                    return g
                light = {k: x for k, x in g.items() if k != "source"}
                return {"lights": [light], "source": g["source"]} if "source" in g else {"lights": [light]}
            return {k: one(g) for k, g in v.items()}
        return v

    @field_validator("groups")
    @classmethod
    def _groups(cls, v):
        if not v:
            raise ValueError("at least one light group is needed")
        for name in v:
            if not re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", name):
                raise ValueError(f"group name {name!r} must be letters and digits (it becomes a Mitsuba id)")
        return v

    @field_validator("levels")
    @classmethod
    def _levels(cls, v):
        if isinstance(v, dict):
            if not v:
                raise ValueError("levels is empty")
            for name, level in v.items():
                if not LEVEL_NAME.fullmatch(name):
                    raise ValueError(f"level name {name!r} must be letters and digits (it becomes a BOP split type)")
                lux = level.lux if isinstance(level, LevelConfig) else level
                if not (1e-4 <= float(lux) <= 1e7):
                    raise ValueError(f"level {name}: {lux} lux is outside [1e-4, 1e7]")
        return v

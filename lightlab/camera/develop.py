"""Developing one view's unit-scale light-group renders into one image per light level.

Per level: mix the groups linearly to the level's targets, check the achieved illuminance
(measured by an independent probe reading), expose (fixed or auto), run the sensor, measure
the image and build its ``scene_light.json`` record. Every level of a view shares the
geometry and the group renders, so the levels are paired by construction.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from lightlab.camera.exposure import Exposure, auto_exposure, fixed_exposure
from lightlab.camera.record import group_record, light_record, round_floats
from lightlab.camera.sensor import Capture, capture, prnu_pattern
from lightlab.camera.stats import SceneStats, image_stats
from lightlab.errors import CalibrationError, Problem
from lightlab.lighting import photometry as ph
from lightlab.lighting.conditions import level_mix
from lightlab.plan.seeding import level_noise_rng, prnu_rng
from lightlab.plan.view_lights import azimuth_from_camera_deg
from lightlab.types import CameraCondition, DatasetPlan, LightLevel, SceneSpec, SensorSettings, ViewSpec


@dataclass(frozen=True, eq=False)
class DevelopedImage:
    """One view at one light level (``level`` None without a lighting plan) under one camera
    condition."""

    level: LightLevel | None
    condition: CameraCondition
    radiance_nit: np.ndarray  # (H, W, 3) float64 linear radiance of the mixed groups
    capture: Capture
    stats: dict
    light_record: dict  # the scene_light.json entry
    error_ev: float | None  # achieved vs target illuminance (None without levels)
    raw_radiance_nit: np.ndarray | None = None  # the same mix of the undenoised renders (if given)


def plan_levels(plan: DatasetPlan) -> list[LightLevel | None]:
    """The levels every view is developed at: the plan's ladder, or ``[None]`` (the lights'
    absolute strengths) without a lighting plan."""
    return list(plan.lighting.levels) if plan.lighting is not None else [None]


@lru_cache(maxsize=2)
def _prnu_pattern(recipe_seed: int, width: int, height: int, prnu: float) -> np.ndarray:
    return prnu_pattern((height, width, 3), prnu, prnu_rng(recipe_seed))


def sensor_prnu_map(plan: DatasetPlan, width: int, height: int, sensor: SensorSettings | None = None
                    ) -> np.ndarray | None:
    """The sensor's fixed photo-response non-uniformity pattern (H, W, 3): a property of the
    camera, so one pattern (seeded by the recipe seed) serves every image; None when the
    sensor (default ``plan.sensor``) has no noise or no PRNU. A small bounded cache keeps the
    last patterns."""
    sensor = sensor or plan.sensor
    if not sensor.noise or sensor.prnu <= 0:
        return None
    return _prnu_pattern(plan.seed, width, height, sensor.prnu)


def condition_sensor(plan: DatasetPlan, condition: CameraCondition) -> SensorSettings:
    """The plan's sensor with the condition's noise setting."""
    return plan.sensor if plan.sensor.noise == condition.noise else replace(plan.sensor, noise=condition.noise)


def condition_exposures(plan: DatasetPlan) -> dict[str, Exposure | None]:
    """Per condition name: its fixed exposure (one for every image), or None for auto."""
    return {c.name: fixed_exposure(plan.exposure, plan.lighting) if c.exposure_mode == "fixed" else None
            for c in plan.camera_conditions()}


def _calibrated_scales(plan: DatasetPlan, scene: SceneSpec, view: ViewSpec, level: LightLevel,
                       unit_lux: Mapping[str, float], check_lux: Mapping[str, float],
                       unit_rgb: Mapping[str, tuple] | None = None, check_rgb: Mapping[str, tuple] | None = None):
    """The mix that gives ``level`` at the probe (:func:`lightlab.lighting.conditions.level_mix`:
    each group's scale, share and colour at this level), the achieved lux (from the check
    readings) and its error in EV; CalibrationError naming the image when out of tolerance."""
    lighting = plan.lighting
    mix = level_mix(lighting, scene, level, unit_lux, check_lux, unit_rgb, check_rgb)
    try:
        err_ev = ph.check_level(level, mix.achieved_lux, lighting.tolerance_ev)
    except CalibrationError as exc:
        first = exc.problems[0]
        raise CalibrationError(Problem(
            f"{scene.unit_id} image {view.im_id}: {first.message}", where=first.where,
            expected=f"|error| <= {lighting.tolerance_ev} EV (the probe's estimated error is far smaller, so "
                     f"this is not its noise alone: raise probe.margin_sigma, or probe.tolerance_ev)",
            found=first.found)) from None
    return mix, err_ev


def condition_record(plan: DatasetPlan, scene: SceneSpec, mix, view: ViewSpec | None = None) -> dict:
    """The ``lighting_condition`` block of ``scene_light.json``: the ladder, the level's
    condition in words, the groups that are on (share of the lux at the objects, role,
    emitter type, CCT in K, area size in m, sun disc in deg), the direct-to-ambient ratio
    (stops; None without ambient or without direct light), the sun's elevation (deg) and,
    with ``view``, the sun's azimuth from the camera's viewing direction (deg, 0 = against
    the light, +-180 = from behind the camera)."""
    lights_of = {g: [light for light in scene.lights if light.group == g] for g in scene.light_groups}
    groups, sun_elev, sun_az = {}, None, None
    for g, m in mix.groups.items():
        if m.share <= 0:
            continue
        first = lights_of[g][0]
        entry = {"group": m.base_group, "share": m.share, "role": m.role, "type": m.type, "cct_k": m.cct_k}
        if getattr(first, "size_m", None) is not None:
            entry["size_m"] = list(first.size_m)
        part = getattr(first, "part", None)
        if part is not None:
            entry["part"] = part
            if part != "sky":
                entry["sun_aperture_deg"] = first.sun_aperture_deg
            if part != "sky" or sun_elev is None:
                sun_elev = first.sun_elevation_deg
                if view is not None:
                    sun_az = round(azimuth_from_camera_deg(first.sun_direction, view.R_w2c), 3)
        if m.rgb_gain is not None:
            entry["rgb_gain"] = list(m.rgb_gain)
        groups[g] = entry
    return {"ladder": plan.lighting.ladder, "level": mix.level.name, "description": mix.level.description,
            "groups": groups, "direct_to_ambient_stops": mix.direct_to_ambient_stops, "sun_elevation_deg": sun_elev,
            "sun_azimuth_from_camera_deg": sun_az}


def develop_levels(plan: DatasetPlan, scene: SceneSpec, view: ViewSpec, images: Mapping[str, np.ndarray],
                   unit_lux: Mapping[str, float], check_lux: Mapping[str, float],
                   masks_visib: Sequence[np.ndarray], exposures: Mapping[str, Exposure | None],
                   render_record: dict, probe_record: dict | None = None,
                   raw_images: Mapping[str, np.ndarray] | None = None, unit_rgb: Mapping[str, tuple] | None = None,
                   check_rgb: Mapping[str, tuple] | None = None) -> Iterator[DevelopedImage]:
    """Develop one view at every level of the plan (in ladder order), under every camera
    condition (in recipe order) within a level.

    ``images``: group -> (H, W, 3) float32 unit-scale radiance (cd/m^2); ``unit_lux`` and
    ``check_lux``: group -> calibration and independent verification probe readings (lux);
    ``masks_visib``: bool (H, W) per annotated instance (for object metering and stats);
    ``exposures``: per condition name its fixed exposure, or None for auto exposure per
    image (:func:`condition_exposures`); ``render_record``: the renderer's settings for the
    record (the view's seed is added); ``probe_record``: the probe's samples and estimated
    error (the record's ``probe`` block); ``raw_images``: the undenoised group renders, mixed
    alike into ``raw_radiance_nit``; ``unit_rgb`` / ``check_rgb``: the probe readings per
    channel (lux), needed where a level colours a group. A condition's noise is drawn from the level's own
    stream, whatever other conditions there are, so a condition's images are the same bytes
    in a run that develops it alone."""
    lighting = plan.lighting
    vis_masks = {gt_id: m for gt_id, m in enumerate(masks_visib)}
    # only the oracle meter gets the ground-truth masks: a real camera's meter never sees them
    oracle = plan.exposure.metering_region == "oracle_object_mask"
    union_mask = np.any(np.stack(masks_visib), axis=0) if masks_visib and oracle else None
    sensors = {c.name: condition_sensor(plan, c) for c in plan.camera_conditions()}
    prnu_maps = {name: sensor_prnu_map(plan, view.width, view.height, sensor) for name, sensor in sensors.items()}
    lights_of = {g: [light for light in scene.lights if light.group == g] for g in scene.light_groups}
    for li, level in enumerate(plan_levels(plan)):
        mix, gains, condition_block = None, None, None
        if level is not None:
            mix, err_ev = _calibrated_scales(plan, scene, view, level, unit_lux, check_lux, unit_rgb, check_rgb)
            scales, achieved, gains = mix.scales, mix.achieved_lux, mix.rgb_gains or None
            target_lux = level.illuminance_lux
            if lighting.level_lighting or lighting.ladder:
                condition_block = condition_record(plan, scene, mix, view)
        else:
            scales = {g: 1.0 for g in scene.light_groups}
            achieved = float(sum(check_lux.values()))
            target_lux, err_ev = None, None
        radiance = ph.mix_groups(images, scales, gains)
        groups = {g: group_record(lights, lighting.role_of(g) if lighting else None, unit_lux[g], scales[g])
                  for g, lights in lights_of.items()}
        raw = ph.mix_groups(raw_images, scales, gains) if raw_images is not None else None
        scene_stats = SceneStats(radiance, vis_masks)  # the level's conditions share the radiance's statistics
        for condition in plan.camera_conditions():
            fixed = exposures[condition.name]
            exposure = fixed if fixed is not None else auto_exposure(radiance, plan.exposure, union_mask)
            cap = capture(radiance, exposure, sensors[condition.name], level_noise_rng(view.noise_seed, li), K=view.K,
                          noise_seed=view.noise_seed, prnu_map=prnu_maps[condition.name])
            stats = image_stats(radiance, cap, vis_masks, scene_stats)
            record = light_record(
                level=level, target_lux=target_lux, achieved_lux=achieved, groups=groups,
                exposure=exposure, capture_record=cap.record(),
                optics={"glare_eta": plan.sensor.glare_eta, "glare_p": plan.sensor.glare_p,
                        "vignetting": plan.sensor.vignetting},
                tone=plan.sensor.tone, stats=stats, render=dict(render_record, seed=view.render_seed),
                key_to_ambient_stops=lighting.key_to_ambient_stops if lighting else None,
                projector_fraction=lighting.projector_fraction if lighting else None, probe=probe_record)
            if condition_block is not None:
                record["lighting_condition"] = round_floats(condition_block)
            if plan.conditions:  # declared in the recipe (a recipe without `conditions` keeps its records)
                record["condition"] = {"name": condition.name, "exposure_mode": condition.exposure_mode,
                                       "noise": condition.noise}
            yield DevelopedImage(level, condition, radiance, cap, stats, record, err_ev, raw)

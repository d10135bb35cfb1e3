"""Render one work unit: one BOP scene, all its views, all light levels.

Per view: ray-cast ground truth once, render each light group once at unit
scale, probe each group at the object, then for every level mix the groups
linearly, expose, run the sensor and write. Geometry is shared by every level,
so the levels are paired by construction.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lightlab.errors import CalibrationError, Problem
from lightlab import types as T


@dataclass
class UnitResult:
    unit_id: str
    n_views: int
    n_images: int
    timings_s: dict = field(default_factory=dict)
    achieved_error_ev: dict = field(default_factory=dict)  # level -> list of errors
    clip_frac: dict = field(default_factory=dict)
    dark_frac: dict = field(default_factory=dict)
    depth_clipped_px: int = 0


def _levels(plan: T.DatasetPlan) -> list[T.LightLevel | None]:
    return list(plan.lighting.levels) if plan.lighting is not None else [None]


def split_name(plan: T.DatasetPlan, base: str, level: T.LightLevel | None) -> str:
    return base if level is None else f"{base}_{level.name}"


def probe_seed(view: T.ViewSpec) -> int:
    """The probe's sampler seed for a view, independent of its render seed."""
    return int(np.random.SeedSequence([view.render_seed, view.im_id, 7919]).generate_state(1)[0])


def sensor_prnu_map(plan: T.DatasetPlan, width: int, height: int) -> np.ndarray | None:
    """The sensor's fixed photo-response non-uniformity pattern: a property of the
    camera, so one pattern (seeded by the recipe seed) serves every image."""
    from lightlab.camera.sensor import prnu_pattern

    if not plan.sensor.noise or plan.sensor.prnu <= 0:
        return None
    key = (plan.seed, width, height, plan.sensor.prnu)
    if key not in _PRNU_CACHE:
        rng = np.random.default_rng(np.random.SeedSequence([plan.seed % (2**63), 0x5052_4E55]))
        _PRNU_CACHE.clear()
        _PRNU_CACHE[key] = prnu_pattern((height, width, 3), plan.sensor.prnu, rng)
    return _PRNU_CACHE[key]


_PRNU_CACHE: dict = {}


def develop_levels(plan: T.DatasetPlan, scene: T.SceneSpec, view: T.ViewSpec, images: dict, unit_lux: dict,
                   check_lux: dict, masks_visib: list, fixed_exposure_value, render_record: dict):
    """For each light level: mix the unit-scale group renders, check the achieved
    illuminance, expose, run the sensor and measure. Yields
    ``(level, radiance_nit, capture, stats, scene_light_record, error_ev)``."""
    from lightlab.camera.exposure import auto_exposure
    from lightlab.camera.record import light_record
    from lightlab.camera.sensor import capture
    from lightlab.camera.stats import image_stats
    from lightlab.lighting import photometry as ph

    lighting = plan.lighting
    roles = dict(lighting.group_roles) if lighting else {}
    groups = scene.light_groups
    levels = _levels(plan)
    fixed = fixed_exposure_value
    vis_masks = {gt_id: m for gt_id, m in enumerate(masks_visib)}
    union_mask = np.any(np.stack(masks_visib), axis=0) if masks_visib else None
    for li, level in enumerate(levels):
        if level is not None:
            targets = ph.group_targets_lux(level.illuminance_lux, lighting.key_to_ambient_stops,
                                           lighting.projector_fraction, {g: roles[g] for g in groups})
            scales = ph.solve_group_scales(targets, unit_lux)
            achieved = ph.achieved_lux(scales, check_lux)
            try:
                err_ev = ph.check_level(level, achieved, lighting.tolerance_ev)
            except CalibrationError as exc:
                first = exc.problems[0]
                raise CalibrationError(Problem(
                    f"{scene.unit_id} image {view.im_id}: {first.message}", where=first.where,
                    expected=f"|error| <= {lighting.tolerance_ev} EV (raise probe.spp for a less noisy probe, "
                             f"or probe.tolerance_ev)", found=first.found)) from None
            target_lux = level.illuminance_lux
        else:
            scales = {g: 1.0 for g in groups}
            achieved = float(sum(check_lux.values()))
            target_lux, err_ev = None, None
        radiance = ph.mix_groups(images, scales)
        exposure = fixed if fixed is not None else auto_exposure(radiance, plan.exposure, union_mask)
        rng = np.random.default_rng(np.random.SeedSequence([view.noise_seed, li]))
        cap = capture(radiance, exposure, plan.sensor, rng, K=view.K, noise_seed=view.noise_seed,
                      prnu_map=sensor_prnu_map(plan, view.width, view.height))
        stats = image_stats(radiance, cap, vis_masks)
        group_record = {}
        for light in scene.lights:
            entry = group_record.setdefault(light.group, {
                "type": light.type, "role": roles.get(light.group), "probe_unit_lux": unit_lux[light.group],
                "scale": scales[light.group], "lights": []})
            entry["lights"].append({k: v for k, v in {
                "name": light.name, "type": light.type, "source": light.envmap_source or None,
                "yaw_deg": light.yaw_deg if light.type in ("envmap", "sunsky") else None,
                "position_m": list(light.position_m) if light.position_m else None,
                "cct_k": light.cct_k, "color_rgb": list(light.color_rgb)}.items() if v is not None})
        record = light_record(
            level=level, target_lux=target_lux, achieved_lux=achieved, groups=group_record,
            exposure=exposure, capture_record=cap.record(),
            optics={"glare_eta": plan.sensor.glare_eta, "glare_p": plan.sensor.glare_p,
                    "vignetting": plan.sensor.vignetting},
            tone=plan.sensor.tone, stats=stats, render=dict(render_record, seed=view.render_seed),
            key_to_ambient_stops=lighting.key_to_ambient_stops if lighting else None,
            projector_fraction=lighting.projector_fraction if lighting else None)
        yield level, radiance, cap, stats, record, err_ev


@dataclass
class ViewInputs:
    """Everything the camera and the writers need from the renderer for one view."""

    depth_png: np.ndarray
    depth_clipped_px: int
    infos: list
    masks: list
    masks_visib: list
    images: dict  # group -> (H, W, 3) float32 linear radiance at unit scale
    unit_lux: dict  # group -> calibration probe reading (lux at unit scale)
    check_lux: dict  # group -> independent verification reading


def render_view_inputs(plan: T.DatasetPlan, scene: T.SceneSpec, view: T.ViewSpec, renderer,
                       timings: dict | None = None) -> ViewInputs:
    """Ray-cast ground truth, render each light group once, probe each group (two
    independent readings per render: calibrate with one, verify with the other, so the
    achieved level is measured, not echoed). ``timings`` accumulates seconds per stage."""
    from lightlab.bop.gt_info import compute_gt_info, quantize_depth

    timings = timings if timings is not None else defaultdict(float)
    depth_scale = plan.output.depth_scale
    t = time.perf_counter()
    gt = renderer.ground_truth(view)
    depth_png, n_clipped = quantize_depth(gt.depth_z_mm, depth_scale)
    infos, masks, masks_visib = compute_gt_info(depth_png, depth_scale, view.K, gt.object_dist_3x_mm,
                                                plan.output.delta_mm)
    timings["ground_truth"] += time.perf_counter() - t
    t = time.perf_counter()
    images = {g: renderer.render_group(view, g) for g in scene.light_groups}
    timings["render"] += time.perf_counter() - t
    t = time.perf_counter()
    readings = {g: renderer.probe_group_estimates(view, g, plan.probe, scene.probe_position_m, probe_seed(view), 2)
                for g in scene.light_groups}
    timings["probe"] += time.perf_counter() - t
    return ViewInputs(depth_png, int(n_clipped), infos, masks, masks_visib, images,
                      {g: r[0] for g, r in readings.items()}, {g: r[1] for g, r in readings.items()})


def _develop_and_write(plan, scene, view, vi: ViewInputs, gt_poses, fixed, render_record, writers, result,
                       timings, on_image, n_levels) -> None:
    """Camera/sensor and writes of one view, for every level (runs on the output thread)."""
    depth_scale = plan.output.depth_scale
    t = time.perf_counter()
    developed = develop_levels(plan, scene, view, vi.images, vi.unit_lux, vi.check_lux, vi.masks_visib, fixed,
                               render_record)
    for level, radiance, cap, stats, record, err_ev in developed:
        timings["camera"] += time.perf_counter() - t
        key = level.name if level else None
        if err_ev is not None:
            result.achieved_error_ev.setdefault(key, []).append(float(err_ev))
        result.clip_frac.setdefault(key, []).append(float(stats.get("clip_frac") or 0.0))
        result.dark_frac.setdefault(key, []).append(float(stats.get("dark_frac") or 0.0))

        t = time.perf_counter()
        t_w2c_mm = np.asarray(view.t_w2c_m, float) * 1000.0
        writers[key].add_image(view.im_id, view.K, view.R_w2c, t_w2c_mm, depth_scale, gt_poses, vi.infos,
                               vi.masks, vi.masks_visib, vi.depth_png, rgb_uint8=cap.rgb8,
                               hdr_float32=radiance.astype(np.float32) if plan.output.write_exr else None,
                               light_record=record)
        timings["write"] += time.perf_counter() - t
        result.n_images += 1
        t = time.perf_counter()
    if on_image is not None:
        on_image(n_levels)


def render_unit(plan: T.DatasetPlan, scene: T.SceneSpec, out_root: Path, variant: str,
                on_image=None) -> UnitResult:
    """Render and write every image of ``scene``; returns timings and checks.

    ``on_image(n)`` is called after each view with the number of images written.
    """
    from lightlab.bop.writer import SceneWriter
    from lightlab.camera.exposure import fixed_exposure
    from lightlab.plan.geometry import pose_m2c
    from lightlab.render.scene import SceneRenderer

    timings: dict[str, float] = defaultdict(float)
    result = UnitResult(unit_id=scene.unit_id, n_views=len(scene.views), n_images=0)
    t0 = time.perf_counter()
    renderer = SceneRenderer(scene, plan.render, variant, plan.width, plan.height)
    timings["scene_build"] += time.perf_counter() - t0

    levels = _levels(plan)
    # levels after the first hard-link their (byte-identical) depth and mask files to it
    first_dir = Path(out_root) / split_name(plan, scene.split, levels[0]) / f"{scene.scene_id:06d}"
    encode_cache: dict = {}
    writers = {lv.name if lv else None: SceneWriter(out_root, split_name(plan, scene.split, lv), scene.scene_id,
                                                    geometry_from=first_dir if k > 0 else None,
                                                    coco=plan.output.write_coco, dataset_name=plan.name,
                                                    encode_cache=encode_cache)
               for k, lv in enumerate(levels)}
    lighting = plan.lighting
    fixed = fixed_exposure(plan.exposure, lighting) if plan.exposure.mode == "fixed" else None
    render_record = {"variant": variant, "spp": plan.render.spp, "max_depth": plan.render.max_depth,
                     "integrator": plan.render.integrator, "rfilter": plan.render.rfilter}
    try:
        import mitsuba
        render_record["mitsuba"] = mitsuba.__version__
    except Exception:  # pragma: no cover
        pass

    from concurrent.futures import ThreadPoolExecutor

    output_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lightlab-output")
    pending = None
    for view in scene.views:
        vi = render_view_inputs(plan, scene, view, renderer, timings)
        result.depth_clipped_px += vi.depth_clipped_px
        gt_poses = []
        for inst in scene.annotated:
            R_m2c, t_m2c_mm = pose_m2c(view.R_w2c, view.t_w2c_m, inst.R_m2w, inst.t_m2w_m)
            gt_poses.append((inst.model.obj_id, R_m2c, t_m2c_mm))

        # Develop and write this view on a helper thread while the next view renders: numpy,
        # zlib and drjit all release the GIL, so CPU-side output work hides behind mi.render.
        # One thread keeps the writes in order; every result is seeded per view, so the bytes
        # do not depend on timing.
        if pending is not None:
            pending.result()
        pending = output_pool.submit(_develop_and_write, plan, scene, view, vi, gt_poses, fixed, render_record,
                                     writers, result, timings, on_image, len(levels))
    if pending is not None:
        pending.result()
    output_pool.shutdown(wait=True)

    t = time.perf_counter()
    for w in writers.values():
        w.finish()
    timings["write"] += time.perf_counter() - t
    # the renderer's own counter isolates mi.render from our conversion work
    timings["mitsuba_render_only"] = float(renderer.timings().get("render", {}).get("seconds", 0.0))
    result.timings_s = dict(timings)
    return result

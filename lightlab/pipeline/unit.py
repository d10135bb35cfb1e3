"""Render one work unit: one BOP scene, all its views, all light levels.

Per view: ray-cast ground truth once, render each light group once at unit
scale, probe each group at the object (once per scene where the probe faces up:
:func:`probe_per_scene`), then for every level mix the groups linearly, expose,
run the sensor and write. Geometry is shared by every level,
so the levels are paired by construction.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lightlab import types as T
from lightlab.bop import layout
from lightlab.bop.gt_info import compute_gt_info, quantize_depth
from lightlab.bop.writer import SceneWriter
from lightlab.io.atomic import atomic_write_json, file_sha256, read_json
from lightlab.io.interrupt import raise_if_interrupted
from lightlab.camera.depth_sensor import depth_rng, level_depth_mm, settings_record
from lightlab.camera.develop import condition_exposures, develop_levels
from lightlab.camera.exposure import Exposure
from lightlab.plan.conditions import probe_weights
from lightlab.plan.geometry import pose_m2c
from lightlab.plan.seeding import probe_seed, scene_probe_seed
from lightlab.rendering.ir import IRRenderer, ir_scene_spec
from lightlab.rendering.probe import ViewCalibration
from lightlab.rendering.scene import SceneRenderer


STATE_DIR = ".lightlab"  # lightlab's bookkeeping at the dataset root (never beside scene folders)


def views_state_dir(out_root: Path, scene: T.SceneSpec) -> Path:
    """Where a unit in progress records its finished views (removed when the unit is done)."""
    return Path(out_root) / STATE_DIR / "views" / f"{scene.split}_{layout.scene_dir_name(scene.scene_id)}"


def _view_marker(out: "UnitOutput", view: T.ViewSpec) -> None:
    """Record a finished view: its JSON entries in every split and its files (bytes, SHA-256),
    so a killed render resumes after it instead of from the scene's first view."""
    root = Path(next(iter(out.writers.values())).root)
    files = {}
    for w in out.writers.values():
        for p in w.image_files(view.im_id):
            files[p.relative_to(root).as_posix()] = {"bytes": p.stat().st_size, "sha256": file_sha256(p)}
    entries = {split: w.image_entries(view.im_id) for split, w in out.writers.items()}
    atomic_write_json(views_state_dir(root, out.scene) / f"{layout.image_file_name(view.im_id, '')}.json",
                      {"im_id": int(view.im_id), "entries": entries, "files": files})


def _restorable_views(out_root: Path, scene: T.SceneSpec, writers: dict) -> int:
    """Give the writers back the views a killed run finished (in order, while each view's
    marker matches its files and splits) and return how many; the rest is rendered."""
    folder = views_state_dir(out_root, scene)
    restored = 0
    for view in scene.views:
        path = folder / f"{layout.image_file_name(view.im_id, '')}.json"
        try:
            rec = read_json(path) if path.is_file() else None
        except ValueError:
            rec = None
        if not rec or set(rec.get("entries", {})) != set(writers) or not all(
                (out_root / rel).is_file() and (out_root / rel).stat().st_size == f["bytes"]
                and file_sha256(out_root / rel) == f["sha256"] for rel, f in rec.get("files", {}).items()):
            break
        for split, entries in rec["entries"].items():
            writers[split].restore_image(view.im_id, entries)
        restored += 1
    return restored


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


def output_split_name(plan: T.DatasetPlan, scene: T.SceneSpec, level: T.LightLevel | None,
                      condition: T.CameraCondition) -> str:
    """The output split of ``scene`` at ``level`` under ``condition``: ``test_L3`` (one
    condition), ``test_L3auto`` (several), or ``test`` without levels."""
    return plan.output_split(scene.split, level.name if level is not None else None, condition)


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
    probe_record: dict | None = None  # the probe's samples and estimated error (scene_light "probe")
    raw_images: dict | None = None  # group -> undenoised render, when ``images`` are denoised
    unit_rgb: dict | None = None  # group -> calibration reading per channel (lux), for per-level colours
    check_rgb: dict | None = None  # group -> check reading per channel (lux)
    ir: dict | None = None  # the depth sensor's IR renders ({"left"/"right": {group: (H, W)}}), with a sensor
    exact_depth_mm: np.ndarray | None = None  # exact Z (H, W) mm, with a sensor


def level_fractions(lighting: T.LightingPlan, groups) -> dict[str, float]:
    """Each group's fraction of a light level at the probe (the same at every level of a
    brightness-only sweep; with per-level lighting, its largest share over the levels)."""
    return probe_weights(lighting, groups)


def probe_per_scene(plan: T.DatasetPlan, scene: T.SceneSpec) -> bool:
    """Whether one probe serves every view of ``scene`` (a planned unit): the disk faces up
    (``probe.normal: up``, as the ``conditions`` ladder sets it), and its position, the objects
    and the lights are the scene's, so no reading depends on the view. A disk that faces the
    camera, and a replayed BOP scene (objects and probe position per image), probe per view.

    Lights drawn per view relative to the camera (``azimuth_from_camera_deg``) only turn about
    the vertical through the probe position (their elevation and distance are the scene's), and
    the irradiance of an up-facing disk with nothing above it does not depend on the sources'
    azimuth: so such a scene keeps one probe when the objects are hidden from it
    (``probe.hide_objects``, the default); with the objects in the probe scene their shadows
    would turn with the lights, and it probes per view."""
    if plan.probe.normal != "up" or scene.view_instances is not None:
        return False
    return scene.view_lights is None or bool(plan.probe.hide_objects)


def calibrate_probe(plan: T.DatasetPlan, scene: T.SceneSpec, view: T.ViewSpec, renderer,
                    scope: str = "view") -> ViewCalibration:
    """The probe's calibration of ``view`` (``scope`` "view": seeded from the view) or of the
    whole of ``scene`` (``scope`` "scene", see :func:`probe_per_scene`: seeded from the recipe
    seed and the unit, so it is the same whichever view it is computed at)."""
    if scope == "scene":
        seed = scene_probe_seed(plan.seed, scene.split, scene.scene_id)
    else:
        seed = probe_seed(view.render_seed, view.im_id)
    lighting = plan.lighting
    weights = None if lighting is None else level_fractions(lighting, scene.light_groups)
    return renderer.calibrate_probe(view, weights, plan.probe, scene.probe_position_m, seed,
                                    lighting.tolerance_ev if lighting is not None else plan.probe.tolerance_ev,
                                    scope)


def render_view_inputs(plan: T.DatasetPlan, scene: T.SceneSpec, view: T.ViewSpec, renderer,
                       timings: dict | None = None, ir_renderer: IRRenderer | None = None,
                       calibration: ViewCalibration | None = None) -> ViewInputs:
    """Ray-cast ground truth, render each light group once, probe each group (two
    independent readings per render: calibrate with one, verify with the other, so the
    achieved level is measured, not echoed; sampled until their estimated Monte Carlo error
    is well inside the tolerance). ``timings`` accumulates seconds per stage; ``ir_renderer``
    (with a depth sensor) renders the view's IR images too; ``calibration``: the scene's probe
    (:func:`probe_per_scene`), else the view is probed."""
    timings = timings if timings is not None else defaultdict(float)
    depth_scale = plan.output.depth_scale
    t = time.perf_counter()
    gt = renderer.ground_truth(view)
    depth_png, n_clipped = quantize_depth(gt.depth_z_mm, depth_scale)
    infos, masks, masks_visib = compute_gt_info(depth_png, depth_scale, view.K, gt.object_dist_3x_mm,
                                                plan.output.delta_mm)
    timings["ground_truth"] += time.perf_counter() - t
    t = time.perf_counter()
    raw = {g: renderer.render_group(view, g) for g in scene.light_groups}
    timings["render"] += time.perf_counter() - t
    images = raw
    if renderer.denoiser.active:
        t = time.perf_counter()
        images = renderer.denoise_groups(view, raw)  # linear HDR, per group, before mixing
        timings["denoise"] += time.perf_counter() - t
    cal = calibration
    if cal is None:
        t = time.perf_counter()
        cal = calibrate_probe(plan, scene, view, renderer)
        timings["probe"] += time.perf_counter() - t
    ir = None
    if ir_renderer is not None:
        t = time.perf_counter()
        ir = ir_renderer.render_view(view, pair=plan.depth.sensor == "active_stereo")
        timings["depth_ir_render"] += time.perf_counter() - t
    return ViewInputs(depth_png, int(n_clipped), infos, masks, masks_visib, images, cal.unit_lux, cal.check_lux,
                      cal.record(), raw if images is not raw else None, cal.unit_rgb, cal.check_rgb, ir,
                      gt.depth_z_mm if ir_renderer is not None else None)


@dataclass
class UnitOutput:
    """What stays fixed while one unit's views are developed and written (output thread)."""

    plan: T.DatasetPlan
    scene: T.SceneSpec
    exposures: dict[str, Exposure | None]  # per condition: its fixed exposure, or None (auto per image)
    render_record: dict  # renderer settings for scene_light.json
    writers: dict[str, SceneWriter]  # by output split name
    result: UnitResult  # accumulates counts and per-split checks
    timings: dict[str, float]  # seconds per stage, accumulated
    on_image: Callable[[int], None] | None  # progress: called with the images written per view
    world_per_view: bool = False  # a replayed BOP scene: each view's world is its own (no cam_R_w2c written)
    depth_record: dict | None = None  # the depth sensor and its settings (scene_light.json), with a sensor


def _develop_and_write(out: UnitOutput, view: T.ViewSpec, vi: ViewInputs,
                       gt_poses: list[tuple[int, np.ndarray, np.ndarray]]) -> None:
    """Camera/sensor and writes of one view, for every level (runs on the output thread).
    ``gt_poses``: (obj_id, R_m2c, t_m2c_mm) per annotated instance in gt_id order."""
    plan, result, timings = out.plan, out.result, out.timings
    t = time.perf_counter()
    developed = develop_levels(plan, out.scene, view, vi.images, vi.unit_lux, vi.check_lux, vi.masks_visib,
                               out.exposures, out.render_record, probe_record=vi.probe_record,
                               raw_images=vi.raw_images if plan.output.write_exr else None,
                               unit_rgb=vi.unit_rgb, check_rgb=vi.check_rgb)
    n_images = 0
    level_names = [lv.name for lv in plan.lighting.levels] if plan.lighting is not None else [None]
    sensed: dict = {}  # level name -> (depth PNG, infos, record): conditions of a level share it
    for image in developed:
        timings["camera"] += time.perf_counter() - t
        depth_png, infos, light_record = vi.depth_png, vi.infos, image.light_record
        if vi.ir is not None:
            t = time.perf_counter()
            name = image.level.name if image.level is not None else None
            if name not in sensed:
                sensed[name] = _sensor_depth(out, view, vi, image.light_record, level_names.index(name))
            depth_png, infos, rec = sensed[name]
            light_record = dict(image.light_record, depth_sensor=rec)
            timings["depth_matching"] += time.perf_counter() - t
        split = output_split_name(plan, out.scene, image.level, image.condition)
        key = layout.split_type(split)  # the summary's row: L3, or L3auto with several conditions
        if image.error_ev is not None:
            result.achieved_error_ev.setdefault(key, []).append(float(image.error_ev))
        result.clip_frac.setdefault(key, []).append(float(image.stats.get("clip_frac") or 0.0))
        result.dark_frac.setdefault(key, []).append(float(image.stats.get("dark_frac") or 0.0))

        t = time.perf_counter()
        R_w2c, t_w2c_mm = (None, None) if out.world_per_view else (view.R_w2c, np.asarray(view.t_w2c_m, float) * 1e3)
        out.writers[split].add_image(
            view.im_id, view.K, R_w2c, t_w2c_mm, plan.output.depth_scale, gt_poses, infos, vi.masks,
            vi.masks_visib, depth_png, rgb_uint8=image.capture.rgb8,
            hdr_float32=image.radiance_nit.astype(np.float32) if plan.output.write_exr else None,
            light_record=light_record, depth_gt_uint16=vi.depth_png if vi.ir is not None else None,
            hdr_layers={"raw": image.raw_radiance_nit} if plan.output.write_exr and image.raw_radiance_nit is not None
            else None)
        timings["write"] += time.perf_counter() - t
        result.n_images += 1
        n_images += 1
        t = time.perf_counter()
    _view_marker(out, view)
    if out.on_image is not None:
        out.on_image(n_images)


def _sensor_depth(out: UnitOutput, view: T.ViewSpec, vi: ViewInputs, light_record: dict, level_index: int):
    """The depth sensor's PNG at one level (group scales from the level's record), the
    ``scene_gt_info`` entries with ``px_count_valid`` counted on it (bop_toolkit: object-mask
    pixels with depth > 0) and its ``scene_light.json`` record."""
    plan = out.plan
    scales = {g: float(rec["scale"]) for g, rec in light_record.get("groups", {}).items()}
    z_mm, rec = level_depth_mm(plan.depth, view.K, vi.ir, scales, vi.exact_depth_mm,
                               depth_rng(view.noise_seed, level_index))
    png, _ = quantize_depth(z_mm, plan.output.depth_scale)
    valid = png > 0
    infos = [dict(info, px_count_valid=int(np.count_nonzero(valid[m]))) for info, m in zip(vi.infos, vi.masks)]
    obj = np.any(np.stack(vi.masks), axis=0) if vi.masks else np.zeros(png.shape, bool)
    rec["object_fill_rate"] = float(np.count_nonzero(valid & obj) / max(1, np.count_nonzero(obj)))
    rec["settings"] = out.depth_record
    return png, infos, rec


def render_unit(plan: T.DatasetPlan, scene: T.SceneSpec, out_root: Path, variant: str,
                on_image=None) -> UnitResult:
    """Render and write every image of ``scene``; returns timings and checks.

    ``on_image(n)`` is called after each view with the number of images written.
    """
    timings: dict[str, float] = defaultdict(float)
    result = UnitResult(unit_id=scene.unit_id, n_views=len(scene.views), n_images=0)
    t0 = time.perf_counter()
    replayed = scene.view_instances is not None  # each view its own objects: one renderer per view
    per_view = scene.per_view  # its own objects or its own lights (azimuth_from_camera_deg): one renderer per view
    renderer = SceneRenderer(scene.view_scene(0), plan.render, variant, plan.width, plan.height)
    renderer_view = 0
    timings["scene_build"] += time.perf_counter() - t0

    splits = plan.split_names(scene.split)  # every (level, condition), in development order
    # splits after the first hard-link their (byte-identical) depth and mask files to it
    first_dir = layout.scene_dir(out_root, splits[0], scene.scene_id)
    encode_cache: dict = {}
    writers = {split: SceneWriter(out_root, split, scene.scene_id, geometry_from=first_dir if k > 0 else None,
                                  coco=plan.output.write_coco, dataset_name=plan.name, encode_cache=encode_cache)
               for k, split in enumerate(splits)}
    render_record = {"variant": variant, "spp": plan.render.spp, "max_depth": plan.render.max_depth,
                     "integrator": plan.render.integrator, "rfilter": plan.render.rfilter,
                     "mitsuba": renderer.mitsuba_version}
    if plan.render.denoise != "none":  # (absent when off: records stay as they were)
        render_record["denoise"] = renderer.denoiser.record()
    ir_renderer = None
    if plan.depth.active:
        t = time.perf_counter()
        ir_renderer = IRRenderer(scene, plan.render, renderer.variant, plan.width, plan.height, plan.depth,
                                 float(plan.K[0, 0]))
        timings["scene_build"] += time.perf_counter() - t
    out = UnitOutput(plan, scene, condition_exposures(plan), render_record, writers, result, timings, on_image,
                     depth_record=settings_record(plan.depth, ir_renderer.ratios) if ir_renderer is not None else None,
                     world_per_view=replayed)
    restored = _restorable_views(out_root, scene, writers)
    if restored:
        print(f"lightlab: {scene.unit_id}: {restored} of {len(scene.views)} views were already written; "
              "resuming after them", file=sys.stderr)
        if on_image is not None:
            on_image(restored * len(splits))

    output_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lightlab-output")
    pending = None
    render_only_s = 0.0
    aux_only_s = 0.0  # the denoiser's albedo/normal AOV renders (inside "denoise")
    ir_only_s = 0.0  # mi.render of the IR renderers replaced mid-unit (each keeps its own counter)
    scene_cal = None  # the scene's probe, where one serves every view
    if probe_per_scene(plan, scene) and restored < len(scene.views):
        # before any view turns the lights (azimuth_from_camera_deg): the renderer holds view 0's, so a
        # resumed unit calibrates in the same state as a fresh one and writes the same bytes
        t0 = time.perf_counter()
        scene_cal = calibrate_probe(plan, scene, scene.views[0], renderer, "scene")
        timings["probe"] += time.perf_counter() - t0
    for k in range(restored, len(scene.views)):
        raise_if_interrupted()  # a Ctrl-C that a library swallowed stops here
        view, vscene = scene.views[k], scene.view_scene(k)
        if per_view and k != renderer_view and not replayed and renderer.set_view_lights(vscene.lights) and (
                ir_renderer is None or ir_renderer.set_view_lights(ir_scene_spec(vscene, plan.depth).lights)):
            renderer_view = k  # only the suns turned (lights relative to the camera): no new renderer
        if per_view and k != renderer_view:
            render_only_s += float(renderer.timings().get("render", {}).get("seconds", 0.0))
            aux_only_s += float(renderer.timings().get("aux", {}).get("seconds", 0.0))
            if ir_renderer is not None:
                ir_only_s += float(ir_renderer.timings().get("render", {}).get("seconds", 0.0))
            t0 = time.perf_counter()
            # the object-free probe scenes carry over only where the lights stay (a replayed scene)
            renderer, renderer_view = SceneRenderer(vscene, plan.render, variant, plan.width, plan.height,
                                                    probe_from=renderer if scene.view_lights is None else None), k
            if ir_renderer is not None:  # the sensor's IR scene follows the view's objects and lights
                ir_renderer = IRRenderer(vscene, plan.render, renderer.variant, plan.width, plan.height, plan.depth,
                                         float(view.K[0, 0]))
            timings["scene_build"] += time.perf_counter() - t0
        vi = render_view_inputs(plan, vscene, view, renderer, timings, ir_renderer, scene_cal)
        result.depth_clipped_px += vi.depth_clipped_px
        gt_poses = []
        for inst in vscene.annotated:
            R_m2c, t_m2c_mm = pose_m2c(view.R_w2c, view.t_w2c_m, inst.R_m2w, inst.t_m2w_m)
            gt_poses.append((inst.model.obj_id, R_m2c, t_m2c_mm))

        # Develop and write this view on a helper thread while the next view renders: numpy,
        # zlib and drjit all release the GIL, so CPU-side output work hides behind mi.render.
        # One thread keeps the writes in order; every result is seeded per view, so the bytes
        # do not depend on timing.
        if pending is not None:
            pending.result()
        pending = output_pool.submit(_develop_and_write, dataclasses.replace(out, scene=vscene) if per_view else out,
                                     view, vi, gt_poses)
    if pending is not None:
        pending.result()
    output_pool.shutdown(wait=True)

    t = time.perf_counter()
    for w in writers.values():
        w.finish()
    shutil.rmtree(views_state_dir(out_root, scene), ignore_errors=True)  # the done marker takes over
    timings["write"] += time.perf_counter() - t
    # the renderer's own counter isolates mi.render from our conversion work
    timings["mitsuba_render_only"] = render_only_s + float(renderer.timings().get("render", {}).get("seconds", 0.0))
    aux_only_s += float(renderer.timings().get("aux", {}).get("seconds", 0.0))
    if aux_only_s > 0:
        timings["denoise_aux_mitsuba_render_only"] = aux_only_s
    if ir_renderer is not None:
        timings["depth_ir_mitsuba_render_only"] = ir_only_s + float(ir_renderer.timings().get("render", {})
                                                                   .get("seconds", 0.0))
    result.timings_s = dict(timings)
    return result

"""``lightlab preview``: a quick, low-spp look at a sweep before paying for it.

The first scene's first views are rendered once per light group and developed at every light
level (rows) under every camera condition (columns, grouped by view), as one labelled grid;
each tile is captioned with its achieved illuminance at the objects (lux) and clipped share
(% of pixels). Nothing is written except the PNG and the vector PDF beside it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from lightlab.camera.develop import condition_exposures, develop_levels
from lightlab.io.figures import save_png_pdf
from lightlab.pipeline.unit import render_view_inputs
from lightlab.plan.build import plan_from_file
from lightlab.plan.views import scale_view
from lightlab.rendering.backend import set_variant
from lightlab.rendering.scene import SceneRenderer
from lightlab.rendering.variants import resolve_variant
from lightlab.viz.grid import _lux_text, grid_figure


def default_preview_path(recipe_path: str | Path) -> Path:
    """``out/<recipe stem>-preview.png`` under the working directory (``out/`` is where renders go
    too, and is ignored by git), not beside the recipe or loose in the working directory."""
    return Path("out") / f"{Path(recipe_path).stem}-preview.png"


def _condition_text(c) -> str:
    """``auto exposure``, ``fixed exposure``, ``clean: auto exposure, no noise``."""
    detail = f"{c.exposure_mode} exposure" + ("" if c.noise else ", no noise")
    return detail if c.name == c.exposure_mode and c.noise else f"{c.name}: {detail}"


def preview(recipe_path: str, out_png: str | None = None, views: int = 3, spp: int = 8, width: int = 256,
            overrides: dict | None = None, allow_external_paths: bool = False) -> Path:
    """Write :func:`preview_figure` as PNG (``out_png``, default :func:`default_preview_path`)
    and the vector PDF beside it; returns the PNG path."""
    fig, dpi = preview_figure(recipe_path, views, spp, width, overrides, allow_external_paths)
    out = Path(out_png) if out_png else default_preview_path(recipe_path)
    return save_png_pdf(fig, out, dpi=dpi)[0]


def preview_figure(recipe_path: str, views: int = 3, spp: int = 8, width: int = 256,
                   overrides: dict | None = None, allow_external_paths: bool = False):
    """Render ``views`` views of the first scene at ``spp`` samples per pixel and ``width`` px and
    lay them out as a grid (rows: levels; columns: camera conditions, grouped by view); returns
    ``(fig, dpi)`` as :func:`lightlab.viz.grid.grid_figure`."""
    plan = plan_from_file(recipe_path, dict(overrides or {}, **{"render.spp": spp}), allow_external_paths)
    scene = plan.scenes[0]
    if scene.view_instances is not None:  # a replayed BOP scene: each image its own objects; show the first
        scene, views = scene.view_scene(0), 1
    vs = [scale_view(v, width) for v in scene.views[:views]]
    view_lights = scene.view_lights[:views] if scene.view_lights is not None else None  # suns relative to the camera
    scene = dataclasses.replace(scene, views=tuple(vs), view_lights=view_lights)
    w, h = vs[0].width, vs[0].height
    plan = dataclasses.replace(plan, width=w, height=h, K=vs[0].K, scenes=(scene,),
                               probe=dataclasses.replace(plan.probe, spp=min(plan.probe.spp, 256)))
    choice = resolve_variant(plan.render.variant, recipe_file=plan.recipe_path)
    set_variant(choice.variant)
    renderer = SceneRenderer(scene, plan.render, choice.variant, w, h)
    exposures = condition_exposures(plan)
    # a preview must show the sweep even where its low-spp probe is noisy: widen the tolerance
    loose = dataclasses.replace(plan, lighting=dataclasses.replace(plan.lighting, tolerance_ev=10.0)) \
        if plan.lighting else plan
    conditions = plan.camera_conditions()
    levels = [lv.name for lv in plan.lighting.levels] if plan.lighting else [None]
    nominal = {lv.name: lv.illuminance_lux for lv in plan.lighting.levels} if plan.lighting else {}
    tiles, captions = {}, {}
    for v, view in enumerate(vs):
        vscene = scene.view_scene(v)
        if vscene is not scene and not renderer.set_view_lights(vscene.lights):
            renderer = SceneRenderer(vscene, plan.render, choice.variant, w, h)
        vi = render_view_inputs(loose, vscene, view, renderer)  # loose: the probe needs no extra rounds
        for image in develop_levels(loose, vscene, view, vi.images, vi.unit_lux, vi.check_lux, vi.masks_visib,
                                    exposures, {}, unit_rgb=vi.unit_rgb, check_rgb=vi.check_rgb):
            r = levels.index(image.level.name if image.level else None)
            c = v * len(conditions) + [cond.name for cond in conditions].index(image.condition.name)
            tiles[(r, c)] = image.capture.rgb8
            captions[(r, c)] = (f"{_lux_text(image.light_record['achieved_illuminance_lux'])}, "
                                f"clip {100 * (image.stats.get('clip_frac') or 0):.0f} %")
    row_labels = [f"{name}\n{_lux_text(nominal[name])}" if name else "no levels" for name in levels]
    col_labels = [(f"view {v}\n" if len(vs) > 1 else "") + _condition_text(c) for v in range(len(vs)) for c in conditions]
    return grid_figure(tiles, row_labels, col_labels, captions, corner=f"scene {scene.scene_id}")

"""A model of what a plan costs to render, so that ``lightlab check`` prices a run without
rendering anything (``--calibrate`` renders a calibration view instead, and caches what it
measured).

Per view, on one worker:

    seconds = fixed_s + sample_s x groups x width x height x spp + develop_s_per_px x width x height x images

- ``fixed_s``: what does not grow with spp (ground truth, the calibration probe, conversions)
  for one view, s;
- ``sample_s``: one pixel-sample of one light group's render (``mi.render`` and the film), s;
- ``develop_s_per_px``: developing one pixel of one output image (every level x camera
  condition: mixing, exposure, sensor, encoding), s;
- ``png_bytes_per_px``: bytes of one RGB PNG per pixel (the disk estimate).

The constants come from, in this order: the newest ``--calibrate`` of the same recipe on this
machine (same variant, CPU count, architecture and Mitsuba version), else the newest
``--calibrate`` of any recipe on this machine, else built-in constants measured on a 2-core
machine (:data:`BUILTIN`). The cache is ``calibration/render_cost.json`` in the user's private
cache (:mod:`lightlab.io.cache`).
"""

from __future__ import annotations

import json
import logging
import os
import platform
import time
from dataclasses import asdict, dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from lightlab import types as T
from lightlab.io.atomic import atomic_write_text, read_json
from lightlab.io.cache import UnsafeCacheError, check_private_file, private_cache_dir
from lightlab.plan.depth_frame import ir_frame

log = logging.getLogger(__name__)
CACHE_KIND = "calibration"
CACHE_FILE = "render_cost.json"


@dataclass(frozen=True)
class CostConstants:
    """The constants of the cost model (see the module docstring), and where they come from."""

    fixed_s: float
    sample_s: float
    develop_s_per_px: float
    png_bytes_per_px: float
    source: str = "built-in"


# Built-in constants, from the quiet-machine figures of docs/performance.md (2-core Xeon VM,
# llvm_ad_rgb, quick start at 320x240, 32 spp, 2 light groups): the group renders 1.68 s per view
# (3.4e-7 s per group-pixel-sample); camera 0.21 s and writes 0.13 s per view of 10 images
# (4.4e-7 s per pixel and image). fixed_s 0.3 s per view (probe, ground truth, scene build): what
# is left of the quick start's 16 s `make quickstart` (6 views, with validate and the contact
# sheet), and it prices recipes/study_dataset.yaml (672 views at 256x192, 8 spp; its comment:
# 572 s of CPU, ~5 min on 2 free cores) at 7.6 min. PNG bytes per pixel measured by
# `check --calibrate` of the quick start (1.53). scalar_rgb traces one ray at a time: about
# 1e6 pixel-samples/s was measured there (lightlab/pipeline/estimate.py), ~3x the LLVM cost per
# sample; its fixed cost is the LLVM one scaled by that ratio (not measured).
BUILTIN = {
    "llvm": CostConstants(fixed_s=0.3, sample_s=3.4e-7, develop_s_per_px=4.4e-7, png_bytes_per_px=1.53,
                          source="built-in constants (llvm variants, a quiet 2-core machine)"),
    "scalar": CostConstants(fixed_s=0.9, sample_s=1.0e-6, develop_s_per_px=4.4e-7, png_bytes_per_px=1.53,
                            source="built-in constants (scalar_rgb, a quiet 2-core machine)"),
}


def machine_key(variant: str) -> str:
    """What makes two calibrations comparable: the variant, this machine's CPUs and architecture,
    and the Mitsuba version."""
    try:
        mitsuba = version("mitsuba")
    except PackageNotFoundError:  # no metadata (a source build): the key says so
        mitsuba = "unknown"
    return f"{variant}|{os.cpu_count()} CPUs|{platform.machine()}|mitsuba {mitsuba}"


def recipe_key(plan: T.DatasetPlan) -> str:
    """A calibration's recipe: its resolved path (the model rescales any override of size or spp)."""
    return str(Path(plan.recipe_path).resolve()) if plan.recipe_path else "<no recipe file>"


def _cache_path() -> Path:
    return private_cache_dir(CACHE_KIND) / CACHE_FILE


def _read_cache() -> dict:
    try:
        path = _cache_path()
        if not path.is_file():
            return {}
        check_private_file(path)
        data = read_json(path)
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError, UnsafeCacheError) as exc:  # a cache is only a shortcut
        log.debug("render cost cache not used: %s", exc)
        return {}


def save_constants(variant: str, plan: T.DatasetPlan, constants: CostConstants) -> None:
    """Cache ``constants`` (measured by a calibration render of ``plan``) for this machine."""
    data = _read_cache()
    entries = data.setdefault(machine_key(variant), {})
    rec = asdict(constants)
    rec.pop("source")
    rec["measured_unix_s"] = time.time()
    entries[recipe_key(plan)] = rec
    try:
        atomic_write_text(_cache_path(), json.dumps(data, indent=1, sort_keys=True))
    except (OSError, UnsafeCacheError) as exc:  # a read-only or unsafe cache must not break check
        log.debug("could not write the render cost cache: %s", exc)


def _from_record(rec: dict, source: str) -> CostConstants | None:
    try:
        vals = [float(rec[k]) for k in ("fixed_s", "sample_s", "develop_s_per_px", "png_bytes_per_px")]
    except (KeyError, TypeError, ValueError):
        return None
    if not all(v >= 0 and v == v and v != float("inf") for v in vals):
        return None
    return CostConstants(*vals, source=source)


def load_constants(variant: str, plan: T.DatasetPlan) -> CostConstants:
    """The constants for ``plan`` on this machine: its own cached calibration, else the newest
    cached one of this machine, else the built-in ones of the variant's family."""
    entries = _read_cache().get(machine_key(variant), {})
    if isinstance(entries, dict):
        own = entries.get(recipe_key(plan))
        if isinstance(own, dict):
            got = _from_record(own, f"this recipe's calibration on this machine "
                                    f"({time.strftime('%Y-%m-%d', time.localtime(own.get('measured_unix_s', 0)))})")
            if got is not None:
                return got
        newest_first = sorted(((k, r) for k, r in entries.items() if isinstance(r, dict)),
                              key=lambda kv: -float(kv[1].get("measured_unix_s", 0) or 0))
        for name, rec in newest_first:
            got = _from_record(rec, f"the calibration of {Path(name).name} on this machine")
            if got is not None:
                return got
    return BUILTIN["scalar" if variant.startswith("scalar") else "llvm"]


#: Seconds per pixel and level of the depth sensor's matching (SGBM + left-right check + sub-pixel fit
#: + IR noise): ~0.65 s per 640 x 480 pair on the dev machine's loaded cores (docs/sensor-depth.md).
DEPTH_MATCH_S_PER_PX = 0.65 / (640 * 480)


def view_cost_s(plan: T.DatasetPlan, constants: CostConstants) -> float:
    """Seconds to render, develop and write one view of ``plan`` on one worker."""
    groups = len(plan.scenes[0].light_groups) if plan.units else 1
    px = plan.width * plan.height
    n_levels = len(plan.lighting.levels) if plan.lighting else 1
    images = n_levels * len(plan.camera_conditions())
    depth_s = 0.0
    if plan.depth.active:  # the sensor's IR renders (every group + its emitter, per IR camera) and its matching
        cameras = 2 if plan.depth.sensor == "active_stereo" else 1
        # over the IR frame: active stereo's is wider on the left by the band it takes off the colour frame
        ir_px = (plan.width + ir_frame(plan.K, plan.width, plan.depth).extra_left_px) * plan.height
        depth_s = (constants.sample_s * cameras * (groups + 1) * ir_px * plan.depth.ir_spp
                   + DEPTH_MATCH_S_PER_PX * ir_px * n_levels)
    return (constants.fixed_s + constants.sample_s * groups * px * plan.render.spp
            + constants.develop_s_per_px * px * images + depth_s)


def image_bytes(plan: T.DatasetPlan, constants: CostConstants) -> int:
    """Bytes of one RGB image of ``plan`` on disk."""
    return int(constants.png_bytes_per_px * plan.width * plan.height)

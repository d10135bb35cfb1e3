"""The depth sensor of one light level: mix the IR renders with the level's group scales and
run the configured sensor (:mod:`lightlab.camera.depth_stereo`, :mod:`lightlab.camera.depth_tof`).

``ir``: ``{"left": {group: (H, W') radiance}, "right": {...}, "extra_left_px": n}`` from the
IR renderer, with the emitter's render under :data:`EMITTER`; each group's image is its
in-band radiance at unit scale, so the level's RGB scale of that group gives the level's NIR
(the same linear mixing as the colour image). The IR frame is ``n`` columns wider than the
colour frame on the left (:mod:`lightlab.plan.depth_frame`; absent: 0). The result is Z in
mm on the colour frame (0 = invalid) and its ``scene_light.json`` record.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from lightlab.camera.depth_stereo import stereo_depth_mm
from lightlab.camera.depth_tof import tof_depth_mm
from lightlab.lighting.nir import IR_EMITTER_KEY
from lightlab.plan.depth_frame import ir_frame
from lightlab.types import DepthSensorSettings

EMITTER = IR_EMITTER_KEY  # the emitter's render among a view's IR renders


def depth_rng(noise_seed: int, level_index: int) -> np.random.Generator:
    """The depth sensor's own stream for one view and level (independent of the RGB noise)."""
    return np.random.default_rng(np.random.SeedSequence([int(noise_seed), int(level_index), 0x24D]))


def mix_ambient(images: Mapping[str, np.ndarray], scales: Mapping[str, float], shape) -> np.ndarray:
    """Sum of ``scales[g] * images[g]`` over the light groups (the emitter excluded)."""
    out = np.zeros(shape, np.float64)
    for g, img in images.items():
        if g != EMITTER:
            out += float(scales.get(g, 0.0)) * img
    return out


def level_depth_mm(depth: DepthSensorSettings, K: np.ndarray, ir: Mapping[str, Mapping[str, np.ndarray]],
                   scales: Mapping[str, float], exact_depth_mm: np.ndarray,
                   rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    """The sensor's depth (H, W) mm at one level on the colour frame of ``K`` (the shape of
    ``exact_depth_mm``) and its record (``sensor``, ``fill_rate``, ``ambient_to_pattern``, the
    sensor's own counts; active stereo: ``ir_frame``, where its left band lies)."""
    f_px = float(K[0, 0])
    shape = np.shape(exact_depth_mm)
    left = ir["left"]
    extra = int(ir.get("extra_left_px", 0))
    ir_shape = np.shape(left[EMITTER])
    if ir_shape != (shape[0], shape[1] + extra):
        raise ValueError(f"IR renders {ir_shape} do not hold the colour frame {shape} with {extra} columns "
                         "on the left")
    amb_left = mix_ambient(left, scales, ir_shape)
    if depth.sensor == "active_stereo":
        right = ir["right"]
        z, rec = stereo_depth_mm(amb_left, mix_ambient(right, scales, ir_shape), left[EMITTER], right[EMITTER],
                                 f_px, depth, rng, extra)
        # the record says where the band lies for the columns these renders hold
        rec["ir_frame"] = dataclasses.replace(ir_frame(K, shape[1], depth), extra_left_px=extra).record()
    elif depth.sensor == "tof":
        z, rec = tof_depth_mm(exact_depth_mm, left[EMITTER], amb_left, depth, rng)
    else:
        raise ValueError(f"no sensor model for {depth.sensor!r}")
    exact = np.asarray(exact_depth_mm, np.float64)
    both = (z > 0) & (exact > 0)
    rec = {"sensor": depth.sensor, **rec,
           "median_abs_error_mm": float(np.median(np.abs(z[both] - exact[both]))) if both.any() else None}
    return z, rec


def settings_record(depth: DepthSensorSettings, nir_ratios: Mapping[str, float]) -> dict:
    """The sensor and its settings for ``scene_light.json`` (``nir_w_m2_per_lux`` per group)."""
    rec = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(depth).items()}
    rec["sources"] = dict(depth.sources)
    rec["nir_albedo"] = dict(depth.nir_albedo)
    rec["nir_w_m2_per_lux"] = {g: float(r) for g, r in nir_ratios.items()}
    return rec

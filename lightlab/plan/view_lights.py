"""Lights whose azimuth is drawn per view, relative to the camera (``azimuth_from_camera_deg``).

A light with ``azimuth_from_camera_deg: [lo, hi]`` (a sun, say) takes, in each view, the azimuth
of that view's viewing direction plus an offset drawn uniformly in [lo, hi] deg: 0 puts the light
straight ahead of the camera (against the light), 180 behind it. Everything else about the light
(its elevation, distance, colour, yaw) is drawn once per scene, as for any light, and a light
that follows it (``direction_of``) follows its per-view direction.

The offsets are drawn from the scene's generator after every other draw of the scene, one per
view and per such recipe light, so a recipe without the option plans exactly as before, and a
derived group of a level (``sun@L5``) gets the same offset as the light it derives from: the
levels stay paired (only the light's azimuth differs from view to view, never the scene).

Cost: the renderer of such a scene is rebuilt per view (``SceneSpec.view_lights``), which is a
scene build (~0.1 s) per view, not a render.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from lightlab.plan.seeding import draw_uniform

if TYPE_CHECKING:  # typing only
    from lightlab import types as T
    from lightlab.recipe.schema import Recipe


def relative_lights(recipe: Recipe) -> list[tuple[str, int, tuple[float, float]]]:
    """(recipe group, light index, offset range in deg) of every light drawn relative to the
    camera, in the recipe's order."""
    return [(gname, i, tuple(lc.azimuth_from_camera_deg))
            for gname, group in recipe.lighting.groups.items()
            for i, lc in enumerate(group.lights) if lc.azimuth_from_camera_deg is not None]


def viewing_azimuth_deg(R_w2c: np.ndarray) -> float:
    """Azimuth (deg, from world +X towards +Y) of the camera's optical axis projected on the
    table plane (world z up). A camera looking straight down has none: its image +y axis
    (down in the image) points back towards the camera's side, so -y is used instead."""
    R = np.asarray(R_w2c, dtype=np.float64).reshape(3, 3)
    fwd = R.T @ np.array([0.0, 0.0, 1.0])
    if math.hypot(fwd[0], fwd[1]) < 1e-6:
        fwd = R.T @ np.array([0.0, -1.0, 0.0])
    return math.degrees(math.atan2(fwd[1], fwd[0]))


def draw_view_offsets(recipe: Recipe, views, rng: np.random.Generator) -> list[dict[tuple[str, int], float]]:
    """Per view, {(group, light index): offset in deg} for the relative lights, drawn from
    ``rng`` (view by view, light by light). Empty dicts when the recipe has none (no draw)."""
    rel = relative_lights(recipe)
    if not rel:
        return [{} for _ in views]
    return [{(g, i): draw_uniform(rng, lo_hi) for g, i, lo_hi in rel} for _ in views]


def view_lights(recipe: Recipe, views, offsets: list[dict[tuple[str, int], float]],
                build: Callable[[dict[tuple[str, int], float]], tuple[T.LightSpec, ...]]
                ) -> tuple[tuple[T.LightSpec, ...], ...] | None:
    """Each view's lights, or None when no light is relative to the camera. ``build(azimuth_of)``
    draws the scene's lights again from the same generator state, with the given azimuths (deg,
    world) for the relative lights."""
    if not relative_lights(recipe):
        return None
    out = []
    for view, off in zip(views, offsets):
        az = viewing_azimuth_deg(view.R_w2c)
        out.append(build({key: (az + d) % 360.0 for key, d in off.items()}))
    return tuple(out)


def azimuth_from_camera_deg(towards: np.ndarray, R_w2c: np.ndarray) -> float:
    """The azimuth (deg, in (-180, 180]) of direction ``towards`` (world, from the objects to the
    light) relative to the camera's viewing direction: 0 = ahead of the camera (against the light)."""
    t = np.asarray(towards, dtype=np.float64)
    d = math.degrees(math.atan2(t[1], t[0])) - viewing_azimuth_deg(R_w2c)
    d = (d + 180.0) % 360.0 - 180.0
    return 180.0 if d == -180.0 else d

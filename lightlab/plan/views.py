"""Camera view and light position sampling on a spherical shell (pure numpy).

A direction is given by its azimuth (deg, from world +X towards +Y, i.e.
counter-clockwise seen from above) and elevation (deg above the table plane:
0 = horizontal, 90 = straight down onto the target, negative = from below).
Sampling is uniform in azimuth and uniform in sin(elevation), which is
area-uniform over the spherical band, and uniform in distance (not in
distance^3): near and far views are equally frequent, which keeps the spread of
object sizes in the image even instead of favouring small, distant objects.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lightlab.errors import LightlabError
from lightlab.plan.geometry import look_at_w2c, project_points
from lightlab.types import ViewSpec


def _range(value, name: str, lo: float | None = None, hi: float | None = None,
           positive: bool = False) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise LightlabError(f"{name} must be a (min, max) pair", where=name,
                            expected="two numbers [min, max]", found=repr(value))
    bounds = ""
    if lo is not None:
        bounds = f" within [{lo:g}, {hi:g}]"
    if positive:
        bounds = " with min > 0"
    expected = f"finite [min, max] with min <= max{bounds}"
    ok = math.isfinite(a) and math.isfinite(b) and a <= b
    if ok and lo is not None:
        ok = lo <= a and b <= hi
    if ok and positive:
        ok = a > 0.0
    if not ok:
        raise LightlabError(f"invalid range for {name}", where=name, expected=expected,
                            found=repr(list(value)))
    return a, b


def _target(target_m) -> np.ndarray:
    arr = np.asarray(target_m, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise LightlabError("target must be a finite 3D point", where="target_m",
                            expected="[x, y, z] (m)", found=repr(target_m))
    return arr


def shell_direction(elevation_deg: float, azimuth_deg: float) -> np.ndarray:
    """Unit vector (world) pointing from the target towards a point at the given
    elevation and azimuth (deg)."""
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _sample_shell(rng: np.random.Generator, dist: tuple[float, float],
                  elev: tuple[float, float], azim: tuple[float, float]
                  ) -> tuple[float, float, float]:
    az = float(rng.uniform(azim[0], azim[1]))
    s = float(rng.uniform(math.sin(math.radians(elev[0])), math.sin(math.radians(elev[1]))))
    el = math.degrees(math.asin(min(1.0, max(-1.0, s))))
    d = float(rng.uniform(dist[0], dist[1]))
    return d, el, az


def sample_views(n_views: int, target_m, rng: np.random.Generator,
                 distance_m=(0.5, 1.0), elevation_deg=(20.0, 70.0),
                 azimuth_deg=(0.0, 360.0), roll_deg=(0.0, 0.0),
                 look_at_jitter_m: float = 0.0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, dict]]:
    """Sample ``n_views`` cameras on a shell around ``target_m`` (world, m).

    Per view, in this order from ``rng``: azimuth uniform in ``azimuth_deg``,
    sin(elevation) uniform over ``elevation_deg`` (deg above the table),
    distance uniform in ``distance_m``, roll uniform in ``roll_deg`` (see
    :func:`look_at_w2c`), and a look-at offset uniform in a ball of radius
    ``look_at_jitter_m`` (the eye stays on the shell around ``target_m``; the
    camera looks at ``target_m + offset``). The draws per view are fixed, so the
    first k views do not depend on ``n_views`` or on the jitter radius.

    Returns ``[(R_w2c, t_w2c_m, eye_m, params), ...]`` with ``params`` holding
    ``distance_m``, ``elevation_deg``, ``azimuth_deg``, ``roll_deg`` and
    ``look_at_m`` as plain floats (for the record).
    """
    if isinstance(n_views, bool) or not isinstance(n_views, (int, np.integer)) or n_views < 0:
        raise LightlabError("n_views must be a non-negative integer", where="n_views",
                            expected="integer >= 0", found=repr(n_views))
    target = _target(target_m)
    dist = _range(distance_m, "distance_m", positive=True)
    elev = _range(elevation_deg, "elevation_deg", -90.0, 90.0)
    azim = _range(azimuth_deg, "azimuth_deg")
    roll = _range(roll_deg, "roll_deg")
    jitter = float(look_at_jitter_m)
    if not (math.isfinite(jitter) and jitter >= 0.0):
        raise LightlabError("look-at jitter must be >= 0", where="look_at_jitter_m",
                            expected="finite number >= 0 (m)", found=repr(look_at_jitter_m))
    if jitter >= dist[0]:
        raise LightlabError("look-at jitter must be smaller than the closest camera distance",
                            where="look_at_jitter_m", expected=f"< {dist[0]} m (distance_m min)",
                            found=repr(look_at_jitter_m))

    views = []
    for _ in range(n_views):
        d, el, az = _sample_shell(rng, dist, elev, azim)
        r = float(rng.uniform(roll[0], roll[1]))
        direction = rng.normal(size=3)
        radius = jitter * float(rng.uniform()) ** (1.0 / 3.0)
        norm = np.linalg.norm(direction)
        offset = direction / norm * radius if norm > 0 else np.zeros(3)
        eye = target + d * shell_direction(el, az)
        look_at = target + offset
        R, t = look_at_w2c(eye, look_at, roll_deg=r)
        params = {"distance_m": d, "elevation_deg": el, "azimuth_deg": az, "roll_deg": r,
                  "look_at_m": [float(x) for x in look_at]}
        views.append((R, t, eye, params))
    return views


def light_position(target_m, rng: np.random.Generator, distance_m, elevation_deg,
                   azimuth_deg=(0.0, 360.0)) -> np.ndarray:
    """A light position (world, m) on a shell around ``target_m``: azimuth uniform,
    sin(elevation) uniform, distance uniform in the given (min, max) ranges, drawn
    from ``rng`` in that order (same maths as :func:`sample_views`)."""
    target = _target(target_m)
    dist = _range(distance_m, "distance_m", positive=True)
    elev = _range(elevation_deg, "elevation_deg", -90.0, 90.0)
    azim = _range(azimuth_deg, "azimuth_deg")
    d, el, az = _sample_shell(rng, dist, elev, azim)
    return target + d * shell_direction(el, az)


def fraction_in_view(K, width: int, height: int, R_w2c, t_w2c_m, points_world) -> float:
    """Fraction of ``points_world`` (N, 3; m) in front of the camera whose projection
    falls inside the image, i.e. within ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` px
    (the outer edges of the pixels under the pixel-centre convention)."""
    pts = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
    if len(pts) == 0:
        return 0.0
    uv = project_points(K, R_w2c, t_w2c_m, pts)
    inside = ((uv[:, 0] >= -0.5) & (uv[:, 0] <= width - 0.5)
              & (uv[:, 1] >= -0.5) & (uv[:, 1] <= height - 0.5))  # NaN rows compare False
    return float(inside.mean())


def views_cover_objects(K, width: int, height: int, R_w2c, t_w2c_m, points_world,
                        min_fraction: float) -> bool:
    """True when at least ``min_fraction`` (0..1) of ``points_world`` project inside the
    image (see :func:`fraction_in_view`); callers resample views that fail."""
    if not (0.0 <= float(min_fraction) <= 1.0):
        raise LightlabError("min_fraction must be in [0, 1]", where="min_fraction",
                            expected="0 <= min_fraction <= 1", found=repr(min_fraction))
    return fraction_in_view(K, width, height, R_w2c, t_w2c_m, points_world) >= float(min_fraction)


def scale_view(view: ViewSpec, width: int) -> ViewSpec:
    """The same view at another resolution (OpenCV pixel centres: u' = s(u + 0.5) - 0.5)."""
    s = width / view.width
    height = max(8, int(round(view.height * s)))
    K = view.K.astype(float).copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] = s * (K[0, 2] + 0.5) - 0.5
    K[1, 2] = s * (K[1, 2] + 0.5) - 0.5
    return dataclasses.replace(view, K=K, width=width, height=height)

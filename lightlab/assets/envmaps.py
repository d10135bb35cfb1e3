"""Built-in HDR environment maps: where they are, what they measure, and the
lat-long geometry shared by the map generator (``tools/build_assets.py``).

Map convention (Mitsuba ``envmap``, see ``lighting-and-sensor.md`` section 9):
pixel (row i, column j) of an H x W map has u = (j + 0.5) / W, v = (i + 0.5) / H;
the map-frame direction is d = (sin v' sin u', cos v', -sin v' cos u') with
u' = 2 pi u, v' = pi v (top row = +Y, centre column = +Z). lightlab renders with
``to_world = rotZ(yaw) @ rotX(90 deg)``, which sends that to the Z-up world
direction ``(sin v' sin u', sin v' cos u', cos v')``: the top row is +Z (zenith),
u = 0 is world +Y, u = 0.25 is +X and the centre column is -Y (at yaw 0).

Pixel values are linear Rec.709 RGB in cd/m^2 (Y = 1 <=> 1 nit).
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

import numpy as np

from lightlab.errors import LightlabError
from lightlab.io.atomic import read_json
from lightlab.lighting.photometry import LUMINANCE_WEIGHTS as LUMINANCE_WEIGHTS_709
from lightlab.lighting.photometry import luminance_nit as _luminance_nit


def scenes_root() -> Path:
    """The ``scenes/`` folder: ``$LIGHTLAB_SCENES`` if set, else the one beside the package."""
    env = os.environ.get("LIGHTLAB_SCENES")
    if env:
        return Path(env).expanduser().resolve()
    return Path(__file__).resolve().parents[2] / "scenes"


def latlong_angles(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre angles of an H x W lat-long map: ``theta`` (H,), the zenith angle
    in radians (0 at the top row), and ``phi`` (W,) = 2 pi u in radians."""
    theta = (np.arange(height) + 0.5) * (np.pi / height)
    phi = (np.arange(width) + 0.5) * (2.0 * np.pi / width)
    return theta, phi


def directions_zup(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Z-up world unit directions (..., 3) for map angles (zenith ``theta``, ``phi`` = 2 pi u)
    at yaw 0, i.e. after ``rotX(90 deg)``: phi = 0 is +Y, phi = pi/2 is +X."""
    theta, phi = np.broadcast_arrays(theta, phi)
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), st * np.cos(phi), np.cos(theta)], axis=-1)


def map_directions_zup(height: int, width: int) -> np.ndarray:
    """(H, W, 3) Z-up world direction of every pixel centre (yaw 0)."""
    theta, phi = latlong_angles(height, width)
    return directions_zup(theta[:, None], phi[None, :])


def zup_to_map_uv(direction: np.ndarray) -> tuple[float, float]:
    """Map coordinates (u, v) in [0, 1) of a Z-up world direction at yaw 0."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    u = (np.arctan2(d[0], d[1]) / (2.0 * np.pi)) % 1.0
    v = np.arccos(np.clip(d[2], -1.0, 1.0)) / np.pi
    return float(u), float(v)


def pixel_solid_angles_sr(height: int, width: int) -> np.ndarray:
    """(H, 1) exact solid angle of each pixel of a row (sr); they sum to 4 pi."""
    edges = np.arange(height + 1) * (np.pi / height)
    band = np.cos(edges[:-1]) - np.cos(edges[1:])
    return (band * (2.0 * np.pi / width))[:, None]


def luminance_nit(rgb: np.ndarray) -> np.ndarray:
    """Luminance Y (cd/m^2) of linear Rec.709 RGB (..., 3), computed in float64 (map
    statistics sum millions of pixels)."""
    return _luminance_nit(np.asarray(rgb, dtype=np.float64))


def illuminance_lux(rgb: np.ndarray, normal_zup=(0.0, 0.0, 1.0)) -> float:
    """Illuminance (lux) on a small open plane with unit ``normal_zup`` (world, yaw 0)
    lit by the whole map: E = sum Y max(0, n.d) dOmega, exact per-pixel solid angles."""
    h, w = rgb.shape[:2]
    n = np.asarray(normal_zup, dtype=float)
    n = n / np.linalg.norm(n)
    cosine = np.clip(map_directions_zup(h, w) @ n, 0.0, None)
    return float(np.sum(luminance_nit(rgb) * cosine * pixel_solid_angles_sr(h, w)))


def weighted_percentiles(values: np.ndarray, weights: np.ndarray, q: list[float]) -> list[float]:
    """Percentiles (q in 0..100) of ``values`` where each value counts with ``weights``."""
    order = np.argsort(values, kind="stable")
    v = values[order]
    cw = np.cumsum(weights[order])
    cw = cw / cw[-1]
    return [float(v[min(np.searchsorted(cw, qq / 100.0), len(v) - 1)]) for qq in q]


def envmap_stats(rgb: np.ndarray) -> dict:
    """Measured statistics of a lat-long map (all luminances in cd/m^2).

    - ``p1/p50/p99/p99_99/max_nit``: percentiles weighted by solid angle (each
      direction of the sphere counts equally; lat-long over-samples the poles);
    - ``pixel_percentiles_nit``: the same over plain pixel counts;
    - ``dr_stops`` = log2(max / p1) and ``max_over_p50_stops``;
    - ``illuminance_lux``: on planes facing +Z (up), -Z and the four horizontals.
    """
    h, w = rgb.shape[:2]
    y = luminance_nit(rgb).ravel()
    sa = np.broadcast_to(pixel_solid_angles_sr(h, w), (h, w)).ravel()
    q = [1.0, 50.0, 99.0, 99.99]
    p1, p50, p99, p9999 = weighted_percentiles(y, sa, q)
    px = np.percentile(y, q)
    ymax = float(y.max())
    normals = {"up": (0, 0, 1), "down": (0, 0, -1), "+x": (1, 0, 0), "-x": (-1, 0, 0),
               "+y": (0, 1, 0), "-y": (0, -1, 0)}
    return {
        "height": int(h),
        "width": int(w),
        "min_nit": float(y.min()),
        "p1_nit": p1,
        "p50_nit": p50,
        "p99_nit": p99,
        "p99_99_nit": p9999,
        "max_nit": ymax,
        "pixel_percentiles_nit": {"p1": float(px[0]), "p50": float(px[1]), "p99": float(px[2]),
                                  "p99_99": float(px[3])},
        "dr_stops": float(np.log2(ymax / max(p1, 1e-30))),
        "max_over_p50_stops": float(np.log2(ymax / max(p50, 1e-30))),
        "illuminance_lux": {k: illuminance_lux(rgb, n) for k, n in normals.items()},
        "negative_pixels": int(np.count_nonzero(np.asarray(rgb) < 0)),
    }


def builtin_envmap_names() -> list[str]:
    """Names of the built-in maps (``scenes/envmaps/<name>.exr`` with a JSON sidecar)."""
    folder = scenes_root() / "envmaps"
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.exr") if (folder / f"{p.stem}.json").is_file())


def _unknown(name: str) -> LightlabError:
    names = builtin_envmap_names()
    close = difflib.get_close_matches(str(name), names, n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    return LightlabError(f"unknown built-in environment map '{name}'{hint}",
                         file=str(scenes_root() / "envmaps"),
                         expected="one of " + ", ".join(names), found=repr(name))


def envmap_path(name: str) -> Path:
    """Path of the float32 EXR of built-in map ``name`` (cd/m^2, lat-long, Y-up map frame)."""
    p = scenes_root() / "envmaps" / f"{name}.exr"
    if not p.is_file() or name not in builtin_envmap_names():
        raise _unknown(name)
    return p


def envmap_info(name: str) -> dict:
    """The sidecar record of built-in map ``name``: generator parameters, seed and the
    measured statistics of :func:`envmap_stats` (under ``"stats"``)."""
    envmap_path(name)
    return read_json(scenes_root() / "envmaps" / f"{name}.json")

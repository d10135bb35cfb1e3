"""The calibration probe: a white Lambertian disk at the objects, facing the camera, read
by a tiny camera a few cm in front of it (E = pi * Y; works for delta lights, unlike
Mitsuba's ``irradiancemeter``).

Probe scenes (support + disk + one group's emitters [+ objects]) are built once per
renderer, group and probe setting; per view only their transforms change, through
``mi.traverse`` with opaque values, so one set of kernels serves every view.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from lightlab.errors import LightlabError
from lightlab.lighting.photometry import luminance_nit
from lightlab.rendering import frames
from lightlab.rendering.materials import rgb_value
from lightlab.types import ProbeSpec

PROBE_METER_OFFSET_M = 0.03
PROBE_FILM_PX = 16  # probe camera film side (px); spp is spread over its pixels
PROBE_DISK_ID = "lightlab_probe_disk"


class GroupProbe:
    """Probe scenes of one renderer, cached by (group, hide_objects, radius, film, spp).

    ``build_scene(extra)`` loads a Mitsuba scene from a dict of the probe's own entries
    plus ``extra`` (shapes and emitters of the renderer); ``shapes_for_probe(hide_objects)``
    and ``emitters(group)`` give those entries."""

    def __init__(self, integrator: dict, load_scene, shapes_for_probe, emitters, jit: bool):
        self._integrator = integrator
        self._load = load_scene
        self._shapes_for_probe = shapes_for_probe
        self._emitters = emitters
        self._jit = jit
        self._scenes: dict[tuple, tuple] = {}

    def _scene(self, group: str, probe: ProbeSpec, offset_m: float, n_px: int, spp_px: int,
               disk_M: np.ndarray, meter_M: np.ndarray):
        """(scene, traverse params) of ``group``'s probe. Callers always set the transforms
        through the params, so the first call and later ones take the same (opaque) path and
        agree to the last bit."""
        key = (group, bool(probe.hide_objects), float(probe.radius_m), n_px, spp_px)
        if key in self._scenes:
            return self._scenes[key]
        # the whole square view lies on the disk: half-diagonal 0.9 r
        half_side = 0.9 * probe.radius_m / math.sqrt(2.0)
        fov_deg = math.degrees(2.0 * math.atan(half_side / offset_m))
        d = {"type": "scene", "integrator": self._integrator,
             "sensor": {"type": "perspective", "to_world": frames.to_mitsuba_transform(meter_M),
                        "fov": fov_deg, "fov_axis": "y",
                        "film": {"type": "hdrfilm", "width": n_px, "height": n_px,
                                 "pixel_format": "rgb", "component_format": "float32",
                                 "rfilter": {"type": "box"}},
                        "sampler": {"type": "independent", "sample_count": spp_px}},
             PROBE_DISK_ID: {"type": "disk", "to_world": frames.to_mitsuba_transform(disk_M),
                             "bsdf": {"type": "diffuse", "reflectance": rgb_value((1.0, 1.0, 1.0))}}}
        d.update(self._shapes_for_probe(probe.hide_objects))
        d.update(self._emitters(group))
        sc = self._load(d, f"probe scene for group {group!r}")
        self._scenes[key] = (sc, mi.traverse(sc))
        return self._scenes[key]

    def estimates(self, camera_center_m: np.ndarray, group: str, probe: ProbeSpec, position_m, seed: int,
                  n_estimates: int, where: str) -> list[float]:
        """``n_estimates`` statistically independent readings (lux) of ``group`` at unit scale on
        a disk at ``position_m`` (m) facing ``camera_center_m``, from one render seeded with
        ``seed``: the probe film's pixels are dealt to the estimates in a checkerboard, so every
        estimate covers the whole disk (a striped projector edge crossing the disk affects all
        alike) with about ``probe.spp`` samples of its own."""
        if not probe.radius_m > 0 or probe.spp < 1:
            raise LightlabError("probe needs radius_m > 0 and spp >= 1", where="probe",
                                expected="radius_m > 0, spp >= 1",
                                found=f"radius_m={probe.radius_m}, spp={probe.spp}")
        p = np.asarray(position_m, dtype=np.float64).reshape(3)
        nrm = frames.unit_vector(camera_center_m - p, "probe normal (camera centre - probe position)")
        offset = max(PROBE_METER_OFFSET_M, 2.0 * probe.radius_m)
        disk_M = frames.look_at_matrix(p, p + nrm, "probe") @ frames.scale_matrix(probe.radius_m, probe.radius_m, 1.0)
        meter_M = frames.look_at_matrix(p + offset * nrm, p, "probe meter")
        # A tiny perspective camera that sees only the disk, not a 1x1 radiancemeter: with one
        # pixel, thousands of samples are atomically added from several threads and the sum's
        # last bits vary run to run; with PROBE_FILM_PX^2 pixels and a box filter every pixel's
        # few samples are summed in a fixed order, so the probe is bit-reproducible.
        n_px = PROBE_FILM_PX
        n_est = int(n_estimates)
        if n_est < 1:
            raise LightlabError("n_estimates must be >= 1", where="probe", expected=">= 1", found=str(n_est))
        spp_px = max(1, int(math.ceil(n_est * probe.spp / (n_px * n_px))))
        sc, params = self._scene(group, probe, offset, n_px, spp_px, disk_M, meter_M)
        # per-view update of the cached probe scene (opaque: no kernel recompilation)
        for key, M in (("sensor.to_world", meter_M), (f"{PROBE_DISK_ID}.to_world", disk_M)):
            if self._jit:
                T = mi.Transform4f(np.asarray(M, dtype=np.float64).tolist())
                dr.make_opaque(T)
                params[key] = T
            else:
                params[key] = frames.to_mitsuba_transform(M)
        params.update()
        img = np.array(mi.render(sc, seed=int(seed), spp=spp_px), dtype=np.float64)  # (n_px, n_px, 3)
        if not np.isfinite(img).all():
            raise LightlabError("probe render produced non-finite values", where=where,
                                expected="finite radiance", found="NaN/inf")
        yy, xx = np.mgrid[0:n_px, 0:n_px]
        owner = (xx + yy) % n_est
        return [float(math.pi * luminance_nit(img[owner == k].mean(axis=0))) for k in range(n_est)]

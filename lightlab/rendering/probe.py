"""The calibration probe: a white Lambertian disk at the objects, facing the camera, read
by a tiny camera a few cm in front of it (E = pi * Y; works for delta lights, unlike
Mitsuba's ``irradiancemeter``).

Probe scenes (support + disk + one group's emitters [+ objects]) are built once per
renderer, group and probe setting; per view only their transforms change, through
``mi.traverse`` with opaque values, so one set of kernels serves every view.

The probe measures its own Monte Carlo error (:func:`calibrate_groups`): every round, the
first included, renders through Mitsuba's ``moment`` integrator, whose per-pixel second moment
gives the variance of every reading exactly (spatial variation over the disk, e.g. a projector
stripe edge, does not inflate it, unlike the spread between pixel subsets), so a group that is
precise enough needs one render. It keeps adding rounds, doubling the samples of the groups
that dominate the error, until the estimated error of the achieved level is a chosen fraction
of the tolerance, or the cap.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from lightlab.errors import CalibrationError, LightlabError, Problem
from lightlab.lighting.photometry import luminance_nit
from lightlab.plan.seeding import probe_round_seed
from lightlab.rendering import frames
from lightlab.rendering.backend import render as backend_render
from lightlab.rendering.materials import rgb_value
from lightlab.types import ProbeSpec

PROBE_METER_OFFSET_M = 0.03
PROBE_FILM_PX = 16  # probe camera film side (px); spp is spread over its pixels
PROBE_DISK_ID = "lightlab_probe_disk"
N_READINGS = 2  # calibration + independent check reading per probe render
LN2 = math.log(2.0)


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

    def carry_over(self, load_scene, shapes_for_probe, emitters) -> "GroupProbe":
        """This probe for the next renderer of a scene with the same support and lights (a replayed
        BOP scene's next image, whose objects alone differ): the probe scenes without objects are
        kept (their kernels stay compiled), the others dropped."""
        self._load, self._shapes_for_probe, self._emitters = load_scene, shapes_for_probe, emitters
        self._scenes = {k: v for k, v in self._scenes.items() if k[1]}
        return self

    def scenes_of(self, group: str) -> list[tuple[tuple, tuple]]:
        """(key, (scene, traverse params)) of ``group``'s cached probe scenes."""
        return [(k, v) for k, v in self._scenes.items() if k[0] == group]

    def _scene(self, group: str, probe: ProbeSpec, offset_m: float, n_px: int, spp_px: int,
               disk_M: np.ndarray, meter_M: np.ndarray, moment: bool = False):
        """(scene, traverse params) of ``group``'s probe; ``moment`` wraps the integrator in
        Mitsuba's ``moment`` integrator (adds per-pixel first and second moments of XYZ).
        Callers always set the transforms through the params, so the first call and later
        ones take the same (opaque) path and agree to the last bit."""
        key = (group, bool(probe.hide_objects), float(probe.radius_m), n_px, spp_px, bool(moment))
        if key in self._scenes:
            return self._scenes[key]
        # the whole square view lies on the disk: half-diagonal 0.9 r
        half_side = 0.9 * probe.radius_m / math.sqrt(2.0)
        fov_deg = math.degrees(2.0 * math.atan(half_side / offset_m))
        integrator = {"type": "moment", "nested": self._integrator} if moment else self._integrator
        d = {"type": "scene", "integrator": integrator,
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

    def _render(self, camera_center_m: np.ndarray, group: str, probe: ProbeSpec, position_m, seed: int,
                n_estimates: int, where: str, moment: bool):
        """One probe render: (image (n_px, n_px, C) float64, pixel owner (n_px, n_px), spp per
        pixel). Pixels are dealt to the ``n_estimates`` estimates in a checkerboard, so every
        estimate covers the whole disk (a striped projector edge crossing the disk affects all
        alike) with about ``probe.spp`` samples of its own."""
        if not probe.radius_m > 0 or probe.spp < 1:
            raise LightlabError("probe needs radius_m > 0 and spp >= 1", where="probe",
                                expected="radius_m > 0, spp >= 1",
                                found=f"radius_m={probe.radius_m}, spp={probe.spp}")
        p = np.asarray(position_m, dtype=np.float64).reshape(3)
        if getattr(probe, "normal", "camera") == "up":  # the horizontal work plane (lighting standards)
            nrm = np.array([0.0, 0.0, 1.0])
        else:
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
        spp_px = probe_spp_per_pixel(probe.spp, n_est)
        sc, params = self._scene(group, probe, offset, n_px, spp_px, disk_M, meter_M, moment)
        # per-view update of the cached probe scene (opaque: no kernel recompilation)
        for key, M in (("sensor.to_world", meter_M), (f"{PROBE_DISK_ID}.to_world", disk_M)):
            if self._jit:
                T = mi.Transform4f(np.asarray(M, dtype=np.float64).tolist())
                dr.make_opaque(T)
                params[key] = T
            else:
                params[key] = frames.to_mitsuba_transform(M)
        params.update()
        img = np.array(backend_render(sc, seed=int(seed), spp=spp_px), dtype=np.float64)  # (n_px, n_px, C)
        if not np.isfinite(img).all():
            raise LightlabError("probe render produced non-finite values", where=where,
                                expected="finite radiance", found="NaN/inf")
        yy, xx = np.mgrid[0:n_px, 0:n_px]
        return img, (xx + yy) % n_est, spp_px, sc

    def estimates(self, camera_center_m: np.ndarray, group: str, probe: ProbeSpec, position_m, seed: int,
                  n_estimates: int, where: str, rgb_out: dict | None = None) -> list[float]:
        """``n_estimates`` statistically independent readings (lux) of ``group`` at unit scale on
        a disk at ``position_m`` (m) facing ``camera_center_m``, from one render seeded with
        ``seed``: the probe film's pixels are dealt to the estimates in a checkerboard, so every
        estimate covers the whole disk (a striped projector edge crossing the disk affects all
        alike) with about ``probe.spp`` samples of its own."""
        img, owner, _, _ = self._render(camera_center_m, group, probe, position_m, seed, n_estimates, where, False)
        if rgb_out is not None:  # the reading per channel (lux, Rec.709), over the whole disk
            rgb_out[group] = tuple(float(math.pi * v) for v in img[..., :3].reshape(-1, 3).mean(axis=0))
        return [float(math.pi * luminance_nit(img[owner == k].mean(axis=0))) for k in range(int(n_estimates))]

    def estimates_with_variance(self, camera_center_m: np.ndarray, group: str, probe: ProbeSpec, position_m,
                                seed: int, n_estimates: int, where: str, rgb_out: dict | None = None
                                ) -> tuple[list[float], list[float]]:
        """As :meth:`estimates` (a statistically equivalent render through Mitsuba's ``moment``
        integrator), plus the Monte Carlo variance (lux^2) of each reading, from the per-pixel
        second moment of luminance: Var(mean) = sum_p s_p^2 / spp_px / N^2 over the N pixels of
        an estimate, with s_p^2 = (m2 - m1^2) spp_px / (spp_px - 1) the sample variance in pixel p.
        ``rgb_out[group]``: the reading per channel (lux, Rec.709) over the whole disk."""
        img, owner, spp_px, sc = self._render(camera_center_m, group, probe, position_m, seed, n_estimates,
                                              where, True)
        if rgb_out is not None:
            rgb_out[group] = tuple(float(math.pi * v) for v in img[..., :3].reshape(-1, 3).mean(axis=0))
        names = list(sc.integrator().aov_names())
        # channels: R, G, B, then the AOVs in aov_names() order
        y1 = img[..., 3 + names.index("nested.Y")]
        y2 = img[..., 3 + names.index("m2_nested.Y")]
        # float32 cancellation can make m2 - m1^2 slightly negative for a noiseless pixel
        s2 = np.maximum(y2 - y1 * y1, 0.0) * (spp_px / max(spp_px - 1, 1))
        means, variances = [], []
        for k in range(int(n_estimates)):
            sel = owner == k
            n = int(sel.sum())
            means.append(float(math.pi * luminance_nit(img[sel][:, :3].mean(axis=0))))
            variances.append(float(math.pi ** 2 * s2[sel].sum() / spp_px / (n * n)))
        return means, variances


def probe_spp_per_pixel(spp_per_estimate: int, n_estimates: int = N_READINGS) -> int:
    """Samples per probe-film pixel for ``spp_per_estimate`` samples in each of ``n_estimates``
    checkerboard estimates."""
    return max(1, int(math.ceil(int(n_estimates) * int(spp_per_estimate) / (PROBE_FILM_PX * PROBE_FILM_PX))))


@dataclass(frozen=True)
class GroupCalibration:
    """One light group's probe result at one view: the calibration and the independent check
    reading (lux at unit scale), their estimated Monte Carlo standard errors (lux), the
    samples behind each reading and the probe renders it took."""

    unit_lux: float
    check_lux: float
    unit_se_lux: float
    check_se_lux: float
    samples_per_reading: int
    renders: int

    def record(self) -> dict:
        return {"unit_lux": self.unit_lux, "check_lux": self.check_lux, "unit_se_lux": self.unit_se_lux,
                "check_se_lux": self.check_se_lux, "samples_per_reading": self.samples_per_reading,
                "renders": self.renders}


@dataclass(frozen=True)
class ViewCalibration:
    """The probe result of one view (or of a whole scene, ``scope``): per group, and the estimated 1-sigma Monte Carlo error
    (EV) of the achieved level as the develop step checks it (calibration vs check reading)."""

    groups: dict[str, GroupCalibration]
    sigma_ev: float
    target_sigma_ev: float
    margin_sigma: float
    # group -> the reading's colour (R, G, B) / its luminance, from the first probe render: the
    # readings per channel are unit_lux x chroma (a level that colours a group needs them)
    chroma: dict = dataclasses.field(default_factory=dict)
    # "view": probed at this view (the disk faces its camera); "scene": probed once for the whole
    # scene (the disk faces up, so the readings do not depend on the view) and shared by its views
    scope: str = "view"

    def _rgb(self, lux: dict[str, float]) -> dict[str, tuple[float, float, float]]:
        return {g: tuple(float(v * c) for c in self.chroma[g]) for g, v in lux.items() if g in self.chroma}

    @property
    def unit_rgb(self) -> dict[str, tuple[float, float, float]]:
        """Calibration readings per channel (lux, Rec.709): unit_lux x chroma."""
        return self._rgb(self.unit_lux)

    @property
    def check_rgb(self) -> dict[str, tuple[float, float, float]]:
        """Check readings per channel (lux, Rec.709): check_lux x chroma."""
        return self._rgb(self.check_lux)

    @property
    def unit_lux(self) -> dict[str, float]:
        return {g: c.unit_lux for g, c in self.groups.items()}

    @property
    def check_lux(self) -> dict[str, float]:
        return {g: c.check_lux for g, c in self.groups.items()}

    def record(self) -> dict:
        """The ``probe`` block of ``scene_light.json``."""
        return {"scope": self.scope, "sigma_ev": self.sigma_ev, "target_sigma_ev": self.target_sigma_ev,
                "margin_sigma": self.margin_sigma,
                "samples": int(sum(N_READINGS * c.samples_per_reading for c in self.groups.values())),
                "groups": {g: c.record() for g, c in self.groups.items()}}


@dataclass
class _GroupState:
    means: list[tuple[float, float]]  # per round: (calibration, check) reading (lux)
    variances: list[tuple[float, float]]  # per round: their MC variances (lux^2), from the moment render

    def n_used(self) -> int:
        return len(self.means)

    def estimate(self) -> tuple[float, float, float, float]:
        """(calibration lux, check lux, their standard errors): the mean over the rounds; every
        round has the same estimator (same spp and film), so the per-round variance is the mean
        of the rounds' variances, divided by the rounds."""
        r = len(self.means)
        u = float(np.mean([m[0] for m in self.means]))
        c = float(np.mean([m[1] for m in self.means]))
        vu = float(np.mean([v[0] for v in self.variances])) / r
        vc = float(np.mean([v[1] for v in self.variances])) / r
        return u, c, math.sqrt(vu), math.sqrt(vc)


def _rel_var(mean: float, se: float) -> float:
    """Relative variance se^2 / mean^2; 0 for a reading that is exactly 0 with no spread (a
    group that does not reach the probe: the scale solver reports it)."""
    if mean > 0:
        return (se / mean) ** 2
    return 0.0 if se == 0 else math.inf


def level_sigma_ev(weights: Mapping[str, float], estimates: Mapping[str, tuple[float, float, float, float]]
                   ) -> tuple[float, dict[str, float]]:
    """Estimated 1-sigma error (EV) of the achieved level log2(sum_g s_g c_g / E), with
    s_g = w_g E / u_g, and each group's share of its variance (EV^2). To first order the
    relative error is sum_g w_g (dc_g / c_g - du_g / u_g), so its variance is
    sum_g w_g^2 (se_u^2 / u^2 + se_c^2 / c^2); ``weights`` are the groups' fractions of the
    level at the probe, ``estimates`` (u, c, se_u, se_c) in lux."""
    contrib = {}
    for g, (u, c, su, sc) in estimates.items():
        w = float(weights.get(g, 0.0))
        contrib[g] = 0.0 if w == 0 else w * w * (_rel_var(u, su) + _rel_var(c, sc)) / (LN2 * LN2)
    return math.sqrt(sum(contrib.values())), contrib


def calibrate_groups(read_moment: Callable[[str, int], tuple[Sequence[float], Sequence[float]]],
                     groups: Sequence[str], weights: Mapping[str, float] | None, probe: ProbeSpec,
                     tolerance_ev: float, seed: int, where: str) -> ViewCalibration:
    """Probe every group until the achieved level is verified within tolerance with margin.

    ``read_moment(group, seed)`` gives the two readings (lux) of one ``moment`` probe render
    and their MC variances (lux^2), with ``probe.spp`` samples per reading. ``weights``: each
    group's fraction of the level at the probe (None without a lighting plan: weights then
    follow the readings and nothing is enforced).

    Round r is seeded with ``probe_round_seed(seed, r)`` (round 0 with ``seed`` itself; the
    same seeds for every group, as a view's renders), and every round gives its own variance,
    so a group that is precise enough at ``probe.spp`` takes one render. While the estimated
    error sigma (EV) of the achieved level exceeds ``tolerance_ev / probe.margin_sigma``, the
    groups that carry more than their share of the variance double their rounds, up to
    ``probe.spp_max`` samples per reading; past the cap it raises :class:`CalibrationError`
    naming the group that dominates and what to change."""
    z = float(probe.margin_sigma)
    target = float(tolerance_ev) / z
    max_rounds = max(1, int(probe.spp_max) // int(probe.spp))
    states: dict[str, _GroupState] = {}
    for g in groups:
        means, variances = read_moment(g, probe_round_seed(seed, 0))
        states[g] = _GroupState([tuple(means[:2])], [tuple(variances[:2])])

    def grow(g: str, rounds: int) -> None:
        st = states[g]
        while st.n_used() < rounds:
            (u, c), (vu, vc) = read_moment(g, probe_round_seed(seed, st.n_used()))
            st.means.append((u, c))
            st.variances.append((vu, vc))

    adaptive = weights is not None
    if not adaptive:  # absolute strengths: nothing to calibrate, so only report the error
        est = {g: st.estimate() for g, st in states.items()}
        total = sum(e[1] for e in est.values())
        weights = {g: (e[1] / total if total > 0 else 0.0) for g, e in est.items()}
    while True:
        est = {g: st.estimate() for g, st in states.items()}
        sigma, contrib = level_sigma_ev(weights, est)
        if sigma <= target or not adaptive:
            break
        active = [g for g in groups if contrib[g] > 0]
        share = target * target / max(len(active), 1)
        todo = [g for g in active if contrib[g] > share and states[g].n_used() < max_rounds]
        if not todo:  # the dominant groups are capped: lower the others' error instead
            todo = [g for g in active if states[g].n_used() < max_rounds]
        if not todo:
            worst = max(active, key=lambda g: contrib[g])
            raise CalibrationError(Problem(
                f"the probe cannot verify the light level within {tolerance_ev} EV: its estimated Monte Carlo "
                f"error is +/-{sigma:.3g} EV (1 sigma) after {states[worst].n_used() * int(probe.spp)} samples per "
                f"reading; group {worst!r} contributes +/-{math.sqrt(contrib[worst]):.3g} EV",
                where=f"{where}: group {worst!r}",
                expected=f"1-sigma error <= tolerance_ev / margin_sigma = {target:.3g} EV: raise probe.spp_max "
                         f"(4x the samples halve the error), or probe.tolerance_ev; a group this noisy at the probe "
                         f"is lit mostly indirectly there (e.g. through the objects with probe.hide_objects: false)",
                found=f"+/-{sigma:.3g} EV at probe.spp_max = {probe.spp_max}"))
        for g in todo:
            grow(g, min(2 * states[g].n_used(), max_rounds))

    per_round = probe_spp_per_pixel(probe.spp) * PROBE_FILM_PX * PROBE_FILM_PX // N_READINGS
    cal = {}
    for g, st in states.items():
        u, c, su, sc = st.estimate()
        cal[g] = GroupCalibration(u, c, su, sc, st.n_used() * per_round, st.n_used())
    return ViewCalibration(cal, sigma, target, z)

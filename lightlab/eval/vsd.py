"""Visible Surface Discrepancy (VSD) as the BOP19 challenge scores it (bop_toolkit ``pose_error.vsd``
with ``visibility.estimate_visib_mask_gt/est``, ``visib_mode="bop19"``, step cost).

For one (estimate, GT) pair, with the model's distance images ``D^`` (estimated pose) and ``D``
(GT pose) and the scene's distance image ``D_I`` (the test depth image, all distances along the
pixel ray, mm, 0 = none):

- visible in the GT pose: ``V = (D > 0) & ((D - D_I <= delta) | (D_I == 0))``;
- visible in the estimated pose: ``V^ = ((D^ > 0) & ((D^ - D_I <= delta) | (D_I == 0))) | (V & (D^ > 0))``;
- ``e_vsd(tau) = (#{p in V & V^ : |D^ - D| / diameter >= tau} + #(V xor V^)) / #(V | V^)``, and 1
  when the union is empty.

BOP19 settings: delta = 15 mm, tau = 0.05..0.50 (x diameter, step 0.05), correctness thresholds
theta = 0.05..0.50 (step 0.05); AR_VSD = mean over (tau, theta) of recall(e_vsd(tau) < theta).
When the projections of the model's bounding spheres at the two poses do not overlap
(bop_toolkit's ``misc.overlapping_sphere_projections``), e_vsd = 1 at every tau without
rendering. VSD compares visible surfaces, so symmetric objects need no symmetry loop.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from lightlab.bop import layout
from lightlab.bop.gt_info import dist_from_depth
from lightlab.errors import DatasetError
from lightlab.io.atomic import read_json
from lightlab.rendering.model_depth import ModelDistance, ModelDistanceCaster

VSD_DELTA_MM = 15.0
VSD_TAUS_REL = np.arange(1, 11) * 0.05     # misalignment tolerance, x diameter
VSD_THETAS = np.arange(1, 11) * 0.05       # correctness thresholds on e_vsd
#: Bytes of GT-pose model renders kept across levels and methods (the levels share the geometry).
GT_CACHE_BYTES = 512 * 2 ** 20


def visib_mask_gt(dist_test_mm: np.ndarray, dist_gt_mm: np.ndarray, delta_mm: float) -> np.ndarray:
    """Visible surface of the model in the GT pose (bool, same shape): rendered there, and not
    behind the scene by more than ``delta_mm``, or where the scene has no depth (bop19 mode).
    The difference is taken in float32, as bop_toolkit does."""
    diff = np.asarray(dist_gt_mm).astype(np.float32) - np.asarray(dist_test_mm).astype(np.float32)
    return ((diff <= delta_mm) | (np.asarray(dist_test_mm) == 0)) & (np.asarray(dist_gt_mm) > 0)


def visib_mask_est(dist_test_mm: np.ndarray, dist_est_mm: np.ndarray, visib_gt: np.ndarray,
                   delta_mm: float) -> np.ndarray:
    """Visible surface of the model in the estimated pose (bool): as :func:`visib_mask_gt`, plus
    every pixel visible in the GT pose that the estimate covers (Hodan et al. 2016, eq. 14: an
    estimate is not rewarded for hiding behind the occluders of the GT)."""
    est = np.asarray(dist_est_mm)
    return visib_mask_gt(dist_test_mm, est, delta_mm) | (visib_gt & (est > 0))


def vsd_errors(dist_est_mm: np.ndarray, dist_gt_mm: np.ndarray, dist_test_mm: np.ndarray, diameter_mm: float,
               delta_mm: float = VSD_DELTA_MM, taus_rel=VSD_TAUS_REL) -> np.ndarray:
    """e_vsd at every misalignment tolerance ``taus_rel`` (x ``diameter_mm``; step cost) for
    distance images (mm, 0 = none, one shape) of the model in the estimated pose, in the GT pose
    and of the scene. Returns (T,) float64 in [0, 1]; 1 everywhere when neither pose is visible."""
    d_e = np.asarray(dist_est_mm, dtype=np.float64)
    d_g = np.asarray(dist_gt_mm, dtype=np.float64)
    d_t = np.asarray(dist_test_mm, dtype=np.float64)
    if not (d_e.shape == d_g.shape == d_t.shape):
        raise ValueError(f"distance images differ in shape: {d_e.shape}, {d_g.shape}, {d_t.shape}")
    taus = np.asarray(taus_rel, dtype=np.float64)
    v_g = visib_mask_gt(d_t, d_g, delta_mm)
    v_e = visib_mask_est(d_t, d_e, v_g, delta_mm)
    inter = v_g & v_e
    n_union = int((v_g | v_e).sum())
    if n_union == 0:
        return np.ones(len(taus))
    n_comp = n_union - int(inter.sum())
    dists = np.abs(d_g[inter] - d_e[inter]) / float(diameter_mm)
    n_far = (dists[:, None] >= taus[None, :]).sum(axis=0)
    return (n_far + n_comp) / float(n_union)


def sphere_projections_overlap(radius_mm: float, t_e_mm: np.ndarray, t_g_mm: np.ndarray) -> bool:
    """Whether the projections of two spheres of ``radius_mm`` centred at ``t_e_mm`` and
    ``t_g_mm`` (camera frame) overlap, approximately, as bop_toolkit decides it (distance of the
    centres' normalised projections < radius (1/Z_e + 1/Z_g)); False when a centre has Z = 0."""
    p1 = np.asarray(t_e_mm, dtype=np.float64).reshape(3)
    p2 = np.asarray(t_g_mm, dtype=np.float64).reshape(3)
    if p1[2] == 0 or p2[2] == 0:
        return False
    d = np.linalg.norm(p1[:2] / p1[2] - p2[:2] / p2[2])
    return bool(d < radius_mm * (1.0 / p1[2] + 1.0 / p2[2]))


def vsd_ar_per_target(errors: np.ndarray, thetas=VSD_THETAS) -> np.ndarray:
    """AR_VSD per target from its e_vsd per tau (U, T): the fraction of (tau, theta) pairs with
    e_vsd(tau) < theta (strict). The mean over targets is BOP's AR_VSD."""
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(thetas, dtype=np.float64)
    return (e[..., None] < th).mean(axis=(-2, -1))


def _union_window(a: ModelDistance, b: ModelDistance) -> tuple[int, int, int, int] | None:
    wins = [w for w in (a.window, b.window) if w is not None]
    if not wins:
        return None
    return (min(w[0] for w in wins), max(w[1] for w in wins), min(w[2] for w in wins), max(w[3] for w in wins))


def _in_window(md: ModelDistance, win: tuple[int, int, int, int]) -> np.ndarray:
    u0, u1, v0, v1 = win
    out = np.zeros((v1 - v0, u1 - u0))
    if md.window is not None:
        a0, a1, b0, b1 = md.window
        out[b0 - v0:b1 - v0, a0 - u0:a1 - u0] = md.dist_mm
    return out


class VsdScorer:
    """e_vsd of (estimate, GT unit) pairs of a dataset, rendering the ``models_eval`` meshes.

    ``diameters_mm``: obj_id -> diameter (``models_info``). The image size is ``camera.json``'s
    (else each depth image's); the test depth is ``depth/`` x ``depth_scale`` (mm). GT-pose
    renders are cached across levels and methods (up to :data:`GT_CACHE_BYTES`).
    ``seconds``, ``n_pairs``, ``n_rendered`` and ``n_skipped`` accumulate the cost."""

    def __init__(self, ds, diameters_mm: Mapping[int, float], variant: str = "auto",
                 delta_mm: float = VSD_DELTA_MM, taus_rel=VSD_TAUS_REL):
        t0 = time.perf_counter()
        self.ds = ds
        self.diameters_mm = {int(o): float(d) for o, d in diameters_mm.items()}
        self.delta_mm = float(delta_mm)
        self.taus_rel = np.asarray(taus_rel, dtype=np.float64)
        self.caster = ModelDistanceCaster({o: ds.model_mesh_mm(o, "eval") for o in self.diameters_mm}, variant)
        cam = ds.root / layout.CAMERA_JSON
        c = read_json(cam) if cam.is_file() else {}
        self.image_size = (int(c["width"]), int(c["height"])) if "width" in c and "height" in c else None
        self._gt_cache: dict[tuple, ModelDistance] = {}
        self._gt_cache_bytes = 0
        self.seconds = time.perf_counter() - t0
        self.n_pairs = self.n_rendered = self.n_skipped = 0

    def _test_dist(self, split: str, scene_id: int, im_id: int, K: np.ndarray) -> np.ndarray:
        try:
            depth = self.ds.read_depth_mm(split, scene_id, im_id)
        except DatasetError as exc:
            first = exc.problems[0]
            raise DatasetError("VSD needs the scene's depth images", file=first.file or str(self.ds.root / split),
                               where=f"scene {scene_id} image {im_id}",
                               expected="depth/ PNGs (or evaluate without VSD)", found=first.found) from exc
        if self.image_size is not None and depth.shape != (self.image_size[1], self.image_size[0]):
            raise DatasetError("depth image size differs from camera.json",
                               file=str(self.ds.image_path(split, scene_id, im_id, "depth")),
                               expected=f"{self.image_size[0]} x {self.image_size[1]} px",
                               found=f"{depth.shape[1]} x {depth.shape[0]} px")
        return dist_from_depth(depth, K)

    def _gt_render(self, key: tuple, obj: int, R, t, K, w: int, h: int) -> ModelDistance:
        hit = self._gt_cache.get(key)
        if hit is not None:
            return hit
        md = self.caster.distance(obj, R, t, K, w, h)
        self.n_rendered += 1
        if self._gt_cache_bytes + md.dist_mm.nbytes <= GT_CACHE_BYTES:
            self._gt_cache[key] = md
            self._gt_cache_bytes += md.dist_mm.nbytes
        return md

    def pair_errors(self, split: str, units: dict, results, pair_e: np.ndarray, pair_u: np.ndarray) -> np.ndarray:
        """e_vsd per tau for the aligned pairs (estimate ``pair_e[p]`` of ``results``, unit
        ``pair_u[p]`` of :func:`~lightlab.eval.matching.split_units`): (P, T) float64.

        Pairs are taken image by image, so one test depth image is held at a time; each
        estimate is rendered once however many units it is paired with."""
        t0 = time.perf_counter()
        P = len(pair_e)
        out = np.ones((P, len(self.taus_rel)))
        sc_all = units["scene_id"][pair_u]
        im_all = units["im_id"][pair_u]
        order = np.lexsort((im_all, sc_all))
        est_cache: dict[int, ModelDistance] = {}
        current, dist_test = None, None
        for p in order:
            e, u = int(pair_e[p]), int(pair_u[p])
            obj = int(units["obj_id"][u])
            diam = self.diameters_mm[obj]
            R_g, t_g, K = units["R"][u], units["t"][u], units["K"][u]
            R_e, t_e = results.R[e], results.t_mm[e]
            if not sphere_projections_overlap(0.5 * diam, t_e, t_g):
                self.n_skipped += 1
                continue
            sc, im = int(units["scene_id"][u]), int(units["im_id"][u])
            if current != (sc, im):
                current = (sc, im)
                dist_test = self._test_dist(split, sc, im, K)
                est_cache.clear()
            h, w = dist_test.shape
            # Keyed by the pose itself: levels share it, but nothing here has checked that.
            key = (obj, R_g.tobytes(), t_g.tobytes(), K.tobytes(), w, h)
            gt = self._gt_render(key, obj, R_g, t_g, K, w, h)
            est = est_cache.get(e)
            if est is None:
                est = est_cache[e] = self.caster.distance(obj, R_e, t_e, K, w, h)
                self.n_rendered += 1
            win = _union_window(est, gt)
            if win is None:
                continue  # neither pose is in the image: e_vsd = 1
            u0, u1, v0, v1 = win
            out[p] = vsd_errors(_in_window(est, win), _in_window(gt, win), dist_test[v0:v1, u0:u1], diam,
                                self.delta_mm, self.taus_rel)
        self.n_pairs += P
        self.seconds += time.perf_counter() - t0
        return out

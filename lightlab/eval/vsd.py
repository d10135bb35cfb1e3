"""Visible Surface Discrepancy (VSD) as the BOP19 challenge scores it (bop_toolkit ``pose_error.vsd``
with ``visibility.estimate_visib_mask_gt/est``, ``visib_mode="bop19"``, step cost).

For one (estimate, GT) pair, with the model's distance images ``D^`` (estimated pose) and ``D``
(GT pose) and the scene's distance image ``D_I`` (the test depth image, all distances along the
pixel ray, mm, 0 = none):

- visible in the GT pose: ``V = (D > 0) & ((D - D_I <= delta) | (D_I == 0))``;
- visible in the estimated pose: ``V^ = ((D^ > 0) & ((D^ - D_I <= delta) | (D_I == 0))) | (V & (D^ > 0))``;
- ``e_vsd(tau) = (#{p in V & V^ : |D^ - D| / diameter >= tau} + #(V xor V^)) / #(V | V^)``, and 1
  when the union is empty.

BOP19 settings (``scripts/eval_bop19_pose.py``): delta = 15 mm (``vsd_deltas``), tau =
0.05..0.50 with ``vsd_normalized_by_diameter`` (the pixel distances are divided by the diameter,
so tau is x diameter), step cost (``dists >= tau``), correctness thresholds theta = 0.05..0.50.
The test depth is bop_toolkit's: ``inout.load_depth`` (float32) ``*= depth_scale`` (float32),
converted to distance as ``misc.depth_im_to_dist_im_fast`` does. When the projections of the
model's bounding spheres at the two poses do not overlap (``misc.overlapping_sphere_projections``),
e_vsd = 1 at every tau without rendering; when neither pose is visible (empty union, e.g. both
outside the image), e_vsd = 1 too. VSD compares visible surfaces, so symmetric objects need no
symmetry loop.

**How AR_VSD is scored (bop_toolkit, read in ``eval_calc_errors.py``, ``eval_bop19_pose.py``,
``eval_calc_scores.py``, ``pose_matching.match_poses``, ``score.calc_localization_scores``).**
``eval_calc_errors.py`` writes one error file per tau (``error=vsd_ntop=-1_delta=15.000_tau=...``),
each holding the e_vsd(tau) of the top-``inst_count`` estimates against the image's GT of their
object. ``eval_bop19_pose.py`` then runs ``eval_calc_scores.py`` once per (tau, theta) pair, 100
runs, each matching *afresh*: ``match_poses`` walks the estimates by decreasing score, and each
takes, among the still-free valid GT, the one of lowest error **below theta** (its running best
starts at the threshold, compared with a strict ``<``); an estimate with no such GT is left
unmatched and takes nothing. The recall of a run is (matched GT) / (targets), pooled over all
targets; AR_VSD is the plain mean of the 100 recalls, and BOP AR the mean of AR_VSD, AR_MSSD and
AR_MSPD (``bop19_average_recall``).

Why lightlab re-matches per (tau, theta) rather than once per tau: with several instances of
one object in an image, a threshold-free pass lets a high-scored estimate that is wrong for every
GT consume the GT it is least wrong for, so a lower-scored estimate that is correct for that GT
can no longer take it. bop_toolkit's thresholded matching leaves that GT free, so the two give
different recalls (``tests/test_eval_vsd.py`` builds such a case). For a target of one instance
they agree. :func:`lightlab.eval.matching.vsd_hits` scores it; :func:`vsd_ar_per_target` is the
one-instance shortcut.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np

from lightlab.bop import layout
from lightlab.errors import DatasetError
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the renderer (Mitsuba) loads only when VSD is computed
    from lightlab.rendering.model_depth import ModelDistance

VSD_DELTA_MM = 15.0
# bop_toolkit's own expression for both lists (eval_calc_errors / eval_bop19_pose): its 0.30 is
# one ulp below 6 * 0.05, which decides a tie at exactly that value.
VSD_TAUS_REL = np.arange(0.05, 0.51, 0.05)   # misalignment tolerance, x diameter
VSD_THETAS = np.arange(0.05, 0.51, 0.05)     # correctness thresholds on e_vsd
#: Bytes of GT-pose model renders kept across levels and methods (the levels share the geometry).
GT_CACHE_BYTES = 512 * 2 ** 20
#: Bytes of test distance images (float32, whole images) kept across results files: the methods
#: of a level score the same images, and each read also checks the path and hashes the PNG.
DEPTH_CACHE_BYTES = 128 * 2 ** 20
#: Pairs whose renders are cast together (whole images; the renders of a block are held at once).
PAIRS_PER_BLOCK = 512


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
    return _vsd_errors_f32(d_e, d_g, d_t.astype(np.float32), d_t == 0, float(diameter_mm), float(delta_mm),
                           np.asarray(taus_rel, dtype=np.float64))


def _vsd_errors_f32(d_e: np.ndarray, d_g: np.ndarray, test32: np.ndarray, test_none: np.ndarray,
                    diameter_mm: float, delta_mm: float, taus: np.ndarray) -> np.ndarray:
    """:func:`vsd_errors` given the scene's distances already in float32 (``test32``) and where
    it has none (``test_none``, bool): the masks of :func:`visib_mask_gt` / :func:`visib_mask_est`
    with the same float32 differences, and the step counts per tau by one sorted lookup when
    ``taus`` ascend (bop_toolkit's do): the same counts as ``dists >= tau`` per tau."""
    e_on = d_e > 0
    v_g = (((d_g.astype(np.float32) - test32) <= delta_mm) | test_none) & (d_g > 0)
    # visib_mask_est: (visible alone | visible in the GT pose) where the estimate is rendered
    v_e = (((d_e.astype(np.float32) - test32) <= delta_mm) | test_none | v_g) & e_on
    n_union = int(np.count_nonzero(v_g | v_e))
    if n_union == 0:
        return np.ones(len(taus))
    inter = v_g & v_e
    n_comp = n_union - int(np.count_nonzero(inter))
    dists = np.abs(d_g[inter] - d_e[inter]) / diameter_mm
    if len(taus) > 1 and np.all(taus[1:] >= taus[:-1]) and not np.isnan(dists).any():
        # k = #{tau <= dist} per pixel; a pixel is far at tau_j for every j < k
        per_k = np.bincount(np.searchsorted(taus, dists, side="right"), minlength=len(taus) + 1)
        n_far = np.cumsum(per_k[::-1])[::-1][1:]
    else:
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
    """AR_VSD per target from its matched e_vsd per tau (U, T): the fraction of (tau, theta)
    pairs with e_vsd(tau) < theta (strict). Exact for targets of one instance only; several
    instances need the per-(tau, theta) matching of :func:`lightlab.eval.matching.vsd_hits`,
    which the evaluator uses."""
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(thetas, dtype=np.float64)
    return (e[..., None] < th).mean(axis=(-2, -1))


def dist_from_depth_window(depth_mm: np.ndarray, K: np.ndarray, window: tuple[int, int, int, int]) -> np.ndarray:
    """Distance along the pixel ray (mm, float64) of the Z-depth ``depth_mm`` (H, W; mm, 0 = none)
    inside ``window`` = (u0, u1, v0, v1), at integer pixel centres: with x = (u - cx)/fx and
    y = (v - cy)/fy, ``sqrt((x d)^2 + (y d)^2 + d^2)`` in that order of operations, as
    bop_toolkit's ``misc.depth_im_to_dist_im_fast`` rounds it (equal to
    :func:`lightlab.bop.gt_info.dist_from_depth`'s ``d sqrt(x^2 + y^2 + 1)`` to ~1 ulp)."""
    u0, u1, v0, v1 = window
    K = np.asarray(K, dtype=np.float64)
    xs = (np.arange(u0, u1, dtype=np.float64) - K[0, 2]) / K[0, 0]
    ys = (np.arange(v0, v1, dtype=np.float64) - K[1, 2]) / K[1, 1]
    d = np.asarray(depth_mm)[v0:v1, u0:u1]
    return np.sqrt((xs[None, :] * d) ** 2 + (ys[:, None] * d) ** 2 + d.astype(np.float64) ** 2)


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
    (else the first depth image's; every depth image must have it); the test depth is ``depth/`` x ``depth_scale`` (mm). GT-pose
    renders are cached across levels and methods (up to :data:`GT_CACHE_BYTES`), the test
    distance image of each image (float32) across results files (up to :data:`DEPTH_CACHE_BYTES`).
    ``seconds``, ``n_pairs``, ``n_rendered`` and ``n_skipped`` accumulate the cost."""

    def __init__(self, ds, diameters_mm: Mapping[int, float], variant: str = "auto",
                 delta_mm: float = VSD_DELTA_MM, taus_rel=VSD_TAUS_REL):
        t0 = time.perf_counter()
        self.ds = ds
        self.diameters_mm = {int(o): float(d) for o, d in diameters_mm.items()}
        self.delta_mm = float(delta_mm)
        self.taus_rel = np.asarray(taus_rel, dtype=np.float64)
        from lightlab.rendering.model_depth import ModelDistanceCaster  # only for VSD: keeps Mitsuba out
        self.caster = ModelDistanceCaster({o: ds.model_mesh_mm(o, "eval") for o in self.diameters_mm}, variant)
        cam = ds.camera_info()  # typed camera.json (DatasetError, exit 2, when it is broken)
        self.image_size = (cam.width, cam.height) if cam is not None else None
        self._gt_cache: dict[tuple, ModelDistance] = {}
        self._gt_cache_bytes = 0
        self._depth_cache: dict[tuple, np.ndarray] = {}
        self._depth_cache_bytes = 0
        self.seconds = time.perf_counter() - t0
        self.n_pairs = self.n_rendered = self.n_skipped = 0

    def _test_dist32(self, split: str, scene_id: int, im_id: int, K: np.ndarray) -> np.ndarray:
        """The scene's distance image of the whole image (:func:`dist_from_depth_window` of the
        float32 test depth, then float32: all VSD reads of it), kept across results files."""
        K = np.asarray(K, dtype=np.float64)
        key = (split, int(scene_id), int(im_id), K.tobytes())
        dist = self._depth_cache.get(key)
        if dist is None:
            depth = self._test_depth(split, int(scene_id), int(im_id))
            dist = dist_from_depth_window(depth, K, (0, depth.shape[1], 0, depth.shape[0])).astype(np.float32)
            if self._depth_cache_bytes + dist.nbytes <= DEPTH_CACHE_BYTES:
                dist.setflags(write=False)
                self._depth_cache[key] = dist
                self._depth_cache_bytes += dist.nbytes
        return dist

    def _test_depth(self, split: str, scene_id: int, im_id: int) -> np.ndarray:
        try:
            # float32, as bop_toolkit loads it: the rounding can decide a pixel at exactly delta
            depth = self.ds.read_depth_mm(split, scene_id, im_id, dtype=np.float32)
        except DatasetError as exc:
            first = exc.problems[0]
            raise DatasetError("VSD needs the scene's depth images", file=first.file or str(self.ds.root / split),
                               where=f"scene {scene_id} image {im_id}",
                               expected="depth/ PNGs (or evaluate without VSD)", found=first.found) from exc
        if self.image_size is not None and depth.shape != (self.image_size[1], self.image_size[0]):
            raise DatasetError("depth image size differs from the dataset's image size",
                               file=str(self.ds.image_path(split, scene_id, im_id, "depth")),
                               expected=f"{self.image_size[0]} x {self.image_size[1]} px (camera.json, else the "
                                        "first depth image)",
                               found=f"{depth.shape[1]} x {depth.shape[0]} px")
        return depth

    def _render_block(self, units: dict, results, pairs: list[int], pair_e, pair_u, gt_keys: dict,
                      w: int, h: int) -> tuple[dict, dict]:
        """Renders of every GT pose (not cached yet) and estimate of ``pairs``, cast together per
        object. Returns ``({gt key: ModelDistance}, {estimate index: ModelDistance})``."""
        gt_jobs: dict[int, dict] = {}
        est_jobs: dict[int, dict] = {}
        for p in pairs:
            e, u = int(pair_e[p]), int(pair_u[p])
            obj = int(units["obj_id"][u])
            if gt_keys[p] not in self._gt_cache:
                gt_jobs.setdefault(obj, {})[gt_keys[p]] = (units["R"][u], units["t"][u], units["K"][u])
            est_jobs.setdefault(obj, {})[e] = (results.R[e], results.t_mm[e], units["K"][u])
        gts: dict = {}
        ests: dict = {}
        for obj in sorted(set(gt_jobs) | set(est_jobs)):
            g, q = gt_jobs.get(obj, {}), est_jobs.get(obj, {})
            rendered = self.caster.distances(obj, list(g.values()) + list(q.values()), w, h)
            self.n_rendered += len(rendered)
            for key, md in zip(g, rendered[:len(g)]):
                gts[key] = md
                if self._gt_cache_bytes + md.dist_mm.nbytes <= GT_CACHE_BYTES:
                    self._gt_cache[key] = md
                    self._gt_cache_bytes += md.dist_mm.nbytes
            ests.update(zip(q, rendered[len(g):]))
        return gts, ests

    def pair_errors(self, split: str, units: dict, results, pair_e: np.ndarray, pair_u: np.ndarray) -> np.ndarray:
        """e_vsd per tau for the aligned pairs (estimate ``pair_e[p]`` of ``results``, unit
        ``pair_u[p]`` of :func:`~lightlab.eval.matching.split_units`): (P, T) float64.

        Pairs are taken in blocks of whole images (about :data:`PAIRS_PER_BLOCK`): the block's
        renders are cast together, then its depth images are read one at a time. Each estimate
        is rendered once however many units it is paired with."""
        t0 = time.perf_counter()
        P = len(pair_e)
        out = np.ones((P, len(self.taus_rel)))
        sc_all = units["scene_id"][pair_u].astype(np.int64)
        im_all = units["im_id"][pair_u].astype(np.int64)
        order = np.lexsort((im_all, sc_all))
        live, gt_keys = [], {}
        for p in order:
            u = int(pair_u[p])
            diam = self.diameters_mm[int(units["obj_id"][u])]
            if not sphere_projections_overlap(0.5 * diam, results.t_mm[int(pair_e[p])], units["t"][u]):
                self.n_skipped += 1  # e_vsd = 1 without rendering, as bop_toolkit does
                continue
            live.append(int(p))
            # Keyed by the pose itself: levels share it, but nothing here has checked that.
            gt_keys[int(p)] = (int(units["obj_id"][u]), units["R"][u].tobytes(), units["t"][u].tobytes(),
                               units["K"][u].tobytes())
        # Blocks of whole images.
        blocks, cur = [], []
        for i, p in enumerate(live):
            cur.append(p)
            nxt = live[i + 1] if i + 1 < len(live) else None
            if nxt is None or (len(cur) >= PAIRS_PER_BLOCK and (sc_all[nxt], im_all[nxt]) != (sc_all[p], im_all[p])):
                blocks.append(cur)
                cur = []
        for block in blocks:
            if self.image_size is None:  # no camera.json: the first depth image gives the size
                d0 = self._test_depth(split, int(sc_all[block[0]]), int(im_all[block[0]]))
                self.image_size = (d0.shape[1], d0.shape[0])
            w, h = self.image_size
            gts, ests = self._render_block(units, results, block, pair_e, pair_u, gt_keys, w, h)
            current, dist_test = None, None
            for p in block:
                e, u = int(pair_e[p]), int(pair_u[p])
                K = units["K"][u]
                if current != (sc_all[p], im_all[p], K.tobytes()):
                    current = (sc_all[p], im_all[p], K.tobytes())
                    dist_test = self._test_dist32(split, int(current[0]), int(current[1]), K)
                gt = self._gt_cache.get(gt_keys[p]) or gts[gt_keys[p]]
                est = ests[e]
                win = _union_window(est, gt)
                if win is None:
                    continue  # neither pose is in the image: e_vsd = 1
                # Outside the union of the two renders no pixel is in either visible mask.
                u0, u1, v0, v1 = win
                test32 = dist_test[v0:v1, u0:u1]
                out[p] = _vsd_errors_f32(_in_window(est, win), _in_window(gt, win), test32, test32 == 0,
                                         self.diameters_mm[int(units["obj_id"][u])], self.delta_mm, self.taus_rel)
        self.n_pairs += P
        self.seconds += time.perf_counter() - t0
        return out

"""The evaluator's metric code as it was before the speed work of issue 15 (the same arithmetic,
with timers added), kept as the reference that the optimised path must reproduce (to 1e-9
mm / px): MSSD / MSPD's single-stage branch and bound, the default-shaped KD-tree of ADD-S,
and per-metric passes for objects without symmetries.

Used by ``tests/test_eval_speed.py`` (old vs new on random poses) and by
``tools/bench_eval.py`` (before/after timings measured in one run). Nothing in ``lightlab``
outside :mod:`lightlab.testing` imports it.

:func:`vsd_reference` is an oracle of another kind: BOP19's VSD written out pixel by pixel from
its definition (Hodan et al. 2018; bop_toolkit ``pose_error.vsd``, ``visib_mode="bop19"``), in
plain Python floats, independent of :mod:`lightlab.eval.vsd`'s vectorised masks
(``tests/test_eval_vsd.py``).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

from lightlab.eval import metrics as M
from lightlab.eval.matching import StageClock


def _pair_max_sq(kind: str, R_e, t_e, RS, tS, K, pts) -> np.ndarray:
    """max_i of the squared point error for aligned pairs (P,): ``kind`` "3d" compares
    R_e x + t_e with RS x + tS (mm^2), "2d" their projections with K (P, 3, 3) (px^2)."""
    P = len(R_e)
    out = np.empty(P)
    for sl in M._chunks(P, len(pts) * (2 if kind == "2d" else 1)):
        if kind == "3d":
            d = M.transform_pts(pts, R_e[sl] - RS[sl], t_e[sl] - tS[sl])
        else:
            d = M.project(M.transform_pts(pts, R_e[sl], t_e[sl]), K[sl]) - M.project(M.transform_pts(pts, RS[sl], tS[sl]), K[sl])
        out[sl] = (d * d).sum(axis=2).max(axis=1)
    return out


def _sym_min_max_reference(kind: str, R_e, t_e, R_g, t_g, K, pts, S_R, S_t, n_sub: int = 64) -> np.ndarray:
    """min over symmetries of max over points of the point error (MSSD "3d" / MSPD "2d").

    Exact branch and bound: the max over an evenly spaced subset of ``n_sub`` points is a
    lower bound for every symmetry; symmetries are then evaluated on all points in
    increasing bound order, per estimate, until every remaining bound is >= the best value
    found. Equal to brute force, but most of the 315 continuous-symmetry steps are never
    evaluated on the full model."""
    B, S = len(R_e), len(S_R)
    RS_all = lambda idx, s: R_g[idx] @ S_R[s]  # noqa: E731
    tS_all = lambda idx, s: (R_g[idx] @ S_t[s][:, :, None])[:, :, 0] + t_g[idx]  # noqa: E731
    if S == 1 or len(pts) <= 2 * n_sub:
        sub = pts
    else:
        sub = pts[np.linspace(0, len(pts) - 1, n_sub).round().astype(np.int64)]
    # Lower bounds (B, S), chunked over estimates.
    lb = np.empty((B, S))
    step = max(1, M._CHUNK_ELEMS // max(1, S * len(sub)))
    for s0 in range(0, B, step):
        idx = np.arange(s0, min(B, s0 + step))
        ii = np.repeat(idx, S)
        ss = np.tile(np.arange(S), len(idx))
        lb[idx] = _pair_max_sq(kind, R_e[ii], t_e[ii], RS_all(ii, ss), tS_all(ii, ss), K[ii], sub).reshape(len(idx), S)
    if sub is pts:
        return np.sqrt(lb.min(axis=1))
    best = np.full(B, np.inf)
    rows = np.arange(B)
    while True:
        s_next = lb.argmin(axis=1)
        bound = lb[rows, s_next]
        idx = np.flatnonzero(bound < best)
        if idx.size == 0:
            break
        s = s_next[idx]
        val = _pair_max_sq(kind, R_e[idx], t_e[idx], RS_all(idx, s), tS_all(idx, s), K[idx], pts)
        best[idx] = np.minimum(best[idx], val)
        lb[idx, s] = np.inf
    return np.sqrt(best)


def mssd_mm_reference(R_e, t_e, R_g, t_g, pts_mm, S_R, S_t, *, pts_are_hull: bool = False) -> np.ndarray:
    """MSSD = min_S max_i ||(R^ x_i + t^) - (R (S_R x_i + S_t) + t)||, mm (bop ``mssd``).

    Evaluated on the convex-hull vertices (exact, see :func:`lightlab.eval.metrics.hull_points`) unless the
    caller already passes them (``pts_are_hull``)."""
    R_e, t_e = M._as_batch(R_e, t_e)
    R_g, t_g = M._as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64) if pts_are_hull else M.hull_points(pts_mm)
    S_R = np.asarray(S_R, float).reshape(-1, 3, 3)
    S_t = np.asarray(S_t, float).reshape(-1, 3)
    K = np.broadcast_to(np.eye(3), (len(R_e), 3, 3))
    return _sym_min_max_reference("3d", R_e, t_e, R_g, t_g, K, pts, S_R, S_t)


def mspd_px_reference(R_e, t_e, R_g, t_g, pts_mm, K, S_R, S_t) -> np.ndarray:
    """MSPD = min_S max_i ||pi(R^ x_i + t^) - pi(R (S_R x_i + S_t) + t)||, px (bop ``mspd``),
    over all points (projection is not affine, so no hull shortcut). Not yet scaled by
    640 / width: see :func:`lightlab.eval.metrics.mspd_normalised`."""
    R_e, t_e = M._as_batch(R_e, t_e)
    R_g, t_g = M._as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    K = M._K_batch(K, len(R_e))
    S_R = np.asarray(S_R, float).reshape(-1, 3, 3)
    S_t = np.asarray(S_t, float).reshape(-1, 3)
    return _sym_min_max_reference("2d", R_e, t_e, R_g, t_g, K, pts, S_R, S_t)


def pair_errors_reference(models: dict, obj_id: np.ndarray, R_e, t_e, R_g, t_g, K, width,
                          timings_s: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """All error types for aligned (estimate, GT) pairs, batched per object: the pre-issue-15
    :func:`lightlab.eval.matching.pair_errors` (``models``: obj_id -> ``ModelData``), with the
    same ``timings_s`` accounting as the new one."""
    n = len(obj_id)
    out = {name: np.empty(n) for name in ("add", "adds", "ad", "prj", "mssd", "mspd", "re", "te")}
    clock = StageClock(timings_s)
    for obj in np.unique(obj_id):
        sel = np.flatnonzero(obj_id == obj)
        md = models[int(obj)]
        a = (R_e[sel], t_e[sel], R_g[sel], t_g[sel])
        with clock("add"):
            out["add"][sel] = M.add_mm(*a, md.pts_mm)
        with clock("adds"):
            out["adds"][sel] = M.adds_mm(*a, md.pts_mm, reference_tree(md.pts_mm))
        out["ad"][sel] = out["adds"][sel] if md.symmetric else out["add"][sel]
        with clock("prj"):
            out["prj"][sel] = M.prj_px(*a, md.pts_mm, K[sel])
        with clock("mssd"):
            out["mssd"][sel] = mssd_mm_reference(*a, md.hull_mm, md.S_R, md.S_t, pts_are_hull=True)
        with clock("mspd"):
            out["mspd"][sel] = M.mspd_normalised(mspd_px_reference(*a, md.pts_mm, K[sel], md.S_R, md.S_t),
                                                 width[sel])
    with clock("re_te"):
        out["re"] = M.re_deg(R_e, R_g)
        out["te"] = M.te_mm(t_e, t_g)
        out["rete"] = np.maximum(out["re"] / 5.0, out["te"] / 50.0)
    return out


_REFERENCE_TREES: dict[int, tuple[np.ndarray, SimpleNamespace]] = {}


def reference_tree(pts_mm: np.ndarray) -> SimpleNamespace:
    """The KD-tree that ADD-S used before issue 15 (scipy's defaults: median splits, leaves of
    16 points), cached per point array; shaped like :class:`lightlab.eval.metrics.ModelTree`."""
    key = id(pts_mm)
    hit = _REFERENCE_TREES.get(key)
    if hit is None or hit[0] is not pts_mm:
        hit = (pts_mm, SimpleNamespace(pts_mm=pts_mm, tree=cKDTree(np.asarray(pts_mm, dtype=np.float64))))
        _REFERENCE_TREES[key] = hit
    return hit[1]


def vsd_reference(depth_est_mm, depth_gt_mm, depth_test_mm, K, diameter_mm: float, delta_mm: float,
                  taus_rel) -> list[float]:
    """BOP19 VSD (step cost, distances normalised by the diameter) of Z-depth images (mm, 0 = none)
    of the model at the estimated pose, at the GT pose, and of the scene, with intrinsics ``K``
    (px; pixel (u, v) looks along K^-1 [u, v, 1]). One pass over the pixels per tau."""
    H, W = len(depth_test_mm), len(depth_test_mm[0])
    fx, fy, cx, cy = float(K[0][0]), float(K[1][1]), float(K[0][2]), float(K[1][2])
    pixels = []  # (visible at GT pose, visible at the estimate, |D^ - D| / diameter)
    for v in range(H):
        for u in range(W):
            # depth -> distance from the camera centre along the pixel's ray
            scale = math.sqrt(((u - cx) / fx) ** 2 + ((v - cy) / fy) ** 2 + 1.0)
            d_e = float(depth_est_mm[v][u]) * scale
            d_g = float(depth_gt_mm[v][u]) * scale
            d_t = float(depth_test_mm[v][u]) * scale
            # bop19: a model pixel is visible unless it lies more than delta behind the scene;
            # where the scene has no depth it counts as visible
            vis_g = d_g > 0 and (d_t == 0 or d_g - d_t <= delta_mm)
            vis_e = d_e > 0 and (d_t == 0 or d_e - d_t <= delta_mm or vis_g)
            if vis_g or vis_e:
                pixels.append((vis_g, vis_e, abs(d_e - d_g) / diameter_mm))
    if not pixels:
        return [1.0 for _ in taus_rel]
    out = []
    for tau in taus_rel:
        cost = 0
        for vis_g, vis_e, dist in pixels:
            if not (vis_g and vis_e):
                cost += 1  # in the union only
            elif dist >= tau:
                cost += 1  # in both, but too far apart
        out.append(cost / len(pixels))
    return out

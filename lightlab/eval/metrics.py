"""Pose-error metrics and AUC conventions (evaluation.md sections 2-3), vectorised numpy.

Conventions: poses are model -> camera, ``R`` (B, 3, 3), ``t`` (B, 3) in mm; model
points ``pts_mm`` (N, 3) are all vertices of ``models_eval``; ``K`` (B, 3, 3) or (3, 3)
in px. Every error function is batched over B estimate/GT pairs and returns (B,)
float64. Work is chunked so that at most ~``_CHUNK_ELEMS`` point coordinates are held
at once. Recall thresholds are strict (``error < threshold``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.spatial.transform import Rotation

_CHUNK_ELEMS = 250_000  # points per chunk (x3 float64 = 6 MB temporaries: cache-friendlier than larger)


def _chunks(n_batch: int, n_per_item: int):
    step = max(1, _CHUNK_ELEMS // max(1, n_per_item))
    for s in range(0, n_batch, step):
        yield slice(s, min(n_batch, s + step))


def _as_batch(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.ndim == 2:
        R = R[None]
    if t.ndim == 1:
        t = t[None]
    return R, t.reshape(-1, 3)


def transform_pts(pts_mm: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R x + t for every point and every pose: (N, 3), (B, 3, 3), (B, 3) -> (B, N, 3) mm."""
    # matmul broadcasting (N,3) @ (B,3,3) is BLAS-backed; einsum here was ~20x slower.
    return np.matmul(pts_mm, np.swapaxes(R, 1, 2)) + t[:, None, :]


def project(X_mm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection pi(X) of camera-frame points (B, N, 3) with K (B, 3, 3) -> (B, N, 2) px."""
    uvw = np.matmul(X_mm, np.swapaxes(K, 1, 2))
    return uvw[..., :2] / uvw[..., 2:3]


def _K_batch(K: np.ndarray, B: int) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    return np.broadcast_to(K, (B, 3, 3)) if K.ndim == 2 else K


# ---------------------------------------------------------------------------- ADD family
def add_mm(R_e, t_e, R_g, t_g, pts_mm) -> np.ndarray:
    """ADD = (1/N) sum_i ||(R^ x_i + t^) - (R x_i + t)||, mm. (bop ``add``)."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    out = np.empty(len(R_e))
    for sl in _chunks(len(R_e), len(pts)):
        # (R^ - R) x + (t^ - t): one transform instead of two.
        d = transform_pts(pts, R_e[sl] - R_g[sl], t_e[sl] - t_g[sl])
        out[sl] = np.sqrt((d * d).sum(axis=2)).mean(axis=1)
    return out


class ModelTree:
    """KD-tree over a model's points (mm), built once per object and reused for every ADD-S
    query of that model.

    Leaves of 32 points split at the mid-point (``balanced_tree=False``) rather than scipy's
    median-split leaves of 16: on the evaluator benchmark's models (1.5k-2.6k vertices, queries
    a few mm off the surface) queries took 0.44-0.56 us per point instead of 0.47-0.81 us,
    single-threaded, best of 5 on the shared 2-core machine. The tree's shape never changes a nearest distance."""

    LEAFSIZE = 32

    def __init__(self, pts_mm: np.ndarray):
        self.pts_mm = np.asarray(pts_mm, dtype=np.float64)
        self.tree = cKDTree(self.pts_mm, leafsize=self.LEAFSIZE, balanced_tree=False)


def adds_mm(R_e, t_e, R_g, t_g, pts_mm, tree: ModelTree | None = None) -> np.ndarray:
    """ADD-S = (1/N) sum_i min_j ||(R x_i + t) - (R^ x_j + t^)||, mm (bop ``adi`` direction:
    for each GT-posed point, the nearest estimated point).

    The GT-posed points are mapped into the estimate's model frame,
    q_i = R^T (R x_i + t - t^), so one KD-tree over the model serves every estimate
    (rigid maps preserve distances)."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    tree = tree or ModelTree(pts)
    out = np.empty(len(R_e))
    for sl in _chunks(len(R_e), len(pts)):
        RT = np.swapaxes(R_e[sl], 1, 2)
        R_rel = RT @ R_g[sl]                                           # R^T R
        t_rel = (RT @ (t_g[sl] - t_e[sl])[:, :, None])[:, :, 0]        # R^T (t - t^)
        q = transform_pts(pts, R_rel, t_rel)
        # workers=-1: the queries are independent, so use every core (exact, same result)
        dist, _ = tree.tree.query(q.reshape(-1, 3), k=1, workers=-1)
        out[sl] = dist.reshape(q.shape[0], -1).mean(axis=1)
    return out


def is_symmetric(model_info: dict) -> bool:
    """True when ``models_info`` has a non-empty ``symmetries_discrete`` or ``symmetries_continuous``."""
    return bool(model_info.get("symmetries_discrete")) or bool(model_info.get("symmetries_continuous"))


def ad_mm(R_e, t_e, R_g, t_g, pts_mm, symmetric: bool, tree: ModelTree | None = None) -> np.ndarray:
    """ADD(-S): ADD-S for symmetric objects (non-empty symmetry fields), else ADD; mm."""
    if symmetric:
        return adds_mm(R_e, t_e, R_g, t_g, pts_mm, tree)
    return add_mm(R_e, t_e, R_g, t_g, pts_mm)


# ---------------------------------------------------------------------------- re, te, Prj
def re_deg(R_e, R_g) -> np.ndarray:
    """Rotation error arccos(clip((tr(R^ R^T) - 1) / 2, -1, 1)) in degrees, (B,)."""
    R_e = np.asarray(R_e, dtype=np.float64).reshape(-1, 3, 3)
    R_g = np.asarray(R_g, dtype=np.float64).reshape(-1, 3, 3)
    tr = np.einsum("bij,bij->b", R_e, R_g)  # tr(R^ R^T) = sum_ij R^_ij R_ij
    return np.degrees(np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0)))


def re_sym_deg(R_e, R_g, S_R) -> np.ndarray:
    """Symmetry-aware rotation error in degrees, (B,): the smallest :func:`re_deg` between
    ``R_e`` and ``R_g S`` over the object's symmetry rotations ``S_R`` (K, 3, 3), identity
    included (BOP's convention: a symmetry acts in the model frame). Without declared
    symmetries it equals :func:`re_deg`."""
    R_e = np.asarray(R_e, dtype=np.float64).reshape(-1, 3, 3)
    R_g = np.asarray(R_g, dtype=np.float64).reshape(-1, 3, 3)
    best = np.full(len(R_e), np.inf)
    for S in np.asarray(S_R, dtype=np.float64).reshape(-1, 3, 3):
        best = np.minimum(best, re_deg(R_e, R_g @ S))
    return best


def te_mm(t_e, t_g) -> np.ndarray:
    """Translation error ||t - t^|| in mm, (B,)."""
    return np.linalg.norm(np.asarray(t_e, float).reshape(-1, 3) - np.asarray(t_g, float).reshape(-1, 3), axis=1)


def prj_px(R_e, t_e, R_g, t_g, pts_mm, K) -> np.ndarray:
    """Prj = (1/N) sum_i ||pi(R^ x_i + t^) - pi(R x_i + t)||, px (bop ``proj``; not
    resolution-normalised)."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    K = _K_batch(K, len(R_e))
    out = np.empty(len(R_e))
    for sl in _chunks(len(R_e), 2 * len(pts)):
        pe = project(transform_pts(pts, R_e[sl], t_e[sl]), K[sl])
        pg = project(transform_pts(pts, R_g[sl], t_g[sl]), K[sl])
        out[sl] = np.linalg.norm(pe - pg, axis=2).mean(axis=1)
    return out


# ---------------------------------------------------------------------------- symmetries, MSSD, MSPD
def symmetry_transforms(model_info: dict, max_sym_disc_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Expand a ``models_info`` entry into symmetry transforms (S_R (S, 3, 3), S_t (S, 3) mm).

    bop-format.md section 7: the identity is always included; each continuous axis is cut
    into n = ceil(pi / max_sym_disc_step) rotations of 2 pi / n (315 for 0.01) with
    t = -R offset + offset; the result is every continuous transform composed with every
    discrete one (identity included in both lists)."""
    disc_R = [np.eye(3)]
    disc_t = [np.zeros(3)]
    for i, sym in enumerate(model_info.get("symmetries_discrete") or []):
        m = np.asarray(sym, dtype=np.float64).reshape(4, 4)
        disc_R.append(m[:3, :3])
        disc_t.append(m[:3, 3])
    cont_R = [np.eye(3)]
    cont_t = [np.zeros(3)]
    for sym in model_info.get("symmetries_continuous") or []:
        axis = np.asarray(sym["axis"], dtype=np.float64)
        axis = axis / np.linalg.norm(axis)
        offset = np.asarray(sym.get("offset", [0.0, 0.0, 0.0]), dtype=np.float64)
        n = int(math.ceil(math.pi / max_sym_disc_step))
        angles = np.arange(1, n) * (2.0 * math.pi / n)
        Rs = Rotation.from_rotvec(angles[:, None] * axis[None]).as_matrix()
        cont_R.extend(Rs)
        cont_t.extend(-Rs @ offset + offset)
    cR, ct = np.asarray(cont_R), np.asarray(cont_t)
    dR, dt = np.asarray(disc_R), np.asarray(disc_t)
    # Compose: x -> Rc (Rd x + td) + tc
    S_R = np.einsum("cij,djk->cdik", cR, dR).reshape(-1, 3, 3)
    S_t = (np.einsum("cij,dj->cdi", cR, dt) + ct[:, None, :]).reshape(-1, 3)
    return S_R, S_t


def hull_points(pts_mm: np.ndarray) -> np.ndarray:
    """Convex-hull vertices of a point set (mm). The max over points of ||A x + b|| (convex
    in x) is reached on a hull vertex, so MSSD over the hull equals MSSD over all points."""
    pts = np.asarray(pts_mm, dtype=np.float64)
    if len(pts) < 5:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]
    except QhullError:  # flat or degenerate model
        return pts


def _pair_max_sq(kind: str, R_e, t_e, RS, tS, K, pts) -> np.ndarray:
    """max_i of the squared point error for aligned pairs (P,): ``kind`` "3d" compares
    R_e x + t_e with RS x + tS (mm^2), "2d" their projections with K (P, 3, 3) (px^2)."""
    P = len(R_e)
    out = np.empty(P)
    for sl in _chunks(P, len(pts) * (2 if kind == "2d" else 1)):
        if kind == "3d":
            d = transform_pts(pts, R_e[sl] - RS[sl], t_e[sl] - tS[sl])
        else:
            d = project(transform_pts(pts, R_e[sl], t_e[sl]), K[sl]) - project(transform_pts(pts, RS[sl], tS[sl]), K[sl])
        out[sl] = (d * d).sum(axis=2).max(axis=1)
    return out


#: Squared lower bounds are deflated by this relative amount before pruning: the bounds are
#: computed as R (S_R x + S_t) + t while the exact values use (R S_R) x + (R S_t + t), and the
#: two roundings differ by ~1e-15 relative, so an undeflated bound could exceed the exact value
#: of the minimising symmetry and prune it. 1e-9 is far above that rounding and costs nothing.
_LB_DEFLATE = 1.0 - 1e-9


def _sym_images(pts: np.ndarray, S_R: np.ndarray, S_t: np.ndarray) -> np.ndarray:
    """Symmetric images S_R x + S_t of model points in the model frame: (S, n, 3) mm."""
    return np.matmul(pts, np.swapaxes(S_R, 1, 2)) + S_t[:, None, :]


def _est_side(kind: str, R_e, t_e, K, sub) -> np.ndarray:
    """Estimate-posed points R^ x + t^ (B, n, 3) mm, or their projections (B, n, 2) px for "2d"."""
    E = transform_pts(sub, R_e, t_e)
    return project(E, K) if kind == "2d" else E


def _bounds_all_sym(kind: str, R_e, t_e, R_g, t_g, K, sub, S_R, S_t) -> np.ndarray:
    """Squared point error maximised over the subset ``sub`` for every (estimate, symmetry):
    (B, S), a lower bound of the squared MSSD / MSPD term of each symmetry.

    The estimate side is computed once per estimate (not once per symmetry) and the GT side as
    one transform of the precomputed symmetric images, which halves the work for MSPD."""
    B, S, n = len(R_e), len(S_R), len(sub)
    Y = _sym_images(sub, S_R, S_t).reshape(S * n, 3)
    out = np.empty((B, S))
    for sl in _chunks(B, S * n * (2 if kind == "2d" else 1)):
        E = _est_side(kind, R_e[sl], t_e[sl], K[sl], sub)                  # (C, n, k)
        G = transform_pts(Y, R_g[sl], t_g[sl])                           # (C, S n, 3)
        if kind == "2d":
            G = project(G, K[sl])
        d = G.reshape(len(E), S, n, -1) - E[:, None]
        out[sl] = (d * d).sum(axis=3).max(axis=2)
    return out


def _bounds_pairs(kind: str, R_e, t_e, R_g, t_g, K, Y, E, b, s) -> np.ndarray:
    """As :func:`_bounds_all_sym` for sparse (estimate ``b``, symmetry ``s``) pairs (P,), with the
    symmetric images ``Y`` (S, n, 3) and estimate side ``E`` (B, n, k) precomputed: (P,)."""
    out = np.empty(len(b))
    n = Y.shape[1]
    for sl in _chunks(len(b), n * (2 if kind == "2d" else 1)):
        bb, ss = b[sl], s[sl]
        G = np.matmul(Y[ss], np.swapaxes(R_g[bb], 1, 2)) + t_g[bb][:, None, :]  # (P, n, 3)
        if kind == "2d":
            G = project(G, K[bb])
        d = G - E[bb]
        out[sl] = (d * d).sum(axis=2).max(axis=1)
    return out


def _subset(pts: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced through the model's point order."""
    return pts[np.linspace(0, len(pts) - 1, n).round().astype(np.int64)]


def _sym_min_max(kind: str, R_e, t_e, R_g, t_g, K, pts, S_R, S_t, n_sub: int = 64,
                 n_coarse: int = 8) -> np.ndarray:
    """min over symmetries of max over points of the point error (MSSD "3d" / MSPD "2d").

    Exact branch and bound. The max over any subset of the points is a lower bound for each
    symmetry. Bounds are tightened in stages, each only where it can still matter:

    1. an ``n_coarse``-point bound for every (estimate, symmetry);
    2. the symmetry of lowest coarse bound is evaluated on all points: an upper bound ``best``;
    3. an ``n_sub``-point bound only for the symmetries whose coarse bound is below ``best``;
    4. symmetries are evaluated on all points in increasing bound order, per estimate, until
       every remaining bound is >= the best value found.

    Equal to brute force (every exact value is computed as :func:`_pair_max_sq` does); most of
    the 315 continuous-symmetry steps get only the coarse bound."""
    B, S = len(R_e), len(S_R)
    RS_all = lambda idx, s: R_g[idx] @ S_R[s]  # noqa: E731
    tS_all = lambda idx, s: (R_g[idx] @ S_t[s][:, :, None])[:, :, 0] + t_g[idx]  # noqa: E731
    if S == 1 or len(pts) <= 2 * n_sub:
        # Every symmetry on every point: nothing to bound.
        out = np.empty(B)
        step = max(1, _CHUNK_ELEMS // max(1, S * len(pts)))
        for s0 in range(0, B, step):
            idx = np.arange(s0, min(B, s0 + step))
            ii = np.repeat(idx, S)
            ss = np.tile(np.arange(S), len(idx))
            val = _pair_max_sq(kind, R_e[ii], t_e[ii], RS_all(ii, ss), tS_all(ii, ss), K[ii], pts)
            out[idx] = val.reshape(len(idx), S).min(axis=1)
        return np.sqrt(out)

    def exact(idx, s):
        return _pair_max_sq(kind, R_e[idx], t_e[idx], RS_all(idx, s), tS_all(idx, s), K[idx], pts)

    rows = np.arange(B)
    lb = _bounds_all_sym(kind, R_e, t_e, R_g, t_g, K, _subset(pts, n_coarse), S_R, S_t) * _LB_DEFLATE
    s0 = lb.argmin(axis=1)
    best = exact(rows, s0)
    lb[rows, s0] = np.inf
    b, s = np.nonzero(lb < best[:, None])
    if b.size:
        sub = _subset(pts, n_sub)
        Y = _sym_images(sub, S_R, S_t)
        E = _est_side(kind, R_e, t_e, K, sub)
        fine = _bounds_pairs(kind, R_e, t_e, R_g, t_g, K, Y, E, b, s) * _LB_DEFLATE
        lb[b, s] = np.maximum(lb[b, s], fine)
    while True:
        s_next = lb.argmin(axis=1)
        bound = lb[rows, s_next]
        idx = np.flatnonzero(bound < best)
        if idx.size == 0:
            break
        s = s_next[idx]
        best[idx] = np.minimum(best[idx], exact(idx, s))
        lb[idx, s] = np.inf
    return np.sqrt(best)


def mssd_mm(R_e, t_e, R_g, t_g, pts_mm, S_R, S_t, *, pts_are_hull: bool = False) -> np.ndarray:
    """MSSD = min_S max_i ||(R^ x_i + t^) - (R (S_R x_i + S_t) + t)||, mm (bop ``mssd``).

    Evaluated on the convex-hull vertices (exact, see :func:`hull_points`) unless the
    caller already passes them (``pts_are_hull``)."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64) if pts_are_hull else hull_points(pts_mm)
    S_R = np.asarray(S_R, float).reshape(-1, 3, 3)
    S_t = np.asarray(S_t, float).reshape(-1, 3)
    K = np.broadcast_to(np.eye(3), (len(R_e), 3, 3))
    return _sym_min_max("3d", R_e, t_e, R_g, t_g, K, pts, S_R, S_t)


def mspd_px(R_e, t_e, R_g, t_g, pts_mm, K, S_R, S_t) -> np.ndarray:
    """MSPD = min_S max_i ||pi(R^ x_i + t^) - pi(R (S_R x_i + S_t) + t)||, px (bop ``mspd``),
    over all points (projection is not affine, so no hull shortcut). Not yet scaled by
    640 / width: see :func:`mspd_normalised`."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    K = _K_batch(K, len(R_e))
    S_R = np.asarray(S_R, float).reshape(-1, 3, 3)
    S_t = np.asarray(S_t, float).reshape(-1, 3)
    return _sym_min_max("2d", R_e, t_e, R_g, t_g, K, pts, S_R, S_t)


def add_mssd_nosym_mm(R_e, t_e, R_g, t_g, pts_mm) -> tuple[np.ndarray, np.ndarray]:
    """ADD and MSSD (mm) of an object without symmetries (the identity alone), from one pass:
    both reduce the same point errors d_i = (R^ - R) x_i + (t^ - t), ADD by the mean of
    ||d_i|| and MSSD by the max. Same values as :func:`add_mm` and :func:`mssd_mm` (the max
    over all points equals the max over the hull vertices, up to rounding in the last bit)."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    add, mssd = np.empty(len(R_e)), np.empty(len(R_e))
    for sl in _chunks(len(R_e), len(pts)):
        d = transform_pts(pts, R_e[sl] - R_g[sl], t_e[sl] - t_g[sl])
        sq = (d * d).sum(axis=2)
        add[sl] = np.sqrt(sq).mean(axis=1)
        mssd[sl] = np.sqrt(sq.max(axis=1))
    return add, mssd


def prj_mspd_nosym_px(R_e, t_e, R_g, t_g, pts_mm, K) -> tuple[np.ndarray, np.ndarray]:
    """Prj and MSPD (px, MSPD not yet scaled by 640 / width) of an object without symmetries,
    from one projection of both poses: the mean and the max of the same 2D point errors. Same
    values as :func:`prj_px` and :func:`mspd_px`."""
    R_e, t_e = _as_batch(R_e, t_e)
    R_g, t_g = _as_batch(R_g, t_g)
    pts = np.asarray(pts_mm, dtype=np.float64)
    K = _K_batch(K, len(R_e))
    prj, mspd = np.empty(len(R_e)), np.empty(len(R_e))
    for sl in _chunks(len(R_e), 2 * len(pts)):
        d = project(transform_pts(pts, R_e[sl], t_e[sl]), K[sl]) - project(transform_pts(pts, R_g[sl], t_g[sl]), K[sl])
        sq = (d * d).sum(axis=2)
        prj[sl] = np.sqrt(sq).mean(axis=1)
        mspd[sl] = np.sqrt(sq.max(axis=1))
    return prj, mspd


def mspd_normalised(mspd: np.ndarray, image_width_px) -> np.ndarray:
    """MSPD scaled by 640 / image width (bop scoring), so thresholds 5..50 px refer to a
    640-px-wide image."""
    return np.asarray(mspd, dtype=np.float64) * (640.0 / np.asarray(image_width_px, dtype=np.float64))


# ---------------------------------------------------------------------------- recall, AR, AUC
# bop_toolkit's own expressions (eval_bop19_pose.py): np.arange(0.05, 0.51, 0.05) holds 0.3 where
# np.arange(1, 11) * 0.05 holds 0.30000000000000004, which decides an error of exactly 0.3 d.
MSSD_THRESHOLDS_REL = np.arange(0.05, 0.51, 0.05)   # x diameter
MSPD_THRESHOLDS_PX = np.arange(5, 51, 5).astype(np.float64)   # px at 640 width (exact integers)


def recall(errors, threshold) -> float:
    """Fraction of errors strictly below ``threshold`` (inf = failure)."""
    e = np.asarray(errors, dtype=np.float64)
    return float(np.mean(e < threshold)) if e.size else float("nan")


def ar_per_target(errors, thresholds) -> np.ndarray:
    """Per-target fraction of thresholds passed (strict <). Its mean over targets equals the
    mean over thresholds of the pooled recall (BOP AR for one error type)."""
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(thresholds, dtype=np.float64)
    return (e[..., None] < th).mean(axis=-1)


def auc_exact(errors, t_max: float) -> float:
    """Exact area under the accuracy curve over [0, t_max], normalised to [0, 1]:
    (1/n) sum_i max(0, 1 - e_i / t_max). lightlab's default convention."""
    e = np.asarray(errors, dtype=np.float64)
    return float(np.mean(np.clip(1.0 - e / t_max, 0.0, None))) if e.size else float("nan")


def auc_voc(errors, t_max: float) -> float:
    """VOC/PVN3D/PoseCNN convention (right-end rectangles; errors > t_max dropped, acc_k = k/n):
    (1/t_max)[sum_k (e_(k) - e_(k-1)) acc_k + (t_max - e_(m)) acc_m], in [0, 1]."""
    e = np.asarray(errors, dtype=np.float64)
    n = e.size
    kept = np.sort(e[e <= t_max])
    m = kept.size
    if m == 0:
        return 0.0
    acc = np.arange(1, m + 1) / n
    widths = np.diff(np.concatenate([[0.0], kept]))
    return float(((widths * acc).sum() + (t_max - kept[-1]) * acc[-1]) / t_max)


def auc_gen6d(errors, t_max: float) -> float:
    """Gen6D ``compute_auc`` convention: trapezoids through (0, 0) and (e_(k), k/n) for
    e_(k) < t_max, closed flat to t_max; in [0, 1]."""
    e = np.asarray(errors, dtype=np.float64)
    n = e.size
    kept = np.sort(e[e < t_max])
    m = kept.size
    if m == 0:
        return 0.0
    acc = np.arange(0, m + 1) / n
    widths = np.diff(np.concatenate([[0.0], kept]))
    area = (widths * (acc[:-1] + acc[1:]) / 2.0).sum() + (t_max - kept[-1]) * acc[-1]
    return float(area / t_max)


def auc_bop_grid(errors, t_max: float, m: int = 10) -> float:
    """BOP-style grid mean (1/m) sum_k F(k t_max / m), strict <; in [0, 1]."""
    th = np.arange(1, m + 1) * (t_max / m)
    return float(ar_per_target(errors, th).mean())


AUC_CONVENTIONS = {"exact": auc_exact, "voc": auc_voc, "gen6d": auc_gen6d, "bop_grid": auc_bop_grid}

"""Pose geometry for the model family (pure numpy; no torch).

Units: translations and points in mm unless a name says otherwise; pixels use OpenCV's
convention (integer coordinates are pixel centres); rotations are model -> camera.
"""

from __future__ import annotations

import numpy as np


def kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rigid (R, t) minimising sum w ||R src_i + t - dst_i||^2, with the reflection fix.

    src, dst: (N, 3), N >= 3 non-collinear. Returns R (3, 3) with det +1 and t (3,).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    w = np.ones(len(src)) if weights is None else np.asarray(weights, np.float64)
    w = w / w.sum()
    ca = (w[:, None] * src).sum(0)
    cb = (w[:, None] * dst).sum(0)
    h = (src - ca).T @ (w[:, None] * (dst - cb))
    u, _, vt = np.linalg.svd(h)
    r = vt.T @ u.T
    if np.linalg.det(r) < 0:  # reflection: flip the last row of V^T and recompute
        vt = vt.copy()
        vt[-1] *= -1
        r = vt.T @ u.T
    return r, cb - r @ ca


def view_direction(R: np.ndarray, t_mm: np.ndarray) -> np.ndarray:
    """Unit direction from the object origin to the camera, in the object frame: -R^T t / |t|
    (how references are chosen and matched)."""
    return -(R.T @ t_mm) / np.linalg.norm(t_mm)


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about the camera's optical axis (in-plane rotation)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at_rotation(ray: np.ndarray) -> np.ndarray:
    """R_look(n): the rotation taking camera coordinates to a virtual camera whose +Z is the
    ray ``n`` and whose +Y stays as close as possible to the camera's +Y (R_look n = |n| e_z)."""
    z = np.asarray(ray, np.float64) / np.linalg.norm(ray)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def pixel_ray(K: np.ndarray, p_px: np.ndarray) -> np.ndarray:
    """n = K^-1 [p; 1] for a pixel p (2,)."""
    return np.linalg.solve(K, np.array([p_px[0], p_px[1], 1.0]))


def compose_pose(K_q: np.ndarray, p_px: np.ndarray, scale_r2q: float, angle_rad: float,
                 R_ref_la: np.ndarray, d_ref_mm: float, f_ref_px: float,
                 c_obj_mm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gen6D's initial pose (models.md section 1) from the detected centre ``p_px``, the
    reference-to-query scale, the in-plane angle and a reference given in its look-at frame
    (``R_ref_la`` = R_look(n_ref) R_ref, distance ``d_ref_mm``, focal ``f_ref_px``).

    Returns (R_q, t_q mm)."""
    c_obj = np.zeros(3) if c_obj_mm is None else np.asarray(c_obj_mm, np.float64)
    n = pixel_ray(K_q, p_px)
    f_q = 0.5 * (K_q[0, 0] + K_q[1, 1])
    c_pp = np.array([K_q[0, 2], K_q[1, 2]])
    f_q_eff = np.sqrt(f_q**2 + np.sum((np.asarray(p_px) - c_pp) ** 2))
    d_q = d_ref_mm * f_q_eff / (f_ref_px * scale_r2q)
    X = d_q * n / np.linalg.norm(n)
    R_q = look_at_rotation(n).T @ rot_z(angle_rad) @ R_ref_la
    return R_q, X - R_q @ c_obj


def reference_lookat(K: np.ndarray, R: np.ndarray, t_mm: np.ndarray) -> tuple[np.ndarray, float]:
    """A posed view in its look-at frame: (R_look(n) R, |t|) with n the ray to the centre."""
    n = np.asarray(t_mm, np.float64)
    return look_at_rotation(n) @ R, float(np.linalg.norm(n))


def inplane_angle(R_q_la: np.ndarray, R_r_la: np.ndarray) -> float:
    """In-plane angle (rad) of R_q_la R_r_la^T read as a rotation about z."""
    rel = R_q_la @ R_r_la.T
    return float(np.arctan2(rel[1, 0], rel[0, 0]))


def project(K: np.ndarray, X_mm: np.ndarray) -> np.ndarray:
    """Pinhole projection of (N, 3) camera points to (N, 2) px."""
    X = np.atleast_2d(X_mm)
    uvw = X @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def decode_detection(score: np.ndarray, log2_scale: np.ndarray, offset: np.ndarray,
                     stride: int = 8) -> tuple[np.ndarray, float, float]:
    """Gen6D decoding: argmax cell (row i, col j) of ``score`` (h, w); offset (2, h, w) as
    (dx, dy) in cells; pixel = (cell + offset + 0.5) * stride - 0.5; scale = 2^s.
    Returns (pixel (x, y) in the detector's input px, scale_r2q, peak score)."""
    i, j = np.unravel_index(int(np.argmax(score)), score.shape)
    px = (np.array([j, i], np.float64) + offset[:, i, j] + 0.5) * stride - 0.5
    return px, float(2.0 ** log2_scale[i, j]), float(score[i, j])


def farthest_point_sampling(points: np.ndarray, n: int, start_index: int = 0) -> np.ndarray:
    """Indices of ``n`` farthest points (deterministic for a fixed start index)."""
    pts = np.asarray(points, np.float64)
    n = min(n, len(pts))
    idx = [int(start_index)]
    dist = np.linalg.norm(pts - pts[start_index], axis=1)
    for _ in range(n - 1):
        nxt = int(np.argmax(dist))
        idx.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(pts - pts[nxt], axis=1))
    return np.array(idx, dtype=np.int64)


def offsets_to_votes(points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """PVN3D convention: offset = point - keypoint, so vote = point - offset.
    points (N, 3), offsets (N, K, 3) or (N, 3) -> votes of the same shape as offsets."""
    p = np.asarray(points, np.float64)
    o = np.asarray(offsets, np.float64)
    return (p[:, None, :] - o) if o.ndim == 3 else p - o


def mean_shift(votes: np.ndarray, bandwidth: float, max_iter: int = 100,
               tol_frac: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian mean-shift from every vote; returns (mode (3,), inlier mask (N,)).

    Stops when every shift is below ``tol_frac`` x bandwidth or after ``max_iter`` steps. The
    mode with the most votes within one bandwidth wins (PVN3D's rule). O(N^2) memory."""
    v = np.asarray(votes, np.float64)
    x = v.copy()
    for _ in range(max_iter):
        d2 = ((x[:, None, :] - v[None, :, :]) ** 2).sum(-1)
        w = np.exp(-0.5 * d2 / bandwidth**2)
        nx = (w @ v) / w.sum(1, keepdims=True)
        shift = np.linalg.norm(nx - x, axis=1).max()
        x = nx
        if shift < tol_frac * bandwidth:
            break
    counts = (np.linalg.norm(x[:, None, :] - v[None, :, :], axis=-1) < bandwidth).sum(1)
    mode = x[int(np.argmax(counts))]
    inliers = np.linalg.norm(v - mode, axis=1) < bandwidth
    return mode, inliers

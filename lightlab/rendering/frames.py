"""OpenCV <-> Mitsuba camera conversion: the ONE place it lives.

- Mitsuba camera space: +X left, +Y up, +Z forward. OpenCV: +X right, +Y down,
  +Z forward. Hence ``R_c2w_mi = R_c2w_cv @ diag(-1, -1, 1)``.
- Half-pixel convention: OpenCV puts the centre of pixel i at u = i; Mitsuba's
  pixel i spans film coordinates [i, i + 1). A centred principal point is thus
  ``cx = W/2 - 0.5``.
- ``principal_point_offset_x/y`` are fractions of the film width/height and, as
  measured on Mitsuba 3.9.1 (pinned by ``tests/test_render_frames.py``), a
  positive offset moves the principal point towards smaller u/v:
  ``cx = W/2 - 0.5 - ppx * W`` and ``cy = H/2 - 0.5 - ppy * H``.

Pure numpy except :func:`to_mitsuba_transform` (a variant must be set before it is called).
"""

from __future__ import annotations

import math

import mitsuba as mi
import numpy as np

from lightlab.errors import LightlabError

FLIP_CV_MI = np.diag([-1.0, -1.0, 1.0])


def check_intrinsics(K: np.ndarray, where: str = "camera.K") -> None:
    """Reject K that Mitsuba's ``perspective`` sensor cannot represent (fx != fy, skew)."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise LightlabError("camera matrix must be 3x3", where=where, expected="(3, 3)",
                            found=str(K.shape))
    fx, fy = K[0, 0], K[1, 1]
    if not (fx > 0 and fy > 0):
        raise LightlabError("focal lengths must be positive", where=where,
                            expected="fx > 0 and fy > 0", found=f"fx={fx}, fy={fy}")
    if abs(fx - fy) > 1e-9 * max(abs(fx), 1.0):
        raise LightlabError("Mitsuba's perspective camera has one fov; fx and fy must be equal",
                            where=where, expected="fx == fy (square pixels)",
                            found=f"fx={fx}, fy={fy}")
    if abs(K[0, 1]) > 1e-12 or abs(K[1, 0]) > 1e-12 or abs(K[2, 0]) > 1e-12 \
            or abs(K[2, 1]) > 1e-12 or abs(K[2, 2] - 1.0) > 1e-12:
        raise LightlabError("camera matrix must have zero skew and last row (0, 0, 1)",
                            where=where, expected="[[fx,0,cx],[0,fy,cy],[0,0,1]]",
                            found=str(K.tolist()))


def R_c2w_mitsuba(R_w2c: np.ndarray) -> np.ndarray:
    """Mitsuba camera-to-world rotation from the OpenCV world-to-camera rotation."""
    return np.asarray(R_w2c, dtype=np.float64).T @ FLIP_CV_MI


def R_w2c_opencv(R_c2w_mi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`R_c2w_mitsuba`: OpenCV world-to-camera rotation."""
    return (np.asarray(R_c2w_mi, dtype=np.float64) @ FLIP_CV_MI).T


def camera_to_world_mi(R_w2c: np.ndarray, t_w2c_m: np.ndarray) -> np.ndarray:
    """4x4 Mitsuba sensor ``to_world`` (m) from the OpenCV extrinsics."""
    R_w2c = np.asarray(R_w2c, dtype=np.float64)
    C = -R_w2c.T @ np.asarray(t_w2c_m, dtype=np.float64).reshape(3)
    M = np.eye(4)
    M[:3, :3] = R_c2w_mitsuba(R_w2c)
    M[:3, 3] = C
    return M


def fov_x_deg(K: np.ndarray, width: int) -> float:
    """Horizontal field of view (deg) for ``fov_axis='x'``: fx = (W/2) / tan(fov/2)."""
    return math.degrees(2.0 * math.atan(0.5 * width / float(K[0, 0])))


def principal_point_offset(K: np.ndarray, width: int, height: int) -> tuple[float, float]:
    """Mitsuba ``principal_point_offset_x/y`` (fractions of the film) for OpenCV (cx, cy) in px."""
    cx, cy = float(K[0, 2]), float(K[1, 2])
    return ((0.5 * width - 0.5 - cx) / width, (0.5 * height - 0.5 - cy) / height)


def intrinsics_from_mitsuba(fov_x: float, ppx: float, ppy: float, width: int,
                            height: int) -> np.ndarray:
    """OpenCV K (px) from Mitsuba's fov (deg, axis x) and principal point offsets."""
    f = 0.5 * width / math.tan(math.radians(fov_x) / 2.0)
    return np.array([[f, 0.0, 0.5 * width - 0.5 - ppx * width],
                     [0.0, f, 0.5 * height - 0.5 - ppy * height],
                     [0.0, 0.0, 1.0]])


def perspective_params(K: np.ndarray, width: int, height: int, R_w2c: np.ndarray,
                       t_w2c_m: np.ndarray) -> dict:
    """Plain-number sensor parameters: ``to_world`` (4x4 ndarray), ``fov`` (deg),
    ``principal_point_offset_x/y`` (film fractions). Raises LightlabError for K with
    fx != fy or skew."""
    check_intrinsics(K)
    ppx, ppy = principal_point_offset(K, width, height)
    return {"to_world": camera_to_world_mi(R_w2c, t_w2c_m), "fov": fov_x_deg(K, width),
            "principal_point_offset_x": ppx, "principal_point_offset_y": ppy}


def to_mitsuba_transform(M: np.ndarray):
    """A 4x4 ndarray as ``mi.ScalarTransform4f`` (a variant must be set)."""
    return mi.ScalarTransform4f(np.asarray(M, dtype=np.float64).tolist())


def perspective_sensor_dict(K: np.ndarray, width: int, height: int, R_w2c: np.ndarray,
                            t_w2c_m: np.ndarray, *, spp: int, rfilter: str,
                            near_clip_m: float = 0.001, far_clip_m: float = 1000.0) -> dict:
    """Mitsuba ``perspective`` sensor dict (float32 RGB ``hdrfilm``, ``independent`` sampler);
    ``spp`` and ``rfilter`` come from the plan's :class:`~lightlab.types.RenderSettings`."""
    p = perspective_params(K, width, height, R_w2c, t_w2c_m)
    if rfilter not in ("box", "gaussian"):
        raise LightlabError("unsupported reconstruction filter", where="render.rfilter",
                            expected="box or gaussian", found=rfilter)
    return {
        "type": "perspective",
        "fov_axis": "x",
        "fov": p["fov"],
        "principal_point_offset_x": p["principal_point_offset_x"],
        "principal_point_offset_y": p["principal_point_offset_y"],
        "near_clip": near_clip_m,
        "far_clip": far_clip_m,
        "to_world": to_mitsuba_transform(p["to_world"]),
        "film": {"type": "hdrfilm", "width": int(width), "height": int(height),
                 "pixel_format": "rgb", "component_format": "float32",
                 "rfilter": {"type": rfilter}},
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }


def pixel_rays_world(K: np.ndarray, width: int, height: int, R_w2c: np.ndarray,
                     t_w2c_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit world-space ray directions (H*W, 3) through OpenCV pixel centres (integer u, v),
    row-major (v, u), and the camera centre (3,) in m. Direction in camera = K^-1 [u, v, 1]."""
    return pixel_rays_world_window(K, (0, width, 0, height), R_w2c, t_w2c_m)


def pixel_rays_world_window(K: np.ndarray, window: tuple[int, int, int, int], R_w2c: np.ndarray,
                            t_w2c_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`pixel_rays_world` for the pixel window u in [u0, u1), v in [v0, v1)
    (``window = (u0, u1, v0, v1)``), row-major."""
    u0, u1, v0, v1 = window
    R_w2c = np.asarray(R_w2c, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    # K is upper triangular with zero skew (check_intrinsics): invert it in closed form.
    x = (np.arange(u0, u1, dtype=np.float64) - K[0, 2]) / K[0, 0]
    y = (np.arange(v0, v1, dtype=np.float64) - K[1, 2]) / K[1, 1]
    xx, yy = np.meshgrid(x, y)
    d_cam = np.stack([xx.ravel(), yy.ravel(), np.ones(xx.size)], axis=1)
    d_world = d_cam @ R_w2c  # rows: (R_w2c^T d)^T
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    C = -R_w2c.T @ np.asarray(t_w2c_m, dtype=np.float64).reshape(3)
    return d_world, C


def projected_bbox_px(points_w: np.ndarray, K: np.ndarray, width: int, height: int,
                      R_w2c: np.ndarray, t_w2c_m: np.ndarray, pad_px: int = 1
                      ) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, u1, v0, v1) that contains the projection of every triangle spanned
    by ``points_w`` (m), clipped to the image; None if it is off-image. Falls back to the
    whole image when a point is not in front of the camera (the projection is then unbounded)."""
    R_w2c = np.asarray(R_w2c, dtype=np.float64)
    Xc = np.asarray(points_w, dtype=np.float64) @ R_w2c.T + np.asarray(t_w2c_m, dtype=np.float64)
    if len(Xc) == 0:
        return None
    if np.any(Xc[:, 2] <= 1e-9):
        return (0, width, 0, height)
    u = K[0, 0] * Xc[:, 0] / Xc[:, 2] + K[0, 2]
    v = K[1, 1] * Xc[:, 1] / Xc[:, 2] + K[1, 2]
    u0 = max(int(np.floor(u.min())) - pad_px, 0)
    u1 = min(int(np.ceil(u.max())) + pad_px + 1, width)
    v0 = max(int(np.floor(v.min())) - pad_px, 0)
    v1 = min(int(np.ceil(v.max())) + pad_px + 1, height)
    if u0 >= u1 or v0 >= v1:
        return None
    return (u0, u1, v0, v1)


def unit_vector(v, where: str) -> np.ndarray:
    """``v`` (3,) normalised; LightlabError naming ``where`` for a zero or non-finite vector."""
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not n > 0 or not np.isfinite(n):
        raise LightlabError("direction must be a non-zero finite 3-vector", where=where,
                            expected="(x, y, z) with |v| > 0", found=str(list(a)))
    return a / n


def look_at_matrix(origin, target, where: str) -> np.ndarray:
    """4x4 local-to-world (m) with local +Z towards ``target`` (Mitsuba's look_at convention)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    z = unit_vector(np.asarray(target, dtype=np.float64) - o, where)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, o
    return M


def scale_matrix(sx: float, sy: float, sz: float) -> np.ndarray:
    """4x4 axis scaling."""
    return np.diag([sx, sy, sz, 1.0])

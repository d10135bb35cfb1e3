"""OpenCV <-> Mitsuba camera conversion, pinned against Mitsuba's own sensor rays."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.errors import LightlabError
from lightlab.plan.geometry import canvas_3x_intrinsics
from lightlab.rendering import frames
from lightlab.rendering.backend import set_variant


def _mitsuba_dirs_cv(K, W, H, R_w2c, t_w2c, pix):
    """Directions of Mitsuba's sensor rays at OpenCV pixel centres, in OpenCV camera axes."""
    set_variant("llvm_ad_rgb")
    import mitsuba as mi

    sensor = mi.load_dict(frames.perspective_sensor_dict(K, W, H, R_w2c, t_w2c, spp=1, rfilter="box"))
    out, origins = [], []
    for u, v in pix:
        ray, _ = sensor.sample_ray(0.0, 0.0, mi.Point2f((u + 0.5) / W, (v + 0.5) / H),
                                   mi.Point2f(0.5, 0.5))
        d_world = np.array(ray.d, dtype=np.float64).ravel()
        out.append(R_w2c @ d_world)
        origins.append(np.array(ray.o, dtype=np.float64).ravel())
    return np.array(out), np.array(origins)


@pytest.mark.parametrize("dx,dy", [(0.0, 0.0), (7.0, -4.0), (-11.5, 9.25)])
def test_sensor_rays_reproduce_K(dx, dy):
    W, H = 64, 48
    K = np.array([[55.0, 0, W / 2 - 0.5 + dx], [0, 55.0, H / 2 - 0.5 + dy], [0, 0, 1]])
    R_w2c = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    t_w2c = np.array([0.1, -0.2, 1.5])
    pix = [(0, 0), (63, 0), (0, 47), (63, 47), (31, 23), (10, 37)]
    d_mi, o_mi = _mitsuba_dirs_cv(K, W, H, R_w2c, t_w2c, pix)
    d_cv = np.linalg.solve(K, np.array([[u, v, 1.0] for u, v in pix]).T).T
    d_cv /= np.linalg.norm(d_cv, axis=1, keepdims=True)
    np.testing.assert_allclose(d_mi, d_cv, atol=2e-6)
    # Rays start at the camera centre (plus the near-clip offset along the ray).
    C = -R_w2c.T @ t_w2c
    assert np.all(np.linalg.norm(o_mi - C, axis=1) < 2e-3)
    # A half-pixel error would show up as an angle of ~0.5/55 rad >> the tolerance above.
    assert 0.5 / 55.0 > 100 * 2e-6


def test_principal_point_offset_sign_and_scale():
    W, H = 64, 48
    K = np.array([[50.0, 0, 25.1], [0, 50.0, 21.1], [0, 0, 1]])
    ppx, ppy = frames.principal_point_offset(K, W, H)
    # Measured: a positive offset moves the principal point towards smaller u, v.
    assert ppx == pytest.approx((31.5 - 25.1) / 64) and ppy == pytest.approx((23.5 - 21.1) / 48)
    K2 = frames.intrinsics_from_mitsuba(frames.fov_x_deg(K, W), ppx, ppy, W, H)
    np.testing.assert_allclose(K2, K, atol=1e-9)
    centred = np.array([[50.0, 0, 31.5], [0, 50, 23.5], [0, 0, 1]])
    assert frames.principal_point_offset(centred, W, H) == (0.0, 0.0)


def test_axis_flip():
    R_w2c = Rotation.from_euler("zyx", [30, 10, -70], degrees=True).as_matrix()
    R_mi = frames.R_c2w_mitsuba(R_w2c)
    np.testing.assert_allclose(R_mi[:, 0], -R_w2c[0])  # Mitsuba +X = OpenCV -X (left)
    np.testing.assert_allclose(R_mi[:, 1], -R_w2c[1])  # Mitsuba +Y = up = OpenCV -Y
    np.testing.assert_allclose(R_mi[:, 2], R_w2c[2])  # both forward
    np.testing.assert_allclose(frames.R_w2c_opencv(R_mi), R_w2c, atol=1e-12)


def test_rejects_unrepresentable_K():
    with pytest.raises(LightlabError, match="fx and fy must be equal"):
        frames.check_intrinsics(np.array([[50.0, 0, 10], [0, 51.0, 10], [0, 0, 1]]))
    with pytest.raises(LightlabError, match="skew"):
        frames.check_intrinsics(np.array([[50.0, 0.3, 10], [0, 50.0, 10], [0, 0, 1]]))
    with pytest.raises(LightlabError):
        frames.check_intrinsics(np.eye(2))


def test_pixel_rays_and_3x_canvas():
    W, H = 8, 6
    K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])
    d, C = frames.pixel_rays_world(K, W, H, np.eye(3), np.array([0.0, 0.0, -2.0]))
    np.testing.assert_allclose(C, [0, 0, 2.0])
    # pixel (u=3, v=2): K^-1 [3, 2, 1] = (-0.05, -0.05, 1)
    ref = np.array([-0.05, -0.05, 1.0]) / np.linalg.norm([-0.05, -0.05, 1.0])
    np.testing.assert_allclose(d[2 * W + 3], ref, atol=1e-12)
    K3 = canvas_3x_intrinsics(K, W, H)
    assert K3[0, 2] == 3.5 + 8 and K3[1, 2] == 2.5 + 6
    d3, _ = frames.pixel_rays_world(K3, 3 * W, 3 * H, np.eye(3), np.zeros(3))
    np.testing.assert_allclose(d3[(2 + H) * 3 * W + (3 + W)], ref, atol=1e-12)

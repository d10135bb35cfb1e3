"""Tests for lightlab.plan.geometry: look-at, intrinsics, projection, pose algebra."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lightlab.errors import LightlabError
from lightlab.plan.geometry import (compose, fov_from_intrinsics, intrinsics_from_fov, invert,
                                    look_at_w2c, pose_m2c, project_points, validate_intrinsics)

W, H = 640, 480
K = intrinsics_from_fov(W, H, 60.0)


def _is_rotation(R):
    return np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)


def test_look_at_hand_computed_side_view():
    # Camera on +X looking at the origin with Z up: right is world +Y, down is -Z.
    R, t = look_at_w2c((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(R, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(t, [0, 0, 1], atol=1e-15)


def test_look_at_target_at_principal_point_and_up_is_up():
    eye, target = np.array([0.7, 0.4, 0.5]), np.array([0.05, -0.02, 0.03])
    R, t = look_at_w2c(eye, target)
    assert _is_rotation(R)
    np.testing.assert_allclose(-R.T @ t, eye, atol=1e-12)  # camera centre
    uv = project_points(K, R, t, [target, target + [0, 0, 0.05], target + [0, 0, -0.05]])
    np.testing.assert_allclose(uv[0], [K[0, 2], K[1, 2]], atol=1e-9)
    # A point above the target lies straight up in the image (same u, smaller v).
    assert uv[1, 1] < uv[0, 1] - 10 and abs(uv[1, 0] - uv[0, 0]) < 1e-9
    assert uv[2, 1] > uv[0, 1] + 10


def test_look_at_roll_rotates_image_counter_clockwise():
    eye, target = np.array([0.0, -0.8, 0.4]), np.zeros(3)
    above = target + [0, 0, 0.05]
    R0, t0 = look_at_w2c(eye, target)
    R90, t90 = look_at_w2c(eye, target, roll_deg=90.0)
    assert _is_rotation(R90)
    # Optical axis unchanged by roll.
    np.testing.assert_allclose(R90[2], R0[2], atol=1e-12)
    d0 = project_points(K, R0, t0, [above])[0] - K[:2, 2]
    d90 = project_points(K, R90, t90, [above])[0] - K[:2, 2]
    assert d0[1] < 0 and abs(d0[0]) < 1e-9          # up at roll 0
    assert d90[0] < 0 and abs(d90[1]) < 1e-9        # left at roll +90
    np.testing.assert_allclose(np.linalg.norm(d90), np.linalg.norm(d0), rtol=1e-9)
    R30, t30 = look_at_w2c(eye, target, roll_deg=30.0)
    d30 = project_points(K, R30, t30, [above])[0] - K[:2, 2]
    # Image vector rotated by -30 deg in (u right, v down) coordinates = CCW on screen.
    ang = math.radians(-30.0)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    np.testing.assert_allclose(d30, rot @ d0, atol=1e-6)


def test_look_at_top_down_fallback():
    R, t = look_at_w2c((0.1, 0.2, 1.0), (0.1, 0.2, 0.0))
    assert _is_rotation(R) and np.all(np.isfinite(R))
    np.testing.assert_allclose(R[2], [0, 0, -1], atol=1e-12)
    uv = project_points(K, R, t, [[0.1, 0.2, 0.0], [0.1, 0.3, 0.0], [0.2, 0.2, 0.0]])
    np.testing.assert_allclose(uv[0], K[:2, 2], atol=1e-9)
    assert uv[1, 1] < uv[0, 1] and abs(uv[1, 0] - uv[0, 0]) < 1e-9   # +Y world is image up
    assert uv[2, 0] > uv[0, 0] and abs(uv[2, 1] - uv[0, 1]) < 1e-9   # +X world is image right
    # From below (anti-parallel) also works.
    Rb, _ = look_at_w2c((0, 0, -1.0), (0, 0, 0))
    assert _is_rotation(Rb)


def test_look_at_rejects_coincident_eye_and_target():
    with pytest.raises(LightlabError, match="coincide"):
        look_at_w2c((1, 2, 3), (1, 2, 3))


def test_intrinsics_from_fov_values_and_round_trip():
    assert K[0, 2] == W / 2 - 0.5 == 319.5 and K[1, 2] == H / 2 - 0.5 == 239.5
    np.testing.assert_allclose(K[0, 0], 320.0 / math.tan(math.radians(30.0)), rtol=1e-15)
    assert K[0, 0] == K[1, 1] and K[0, 1] == 0.0
    Ky = intrinsics_from_fov(W, H, 45.0, axis="y")
    np.testing.assert_allclose(Ky[1, 1], 240.0 / math.tan(math.radians(22.5)))
    for axis in ("x", "y", "diagonal", "smaller", "larger"):
        Ka = intrinsics_from_fov(W, H, 52.0, axis=axis)
        assert fov_from_intrinsics(Ka, W, H, axis=axis) == pytest.approx(52.0, abs=1e-12)
    # The x fov of a y-specified camera is wider for a landscape image.
    assert fov_from_intrinsics(Ky, W, H, "x") > 45.0
    with pytest.raises(LightlabError, match="fov"):
        intrinsics_from_fov(W, H, 180.0)
    with pytest.raises(LightlabError, match="fov axis"):
        intrinsics_from_fov(W, H, 60.0, axis="z")


def test_validate_intrinsics():
    validate_intrinsics(K, W, H)
    bad = K.copy()
    bad[1, 1] *= 1.01
    with pytest.raises(LightlabError, match="fx == fy"):
        validate_intrinsics(bad, W, H)
    bad = K.copy()
    bad[0, 1] = 0.5
    with pytest.raises(LightlabError, match="skew"):
        validate_intrinsics(bad, W, H)
    bad = K.copy()
    bad[0, 2] = 700.0
    bad[1, 2] = -3.0
    with pytest.raises(LightlabError) as exc:
        validate_intrinsics(bad, W, H, where="camera.K", file="r.yaml")
    assert len(exc.value.problems) == 2
    assert "r.yaml: camera.K" in str(exc.value) and "cx=700.0" in str(exc.value)
    with pytest.raises(LightlabError, match="3x3"):
        validate_intrinsics(np.eye(2), W, H)


def test_project_points_hand_computed():
    Ks = np.array([[100.0, 0, 50.0], [0, 100.0, 40.0], [0, 0, 1]])
    uv = project_points(Ks, np.eye(3), np.zeros(3), [[0.1, -0.2, 1.0], [0.0, 0.0, 2.0],
                                                     [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(uv[:2], [[60.0, 20.0], [50.0, 40.0]])
    assert np.all(np.isnan(uv[2]))


def test_compose_invert_round_trip():
    R1 = Rotation.from_euler("xyz", [10, -40, 75], degrees=True).as_matrix()
    t1 = np.array([0.3, -0.1, 0.7])
    R2 = Rotation.from_euler("zyx", [5, 20, -30], degrees=True).as_matrix()
    t2 = np.array([-0.05, 0.2, 0.01])
    Ri, ti = invert(R1, t1)
    Rc, tc = compose(R1, t1, Ri, ti)
    np.testing.assert_allclose(Rc, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(tc, 0, atol=1e-12)
    x = np.array([0.01, 0.02, 0.03])
    R12, t12 = compose(R1, t1, R2, t2)
    np.testing.assert_allclose(R12 @ x + t12, R1 @ (R2 @ x + t2) + t1, atol=1e-12)


def test_pose_m2c_units_mm():
    R, t = pose_m2c(np.eye(3), [0, 0, 0.5], np.eye(3), [0.01, 0.02, 0.03])
    np.testing.assert_allclose(t, [10.0, 20.0, 530.0], atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3))
    # Projection through BOP's mm pose equals projection through the metre world pose.
    R_w2c, t_w2c = look_at_w2c((0.5, -0.4, 0.45), (0.0, 0.0, 0.02))
    R_m2w = Rotation.from_euler("z", 37, degrees=True).as_matrix()
    t_m2w = np.array([0.04, -0.03, 0.015])
    R_m2c, t_m2c_mm = pose_m2c(R_w2c, t_w2c, R_m2w, t_m2w)
    model_pts_m = np.array([[0.01, 0.0, 0.0], [0.0, -0.02, 0.01], [0.015, 0.01, -0.005]])
    uv_bop = project_points(K, R_m2c, t_m2c_mm, model_pts_m * 1000.0)
    uv_world = project_points(K, R_w2c, t_w2c, model_pts_m @ R_m2w.T + t_m2w)
    np.testing.assert_allclose(uv_bop, uv_world, atol=1e-9)
    np.testing.assert_allclose(t_m2c_mm, 1000.0 * (R_w2c @ t_m2w + t_w2c), atol=1e-9)

"""Tests for lightlab.plan.views: shell sampling of cameras and lights."""

import math

import numpy as np
import pytest
from scipy import stats

from lightlab.errors import LightlabError
from lightlab.plan.geometry import intrinsics_from_fov, look_at_w2c, project_points
from lightlab.plan.views import (fraction_in_view, light_position, sample_views,
                                 shell_direction, views_cover_objects)

W, H = 64, 48
K = intrinsics_from_fov(W, H, 50.0)
TARGET = np.array([0.02, -0.01, 0.03])


def test_shell_direction_hand_computed():
    np.testing.assert_allclose(shell_direction(0, 0), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(shell_direction(0, 90), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(shell_direction(90, 37), [0, 0, 1], atol=1e-15)
    s = math.sqrt(0.5)
    np.testing.assert_allclose(shell_direction(45, 180), [-s, 0, s], atol=1e-15)


def test_sample_views_ranges_geometry_and_centering():
    views = sample_views(200, TARGET, np.random.default_rng(3), distance_m=(0.4, 0.8),
                         elevation_deg=(10.0, 60.0), azimuth_deg=(30.0, 120.0),
                         roll_deg=(-20.0, 20.0))
    assert len(views) == 200
    for R, t, eye, p in views:
        assert 0.4 <= p["distance_m"] <= 0.8 and 10.0 <= p["elevation_deg"] <= 60.0
        assert 30.0 <= p["azimuth_deg"] <= 120.0 and -20.0 <= p["roll_deg"] <= 20.0
        off = eye - TARGET
        assert np.linalg.norm(off) == pytest.approx(p["distance_m"], rel=1e-12)
        assert math.degrees(math.asin(off[2] / np.linalg.norm(off))) == \
            pytest.approx(p["elevation_deg"], abs=1e-9)
        assert math.degrees(math.atan2(off[1], off[0])) == pytest.approx(p["azimuth_deg"],
                                                                           abs=1e-9)
        np.testing.assert_allclose(-R.T @ t, eye, atol=1e-12)
        np.testing.assert_allclose(project_points(K, R, t, [TARGET])[0], K[:2, 2], atol=1e-9)
        # The pose is exactly look_at with the recorded roll.
        R2, t2 = look_at_w2c(eye, p["look_at_m"], roll_deg=p["roll_deg"])
        np.testing.assert_allclose(R, R2, atol=1e-15)
    rolls = np.array([v[3]["roll_deg"] for v in views])
    assert rolls.min() < -15 and rolls.max() > 15  # the whole roll range is used


def test_sample_views_deterministic_prefix_and_jitter():
    a = sample_views(10, TARGET, np.random.default_rng(11), look_at_jitter_m=0.02)
    b = sample_views(10, TARGET, np.random.default_rng(11), look_at_jitter_m=0.02)
    c = sample_views(3, TARGET, np.random.default_rng(11), look_at_jitter_m=0.02)
    d = sample_views(10, TARGET, np.random.default_rng(11), look_at_jitter_m=0.0)
    for (Ra, ta, ea, pa), (Rb, tb, eb, pb) in zip(a, b):
        assert np.array_equal(Ra, Rb) and np.array_equal(ta, tb) and pa == pb
    for va, vc in zip(a, c):
        assert np.array_equal(va[0], vc[0])
    jit = []
    for (_, _, ea, pa), (_, _, ed, pd) in zip(a, d):
        np.testing.assert_array_equal(ea, ed)  # jitter moves the look-at point, not the eye
        jit.append(np.linalg.norm(np.array(pa["look_at_m"]) - TARGET))
        assert pd["look_at_m"] == TARGET.tolist()
    assert max(jit) <= 0.02 and min(jit) > 0.0


def test_elevation_area_uniform():
    views = sample_views(4000, TARGET, np.random.default_rng(2024), distance_m=(0.5, 0.5),
                         elevation_deg=(0.0, 90.0))
    el = np.radians([v[3]["elevation_deg"] for v in views])
    # sin(elevation) uniform on [0, 1]; elevation itself is not uniform:
    # E[elevation] = integral_0^1 asin(u) du = pi/2 - 1 rad = 32.70 deg (uniform would give 45).
    assert stats.kstest(np.sin(el), "uniform").pvalue > 0.01
    assert math.degrees(el.mean()) == pytest.approx(math.degrees(math.pi / 2 - 1), abs=1.0)
    az = np.array([v[3]["azimuth_deg"] for v in views])
    assert stats.kstest(az / 360.0, "uniform").pvalue > 0.01


def test_top_down_views():
    views = sample_views(5, TARGET, np.random.default_rng(0), elevation_deg=(90.0, 90.0),
                         roll_deg=(0.0, 180.0))
    for R, t, eye, p in views:
        np.testing.assert_allclose(eye[:2], TARGET[:2], atol=1e-12)
        np.testing.assert_allclose(R[2], [0, 0, -1], atol=1e-12)
        assert np.all(np.isfinite(R))


@pytest.mark.parametrize("kwargs, name", [
    ({"distance_m": (0.8, 0.4)}, "distance_m"),
    ({"distance_m": (0.0, 0.4)}, "distance_m"),
    ({"elevation_deg": (10.0, 95.0)}, "elevation_deg"),
    ({"elevation_deg": (50.0, 10.0)}, "elevation_deg"),
    ({"azimuth_deg": (0.0, float("nan"))}, "azimuth_deg"),
    ({"roll_deg": 5.0}, "roll_deg"),
    ({"look_at_jitter_m": -0.1}, "look_at_jitter_m"),
])
def test_sample_views_validation_names_parameter(kwargs, name):
    with pytest.raises(LightlabError) as exc:
        sample_views(2, TARGET, np.random.default_rng(0), **kwargs)
    assert exc.value.problems[0].where == name and name in str(exc.value)


def test_views_cover_objects():
    R, t = look_at_w2c((0.6, 0.0, 0.3), TARGET)
    near = TARGET + np.array([[0.0, 0.0, 0.0], [0.01, 0.01, 0.0], [-0.01, 0.0, 0.02]])
    assert fraction_in_view(K, W, H, R, t, near) == 1.0
    assert views_cover_objects(K, W, H, R, t, near, 0.9)
    behind = np.array([[1.2, 0.0, 0.6]])  # beyond the camera, opposite the target
    far_side = TARGET + np.array([[0.0, 2.0, 0.0]])  # in front but far outside the fov
    pts = np.concatenate([near[:2], behind, far_side])
    assert fraction_in_view(K, W, H, R, t, pts) == 0.5
    assert views_cover_objects(K, W, H, R, t, pts, 0.5)
    assert not views_cover_objects(K, W, H, R, t, pts, 0.51)
    with pytest.raises(LightlabError, match="min_fraction"):
        views_cover_objects(K, W, H, R, t, pts, 1.5)


def test_light_position_shell_and_determinism():
    ps = [light_position(TARGET, np.random.default_rng(s), (1.0, 2.0), (30.0, 60.0),
                         (90.0, 180.0)) for s in range(50)]
    for p in ps:
        off = p - TARGET
        d = np.linalg.norm(off)
        assert 1.0 <= d <= 2.0
        assert 30.0 - 1e-9 <= math.degrees(math.asin(off[2] / d)) <= 60.0 + 1e-9
        assert 90.0 - 1e-9 <= math.degrees(math.atan2(off[1], off[0])) <= 180.0 + 1e-9
    again = light_position(TARGET, np.random.default_rng(0), (1.0, 2.0), (30.0, 60.0),
                           (90.0, 180.0))
    np.testing.assert_array_equal(ps[0], again)
    with pytest.raises(LightlabError, match="elevation_deg"):
        light_position(TARGET, np.random.default_rng(0), (1.0, 2.0), (-100.0, 60.0))

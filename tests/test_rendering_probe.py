"""Calibration probe: E = pi * Y of a white Lambertian disk, hand-computed references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightlab.io.atomic import atomic_write_png, write_exr_float32
from lightlab.types import (AreaLight, DirectionalLight, EnvmapLight, Instance, PointLight, ProbeSpec, ProjectorLight,
                            RenderSettings, SceneSpec, SpotLight, SunskyLight, SupportSpec)
from lightlab.rendering.scene import SceneRenderer
from lightlab.testing.simple_scene import WHITE, box_model, look_at_view, simple_K

W, H = 16, 12
SETTINGS = RenderSettings(spp=4, max_depth=4)
PROBE = ProbeSpec(radius_m=0.01, spp=256)
K = simple_K(W, H, 12.0)


def _probe(lights, eye, probe_at=(0.0, 0.0, 0.0), instances=(), support=None, probe=PROBE,
           seed=5, group="g"):
    view = look_at_view(0, eye, probe_at, K, W, H, up=(0, 1, 0) if abs(eye[2]) > 0.9 * np.linalg.norm(eye) else (0, 0, 1))
    scene = SceneSpec(split="test", scene_id=0, instances=tuple(instances), support=support,
                      lights=tuple(lights), views=(view,), probe_position_m=np.asarray(probe_at))
    r = SceneRenderer(scene, SETTINGS, "llvm_ad_rgb", W, H)
    return r.probe_group(view, group, probe, np.asarray(probe_at, dtype=float), seed), r, view


def test_point_100cd_at_2m_is_25_lux():
    # The light sits at the camera, 2 m from the probe along its normal: E = I / d^2.
    light = PointLight(name="bulb", group="g", position_m=(0, -2.0, 0), intensity_cd=100.0)
    e, _, _ = _probe([light], eye=(0, -2.0, 0))
    assert e == pytest.approx(25.0, rel=0.01)


def test_point_light_obliquity_and_colour():
    # 60 deg off the normal: E = I cos(60) / d^2; a coloured light of luminance 1 gives the same.
    col = (1.677, 0.867, 0.326)  # 3200 K, Y = 1
    d = 1.5
    light = PointLight(name="bulb", group="g", color_rgb=col, intensity_cd=90.0,
                      position_m=(d * math.sin(math.radians(60)), -d * math.cos(math.radians(60)), 0))
    e, _, _ = _probe([light], eye=(0, -1.0, 0))
    y = 0.2126 * col[0] + 0.7152 * col[1] + 0.0722 * col[2]
    assert e == pytest.approx(90.0 * 0.5 / d ** 2 * y, rel=0.01)


def test_directional_1000_lux_normal_to_probe():
    light = DirectionalLight(name="sun", group="g", direction=(0, 1.0, 0),
                      irradiance_lux=1000.0)
    e, _, _ = _probe([light], eye=(0, -1.0, 0))
    assert e == pytest.approx(1000.0, rel=0.01)


def test_spot_on_axis_and_outside_cone():
    light = SpotLight(name="spot", group="g", position_m=(0, -2.0, 0),
                      target_m=(0, 0, 0), intensity_cd=100.0, cutoff_deg=20.0)
    e, _, _ = _probe([light], eye=(0, -2.0, 0))
    assert e == pytest.approx(25.0, rel=0.01)
    aside = SpotLight(name="spot", group="g", position_m=(0, -2.0, 0),
                      target_m=(2.0, 0, 0), intensity_cd=100.0, cutoff_deg=20.0)
    e2, _, _ = _probe([aside], eye=(0, -2.0, 0))
    assert e2 == 0.0


def test_envmap_constant_radiance_gives_pi_L(tmp_path):
    L = 3.0
    path = tmp_path / "const.exr"
    write_exr_float32(path, np.full((16, 32, 3), L, dtype=np.float32))
    light = EnvmapLight(name="env", group="g", envmap_path=str(path), scale=2.0)
    e, _, _ = _probe([light], eye=(0.3, -1.0, 0.5), probe=ProbeSpec(spp=4096))
    assert e == pytest.approx(math.pi * L * 2.0, rel=0.01)


def test_envmap_is_z_up_and_yaw_rotates_about_z(tmp_path):
    # Local map: only u in [0, 0.5) is lit, i.e. local +X half-space (u = atan2(x, -z) / 2 pi).
    img = np.zeros((32, 64, 3), dtype=np.float32)
    img[:, :32] = 1.0
    path = tmp_path / "half.exr"
    write_exr_float32(path, img)
    top = np.zeros((32, 64, 3), dtype=np.float32)
    top[:16] = 1.0  # upper half of the image = +Y local = +Z world
    path_top = tmp_path / "top.exr"
    write_exr_float32(path_top, top)
    env = lambda p, yaw: EnvmapLight(name="env", group="g", envmap_path=str(p), yaw_deg=yaw)
    probe = ProbeSpec(spp=4096)
    up, _, _ = _probe([env(path_top, 0.0)], eye=(0, 0, 1.0), probe=probe)
    down, _, _ = _probe([env(path_top, 0.0)], eye=(0, 0, -1.0), probe=probe)
    assert up == pytest.approx(math.pi, rel=0.02) and down < 0.01 * math.pi
    px, _, _ = _probe([env(path, 0.0)], eye=(1.0, 0, 0), probe=probe)
    mx, _, _ = _probe([env(path, 0.0)], eye=(-1.0, 0, 0), probe=probe)
    assert px == pytest.approx(math.pi, rel=0.03) and mx < 0.03 * math.pi
    py, _, _ = _probe([env(path, 90.0)], eye=(0, 1.0, 0), probe=probe)
    py0, _, _ = _probe([env(path, 0.0)], eye=(0, 1.0, 0), probe=probe)
    assert py == pytest.approx(math.pi, rel=0.03)  # yaw 90 deg turns +X into +Y
    assert py0 == pytest.approx(math.pi / 2, rel=0.03)  # half of the hemisphere lit


def test_projector_lux_at_1m_falls_as_inverse_square():
    light = ProjectorLight(name="proj", group="g", position_m=(0, -2.0, 0),
                      target_m=(0, 0, 0), irradiance_lux=50.0, fov_deg=20.0)
    e, _, _ = _probe([light], eye=(0, -2.0, 0))
    assert e == pytest.approx(50.0 / 4.0, rel=0.01)


def test_projector_pattern_png_is_srgb_decoded(tmp_path):
    # A uniform 8-bit grey pattern of code 128 is sRGB-decoded: ((128/255 + 0.055)/1.055)^2.4.
    path = tmp_path / "grey.png"
    atomic_write_png(path, np.full((8, 8, 3), 128, dtype=np.uint8))
    light = ProjectorLight(name="proj", group="g", position_m=(0, -1.0, 0),
                      target_m=(0, 0, 0), irradiance_lux=40.0, fov_deg=20.0, pattern_path=str(path))
    e, _, _ = _probe([light], eye=(0, -2.0, 0))
    assert e == pytest.approx(40.0 * ((128 / 255 + 0.055) / 1.055) ** 2.4, rel=0.01)


def test_area_light_matches_form_factor():
    # 0.5 m x 0.5 m square of L = 1000 nit, 1 m away on axis, facing the probe.
    L, a, d = 1000.0, 0.25, 1.0
    light = AreaLight(name="box", group="g", position_m=(0, -d, 0), target_m=(0, 0, 0),
                      radiance_nit=L, size_m=(2 * a, 2 * a))
    e, _, _ = _probe([light], eye=(0, -2.0, 0.0), probe=ProbeSpec(spp=4096))
    A = B = a / d  # corner form factor of a parallel rectangle, four quarters
    F = (A / math.sqrt(1 + A * A) * math.atan(B / math.sqrt(1 + A * A))
         + B / math.sqrt(1 + B * B) * math.atan(A / math.sqrt(1 + B * B))) / (2 * math.pi)
    assert e == pytest.approx(math.pi * L * 4 * F, rel=0.02)


def test_sunsky_zenith_sun_on_horizontal_probe():
    # Measured in mitsuba.md: the zenith sun gives ~117 klx on a horizontal plane at scale 1.
    light = SunskyLight(name="sky", group="g", sun_direction=(0, 0, 1.0), turbidity=3.0, ground_albedo=0.3,
                        scale=1.0)
    e, _, _ = _probe([light], eye=(0, 0, 1.0), probe=ProbeSpec(spp=1024))
    assert e == pytest.approx(117000.0, rel=0.05)


def test_hide_objects_and_determinism():
    light = PointLight(name="bulb", group="g", position_m=(0, -2.0, 0), intensity_cd=100.0)
    blocker = Instance(box_model(0, (0.3, 0.02, 0.3)), np.eye(3), np.array([0, -1.0, 0]))
    e_hidden, r, view = _probe([light], eye=(0, -2.0, 0), instances=[blocker])
    assert e_hidden == pytest.approx(25.0, rel=0.01)
    shown = r.probe_group(view, "g", ProbeSpec(spp=256, hide_objects=False), np.zeros(3), 5)
    assert shown < 0.5  # the box shadows the probe (only a little bounce light remains)
    again = r.probe_group(view, "g", PROBE, np.zeros(3), 5)
    assert again == e_hidden  # bit-identical for the same seed


def test_support_plane_adds_bounce_light():
    # Probe facing the horizon 5 cm above a white floor lit from above: the floor adds light.
    light = DirectionalLight(name="sun", group="g", direction=(0, 0, -1.0),
                      irradiance_lux=1000.0)
    none, _, _ = _probe([light], eye=(0, -1.0, 0.05), probe_at=(0, 0, 0.05))
    floor, _, _ = _probe([light], eye=(0, -1.0, 0.05), probe_at=(0, 0, 0.05),
                         support=SupportSpec(20.0, WHITE), probe=ProbeSpec(spp=2048))
    assert none == pytest.approx(0.0, abs=1.0)  # grazing on the disk
    # A floor of albedo 0.8 at 1000 lux has L = 0.8 * 1000 / pi; a vertical plane sees half
    # of that lower hemisphere: E ~= pi * L / 2 = 400 lux (infinite floor).
    assert floor == pytest.approx(400.0, rel=0.05)

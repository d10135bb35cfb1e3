"""SceneRenderer: light groups, linearity, determinism, sensor updates, materials."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from lightlab.errors import LightlabError
from lightlab.types import (DirectionalLight, Instance, MaterialSpec, ObjectModel, PointLight, RenderSettings,
                            SceneSpec, SupportSpec)
from lightlab.rendering import materials
from lightlab.lighting.photometry import luminance_nit as luminance
from lightlab.rendering.scene import SceneRenderer
from lightlab.testing.simple_scene import (WHITE, demo_scene, look_at_view, part_from_trimesh, simple_K,
                                    sphere_model)
from lightlab.rendering.backend import set_variant

W, H = 64, 48
SETTINGS = RenderSettings(spp=16, max_depth=6)


@pytest.fixture(scope="module")
def demo():
    scene = demo_scene(W, H)
    return scene, SceneRenderer(scene, SETTINGS, "llvm_ad_rgb", W, H)


def test_render_group_float32_finite(demo):
    scene, r = demo
    assert r.light_groups == ("key", "ambient")
    for g in r.light_groups:
        img = r.render_group(scene.views[0], g)
        assert img.dtype == np.float32 and img.shape == (H, W, 3)
        assert np.isfinite(img).all() and img.mean() > 0
    t = r.timings()
    assert {"scene_build", "render"} <= set(t) and t["render"]["calls"] >= 2


def test_same_seed_is_bit_identical_and_seed_matters(demo):
    scene, _ = demo
    v = scene.views[0]
    box = SceneRenderer(scene, dataclasses.replace(SETTINGS, rfilter="box"), "llvm_ad_rgb", W, H)
    a = box.render_group(v, "key")
    for _ in range(5):
        assert np.array_equal(a, box.render_group(v, "key"))
    c = box.render_group(dataclasses.replace(v, render_seed=v.render_seed + 1), "key")
    assert not np.array_equal(a, c)


def test_gaussian_filter_repeats_to_float_rounding(demo):
    # Measured: with the gaussian filter, overlapping splats are summed by threaded float
    # atomics, so repeats differ by ~1 ulp (max relative 9e-7 in 7 of 30 repeats); box is exact.
    scene, r = demo
    v = scene.views[0]
    a = r.render_group(v, "key")
    for _ in range(3):
        np.testing.assert_allclose(r.render_group(v, "key"), a, rtol=1e-5, atol=1e-6)


def test_sensor_update_equals_fresh_build(demo):
    scene, r = demo
    K = simple_K(W, H, 50.0, dx=3.0, dy=-2.0)
    other = look_at_view(1, (0.3, -0.5, 0.5), (0, 0, 0.05), K, W, H, seed=11)
    moved = r.render_group(other, "ambient")
    back = r.render_group(scene.views[0], "ambient")
    first_again = SceneRenderer(scene, SETTINGS, "llvm_ad_rgb", W, H).render_group(scene.views[0], "ambient")
    np.testing.assert_allclose(back, first_again, rtol=1e-5, atol=1e-6)  # gaussian: ~1 ulp
    fresh = SceneRenderer(dataclasses.replace(scene, views=(other,)), SETTINGS, "llvm_ad_rgb", W, H)
    np.testing.assert_allclose(fresh.render_group(other, "ambient"), moved, rtol=1e-5, atol=1e-5)


def test_groups_sum_to_joint_render(demo):
    scene, r = demo
    v = scene.views[0]
    parts = sum(r.render_group(v, g, spp=64) for g in r.light_groups)
    joint_scene = dataclasses.replace(scene, lights=tuple(dataclasses.replace(li, group="all")
                                                          for li in scene.lights))
    joint = SceneRenderer(joint_scene, SETTINGS, "llvm_ad_rgb", W, H).render_group(v, "all", spp=64)
    assert luminance(parts).mean() == pytest.approx(luminance(joint).mean(), rel=0.03)
    # Region-wise as well (4x4 blocks), to catch a misplaced light rather than only the total.
    bl = lambda x: luminance(x).reshape(4, H // 4, 4, W // 4).mean(axis=(1, 3))
    np.testing.assert_allclose(bl(parts), bl(joint), rtol=0.1)


def test_unknown_group_and_wrong_view_size(demo):
    scene, r = demo
    with pytest.raises(LightlabError, match="unknown light group"):
        r.render_group(scene.views[0], "nope")
    with pytest.raises(LightlabError, match="view size"):
        r.render_group(dataclasses.replace(scene.views[0], width=W + 2), "key")
    bad_K = scene.views[0].K.copy()
    bad_K[1, 1] += 1.0
    with pytest.raises(LightlabError, match="fx and fy must be equal"):
        r.ground_truth(dataclasses.replace(scene.views[0], K=bad_K))


def test_directional_on_white_floor_renders_E_over_pi():
    # E = pi lux on a white Lambertian (albedo 1) floor renders Y = 1 (Y = 1 <=> 1 cd/m^2).
    one = MaterialSpec(kind="diffuse", name="one", base_color_rgb=(1.0, 1.0, 1.0))
    K = simple_K(W, H, 60.0)
    view = look_at_view(0, (0, 0, 1.0), (0, 0, 0), K, W, H, up=(0, 1, 0))
    scene = SceneSpec(split="test", scene_id=0, instances=(), support=SupportSpec(10.0, one),
                      lights=(DirectionalLight(name="s", group="g", direction=(0, 0, -1.0),
                                        irradiance_lux=float(np.pi)),), views=(view,),
                      probe_position_m=np.zeros(3))
    img = SceneRenderer(scene, RenderSettings(spp=4, max_depth=2, rfilter="box"), "llvm_ad_rgb",
                        W, H).render_group(view, "g")
    np.testing.assert_allclose(luminance(img), 1.0, rtol=1e-4)


ALL_MATERIALS = [
    MaterialSpec(kind="diffuse"),
    MaterialSpec(kind="plastic", alpha=0.0),
    MaterialSpec(kind="plastic", alpha=0.2, ior=1.49),
    MaterialSpec(kind="conductor", conductor="Al", alpha=0.0),
    MaterialSpec(kind="conductor", conductor="Cr", alpha=0.1),
    MaterialSpec(kind="conductor", eta_rgb=(1.66, 0.88, 0.52), k_rgb=(9.2, 6.3, 4.8), alpha_u=0.05, alpha_v=0.3),
    MaterialSpec(kind="conductor"),
    MaterialSpec(kind="dielectric", ior=1.5),
    MaterialSpec(kind="dielectric", ior=1.33, alpha=0.1),
    MaterialSpec(kind="principled", base_color_rgb=(0.8, 0.2, 0.1), roughness=0.3, metallic=0.5),
]


def test_material_dicts():
    d = materials.bsdf_dict(MaterialSpec(kind="plastic", alpha=0.2, ior=1.4))
    assert d == {"type": "twosided", "bsdf": {"type": "roughplastic", "distribution": "ggx", "alpha": 0.2,
                                              "int_ior": 1.4, "diffuse_reflectance":
                                              {"type": "rgb", "value": [0.5, 0.5, 0.5]}}}
    assert materials.bsdf_dict(MaterialSpec(kind="plastic"))["bsdf"]["type"] == "plastic"
    c = materials.bsdf_dict(MaterialSpec(kind="conductor", conductor="Cr", alpha=0.1))
    assert c["type"] == "twosided" and c["bsdf"]["type"] == "roughconductor" and c["bsdf"]["material"] == "Cr"
    g = materials.bsdf_dict(MaterialSpec(kind="dielectric", ior=1.5))
    assert g["type"] == "dielectric" and g["int_ior"] == 1.5
    with pytest.raises(LightlabError):
        materials.bsdf_dict(MaterialSpec(kind="conductor", eta_rgb=(1, 1, 1)))
    with pytest.raises(LightlabError):
        materials.bsdf_dict(MaterialSpec(kind="conductor", alpha_u=0.1))
    with pytest.raises(LightlabError):
        materials.bsdf_dict(MaterialSpec(kind="plastic", alpha=-0.1))


def test_every_material_loads_and_renders_finite():
    set_variant("llvm_ad_rgb")
    K = simple_K(32, 24, 30.0)
    view = look_at_view(0, (0, -1.0, 0.3), (0, 0, 0.1), K, 32, 24)
    insts = []
    for i, m in enumerate(ALL_MATERIALS):
        model = dataclasses.replace(sphere_model(i + 1, 0.03, subdivisions=2),
                                    parts=(dataclasses.replace(sphere_model(i + 1, 0.03, subdivisions=2).parts[0],
                                                               material=m),))
        insts.append(Instance(model, np.eye(3), np.array([0.07 * (i - 4.5), 0, 0.1]), gt_id=i))
    scene = SceneSpec(split="test", scene_id=0, instances=tuple(insts), support=SupportSpec(2.0, WHITE),
                      lights=(PointLight(name="p", group="g", position_m=(0, -0.5, 1.0),
                                        intensity_cd=10.0),), views=(view,), probe_position_m=np.zeros(3))
    r = SceneRenderer(scene, RenderSettings(spp=4, max_depth=8), "llvm_ad_rgb", 32, 24)
    img = r.render_group(view, "g")
    assert np.isfinite(img).all() and img.mean() > 0


def test_glass_depth_warning_does_not_change_settings():
    glass = MaterialSpec(kind="dielectric", ior=1.5)
    K = simple_K(16, 12, 12.0)
    view = look_at_view(0, (0, -1.0, 0.1), (0, 0, 0.1), K, 16, 12)
    model = sphere_model(1, 0.05)
    model = dataclasses.replace(model, parts=(dataclasses.replace(model.parts[0], material=glass),))
    scene = SceneSpec(split="test", scene_id=0, instances=(Instance(model, np.eye(3), np.array([0, 0, 0.1]), 0),),
                      support=None, lights=(PointLight(name="p", group="g", position_m=(0, -1, 1)),),
                      views=(view,), probe_position_m=np.zeros(3))
    with pytest.warns(RuntimeWarning, match="max_depth >= 8"):
        r = SceneRenderer(scene, RenderSettings(spp=2, max_depth=4), "llvm_ad_rgb", 16, 12)
    assert r.settings.max_depth == 4 and r.glass_warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SceneRenderer(scene, RenderSettings(spp=2, max_depth=8), "llvm_ad_rgb", 16, 12)


def test_glass_first_hit_is_the_surface():
    glass = MaterialSpec(kind="dielectric", ior=1.5)
    K = simple_K(16, 12, 12.0, dx=0.5, dy=0.5)  # principal point on pixel (8, 6)
    view = look_at_view(0, (0, -1.0, 0.1), (0, 0, 0.1), K, 16, 12)
    model = sphere_model(1, 0.2)
    model = dataclasses.replace(model, parts=(dataclasses.replace(model.parts[0], material=glass),))
    scene = SceneSpec(split="test", scene_id=0, instances=(Instance(model, np.eye(3), np.array([0, 0, 0.1]), 0),),
                      support=SupportSpec(4.0, WHITE), lights=(), views=(view,), probe_position_m=np.zeros(3))
    gt = SceneRenderer(scene, RenderSettings(spp=2, max_depth=8), "llvm_ad_rgb", 16, 12).ground_truth(view)
    assert gt.instance_index[6, 8] == 0
    assert gt.depth_z_mm[6, 8] == pytest.approx(800.0, abs=3.0)


def test_scalar_variant_renders_too():
    scene = demo_scene(32, 24)
    r = SceneRenderer(scene, RenderSettings(spp=4, max_depth=4, rfilter="box"), "scalar_rgb", 32, 24)
    img = r.render_group(scene.views[0], "key")
    assert img.dtype == np.float32 and img.shape == (24, 32, 3) and np.isfinite(img).all()
    # Box filter: bit-identical repeats (the gaussian one differs by ~1 ulp across image blocks).
    assert np.array_equal(img, r.render_group(scene.views[0], "key"))
    llvm = SceneRenderer(scene, RenderSettings(spp=64, max_depth=4, rfilter="box"), "llvm_ad_rgb", 32, 24)
    ref = llvm.render_group(scene.views[0], "key")
    sc64 = r.render_group(scene.views[0], "key", spp=64)
    assert luminance(sc64).mean() == pytest.approx(luminance(ref).mean(), rel=0.03)

"""Active stereo's IR frame (lightlab.plan.depth_frame): the depth frame's own, wider field of
view takes SGBM's left invalid band off the colour frame where the preset's margin allows, and
the band stays (and the record says so) where the colour camera sees wider than the depth frame."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lightlab.plan.depth_frame import ir_frame, ir_view, num_disparities
from lightlab.recipe.depth_schema import DepthConfig
from lightlab.types import DepthSensorSettings


def _K(width, height, hfov_deg, dx=0.0):
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, width / 2 - 0.5 + dx], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def test_presets_carry_the_depth_fov():
    assert DepthConfig(sensor="active_stereo").settings().depth_hfov_deg == pytest.approx(65.0)
    assert DepthConfig(sensor="active_stereo", preset="d435").settings().depth_hfov_deg == pytest.approx(87.0)
    assert DepthConfig(sensor="active_stereo", depth_hfov_deg=40).settings().depth_hfov_deg == pytest.approx(40.0)
    with pytest.raises(ValueError):
        DepthConfig(sensor="active_stereo", depth_hfov_deg=5)


def test_the_frame_of_the_goal_recipe_takes_the_whole_band():
    """recipes/depth_sensor.yaml: 320 px at 50 deg (f = 343 px), min_depth 0.4 m: SGBM needs 48
    disparities (+5 px of the sub-pixel window); the D415's 65 deg reach 343 tan(32.5) - 160 =
    58.6 px beyond the colour frame's left edge, so all 53 columns lie outside it."""
    depth = DepthConfig(sensor="active_stereo", preset="d415", min_depth_m=0.4).settings()
    K = _K(320, 240, 50.0)
    fr = ir_frame(K, 320, depth)
    assert num_disparities(K[0, 0], depth, 320) == 48
    assert fr.band_needed_px == 53 and fr.extra_left_px == 53 and fr.band_in_frame_px == 0
    assert fr.margin_px == pytest.approx(K[0, 0] * math.tan(math.radians(32.5)) - 160.0, abs=1e-9)
    assert fr.colour_hfov_deg == pytest.approx(50.0, abs=1e-9)
    rec = fr.record()
    assert rec["band_in_frame_px"] == 0 and "band_note" not in rec
    # a principal point off centre moves the colour frame's left edge, hence the margin
    off = ir_frame(_K(320, 240, 50.0, dx=8.0), 320, depth)
    assert off.margin_px == pytest.approx(fr.margin_px - 8.0, abs=1e-9)


def test_the_band_stays_where_the_colour_fov_is_wider_or_the_margin_short():
    depth = DepthSensorSettings(sensor="active_stereo", min_depth_m=0.4, depth_hfov_deg=65.0)
    wide = ir_frame(_K(320, 240, 70.0), 320, depth)  # a 70 deg colour camera, a 65 deg depth frame
    assert wide.margin_px < 0 and wide.extra_left_px == 0 and wide.band_in_frame_px == wide.band_needed_px
    assert "wider than the depth frame" in wide.record()["band_note"]
    short = ir_frame(_K(320, 240, 60.0), 320, depth)  # 277 tan(32.5) - 160 = 16.6 px of margin
    assert short.extra_left_px == 16 and short.band_in_frame_px == short.band_needed_px - 16
    assert "reaches only" in short.record()["band_note"]
    tof = ir_frame(_K(320, 240, 50.0), 320, DepthSensorSettings(sensor="tof"))
    assert tof.extra_left_px == 0 and tof.band_in_frame_px == 0


def test_the_ir_view_keeps_centre_and_focal():
    from lightlab.testing.simple_scene import look_at_view

    K = _K(64, 48, 50.0)
    view = look_at_view(0, (0.0, -0.3, 0.4), (0.0, 0.0, 0.0), K, 64, 48)
    wide = ir_view(view, 20)
    assert (wide.width, wide.height) == (84, 48)
    assert wide.K[0, 0] == pytest.approx(K[0, 0]) and wide.K[0, 2] == pytest.approx(K[0, 2] + 20)
    assert np.array_equal(wide.R_w2c, view.R_w2c) and np.array_equal(wide.t_w2c_m, view.t_w2c_m)
    # a point projects to the same colour pixel: IR column = colour column + 20
    p = np.array([0.02, 0.01, 0.0])
    uv = [k @ (view.R_w2c @ p + view.t_w2c_m) for k in (view.K, wide.K)]
    assert uv[1][0] / uv[1][2] == pytest.approx(uv[0][0] / uv[0][2] + 20.0)


def test_the_cost_model_prices_the_wider_ir_frame(tmp_path):
    from lightlab.pipeline import cost_model as CM
    from lightlab.plan.build import plan_from_file
    from tests.helpers_recipe import tiny_recipe, write_recipe

    plan = plan_from_file(write_recipe(tmp_path, tiny_recipe()))
    c = CM.CostConstants(fixed_s=1.0, sample_s=1e-7, develop_s_per_px=2e-7, png_bytes_per_px=2.0)
    narrow = DepthSensorSettings(sensor="active_stereo", min_depth_m=0.4, depth_hfov_deg=10.5)
    wide = dataclasses.replace(narrow, depth_hfov_deg=120.0)
    extra = ir_frame(plan.K, plan.width, wide).extra_left_px
    assert extra > 0 and ir_frame(plan.K, plan.width, narrow).extra_left_px == 0
    base = CM.view_cost_s(dataclasses.replace(plan, depth=narrow), c)
    more = CM.view_cost_s(dataclasses.replace(plan, depth=wide), c)
    ratio = (plan.width + extra) / plan.width
    assert more - CM.view_cost_s(plan, c) == pytest.approx((base - CM.view_cost_s(plan, c)) * ratio, rel=1e-9)


def _plane(W, H, f, z_m, **settings):
    from lightlab.rendering.ir import IRRenderer
    from lightlab.rendering.variants import resolve_variant
    from lightlab.testing.simple_scene import WHITE, look_at_view, simple_K
    from lightlab.types import DirectionalLight, RenderSettings, SceneSpec, SupportSpec

    K = simple_K(W, H, f)
    var = resolve_variant("auto").variant
    depth = DepthSensorSettings(**{"sensor": "active_stereo", "min_depth_m": 0.4, **settings})
    view = look_at_view(0, (0.0, 0.0, z_m), (0.0, 0.0, 0.0), K, W, H, seed=3, up=(0, 1, 0))
    sc = SceneSpec(split="test", scene_id=1, instances=(), support=SupportSpec(size_m=6.0, material=WHITE),
                   lights=(DirectionalLight(name="sun", group="sun", direction=(0.2, 0.1, -1.0)),),
                   views=(view,), probe_position_m=np.zeros(3))
    r = IRRenderer(sc, RenderSettings(variant=var, spp=4), var, W, H, depth, f)
    ir = r.render_view(view)
    exact = np.full((H, W), z_m * 1000.0)  # a fronto-parallel plane: Z is the same at every pixel
    return ir, K, depth, exact


@pytest.mark.slow
def test_the_band_is_gone_on_a_plane_filling_the_frame_and_stays_without_margin():
    """A fronto-parallel plane filling the frame at 0.6 m, lit by the dot pattern alone (its
    texture), 128 x 96 px at f = 1.4 W (a 39 deg colour camera): with the D415's 65 deg depth
    frame the IR renders carry 37 more columns and the colour frame's left columns are measured;
    with a 30 deg depth frame (narrower than the colour camera) the left band stays."""
    from lightlab.camera.depth_sensor import EMITTER, depth_rng, level_depth_mm

    W, H = 128, 96
    f = 1.4 * W
    ir, K, depth, exact = _plane(W, H, f, 0.6)
    n_disp = num_disparities(f, depth, W)
    assert ir["extra_left_px"] == n_disp + depth.subpixel_block_px // 2 == 37
    assert ir["left"][EMITTER].shape == ir["right"][EMITTER].shape == (H, W + 37)
    pattern = ir["left"][EMITTER]
    # the dot pattern covers the whole wider frame: every column holds dots
    assert pattern.mean(axis=0).min() > 0.2 * pattern.mean()
    d, rec = level_depth_mm(depth, K, ir, {"sun": 0.0}, exact, depth_rng(1, 0))
    assert d.shape == (H, W) and rec["ir_frame"]["band_in_frame_px"] == 0 and "band_note" not in rec["ir_frame"]
    right = np.abs(d - exact) < 0.02 * exact
    assert right[:, :n_disp].mean() > 0.95, right[:, :n_disp].mean()  # where the band was
    assert right.mean() > 0.95

    ir0, K0, depth0, _ = _plane(W, H, f, 0.6, depth_hfov_deg=30.0)
    assert ir0["extra_left_px"] == 0 and ir0["left"][EMITTER].shape == (H, W)
    d0, rec0 = level_depth_mm(depth0, K0, ir0, {"sun": 0.0}, exact, depth_rng(1, 0))
    assert rec0["ir_frame"]["band_in_frame_px"] == 37 and "wider than the depth frame" in rec0["ir_frame"]["band_note"]
    assert not (d0[:, :n_disp] > 0).any()  # SGBM's band: no column to match
    assert (np.abs(d0 - exact) < 0.02 * exact)[:, n_disp:].mean() > 0.95

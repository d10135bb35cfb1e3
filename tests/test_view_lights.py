"""Lights drawn per view relative to the camera (``azimuth_from_camera_deg``, issue 23: the
sun against the light): the plan, the recipe errors and a tiny real render (64x48, 4 spp)."""

from __future__ import annotations

import filecmp
import math

import numpy as np
import pytest

from lightlab.io.atomic import read_json
from tests.helpers_recipe import DELETE, tiny_recipe, write_recipe


def _plan(tmp_path, recipe):
    from lightlab.plan.build import plan_from_file

    return plan_from_file(write_recipe(tmp_path, recipe))


def test_shipped_ladder_l5_is_the_sun_against_the_light():
    from lightlab.recipe.ladders import ladder_lighting

    sun = ladder_lighting("conditions")["groups"]["sun"]["lights"][0]
    assert sun["azimuth_from_camera_deg"] == [-30, 30] and "azimuth_deg" not in sun
    assert "against the light" in ladder_lighting("conditions")["levels"]["L5"]["description"]


def _sun_lighting(offset=(-30.0, 30.0), levels=("L3", "L5")):
    from lightlab.recipe.ladders import ladder_lighting

    lighting = ladder_lighting("conditions")
    lighting["groups"]["sun"]["lights"][0].pop("azimuth_deg", None)
    lighting["groups"]["sun"]["lights"][0]["azimuth_from_camera_deg"] = list(offset)
    lighting["levels"] = {k: lighting["levels"][k] for k in levels}
    lighting["reference"] = levels[0]
    return lighting


def test_viewing_azimuth_and_relative_azimuth():
    from lightlab.plan.view_lights import azimuth_from_camera_deg, viewing_azimuth_deg
    from lightlab.plan.geometry import look_at_w2c

    # a camera on the +X side looking back at the origin looks towards azimuth 180 deg
    R, _ = look_at_w2c(np.array([1.0, 0.0, 0.8]), np.zeros(3))
    assert viewing_azimuth_deg(R) == pytest.approx(180.0, abs=1e-6)
    # a light on the -X side is ahead of that camera (against the light), one on +X behind it
    assert azimuth_from_camera_deg(np.array([-1.0, 0.0, 1.0]), R) == pytest.approx(0.0, abs=1e-6)
    assert abs(azimuth_from_camera_deg(np.array([1.0, 0.0, 1.0]), R)) == pytest.approx(180.0, abs=1e-6)
    assert azimuth_from_camera_deg(np.array([-1.0, -1.0, 1.0]), R) == pytest.approx(45.0, abs=1e-6)


def test_plan_draws_the_sun_per_view_relative_to_the_camera(tmp_path):
    from lightlab.plan.view_lights import azimuth_from_camera_deg
    from lightlab.recipe.ladders import ladder_lighting

    recipe = tiny_recipe(lighting=_sun_lighting((-20.0, 10.0)), **{"probe.tolerance_ev": DELETE,
                                                                    "splits.test": {"scenes": 2, "images_per_scene": 4}})
    plan = _plan(tmp_path, recipe)
    for scene in plan.scenes:
        assert scene.view_lights is not None and len(scene.view_lights) == len(scene.views) == 4
        elevations, offsets, others = set(), [], set()
        for k, view in enumerate(scene.views):
            vs = scene.view_scene(k)
            assert vs.views == (view,) and vs.instances == scene.instances
            by = {light.group: light for light in vs.lights}
            assert by["sky"].sun_direction == by["sun"].sun_direction  # the sky follows its per-view sun
            elevations.add(round(by["sun"].sun_elevation_deg, 9))
            offsets.append(azimuth_from_camera_deg(by["sun"].sun_direction, view.R_w2c))
            others.add((by["ceiling"].position_m, by["room"].yaw_deg))
        assert all(-20.0 - 1e-6 <= d <= 10.0 + 1e-6 for d in offsets), offsets
        assert len({round(d, 6) for d in offsets}) == 4  # drawn per view
        assert len(elevations) == 1 and len(others) == 1  # the rest is drawn per scene
        assert scene.lights == scene.view_lights[0]
    # a recipe without the option plans as before: no per-view lights, the same draws
    (tmp_path / "plain").mkdir()
    lighting = ladder_lighting("conditions")
    lighting["groups"]["sun"]["lights"][0].pop("azimuth_from_camera_deg")
    plain = _plan(tmp_path / "plain",
                  tiny_recipe(lighting=lighting, **{"probe.tolerance_ev": DELETE,
                              "splits.test": {"scenes": 2, "images_per_scene": 4}}))
    for a, b in zip(plain.scenes, plan.scenes):
        assert a.view_lights is None and a.view_scene(0) is a
        assert [v.render_seed for v in a.views] == [v.render_seed for v in b.views]
        np.testing.assert_array_equal(a.views[3].R_w2c, b.views[3].R_w2c)


def test_azimuth_from_camera_recipe_errors(tmp_path):
    from lightlab.errors import RecipeError

    def with_sun(**light):
        lighting = _sun_lighting()
        lighting["groups"]["sun"]["lights"][0].update(light)
        return lighting

    bad = [(with_sun(azimuth_deg=[0, 90]), "not both"),
           (with_sun(azimuth_from_camera_deg=[30, -30]), "min > max"),
           (with_sun(azimuth_from_camera_deg=[-200, 200]), "at most 360"),
           (with_sun(azimuth_from_camera_deg=["a", 3]), "azimuth_from_camera_deg")]
    lighting = _sun_lighting()
    lighting["groups"]["room"]["lights"][0]["azimuth_from_camera_deg"] = [0, 10]
    bad.append((lighting, "envmap"))
    lighting = _sun_lighting()
    lighting["groups"]["sky"]["lights"][0]["azimuth_from_camera_deg"] = [0, 10]
    bad.append((lighting, "direction_of"))
    lighting = _sun_lighting()
    lighting["levels"]["L5"]["groups"]["sun"]["azimuth_deg"] = [0, 90]
    bad.append((lighting, "drawn per view"))
    for i, (lighting, words) in enumerate(bad):
        folder = tmp_path / str(i)
        folder.mkdir()
        with pytest.raises(RecipeError) as exc:
            _plan(folder, tiny_recipe(lighting=lighting, **{"probe.tolerance_ev": DELETE}))
        text = str(exc.value)
        assert words in text and "recipe.yaml" in text and "lighting." in text, (words, text)


def test_render_sun_per_view_levels_paired(tmp_path, monkeypatch):
    """Rendered for real: every level within 0.05 EV, scene_gt the same at every level, and each
    image records the sun ahead of its own camera, within the range (so each view rendered and
    developed with its own lights). Turning the suns through Mitsuba's parameters gives the
    bytes a new renderer per view gives."""
    from lightlab.cli import main
    from lightlab.rendering.scene import SceneRenderer

    recipe = tiny_recipe(lighting=_sun_lighting((-15.0, 15.0)),
                         **{"probe.tolerance_ev": DELETE, "splits.test": {"scenes": 1, "images_per_scene": 2},
                            "camera.sensor": {"noise": False}, "probe.spp": 2048, "probe.normal": "up",
                            "camera.exposure": {"mode": "auto"}, "output.write_exr": True})
    path = write_recipe(tmp_path, recipe)
    out = tmp_path / "ds"
    turned, original = [], SceneRenderer.set_view_lights

    def spy(self, lights):
        turned.append(original(self, lights))
        return turned[-1]

    monkeypatch.setattr(SceneRenderer, "set_view_lights", spy)
    assert main(["render", str(path), "--out", str(out), "--quiet"]) == 0
    assert turned == [True]  # view 1's sun was turned in view 0's renderer
    monkeypatch.setattr(SceneRenderer, "set_view_lights", lambda self, lights: False)  # a renderer per view
    assert main(["render", str(path), "--out", str(tmp_path / "rebuilt"), "--quiet"]) == 0
    for lv in ("L3", "L5"):
        for name in ("hdr/000001.exr", "rgb/000001.png"):
            assert filecmp.cmp(out / f"test_{lv}" / "000000" / name,
                               tmp_path / "rebuilt" / f"test_{lv}" / "000000" / name, shallow=False), (lv, name)
    ref = out / "test_L3" / "000000"
    rec5 = read_json(out / "test_L5" / "000000" / "scene_light.json")
    for lv in ("L3", "L5"):
        d = out / f"test_{lv}" / "000000"
        assert filecmp.cmp(ref / "scene_gt.json", d / "scene_gt.json", shallow=False), lv
        assert filecmp.cmp(ref / "scene_camera.json", d / "scene_camera.json", shallow=False), lv
        for im, rec in read_json(d / "scene_light.json").items():
            assert abs(rec["achieved_error_ev"]) <= 0.05, (lv, im, rec["achieved_error_ev"])
    az = [rec5[k]["lighting_condition"]["sun_azimuth_from_camera_deg"] for k in ("0", "1")]
    assert all(-15.0 - 1e-3 <= a <= 15.0 + 1e-3 for a in az), az
    assert not math.isclose(az[0], az[1], abs_tol=1e-3)
    assert read_json(ref / "scene_light.json")["0"]["lighting_condition"]["sun_azimuth_from_camera_deg"] is None


def test_preview_shows_every_view_with_its_own_sun(tmp_path, monkeypatch):
    from lightlab.rendering.scene import SceneRenderer
    from lightlab.viz.preview import preview_figure
    from tests.test_preview import _tile_grid

    turned, original = [], SceneRenderer.set_view_lights

    def spy(self, lights):
        turned.append(original(self, lights))
        return turned[-1]

    monkeypatch.setattr(SceneRenderer, "set_view_lights", spy)
    recipe = write_recipe(tmp_path, tiny_recipe(lighting=_sun_lighting(), **{"probe.tolerance_ev": DELETE,
                                                                               "probe.normal": "up"}))
    fig, _ = preview_figure(str(recipe), views=2, spp=2, width=48)
    assert sorted(_tile_grid(fig)) == [(r, c) for r in range(2) for c in range(2)]  # L3, L5 x 2 views
    assert turned == [True, True]  # view 0 (no change) and view 1 turned in the same renderer

"""The probe estimates its own Monte Carlo error and samples until the achieved level is
verified within tolerance with margin; it fails, naming the group, only past its cap."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from lightlab.errors import CalibrationError
from lightlab.plan.seeding import probe_round_seed, probe_seed
from lightlab.rendering.probe import calibrate_groups, level_sigma_ev
from lightlab.types import ProbeSpec

ROOT = Path(__file__).resolve().parents[1]


def _fake_probe(true_lux: dict, rel_sd: dict):
    """A moment reader whose two readings are Gaussian around ``true_lux`` with relative sd
    ``rel_sd`` per render, seeded by (group, seed) so they are deterministic, and which
    reports the true variance, as the moment integrator estimates it."""
    calls = []

    def moment(group, seed):
        calls.append(("moment", group, seed))
        rng = np.random.default_rng([seed, sum(map(ord, group))])
        sd = rel_sd[group] * true_lux[group]
        return [float(true_lux[group] + sd * rng.standard_normal()) for _ in range(2)], [sd * sd, sd * sd]

    return moment, calls


def test_sigma_formula_matches_first_order_error_propagation():
    # one group of weight 1: sigma = sqrt(ru^2 + rc^2) / ln 2
    sigma, contrib = level_sigma_ev({"a": 1.0}, {"a": (100.0, 100.0, 1.0, 2.0)})
    assert sigma == pytest.approx(math.sqrt(0.01 ** 2 + 0.02 ** 2) / math.log(2))
    # a group with no weight (e.g. a disabled projector) does not count
    sigma2, contrib2 = level_sigma_ev({"a": 1.0, "b": 0.0}, {"a": (100.0, 100.0, 1.0, 2.0), "b": (1.0, 1.0, 1.0, 1.0)})
    assert sigma2 == pytest.approx(sigma) and contrib2["b"] == 0.0


def test_precise_probe_takes_one_render_per_group_with_the_probe_seed():
    moment, calls = _fake_probe({"amb": 100.0, "key": 800.0}, {"amb": 0.001, "key": 0.001})
    probe = ProbeSpec(spp=1024)
    cal = calibrate_groups(moment, ["amb", "key"], {"amb": 0.1, "key": 0.9}, probe, 0.05, 77, "test")
    assert cal.sigma_ev <= cal.target_sigma_ev == pytest.approx(0.05 / probe.margin_sigma)
    # round 0 is a moment render seeded with the probe seed itself: its readings and variance suffice
    assert calls == [("moment", "amb", 77), ("moment", "key", 77)]
    for g in ("amb", "key"):
        assert [cal.groups[g].unit_lux, cal.groups[g].check_lux] == moment(g, 77)[0]
        assert cal.groups[g].samples_per_reading == 1024 and cal.groups[g].renders == 1
        se = 0.001 * {"amb": 100.0, "key": 800.0}[g]
        assert cal.groups[g].unit_se_lux == pytest.approx(se, rel=1e-9)
        assert cal.groups[g].check_se_lux == pytest.approx(se, rel=1e-9)


def test_noisy_group_doubles_until_the_margin_and_only_that_group():
    # key 3 % per render at weight 0.9: sigma ~ 0.055 EV; to reach 0.01 EV it needs ~32 rounds
    true = {"amb": 100.0, "key": 1.0}
    moment, calls = _fake_probe(true, {"amb": 0.002, "key": 0.03})
    probe = ProbeSpec(spp=1024, spp_max=1024 * 64)
    w = {"amb": 0.1, "key": 0.9}
    cal = calibrate_groups(moment, ["amb", "key"], w, probe, 0.05, 5, "test")
    assert cal.sigma_ev <= cal.target_sigma_ev
    n_key = cal.groups["key"].samples_per_reading // 1024
    assert n_key in (16, 32, 64) and cal.groups["amb"].samples_per_reading == 1024
    assert cal.groups["key"].renders == n_key and cal.groups["amb"].renders == 1
    # the level's standard error is the per-render one over sqrt(rounds)
    assert cal.groups["key"].unit_se_lux == pytest.approx(0.03 / math.sqrt(n_key), rel=1e-9)
    # the achieved level (as develop checks it) is well within tolerance
    achieved = sum(w[g] / cal.groups[g].unit_lux * cal.groups[g].check_lux for g in w)
    assert abs(math.log2(achieved)) < 0.05
    # deterministic: the same seeds again give the same result
    moment2, _ = _fake_probe(true, {"amb": 0.002, "key": 0.03})
    assert calibrate_groups(moment2, ["amb", "key"], w, probe, 0.05, 5, "test") == cal
    # every extra round has its own seed derived from the view's probe seed
    seeds = [s for kind, g, s in calls if g == "key"]
    assert len(set(seeds)) == len(seeds) == n_key
    assert seeds[0] == 5 and seeds[1:] == [probe_round_seed(5, r) for r in range(1, n_key)]


def test_cap_reached_names_the_group_and_the_fix():
    moment, _ = _fake_probe({"amb": 100.0, "key": 1.0}, {"amb": 0.002, "key": 0.2})
    probe = ProbeSpec(spp=1024, spp_max=4096)
    with pytest.raises(CalibrationError) as exc:
        calibrate_groups(moment, ["amb", "key"], {"amb": 0.1, "key": 0.9}, probe, 0.05, 5, "scene test/000001 view 1")
    text = str(exc.value)
    assert "group 'key'" in text and "probe.spp_max" in text and "scene test/000001 view 1" in text


def test_without_levels_nothing_is_enforced():
    moment, calls = _fake_probe({"a": 10.0}, {"a": 0.5})
    cal = calibrate_groups(moment, ["a"], None, ProbeSpec(spp=1024), 0.05, 1, "test")
    assert cal.groups["a"].renders == 1 and len(calls) == 1 and cal.sigma_ev > cal.target_sigma_ev


@pytest.mark.slow
def test_reflective_recipe_view_that_failed_now_passes_with_margin():
    """recipes/reflective_objects.yaml, test/000001 image 1: the old single 8192-spp probe
    render gave +0.077 EV against a 0.05 EV tolerance (the key spot reaches the camera-facing
    probe only by bounce light, so its reading is noisy). Image size does not enter the probe:
    a 32x24 film keeps the test fast."""
    from lightlab.camera.develop import condition_exposures, develop_levels
    from lightlab.pipeline.unit import level_fractions, render_view_inputs
    from lightlab.plan.build import plan_from_file
    from lightlab.rendering.scene import SceneRenderer
    from lightlab.rendering.variants import resolve_variant

    plan = plan_from_file(ROOT / "recipes" / "reflective_objects.yaml",
                          {"camera.width": 32, "camera.height": 24, "render.spp": 1, "splits.test.scenes": 2})
    scene = next(s for s in plan.scenes if s.scene_id == 1)
    view = next(v for v in scene.views if v.im_id == 1)
    scene = dataclasses.replace(scene, views=(view,))
    renderer = SceneRenderer(scene, plan.render, resolve_variant("auto").variant, plan.width, plan.height)
    tol = plan.lighting.tolerance_ev
    w = level_fractions(plan.lighting, scene.light_groups)
    seed = probe_seed(view.render_seed, view.im_id)

    # the old probe: one render per group, calibrate with one reading, check with the other
    old = {g: renderer.probe_group_estimates(view, g, plan.probe, scene.probe_position_m, seed, 2)
           for g in scene.light_groups}
    old_err = math.log2(sum(w[g] / old[g][0] * old[g][1] for g in w))
    assert abs(old_err) > tol, old_err  # the case really failed before

    vi = render_view_inputs(plan, scene, view, renderer)
    probe_rec = vi.probe_record
    assert probe_rec["sigma_ev"] <= tol / plan.probe.margin_sigma
    assert probe_rec["groups"]["key"]["samples_per_reading"] > plan.probe.spp  # it sampled more where needed
    images = list(develop_levels(plan, scene, view, vi.images, vi.unit_lux, vi.check_lux, vi.masks_visib,
                                 condition_exposures(plan), {}, probe_record=probe_rec))
    for image in images:
        assert abs(image.error_ev) <= tol / 2, image.error_ev  # passes with margin
        assert image.light_record["probe"]["sigma_ev"] == pytest.approx(probe_rec["sigma_ev"], rel=1e-5)


def test_recipe_probe_cap_below_spp_is_a_located_error(tmp_path):
    from lightlab.errors import LightlabError
    from lightlab.plan.build import plan_from_file
    from tests.helpers_recipe import tiny_recipe, write_recipe

    with pytest.raises(LightlabError) as exc:
        plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"probe.spp": 4096, "probe.spp_max": 1024})))
    assert "spp_max" in str(exc.value)
    plan = plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"probe.margin_sigma": 4, "probe.spp_max": 65536})))
    assert plan.probe.margin_sigma == 4 and plan.probe.spp_max == 65536

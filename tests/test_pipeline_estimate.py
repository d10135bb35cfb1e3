"""Sanity before a long run: cost estimates, obvious-mistake warnings, and the refusal of huge
runs unless --yes."""

from __future__ import annotations

import pytest

from lightlab.cli import main
from lightlab.pipeline import estimate as E
from lightlab.plan.build import plan_from_file
from tests.helpers_recipe import tiny_recipe, write_recipe


def test_objects_far_away_are_flagged_without_rendering(tmp_path):
    far = plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"camera.views.distance_m": [40, 50],
                                                               "output.depth_scale": 1.0})))
    est = E.estimate_plan(far)
    assert est.views_showing_objects == 0.0 and est.median_object_px < 4
    assert any("distance_m" in w for w in est.warnings)
    near = E.estimate_plan(plan_from_file(write_recipe(tmp_path, tiny_recipe(), "near.yaml")))
    assert near.views_showing_objects == 1.0 and near.warnings == []
    assert near.n_images == 2 * 2 * 3 and near.render_s is None


def test_limits_name_time_and_memory():
    est = E.PlanEstimate(1, 1, 1, 1.0, 100.0, peak_memory_bytes=10 ** 15, render_s=E.LIMIT_HOURS * 3600 * 3)
    reasons = E.over_limits(est, workers=2)
    assert any("h on this machine" in r for r in reasons) and any("peak memory" in r for r in reasons)
    assert E.over_limits(E.PlanEstimate(1, 1, 1, 1.0, 100.0, peak_memory_bytes=10 ** 6, render_s=60.0), 1) == []


@pytest.mark.slow
def test_check_prints_cost_and_flags_a_level_that_shows_nothing(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    path = write_recipe(tmp_path, tiny_recipe(**{"camera.exposure.mode": "fixed"}))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "cost: 12 images (4 views)" in out and "min on this machine" in out and "MiB on disk" in out
    assert "L5: " in out and "clipped under every camera condition" in out  # fixed exposure at 100 000 lux


@pytest.mark.slow
def test_render_refuses_a_huge_run_and_writes_nothing(tmp_path, capsys):
    pytest.importorskip("mitsuba")
    path = write_recipe(tmp_path, tiny_recipe(**{"camera.width": 4096, "camera.height": 3072, "render.spp": 65536,
                                                 "splits.test.scenes": 100}))
    out = tmp_path / "huge"
    assert main(["render", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "beyond what lightlab starts unasked" in err and "--yes" in err and not out.exists()

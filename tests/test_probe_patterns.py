"""The two probe readings of one render (calibrate / verify) see the same disk area,
so a striped projector edge crossing the probe cannot make them disagree."""

import math

import pytest

from lightlab.plan.build import plan_from_file
from tests.helpers_recipe import tiny_recipe, write_recipe


@pytest.mark.slow
def test_projector_stripes_probe_readings_agree(tmp_path):
    from lightlab.rendering.scene import SceneRenderer
    from lightlab.rendering.variants import resolve_variant

    r = tiny_recipe(**{"lighting.projector_fraction": 0.5})
    r["lighting"]["groups"]["projector"] = {"type": "projector", "pattern": "stripes", "distance_m": 1.0,
                                            "elevation_deg": 50, "fov_deg": 25}
    plan = plan_from_file(write_recipe(tmp_path, r))
    variant = resolve_variant("auto").variant
    scene = plan.scenes[0]
    renderer = SceneRenderer(scene, plan.render, variant, plan.width, plan.height)
    for view in scene.views:
        a, b = renderer.probe_group_estimates(view, "projector", plan.probe, scene.probe_position_m, 5, 2)
        assert a > 0 and b > 0
        assert abs(math.log2(a / b)) < 0.03, (a, b)
        # deterministic: the same seed gives the same two readings
        assert renderer.probe_group_estimates(view, "projector", plan.probe, scene.probe_position_m, 5, 2) == [a, b]

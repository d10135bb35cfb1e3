"""The physics chain behind L5's glints (issue 23): the sun disc a camera sees (what a mirror
shows) carries the light the sun gives the table. E_horizontal / E_normal = sin(elevation), and
the disc is pi / (0.8 Omega sin(el)) ~ 7.5e4 x (16.2 stops above) white paper (albedo 0.8) in
its light at 50 deg, as lightlab builds the sunsky emitter (``rendering/emitters.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest


def test_sun_disc_radiance_matches_its_illuminance():
    mi = pytest.importorskip("mitsuba")
    from lightlab.lighting.photometry import luminance_nit
    from lightlab.lights import SunskyLight
    from lightlab.rendering.backend import set_variant
    from lightlab.rendering.emitters import BitmapCache, emitter_dict
    from lightlab.rendering.variants import resolve_variant

    set_variant(resolve_variant("auto").variant)
    el = math.radians(50.0)
    d = (math.cos(el), 0.0, math.sin(el))
    sun = emitter_dict(SunskyLight(name="sun0", group="sun", sun_direction=d, turbidity=3.0, ground_albedo=0.2,
                                   part="sun", scale=1.0), BitmapCache())

    def render(sensor, **shapes):
        return np.array(mi.render(mi.load_dict({"type": "scene", "integrator": {"type": "direct"}, "sensor": sensor,
                                                "sun": sun, **shapes})), dtype=np.float64)[..., :3]

    # the disc, looked at through a 1 deg lens: E_normal = sum of L x the pixels' solid angle
    n, fov = 101, 1.0
    disc = luminance_nit(render({"type": "perspective", "fov": fov, "fov_axis": "x",
                                 "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=list(d), up=[0, 0, 1]),
                                 "film": {"type": "hdrfilm", "width": n, "height": n, "rfilter": {"type": "box"}},
                                 "sampler": {"type": "independent", "sample_count": 16}}))
    e_normal = float(disc.sum()) * (math.radians(fov) / n) ** 2
    # a horizontal white Lambertian plane (reflectance 1) seen from above: L = E_horizontal / pi
    plane = {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([5, 5, 1]),
             "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}}
    seen = render({"type": "perspective", "fov": 10,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 1], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 8, "height": 8, "rfilter": {"type": "box"}},
                   "sampler": {"type": "independent", "sample_count": 64}}, plane=plane)
    e_horizontal = math.pi * float(luminance_nit(seen).mean())
    assert e_horizontal / e_normal == pytest.approx(math.sin(el), rel=0.01)
    omega = math.pi * math.radians(0.5358 / 2.0) ** 2
    paper = 0.8 * e_horizontal / math.pi
    ratio = (e_normal / omega) / paper
    assert ratio == pytest.approx(math.pi / (0.8 * omega * math.sin(el)), rel=0.02)
    assert math.log2(ratio) == pytest.approx(16.2, abs=0.1)

import json
import math

import numpy as np
import pytest

from lightlab.camera.exposure import auto_exposure, fixed_exposure
from lightlab.camera.record import group_record, light_record, round_floats
from lightlab.camera.sensor import capture
from lightlab.camera.stats import image_stats
from lightlab.lighting.photometry import (
    achieved_lux, check_level, default_ladder, group_targets_lux, mix_groups, solve_group_scales,
)
from lightlab.types import EnvmapLight, ExposureSettings, LightingPlan, PointLight, SensorSettings

TOP_KEYS = {"level", "target_illuminance_lux", "achieved_illuminance_lux", "achieved_error_ev",
            "target_ev100", "achieved_ev100",
            "key_to_ambient_stops", "projector_fraction", "groups", "exposure", "sensor", "optics",
            "tone", "stats", "render"}
EXPOSURE_KEYS = {"mode", "ev100", "f_number", "exposure_time_s", "iso", "gain", "bias_ev", "metering"}
SENSOR_KEYS = {"noise", "full_well_e", "read_noise_e", "adc_bits", "black_level_dn", "lambda_shot",
               "lambda_read", "noise_seed"}
STATS_KEYS = {"dr_scene_stops", "dr_captured_stops", "key_nit", "clip_frac", "dark_frac",
              "ev_zone_hist", "objects"}


def build_entry(level_name="L2", mode="fixed", seed=77):
    plan = LightingPlan(levels=default_ladder(), reference="L3", key_to_ambient_stops=3.0,
                        projector_fraction=0.0, group_roles=(("sky", "ambient"), ("lamp", "key")))
    roles = dict(plan.group_roles)
    level = plan.level(level_name)
    rng = np.random.default_rng(0)
    unit = {"sky": rng.random((24, 32, 3), dtype=np.float32) * 2.0,
            "lamp": rng.random((24, 32, 3), dtype=np.float32) * 0.5}
    probe = {"sky": 6.0, "lamp": 1.5}  # unit-scale probe lux
    targets = group_targets_lux(level.illuminance_lux, plan.key_to_ambient_stops, plan.projector_fraction, roles)
    scales = solve_group_scales(targets, probe, roles)
    reprobe = {"sky": 6.0 * 1.001, "lamp": 1.5 * 0.999}
    got = achieved_lux(scales, reprobe)
    check_level(level, got, plan.tolerance_ev)
    radiance = mix_groups(unit, scales)
    if mode == "fixed":
        ex = fixed_exposure(ExposureSettings(), plan)
    else:
        ex = auto_exposure(radiance, ExposureSettings(mode="auto"))
    sensor = SensorSettings()
    cap = capture(radiance, ex, sensor, np.random.default_rng(seed), noise_seed=seed)
    mask = np.zeros((24, 32), bool)
    mask[5:15, 8:20] = True
    stats = image_stats(radiance, cap, {0: mask, 1: np.zeros_like(mask)})
    lights = {"sky": [EnvmapLight(name="sky", group="sky", envmap_path="studio.exr", envmap_source="builtin:studio",
                                  yaw_deg=30.0)],
              "lamp": [PointLight(name="lamp", group="lamp", position_m=(0.5, 0.2, 1.0), cct_k=3200.0)]}
    groups = {g: group_record(lights[g], roles[g], probe[g], scales[g]) for g in scales}
    render = {"variant": "llvm_ad_rgb", "mitsuba": "3.9.1", "spp": 16, "seed": 5, "max_depth": 12}
    return light_record(level, level.illuminance_lux, got, groups, ex, cap.record(), cap.optics_record(),
                        sensor.tone, stats, render, plan.key_to_ambient_stops, plan.projector_fraction), got


def test_record_fields_and_json():
    entry, got = build_entry()
    assert set(entry) == TOP_KEYS
    assert EXPOSURE_KEYS <= set(entry["exposure"])
    assert SENSOR_KEYS <= set(entry["sensor"])
    assert STATS_KEYS <= set(entry["stats"])
    assert set(entry["optics"]) >= {"glare_eta", "glare_p", "vignetting"}
    assert entry["level"] == "L2" and entry["target_illuminance_lux"] == 100.0
    assert entry["achieved_error_ev"] == pytest.approx(math.log2(got / 100.0), abs=1e-6)
    assert entry["exposure"]["mode"] == "fixed" and entry["exposure"]["ev100"] == pytest.approx(8.64386)
    assert entry["sensor"]["noise_seed"] == 77 and entry["sensor"]["lambda_shot"] == pytest.approx(1e-4)
    lamp, sky = entry["groups"]["lamp"]["lights"][0], entry["groups"]["sky"]["lights"][0]
    assert lamp["cct_k"] == 3200.0 and lamp["position_m"] == [0.5, 0.2, 1.0]
    assert sky["source"] == "builtin:studio" and sky["yaw_deg"] == 30.0
    assert entry["groups"]["lamp"]["type"] == "point" and entry["groups"]["lamp"]["role"] == "key"
    assert entry["groups"]["lamp"]["scale"] == pytest.approx(100 * 8 / 9 / 1.5, rel=1e-5)
    assert entry["stats"]["objects"]["1"]["key_nit"] is None
    text = json.dumps(entry, allow_nan=False, sort_keys=True)
    assert json.loads(text) == entry


def test_record_deterministic_and_rounded():
    a, _ = build_entry(mode="auto")
    b, _ = build_entry(mode="auto")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["exposure"]["metering"] == "iso" and a["exposure"]["mode"] == "auto"
    assert round_floats({"x": 1.23456789, "n": float("nan"), "t": (np.float32(2.5), np.int64(3))}) == \
        {"x": 1.23457, "n": None, "t": [2.5, 3]}


def test_record_ev100_of_levels():
    """EV100 = log2(0.4 E): 1000 lux is 8.64, 10 lux is 2.0."""
    from lightlab.camera.record import light_record
    from lightlab.camera.exposure import fixed_exposure
    from lightlab.types import ExposureSettings, LightLevel

    exp = fixed_exposure(ExposureSettings(mode="fixed", fixed_ev100=8.0), None)
    rec = light_record(LightLevel("L1", 10.0), 10.0, 1000.0, {}, exp, {}, {}, "srgb", {}, {}, 0.0, 0.0)
    assert rec["target_ev100"] == 2.0
    assert abs(rec["achieved_ev100"] - 8.64386) < 1e-4

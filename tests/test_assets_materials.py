"""Material presets and resolve_material."""

from __future__ import annotations

import pytest

from lightlab.assets.materials import (KIND_FIELDS, MITSUBA_CONDUCTORS, material_preset_names,
                                       presets_path, resolve_material)
from lightlab.errors import LightlabError

REQUIRED = ["plastic_white_glossy", "plastic_black_glossy", "plastic_red_glossy", "plastic_blue_glossy",
            "plastic_matte_grey", "ceramic_white", "painted_red", "aluminium_polished", "aluminium_brushed",
            "chrome_polished", "copper", "gold", "steel_polished", "steel_brushed", "glass_clear",
            "glass_frosted", "table_wood", "table_grey", "table_black_glossy"]


def _raw_presets():
    import yaml

    return yaml.safe_load(presets_path().read_text())["presets"]


def test_required_presets_exist_and_resolve():
    names = material_preset_names()
    assert set(REQUIRED) <= set(names)
    raw = _raw_presets()
    for n in names:
        spec = resolve_material(n, f"materials.{n}")
        assert spec.name == n
        assert set(raw[n]) <= KIND_FIELDS[spec.kind], n  # no field without an effect
    steel = resolve_material("steel_polished", "x")
    assert steel.kind == "conductor" and steel.conductor == "Cr" and "Cr" in steel.approximates
    brushed = resolve_material("aluminium_brushed", "x")
    assert (brushed.alpha_u, brushed.alpha_v) == (0.05, 0.30)
    glass = resolve_material("glass_frosted", "x")
    assert (glass.kind, glass.ior, glass.alpha) == ("dielectric", 1.5, 0.15)
    ceramic = resolve_material("ceramic_white", "x")
    assert ceramic.kind == "plastic" and ceramic.ior == 1.5 and ceramic.alpha <= 0.05


def test_conductor_presets_load_in_mitsuba():
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    used = sorted({resolve_material(n, "x").conductor for n in material_preset_names()} - {None})
    assert {"Al", "Cr", "Cu", "Au"} <= set(used)
    for name in used:
        assert name in MITSUBA_CONDUCTORS
        bsdf = mi.load_dict({"type": "roughconductor", "material": name, "alpha": 0.1})
        assert bsdf is not None
    with pytest.raises(Exception):
        mi.load_dict({"type": "roughconductor", "material": "Fe"})  # why steel is approximated


def test_overrides():
    red = resolve_material("plastic_red_glossy", "x")
    rough = resolve_material({"preset": "plastic_red_glossy", "alpha": 0.2}, "x")
    assert rough.alpha == 0.2 and rough.base_color_rgb == red.base_color_rgb and rough.ior == red.ior
    assert rough.name == "plastic_red_glossy+custom"
    blue = resolve_material({"preset": "plastic_red_glossy", "color": [0.1, 0.2, 0.7], "name": "b"}, "x")
    assert blue.base_color_rgb == (0.1, 0.2, 0.7) and blue.name == "b"
    al = resolve_material({"preset": "aluminium_polished", "roughness": 0.3}, "x")
    assert al.alpha == pytest.approx(0.09)  # alpha = roughness^2
    iso = resolve_material({"preset": "aluminium_brushed", "alpha": 0.02}, "x")
    assert iso.alpha == 0.02 and iso.alpha_u is None and iso.alpha_v is None
    explicit = resolve_material({"kind": "conductor", "eta_rgb": [0.2, 0.9, 1.1], "k_rgb": [3.9, 2.4, 2.2]}, "x")
    assert explicit.conductor is None and explicit.k_rgb == (3.9, 2.4, 2.2)
    pr = resolve_material({"kind": "principled", "base_color_rgb": [0.5, 0.5, 0.5], "roughness": 0.4}, "x")
    assert pr.roughness == 0.4 and pr.alpha == 0.0


def test_errors_name_the_place_and_suggest():
    with pytest.raises(LightlabError) as e:
        resolve_material("steel_polishd", "objects[2].material", file="r.yaml")
    msg = str(e.value)
    assert "r.yaml: objects[2].material" in msg and "did you mean 'steel_polished'" in msg
    with pytest.raises(LightlabError, match=r"objects\[0\].material.metallic: 'metallic' has no effect on a dielectric"):
        resolve_material({"preset": "glass_clear", "metallic": 0.5}, "objects[0].material")
    with pytest.raises(LightlabError, match="did you mean 'Cu'"):
        resolve_material({"kind": "conductor", "conductor": "Cuu"}, "m")
    with pytest.raises(LightlabError, match="out of range"):
        resolve_material({"preset": "gold", "alpha": 1.5}, "m")
    with pytest.raises(LightlabError, match="alpha_u"):
        resolve_material({"preset": "gold", "alpha_u": 0.1}, "m")
    with pytest.raises(LightlabError, match="did you mean 'roughness'"):
        resolve_material({"preset": "gold", "roughnes": 0.1}, "m")
    with pytest.raises(LightlabError, match="'preset' or 'kind'"):
        resolve_material({"alpha": 0.1}, "m")
    with pytest.raises(LightlabError, match="needs 'conductor'"):
        resolve_material({"kind": "conductor"}, "m")
    with pytest.raises(LightlabError, match="3 numbers"):
        resolve_material({"kind": "diffuse", "base_color_rgb": [0.5, 0.5]}, "m")
    with pytest.raises(LightlabError, match="not both"):
        resolve_material({"preset": "gold", "alpha": 0.1, "roughness": 0.2}, "m")

"""Built-in HDR environment maps: files, measured statistics, frame convention."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lightlab.assets import envmaps as em
from lightlab.errors import LightlabError
from lightlab.io.atomic import read_exr

NAMES = ["dimroom", "overcast", "studio", "sunsky"]
ROOT = Path(__file__).resolve().parents[1]


def test_names_files_and_float32():
    import OpenEXR

    assert em.builtin_envmap_names() == NAMES
    total = 0
    for n in NAMES:
        p = em.envmap_path(n)
        with OpenEXR.File(str(p)) as f:
            px = f.channels()["RGB"].pixels
            assert px.dtype == np.float32
            h, w, _ = px.shape
            assert w == 2 * h
        total += p.stat().st_size
    assert total < 8e6


def test_luminance_weights_match_colour_science():
    colour = pytest.importorskip("colour")
    np.testing.assert_allclose(em.LUMINANCE_WEIGHTS_709,
                               colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ[1], atol=1e-4)


def test_solid_angles_and_a_constant_map():
    sa = em.pixel_solid_angles_sr(64, 128)
    assert sa.sum() * 128 == pytest.approx(4 * np.pi)
    const = np.full((64, 128, 3), 100.0, np.float32)
    # A uniform sky of L nit gives E = pi L on any plane.
    assert em.illuminance_lux(const) == pytest.approx(np.pi * 100, rel=2e-3)
    assert em.illuminance_lux(const, (1, 0, 0)) == pytest.approx(np.pi * 100, rel=2e-3)


@pytest.mark.parametrize("name", NAMES)
def test_sidecar_stats_match_the_file(name):
    info = em.envmap_info(name)
    img = read_exr(em.envmap_path(name))
    stats = em.envmap_stats(img)
    for key in ("p1_nit", "p50_nit", "p99_nit", "max_nit", "dr_stops"):
        assert info["stats"][key] == pytest.approx(stats[key], rel=1e-9), key
    assert info["stats"]["illuminance_lux"]["up"] == pytest.approx(stats["illuminance_lux"]["up"], rel=1e-9)
    assert info["dtype"] == "float32" and "params" in info


def test_sunsky_dynamic_range_and_sun():
    info = em.envmap_info("sunsky")
    s = info["stats"]
    assert s["max_over_p50_stops"] > 16 and s["dr_stops"] > 16
    assert s["max_nit"] == pytest.approx(1.2e9, rel=0.01)  # a fully covered sun pixel
    img = read_exr(em.envmap_path("sunsky"))
    i, j = np.unravel_index(np.argmax(em.luminance_nit(img)), img.shape[:2])
    d = em.map_directions_zup(*img.shape[:2])[i, j]
    # Hand-computed: azimuth 120 deg, elevation 35 deg.
    sun = np.array([np.cos(np.radians(35)) * np.cos(np.radians(120)),
                    np.cos(np.radians(35)) * np.sin(np.radians(120)), np.sin(np.radians(35))])
    assert np.degrees(np.arccos(np.clip(d @ sun, -1, 1))) < 0.2
    # Sun illuminance on its normal plane = L Omega = 1.2e9 * 2 pi (1 - cos 0.2665 deg) ~ 81.6 klx;
    # the map's pixels near the sun must hold that much (coverage is energy preserving).
    y = em.luminance_nit(img)
    dirs = em.map_directions_zup(*img.shape[:2])
    near = (dirs @ sun) > np.cos(np.radians(1.0))
    sa = np.broadcast_to(em.pixel_solid_angles_sr(*img.shape[:2]), y.shape)
    sky_level = np.median(y[near & (y < 1e6)])
    e_sun = float(np.sum(((y - sky_level) * (dirs @ sun) * sa)[near]))
    expected = 1.2e9 * 2 * np.pi * (1 - np.cos(np.radians(0.2665)))
    assert e_sun == pytest.approx(expected, rel=0.01)
    assert 50e3 < s["illuminance_lux"]["up"] < 120e3  # a clear day


def test_overcast_matches_the_cie_formula():
    info = em.envmap_info("overcast")
    lz = info["params"]["zenith_nit"]
    # E_up of a CIE overcast sky is 7 pi Lz / 9 (set to 10 klx).
    assert 7 * np.pi * lz / 9 == pytest.approx(1e4)
    assert info["stats"]["illuminance_lux"]["up"] == pytest.approx(1e4, rel=2e-3)
    img = read_exr(em.envmap_path("overcast"))
    y = em.luminance_nit(img)
    assert y[0, 0] == pytest.approx(lz, rel=2e-3)  # zenith row
    # The ground reflects albedo * E / pi.
    assert y[-1, 0] == pytest.approx(0.15 * 1e4 / np.pi, rel=1e-3)


def test_studio_key_softbox_solid_angle():
    info = em.envmap_info("studio")
    p = info["params"]
    key = p["softboxes"][0]
    img = read_exr(em.envmap_path("studio"))
    h, w = img.shape[:2]
    d = em.map_directions_zup(h, w)
    y = em.luminance_nit(img)
    base = p["base_bottom_nit"] + (p["base_top_nit"] - p["base_bottom_nit"]) * (0.5 + 0.5 * d[..., 2])
    a, e = np.radians(key["az_deg"]), np.radians(key["el_deg"])
    c = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    near = (d @ c) > np.cos(np.radians(40))
    frac = np.clip((y - base) / (key["nit"] - base), 0, 1)
    omega = float(np.sum((frac * np.broadcast_to(em.pixel_solid_angles_sr(h, w), y.shape))[near]))
    # Solid angle of a w x h rectangle seen on-axis from distance D.
    W, H, D = key["width_m"], key["height_m"], key["dist_m"]
    expected = 4 * np.arctan(W * H / (2 * D * np.sqrt(4 * D * D + W * W + H * H)))
    assert expected == pytest.approx(0.3886, abs=1e-4)
    assert omega == pytest.approx(expected, rel=0.01)


def test_dimroom_is_dim_with_8_to_16_stops():
    s = em.envmap_info("dimroom")["stats"]
    assert 8 <= s["dr_stops"] <= 16
    assert 10 < s["illuminance_lux"]["up"] < 300


def test_unknown_name_and_scenes_override(tmp_path, monkeypatch):
    with pytest.raises(LightlabError, match="did you mean 'studio'"):
        em.envmap_path("stuido")
    monkeypatch.setenv("LIGHTLAB_SCENES", str(tmp_path))
    assert em.scenes_root() == tmp_path.resolve()
    assert em.builtin_envmap_names() == []


def test_map_convention_matches_mitsuba():
    """A one-blob marker placed with zup_to_map_uv is seen by Mitsuba's envmap, with
    lightlab's to_world = rotZ(yaw) @ rotX(90), in that Z-up direction."""
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    h, w = 32, 64
    target = np.array([0.3, 0.5, 0.6])
    target /= np.linalg.norm(target)
    u, v = em.zup_to_map_uv(target)
    img = np.full((h, w, 3), 0.01, np.float32)
    img[int(v * h), int(u * w)] = 100.0
    for yaw in (0.0, 30.0):
        emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(img),
                                "to_world": mi.ScalarTransform4f().rotate([0, 0, 1], yaw).rotate([1, 0, 0], 90)})
        rz = np.array([[np.cos(np.radians(yaw)), -np.sin(np.radians(yaw)), 0],
                       [np.sin(np.radians(yaw)), np.cos(np.radians(yaw)), 0], [0, 0, 1]])

        def seen(d):
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(*(-d))
            return float(emitter.eval(si)[0])

        assert seen(rz @ target) > 20.0
        assert seen(rz @ -target) < 0.1
        assert seen(rz @ np.array([target[0], -target[1], target[2]])) < 0.1
    # Fixed points of the convention: top row is +Z, u = 0.25 is +X, u = 0 is +Y.
    assert em.zup_to_map_uv([0, 0, 1])[1] == pytest.approx(0.0)
    assert em.zup_to_map_uv([1, 0, 0]) == pytest.approx((0.25, 0.5))
    assert em.zup_to_map_uv([0, 1, 0]) == pytest.approx((0.0, 0.5))


@pytest.mark.slow
def test_build_is_deterministic_and_scenes_are_up_to_date(tmp_path):
    out = tmp_path / "scenes"
    subprocess.run([sys.executable, str(ROOT / "tools" / "build_assets.py"), "--out", str(out)],
                   check=True, capture_output=True)
    built = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    shipped = sorted(p.relative_to(ROOT / "scenes") for p in (ROOT / "scenes").rglob("*") if p.is_file())
    assert built == shipped
    for rel in built:
        assert (out / rel).read_bytes() == (ROOT / "scenes" / rel).read_bytes(), rel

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


def _ply_arrays(path: Path) -> tuple[str, np.ndarray, bytes]:
    """(header, vertex float columns, face bytes) of a binary little-endian float32 PLY."""
    data = path.read_bytes()
    body = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:body].decode()
    n_vertices = int(next(ln for ln in header.splitlines() if ln.startswith("element vertex")).split()[2])
    n_columns = sum(1 for ln in header.splitlines() if ln.startswith("property float"))
    vertex_bytes = n_vertices * n_columns * 4
    vertices = np.frombuffer(data[body:body + vertex_bytes], dtype="<f4").reshape(n_vertices, n_columns)
    return header, vertices, data[body + vertex_bytes:]


def _assert_close_tree(a, b, where: str, rel: float = 1e-6, abs_: float = 2e-3) -> None:
    """Equal structure; numbers within ``abs_ + rel * |b|`` (volumes are rounded to 1e-3 mm^3)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            _assert_close_tree(a[k], b[k], f"{where}.{k}", rel, abs_)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_close_tree(x, y, f"{where}[{i}]", rel, abs_)
    elif isinstance(a, (int, float)) and not isinstance(a, bool):
        assert isinstance(b, (int, float)) and abs(a - b) <= abs_ + rel * abs(b), (where, a, b)
    else:
        assert a == b, where


def assert_asset_matches(built: Path, shipped: Path) -> None:
    """The asset ``built`` on this machine equals the ``shipped`` one up to cross-CPU round-off:
    mesh positions within 1e-4 mm and normals within 1e-4, faces and headers exact; JSON/YAML
    numbers within 1e-6 relative (+ 2e-3 absolute for the rounded volumes); EXR pixels within
    1e-3 relative (maps are stored with 12-bit mantissas, a step of 2.4e-4); other files exact."""
    import yaml

    suffix = built.suffix.lower()
    if suffix == ".ply":
        (h1, v1, f1), (h2, v2, f2) = _ply_arrays(built), _ply_arrays(shipped)
        assert h1 == h2 and f1 == f2, shipped
        np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-4, err_msg=str(shipped))
    elif suffix == ".json":
        import json

        _assert_close_tree(json.loads(built.read_text()), json.loads(shipped.read_text()), str(shipped))
    elif suffix in (".yaml", ".yml"):
        _assert_close_tree(yaml.safe_load(built.read_text()), yaml.safe_load(shipped.read_text()), str(shipped))
    elif suffix == ".exr":
        np.testing.assert_allclose(read_exr(built), read_exr(shipped), rtol=1e-3, atol=0, err_msg=str(shipped))
    else:
        assert built.read_bytes() == shipped.read_bytes(), shipped


@pytest.mark.slow
def test_build_is_deterministic_and_scenes_are_up_to_date(tmp_path):
    """The shipped ``scenes/`` are what ``tools/build_assets.py`` builds (within cross-CPU
    round-off, see :func:`assert_asset_matches`), and two builds on one machine are byte-identical."""
    builds = []
    for run in ("a", "b"):
        out = tmp_path / run
        subprocess.run([sys.executable, str(ROOT / "tools" / "build_assets.py"), "--out", str(out)],
                       check=True, capture_output=True)
        builds.append(out)
    built = sorted(p.relative_to(builds[0]) for p in builds[0].rglob("*") if p.is_file())
    shipped = sorted(p.relative_to(ROOT / "scenes") for p in (ROOT / "scenes").rglob("*") if p.is_file())
    assert built == shipped
    for rel in built:
        assert (builds[0] / rel).read_bytes() == (builds[1] / rel).read_bytes(), rel
        assert_asset_matches(builds[0] / rel, ROOT / "scenes" / rel)


def test_asset_comparison_catches_a_moved_vertex(tmp_path):
    """The tolerance comparison is not vacuous: a 1 mm move of one vertex fails it."""
    shipped = ROOT / "scenes" / "objects" / "can" / "body.ply"
    header, vertices, faces = _ply_arrays(shipped)
    moved = vertices.copy()
    moved[0, 0] += 1.0
    copy = tmp_path / "body.ply"
    copy.write_bytes(header.encode() + moved.astype("<f4").tobytes() + faces)
    assert_asset_matches(shipped, shipped)
    with pytest.raises(AssertionError):
        assert_asset_matches(copy, shipped)

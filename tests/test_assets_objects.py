"""Built-in objects: files, sizes, watertightness, models_info and real symmetries."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from lightlab.assets.library import (builtin_object_entry, builtin_object_names, library_path,
                                     load_builtin_object)
from lightlab.errors import LightlabError
from lightlab.io.atomic import read_json

NAMES = ["knife", "scissors", "glass", "mug", "can", "hexnut", "plug", "figurine"]
# Plausible bbox diagonal (mm) of each real object.
DIAG_RANGE_MM = {"knife": (200, 260), "scissors": (170, 230), "glass": (120, 160), "mug": (120, 170),
                 "can": (120, 150), "hexnut": (35, 60), "plug": (60, 100), "figurine": (80, 140)}


def _model_mm(name):
    return trimesh.load(str(library_path().parent / name / "model.ply"), process=False)


def _brute_diameter(v):
    best = 0.0
    for i in range(0, len(v), 1000):
        best = max(best, float(cdist(v[i:i + 1000], v).max()))
    return best


def _max_nn_dist(v, transformed):
    return float(cKDTree(v).query(transformed)[0].max())


def _apply(m4, v):
    m4 = np.asarray(m4, float).reshape(4, 4)
    return v @ m4[:3, :3].T + m4[:3, 3]


def _rot(axis, angle):
    return trimesh.transformations.rotation_matrix(angle, axis)


def test_library_lists_the_eight_objects():
    assert builtin_object_names() == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_object_loads_in_metres_with_closed_parts(name):
    obj = load_builtin_object(name, 7)
    assert obj.obj_id == 7 and obj.name == name and obj.source == f"builtin:{name}"
    v = obj.merged_vertices_m()
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag_mm = np.linalg.norm(hi - lo) * 1e3
    assert DIAG_RANGE_MM[name][0] <= diag_mm <= DIAG_RANGE_MM[name][1]
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=1e-8)  # origin at the bbox centre (m)
    entry = builtin_object_entry(name)
    for part, rec in zip(obj.parts, entry["parts"]):
        m = trimesh.Trimesh(part.vertices_m, part.faces, process=False)
        assert m.is_watertight, (name, part.name)
        assert m.is_winding_consistent, (name, part.name)
        assert m.volume > 0, (name, part.name)  # outward
        assert part.material.name == rec["material"]
        if rec["shading"] == "flat":
            assert part.vertex_normals is None
        else:
            assert part.vertex_normals.shape == part.vertices_m.shape
            np.testing.assert_allclose(np.linalg.norm(part.vertex_normals, axis=1), 1.0, atol=1e-5)
    n_faces = sum(len(p.faces) for p in obj.parts)
    assert 40 < n_faces < 10000


@pytest.mark.parametrize("name", NAMES)
def test_model_ply_is_the_merged_parts_in_mm(name):
    obj = load_builtin_object(name, 1)
    model = _model_mm(name)
    verts_mm, faces = obj.merged_mesh_mm()
    np.testing.assert_allclose(np.asarray(model.vertices), verts_mm, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(model.faces), faces)
    header = (library_path().parent / name / "model.ply").read_bytes()[:400]
    assert b"property float nx" in header and b"property list uchar int vertex_indices" in header


def test_models_info_matches_recomputation():
    info = read_json(library_path().parent / "models_info.json", keys_to_int=True)
    assert sorted(info) == list(range(1, 9))
    for obj_id, name in enumerate(NAMES, start=1):
        v = np.asarray(_model_mm(name).vertices)
        rec = info[obj_id]
        assert rec["diameter"] == pytest.approx(_brute_diameter(v), abs=1e-6)
        assert rec["diameter"] > max(rec["size_x"], rec["size_y"], rec["size_z"])
        np.testing.assert_allclose([rec["min_x"], rec["min_y"], rec["min_z"]], v.min(axis=0), atol=1e-9)
        np.testing.assert_allclose([rec["size_x"], rec["size_y"], rec["size_z"]], np.ptp(v, axis=0), atol=1e-9)
        entry = builtin_object_entry(name)
        assert rec.get("symmetries_discrete", []) == entry["symmetries_discrete"]
        assert rec.get("symmetries_continuous", []) == entry["symmetries_continuous"]
    # Hand check: the can is 66.2 mm wide and 115.2 mm tall.
    can = info[5]
    assert can["size_z"] == pytest.approx(115.2, abs=1e-3)
    assert can["size_x"] == pytest.approx(66.2, abs=1e-3)


def test_hexnut_discrete_symmetries_are_real():
    obj = load_builtin_object("hexnut", 1)
    v = obj.merged_mesh_mm()[0]
    syms = obj.symmetries_discrete
    assert len(syms) == 11
    seen = set()
    for s in syms:
        m = np.asarray(s).reshape(4, 4)
        r = m[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_array_equal(m[3], [0, 0, 0, 1])
        assert _max_nn_dist(v, _apply(m, v)) < 1e-3
        seen.add(tuple(np.round(r, 6).ravel()))
    assert len(seen) == 11 and tuple(np.eye(3).ravel()) not in seen
    # A 30 deg turn is not a symmetry (corner goes to flat: 20.78 vs 18 mm).
    assert _max_nn_dist(v, _apply(_rot([0, 0, 1], np.radians(30)), v)) > 1.0


@pytest.mark.parametrize("name,sections", [("glass", 64), ("can", 72)])
def test_continuous_symmetry_about_z(name, sections):
    obj = load_builtin_object(name, 1)
    (sym,) = obj.symmetries_continuous
    assert sym == {"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}
    verts, faces = obj.merged_mesh_mm()
    mesh = trimesh.Trimesh(verts, faces, process=False)
    r_max = float(np.linalg.norm(verts[:, :2], axis=1).max())
    for k in (1, 5, 17):  # exact on the tessellation's own angles
        assert _max_nn_dist(verts, _apply(_rot([0, 0, 1], 2 * np.pi * k / sections), verts)) < 1e-3
    rng = np.random.default_rng(3)
    sub = verts[rng.choice(len(verts), 150, replace=False)]
    for angle in (0.37, 1.9, 4.4):  # arbitrary angles: vertices stay on the surface
        rot = _apply(_rot([0, 0, 1], angle), sub)
        assert _max_nn_dist(verts, rot) <= r_max * 2 * np.sin(np.pi / sections / 2) * 1.01
        _, dist, _ = trimesh.proximity.closest_point_naive(mesh, rot)
        assert dist.max() < r_max * (1 - np.cos(np.pi / sections)) + 1e-3


@pytest.mark.parametrize("name", ["knife", "scissors", "mug", "plug", "figurine"])
def test_objects_without_declared_symmetry_have_none_of_the_simple_ones(name):
    obj = load_builtin_object(name, 1)
    assert obj.symmetries_discrete == () and obj.symmetries_continuous == ()
    v = obj.merged_mesh_mm()[0]
    for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1]):
        assert _max_nn_dist(v, _apply(_rot(axis, np.pi), v)) > 1.0, axis
    assert _max_nn_dist(v, _apply(_rot([0, 0, 1], np.pi / 2), v)) > 1.0


def test_material_override_and_bad_names():
    from lightlab.assets.materials import resolve_material

    gold = resolve_material("gold", "x")
    obj = load_builtin_object("knife", 2, materials={"blade": gold})
    assert obj.parts[0].material.conductor == "Au"
    assert obj.parts[1].material.name == "plastic_black_glossy"
    with pytest.raises(LightlabError, match="no part 'blad'"):
        load_builtin_object("knife", 2, materials={"blad": gold})
    with pytest.raises(LightlabError, match="did you mean 'scissors'"):
        load_builtin_object("sissors", 1)
    with pytest.raises(LightlabError, match="obj_id"):
        load_builtin_object("knife", -1)

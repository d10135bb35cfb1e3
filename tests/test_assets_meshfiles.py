"""load_mesh_object: formats, units, recentring and validation errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from lightlab.assets.library import load_mesh_object
from lightlab.assets.materials import resolve_material
from lightlab.errors import LightlabError

MAT = resolve_material("plastic_matte_grey", "x")


def _box_file(tmp_path, extents, centre, name="box.stl"):
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    p = tmp_path / name
    m.export(str(p))
    return p


def test_stl_in_mm_is_recentred_in_metres(tmp_path):
    p = _box_file(tmp_path, (40, 20, 10), (100, 0, 5))
    sym = [[-1, 0, 0, 200, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]  # 180 deg about x = 100 (file frame)
    obj = load_mesh_object(p, "mm", 3, MAT, symmetries_discrete=sym,
                           symmetries_continuous=[{"axis": [0, 0, 1], "offset": [100, 0, 0]}])
    v = obj.merged_vertices_m()
    np.testing.assert_allclose(v.min(axis=0), [-0.02, -0.01, -0.005], atol=1e-12)
    np.testing.assert_allclose(v.max(axis=0), [0.02, 0.01, 0.005], atol=1e-12)
    assert obj.recentre_offset_mm == pytest.approx((-100.0, 0.0, -5.0))
    assert obj.name == "box" and obj.obj_id == 3 and obj.source == f"file:{p}"
    # The symmetry moves with the model: now a rotation about the origin.
    np.testing.assert_allclose(np.reshape(obj.symmetries_discrete[0], (4, 4))[:3, 3], 0.0, atol=1e-9)
    assert obj.symmetries_continuous[0]["offset"] == pytest.approx([0.0, 0.0, -5.0])
    assert obj.parts[0].vertex_normals.shape == v.shape


def test_glb_scene_becomes_named_parts(tmp_path):
    base = trimesh.creation.box(extents=(0.1, 0.1, 0.02))
    lid = trimesh.creation.cylinder(radius=0.03, height=0.01)
    scene = trimesh.Scene()
    scene.add_geometry(base, geom_name="base")
    scene.add_geometry(lid, geom_name="lid", transform=trimesh.transformations.translation_matrix([0, 0, 0.05]))
    p = tmp_path / "thing.glb"
    scene.export(str(p))
    gold = resolve_material("gold", "x")
    obj = load_mesh_object(p, "m", 1, {"lid": gold, "*": MAT}, name="thing")
    names = {part.name: part for part in obj.parts}
    assert set(names) == {"base", "lid"}
    assert names["lid"].material.conductor == "Au" and names["base"].material is MAT
    # The lid's scene transform is applied: z spans -0.01 .. 0.055 before recentring.
    v = obj.merged_vertices_m()
    assert np.ptp(v[:, 2]) == pytest.approx(0.065, abs=1e-9)
    with pytest.raises(LightlabError, match="missing base"):
        load_mesh_object(p, "m", 1, {"lid": gold})


def test_no_faces_raises_with_file(tmp_path):
    p = tmp_path / "cloud.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                 "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(LightlabError) as e:
        load_mesh_object(p, "m", 1, MAT)
    assert str(p) in str(e.value) and "no faces" in str(e.value)


def test_nan_vertex_raises_with_file(tmp_path):
    p = tmp_path / "nan.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                 "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
                 "0 0 0\n0.1 0 0\n0 0.1 0\nnan 0 0.1\n3 0 1 2\n3 0 2 3\n")
    with pytest.raises(LightlabError) as e:
        load_mesh_object(p, "m", 1, MAT)
    assert str(p) in str(e.value) and "NaN or inf" in str(e.value) and "vertex 3" in str(e.value)


def test_absurd_size_suggests_the_other_unit(tmp_path):
    big = _box_file(tmp_path, (120, 80, 40), (0, 0, 0), "mm_box.stl")
    with pytest.raises(LightlabError) as e:
        load_mesh_object(big, "m", 1, MAT)
    msg = str(e.value)
    assert str(big) in msg and "when read as m" in msg and "did you mean unit: mm?" in msg
    tiny = _box_file(tmp_path, (0.04, 0.03, 0.02), (0, 0, 0), "m_box.stl")
    with pytest.raises(LightlabError, match=r"0\.05385 mm across when read as mm; did you mean unit: m\?"):
        load_mesh_object(tiny, "mm", 1, MAT)
    with pytest.raises(LightlabError, match="unit"):
        load_mesh_object(big, "cm", 1, MAT)


def test_unreadable_and_unsupported_files(tmp_path):
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"not a ply at all")
    with pytest.raises(LightlabError) as e:
        load_mesh_object(bad, "m", 1, MAT)
    assert str(bad) in str(e.value)
    with pytest.raises(LightlabError, match="unsupported mesh file type"):
        load_mesh_object(tmp_path / "x.fbx", "m", 1, MAT)
    with pytest.raises(LightlabError, match="not found"):
        load_mesh_object(tmp_path / "missing.obj", "m", 1, MAT)

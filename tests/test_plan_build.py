"""Semantic recipe errors (caught while planning, before rendering) and plan determinism."""

import pickle

import numpy as np
import pytest

from lightlab import types as T
from lightlab.plan import build

from lightlab.cli import main
from lightlab.errors import LightlabError, RecipeError
from lightlab.plan.build import plan_from_file
from tests.helpers_recipe import DELETE, tiny_recipe, write_recipe


def _plan(tmp_path, recipe):
    return plan_from_file(write_recipe(tmp_path, recipe))


def _plan_error(tmp_path, recipe) -> str:
    with pytest.raises(LightlabError) as info:
        _plan(tmp_path, recipe)
    return info.value.format()


def test_unknown_builtin_object_suggests(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(objects=[{"builtin": "knif"}]))
    assert "objects[0].builtin" in text and "did you mean `knife`" in text


def test_missing_mesh_file(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(objects=[{"mesh": "missing.ply", "unit": "mm"}]))
    assert "objects[0].mesh" in text and "not found" in text and "missing.ply" in text


def test_mesh_without_faces(tmp_path):
    (tmp_path / "points.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n0 0 0\n1 0 0\n0 1 0\n")
    text = _plan_error(tmp_path, tiny_recipe(objects=[{"mesh": "points.ply", "unit": "mm"}]))
    assert "points.ply" in text and "face" in text.lower()


def test_mesh_absurd_size_for_unit(tmp_path):
    import trimesh

    trimesh.creation.box(extents=(50, 40, 30)).export(tmp_path / "box_mm.ply")
    text = _plan_error(tmp_path, tiny_recipe(objects=[{"mesh": "box_mm.ply", "unit": "m"}]))
    assert "box_mm.ply" in text and "unit" in text


def test_mesh_file_object_plans(tmp_path):
    import trimesh

    trimesh.creation.box(extents=(50, 40, 30)).export(tmp_path / "box_mm.ply")
    plan = _plan(tmp_path, tiny_recipe(objects=[{"mesh": "box_mm.ply", "unit": "mm",
                                                  "material": "plastic_red_glossy"}]))
    v = plan.models[0].merged_vertices_m()
    assert np.allclose(v.max(0) - v.min(0), [0.05, 0.04, 0.03])


def test_unknown_part_in_materials(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(objects=[{"builtin": "knife", "materials": {"blad": "gold"}}]))
    assert "objects[0].materials.blad" in text and "blade" in text


def test_unknown_material_preset(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(**{"scene.table.material": "table_gray"}))
    assert "scene.table.material" in text and "table_grey" in text


def test_unknown_envmap(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(**{"lighting.groups.ambient.map": "studo"}))
    assert "lighting.groups.ambient" in text and "studio" in text


def test_reference_level_must_exist(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(**{"lighting.reference": "L4"}))
    assert "lighting.reference" in text and "L4" in text


def test_projector_fraction_needs_projector(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(**{"lighting.projector_fraction": 0.3}))
    assert "lighting.projector_fraction" in text


def test_absolute_mode_needs_strengths(tmp_path):
    text = _plan_error(tmp_path, tiny_recipe(**{"lighting.levels": None,
                                                "camera.exposure": {"mode": "auto"}}))
    assert "intensity_cd" in text


def test_non_square_pixels_rejected(tmp_path):
    r = tiny_recipe(**{"camera.fov_deg": DELETE})
    r["camera"]["intrinsics"] = {"fx": 60.0, "fy": 70.0, "cx": 31.5, "cy": 23.5}
    text = _plan_error(tmp_path, r)
    assert "camera.intrinsics" in text and "fy" in text


def test_semantic_error_exit_code_2(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe(objects=[{"builtin": "knif"}]))
    assert main(["render", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "knife" in err
    assert not (tmp_path / "o").exists()


def test_plan_is_deterministic_and_independent_of_scene_count(tmp_path):
    a = _plan(tmp_path, tiny_recipe())
    b = plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"splits.test.scenes": 4}), "b.yaml"))
    assert len(a.scenes) == 2 and len(b.scenes) == 4
    for sa, sb in zip(a.scenes, b.scenes):
        assert [v.render_seed for v in sa.views] == [v.render_seed for v in sb.views]
        for ia, ib in zip(sa.instances, sb.instances):
            assert np.array_equal(ia.R_m2w, ib.R_m2w) and np.array_equal(ia.t_m2w_m, ib.t_m2w_m)
        for va, vb in zip(sa.views, sb.views):
            assert np.array_equal(va.R_w2c, vb.R_w2c)
    # different scenes differ
    assert not np.array_equal(b.scenes[0].views[0].R_w2c, b.scenes[1].views[0].R_w2c)


def test_plan_objects_rest_on_table_and_levels(tmp_path):
    plan = _plan(tmp_path, tiny_recipe())
    assert [lv.name for lv in plan.lighting.levels] == ["L1", "L3", "L5"]
    assert plan.split_names("test") == ["test_L1", "test_L3", "test_L5"]
    for scene in plan.scenes:
        for inst in scene.instances:
            z = (inst.model.merged_vertices_m() @ inst.R_m2w.T + inst.t_m2w_m)[:, 2]
            assert abs(z.min()) < 1e-9
        assert {g for g in scene.light_groups} == {"ambient", "key"}


def test_distractors_and_instance_counts(tmp_path):
    plan = _plan(tmp_path, tiny_recipe(objects=[{"builtin": "knife", "count": 2}],
                                       distractors=[{"builtin": "figurine", "material": "gold"}]))
    for scene in plan.scenes:
        gt_ids = sorted(i.gt_id for i in scene.instances)
        assert gt_ids == [-1, 0, 1]
        distractor = [i for i in scene.instances if i.gt_id == -1][0]
        assert distractor.model.obj_id == 0 and distractor.model.parts[0].material.conductor == "Au"
    assert [m.obj_id for m in plan.models] == [1]


def test_shipped_recipes_plan(recipes_dir):
    """Every shipped render recipe validates and plans (not only the demo one); every shipped
    study file (it has ``variants``) validates against the study schema."""
    import yaml

    from lightlab.models.study_spec import load_study

    n_study = 0
    for path in sorted(recipes_dir.glob("*.yaml")):
        if "variants" in (yaml.safe_load(path.read_text()) or {}):
            load_study(path)  # study files have their own schema (lightlab study)
            n_study += 1
            continue
        plan = plan_from_file(path)
        assert plan.scenes, path
    assert n_study >= 4  # study, study_quick and the post-hoc ICP analyses


def test_a_huge_plan_plans_only_a_sample_up_front(tmp_path, monkeypatch):
    """Lazy planning: a 1e5-scene recipe plans its validation sample (the first scene of each
    split, the rest spread evenly) and holds only unit keys; every scene is planned on demand
    and equals the one a small plan of the same seed holds."""
    calls = []
    original = build.ScenePlanner.scene
    monkeypatch.setattr(build.ScenePlanner, "scene",
                        lambda self, split, sid, check=True: calls.append((split, sid)) or original(self, split, sid,
                                                                                                   check))
    big = plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"splits.test.scenes": 100000,
                                                               "splits.train": {"scenes": 3,
                                                                                "images_per_scene": 1}})))
    assert len(big.units) == 100003 and 2 <= len(calls) <= build.VALIDATION_SAMPLE_SCENES
    assert ("test", 0) in calls and ("train", 0) in calls
    assert big.units[5] == T.UnitKey("test", 5, 2) and big.units[-1] == T.UnitKey("train", 2, 1)
    small = plan_from_file(write_recipe(tmp_path, tiny_recipe(**{"splits.test.scenes": 8}), "small.yaml"))
    for sid in (0, 7):
        a, b = big.scene_of(T.UnitKey("test", sid, 2)), small.scenes[sid]
        for va, vb in zip(a.views, b.views):
            assert np.array_equal(va.R_w2c, vb.R_w2c) and va.render_seed == vb.render_seed
    # a pickled plan (what a worker gets) carries no planned scenes and plans the same ones
    again = pickle.loads(pickle.dumps(big))
    assert not again.scenes._cache
    assert again.scene_of(T.UnitKey("test", 7, 2)).views[1].noise_seed == small.scenes[7].views[1].noise_seed


def test_validation_sample_takes_the_first_scene_of_every_split():
    units = tuple(T.UnitKey("test", i, 1) for i in range(50)) + tuple(T.UnitKey("train", i, 1) for i in range(50))
    picked = build.validation_sample(units, 6)
    assert len(picked) <= 6 and units[0] in picked and units[50] in picked and units[-1] in picked
    assert build.validation_sample(units[:4], 6) == list(units[:4])

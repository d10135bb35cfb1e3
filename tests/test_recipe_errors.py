"""Every recipe error path stops before rendering with a located message and exit code 2."""

import pytest

from lightlab.cli import main
from lightlab.errors import RecipeError
from lightlab.recipe.load import load_recipe
from tests.helpers_recipe import DELETE, tiny_recipe, write_recipe


def _err(tmp_path, recipe) -> RecipeError:
    path = write_recipe(tmp_path, recipe)
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    return info.value


def test_valid_tiny_recipe_loads(tmp_path):
    recipe, raw = load_recipe(write_recipe(tmp_path, tiny_recipe()))
    assert recipe.name == "tiny" and raw["seed"] == 3
    assert recipe.camera.views.distance_m == (0.45, 0.5)
    assert recipe.lighting.groups["ambient"].lights[0].type == "envmap"


def test_unknown_key_suggests_nearest(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"render.sp": 4}))
    text = e.format()
    assert "render.sp" in text and "did you mean `spp`" in text and "recipe.yaml" in text
    assert "(line " in text


def test_unknown_key_inside_one_light_group_uses_user_path(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"lighting.groups.key.cutof_deg": 20}))
    text = e.format()
    assert "lighting.groups.key.cutof_deg" in text and "cutoff_deg" in text
    assert "lights[0]" not in text


def test_wrong_type_names_path_and_found_value(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"camera.width": "wide"}))
    p = e.problems[0]
    assert p.where.startswith("camera.width") and "'wide'" in p.found


def test_out_of_range_value(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"render.spp": 0}))
    assert e.problems[0].where.startswith("render.spp")
    assert "greater than or equal to 1" in e.problems[0].message


def test_reversed_range(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"camera.views.distance_m": [0.9, 0.3]}))
    assert e.problems[0].where.startswith("camera.views.distance_m")
    assert "min > max" in e.problems[0].message


def test_missing_required_key(tmp_path):
    e = _err(tmp_path, tiny_recipe(lighting=DELETE))
    assert any(p.where.startswith("lighting") and "missing" in p.message for p in e.problems)


def test_mesh_needs_unit(tmp_path):
    e = _err(tmp_path, tiny_recipe(objects=[{"mesh": "x.ply"}]))
    assert e.problems[0].where.startswith("objects[0]") and "unit" in e.problems[0].message


def test_bad_dataset_name(tmp_path):
    e = _err(tmp_path, tiny_recipe(name="my_data-set"))
    assert "letters and digits" in e.problems[0].message


def test_several_problems_reported_together(tmp_path):
    e = _err(tmp_path, tiny_recipe(**{"render.spp": -1, "camera.height": 2}))
    wheres = " ".join(p.where for p in e.problems)
    assert "render.spp" in wheres and "camera.height" in wheres


def test_invalid_yaml_syntax(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nsplits: [unclosed\n")
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    assert "line" in info.value.problems[0].where


def test_cli_exit_code_2_and_no_traceback(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe(**{"render.spp": "many"}))
    out_dir = tmp_path / "out"
    code = main(["render", str(path), "--out", str(out_dir)])
    captured = capsys.readouterr()
    assert code == 2
    assert "Traceback" not in captured.err and "render.spp" in captured.err
    assert not out_dir.exists()


def test_missing_recipe_file(tmp_path, capsys):
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_schema_command_prints_json_schema(capsys):
    import json

    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["title"] == "lightlab recipe" and "objects" in schema["properties"]

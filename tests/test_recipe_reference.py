"""Every recipe key is documented (a description with its unit), and the Markdown reference
lists every key of every section."""

from __future__ import annotations

from lightlab.cli import main
from lightlab.recipe.reference import recipe_reference_markdown
from lightlab.recipe.schema import Recipe


def _properties():
    schema = Recipe.model_json_schema()
    sections = [("Recipe", schema)] + list(schema.get("$defs", {}).items())
    return [(name, key, prop) for name, sec in sections for key, prop in (sec.get("properties") or {}).items()]


def test_every_recipe_key_has_a_description():
    undocumented = [f"{name}.{key}" for name, key, prop in _properties() if not prop.get("description")]
    assert undocumented == []


def test_markdown_reference_lists_every_key(capsys):
    text = recipe_reference_markdown()
    missing = [f"{name}.{key}" for name, key, _ in _properties() if f"| `{key}` |" not in text]
    assert missing == []
    assert "## `camera.exposure.auto` (AutoExposureConfig)" in text
    assert main(["schema", "--markdown"]) == 0 and capsys.readouterr().out.startswith("# lightlab recipe reference")

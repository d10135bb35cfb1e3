"""Small CLI commands: objects, check, merge errors, shard syntax."""

import pytest

from lightlab.cli import main
from lightlab.errors import LightlabError
from lightlab.pipeline.run import Shard
from tests.helpers_recipe import tiny_recipe, write_recipe


def test_objects_lists_library(capsys):
    assert main(["objects"]) == 0
    out = capsys.readouterr().out
    for name in ("knife", "scissors", "glass", "mug", "can", "hexnut", "plug", "figurine", "studio", "sunsky"):
        assert name in out


def test_check_summarises_plan(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe())
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 scenes, 4 views x 3 levels, 2 objects, 64x48 at 4 spp" in out


def test_set_override_is_validated(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe())
    assert main(["check", str(path), "--set", "camera.width=-5"]) == 2
    assert "camera.width" in capsys.readouterr().err


def test_shard_syntax():
    assert Shard.parse("1/3") == Shard(1, 3)
    for bad in ("3/3", "a/b", "1", "-1/2"):
        with pytest.raises(LightlabError):
            Shard.parse(bad)


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "render" in capsys.readouterr().out

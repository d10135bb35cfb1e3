"""The probe runs once per scene where its disk faces up (its readings do not depend on the
view), once per view where it faces the camera; either way the bytes are reproducible,
through a resume too. Tiny renders (64x48, 4 spp)."""

from __future__ import annotations

from pathlib import Path

import pytest

from lightlab.io.atomic import read_json
from lightlab.plan.seeding import probe_seed, scene_probe_seed
from tests.helpers_recipe import tiny_recipe, write_recipe

pytestmark = pytest.mark.slow


def _plan(tmp_path: Path, normal: str, views: int = 3):
    from lightlab.plan.build import plan_from_file

    recipe = tiny_recipe(**{"splits.test.scenes": 1, "splits.test.images_per_scene": views, "probe.normal": normal})
    return plan_from_file(write_recipe(tmp_path, recipe))


def _probe_records(out: Path) -> dict[str, dict]:
    """im_id -> the ``probe`` block of scene_light.json at L3 (every level carries the same)."""
    light = read_json(out / "test_L3" / "000000" / "scene_light.json")
    return {k: rec["probe"] for k, rec in light.items()}


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not p.relative_to(root).as_posix().startswith(".lightlab")
            and p.name != "lightlab_run.json"}


def _stop_after_first_view(plan, target: Path, monkeypatch) -> None:
    """Render ``plan`` into ``target`` and stop it right after its first view is written."""
    from lightlab.pipeline import unit as unit_mod
    from lightlab.pipeline.run import render_plan

    marker = unit_mod._view_marker

    def stop_after_first(out, view):
        marker(out, view)
        raise RuntimeError("stopped after the first view")

    monkeypatch.setattr(unit_mod, "_view_marker", stop_after_first)
    with pytest.raises(RuntimeError, match="stopped after the first view"):
        render_plan(plan, target, progress=False)
    monkeypatch.setattr(unit_mod, "_view_marker", marker)


def test_scene_seed_depends_on_the_unit_only():
    a = scene_probe_seed(7, "test", 0)
    assert a == scene_probe_seed(7, "test", 0) and 0 <= a < 2 ** 32
    assert len({a, scene_probe_seed(8, "test", 0), scene_probe_seed(7, "train", 0), scene_probe_seed(7, "test", 1)}) == 4
    assert a != probe_seed(7, 0)


def test_upward_probe_runs_once_per_scene_and_camera_probe_per_view(tmp_path, monkeypatch):
    from lightlab.pipeline.run import render_plan
    from lightlab.rendering.scene import SceneRenderer

    calls = []
    original = SceneRenderer.calibrate_probe

    def counted(self, view, *args, **kwargs):
        calls.append(view.im_id)
        return original(self, view, *args, **kwargs)

    monkeypatch.setattr(SceneRenderer, "calibrate_probe", counted)
    up = tmp_path / "up"
    render_plan(_plan(tmp_path, "up"), up / "dsup", progress=False)
    assert calls == [0]
    recs = _probe_records(up / "dsup")
    assert len(recs) == 3 and all(r["scope"] == "scene" for r in recs.values())
    assert all(r == recs["0"] for r in recs.values())  # one calibration serves every view

    calls.clear()
    cam = tmp_path / "cam"
    render_plan(_plan(tmp_path, "camera"), cam / "dscam", progress=False)
    assert calls == [0, 1, 2]
    recs = _probe_records(cam / "dscam")
    assert all(r["scope"] == "view" for r in recs.values())
    assert recs["0"]["groups"] != recs["1"]["groups"]  # each view's disk faces its own camera


def test_resume_with_a_scene_probe_gives_identical_bytes(tmp_path, monkeypatch, capsys):
    """A run stopped after its first view resumes at the second, where it computes the scene's
    probe again: the same seed and the same geometry give the same bytes as a plain run."""
    from lightlab.pipeline.run import render_plan

    plan = _plan(tmp_path, "up")
    plain = tmp_path / "a" / "dsplain"
    render_plan(plan, plain, progress=False)

    target = tmp_path / "b" / "dsresumed"
    _stop_after_first_view(plan, target, monkeypatch)
    assert len(list((target / ".lightlab" / "views").rglob("*.json"))) == 1
    capsys.readouterr()
    render_plan(plan, target, progress=False)
    assert "1 of 3 views were already written" in capsys.readouterr().err
    a, b = _files(plain), _files(target)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []


def test_resume_with_lights_turned_per_view_gives_identical_bytes(tmp_path, monkeypatch, capsys):
    """With L5's sun turned per view (the `conditions` ladder), the scene's probe is taken with
    view 0's lights, also when a run resumes at a later view (it once took the resumed view's:
    a Ray worker killed mid-unit then wrote other bytes than a plain run)."""
    from lightlab.pipeline.run import render_plan
    from lightlab.plan.build import plan_from_file

    recipe = tiny_recipe(**{"splits.test.scenes": 1, "splits.test.images_per_scene": 2,
                            "lighting": {"ladder": "conditions"}})
    plan = plan_from_file(write_recipe(tmp_path, recipe))
    assert plan.scenes[0].view_lights is not None
    plain = tmp_path / "a" / "dsplain"
    render_plan(plan, plain, progress=False)
    target = tmp_path / "b" / "dsresumed"
    _stop_after_first_view(plan, target, monkeypatch)
    render_plan(plan, target, progress=False)
    a, b = _files(plain), _files(target)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []

"""Hostile inputs: a checkpoint, a cache file, an output folder or a recipe path must not run
code, load a foreign library, delete a user's files or read files outside the recipe's reach.
Each case: exit code 2 (or a refusal), the file or key named, nothing run, nothing lost."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers_recipe import tiny_recipe, write_recipe
from lightlab.cli import main
from lightlab.errors import LightlabError
from lightlab.io.cache import UnsafeCacheError, check_private_file, private_cache_dir
from lightlab.io.paths import ExternalPathError, resolve_recipe_file
from lightlab.pipeline.run import STATE_DIR, _prepare_root, foreign_entries
from lightlab.plan.build import plan_from_file

ROOT = Path(__file__).resolve().parents[1]


class _RunsCode:
    """Unpickling this calls ``os.system``: what a crafted checkpoint would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


# ---------------------------------------------------------------------------- checkpoints
def test_checkpoint_that_runs_code_is_refused_and_runs_nothing(tmp_path, capsys):
    torch = pytest.importorskip("torch")
    from lightlab.models.train import read_checkpoint

    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"config": {}, "payload": _RunsCode(marker)}, evil)
    with pytest.raises(LightlabError) as err:
        read_checkpoint(evil)
    assert str(evil) in str(err.value) and not marker.exists()
    rc = main(["predict", "--checkpoint", str(evil), "--dataset", str(tmp_path), "--split", "test_L3",
               "--out", str(tmp_path / "x.csv")])
    assert rc == 2 and not marker.exists() and not (tmp_path / "x.csv").exists()
    assert "evil.pt" in capsys.readouterr().err


def test_plain_pickle_checkpoint_is_refused(tmp_path):
    pytest.importorskip("torch")
    from lightlab.models.train import read_checkpoint

    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    evil.write_bytes(pickle.dumps({"x": _RunsCode(marker)}, protocol=2))
    with pytest.raises(LightlabError, match="not a loadable lightlab checkpoint"):
        read_checkpoint(evil)
    assert not marker.exists()


@pytest.mark.parametrize("content", [b"", b"garbage" * 10, None])
def test_checkpoint_that_is_not_lightlabs_is_a_located_error(tmp_path, content):
    torch = pytest.importorskip("torch")
    from lightlab.models.train import read_checkpoint

    path = tmp_path / "other.pt"
    if content is None:  # a valid torch file of someone else's
        torch.save({"weights": torch.zeros(3)}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(LightlabError) as err:
        read_checkpoint(path)
    assert str(path) in str(err.value) and "expected" in str(err.value)


# ---------------------------------------------------------------------------- cache
def test_private_cache_dir_is_created_0700(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTLAB_CACHE", str(tmp_path / "cache"))
    folder = private_cache_dir("kernels")
    assert folder == tmp_path / "cache" / "kernels"
    assert (folder.stat().st_mode & 0o777) == 0o700 and ((tmp_path / "cache").stat().st_mode & 0o777) == 0o700


def test_cache_writable_by_others_is_refused(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    root.mkdir()
    os.chmod(root, 0o777)
    monkeypatch.setenv("LIGHTLAB_CACHE", str(root))
    with pytest.raises(UnsafeCacheError, match="written by other users"):
        private_cache_dir("kernels")
    os.chmod(root, 0o700)
    (root / "kernels").symlink_to(tmp_path)
    with pytest.raises(UnsafeCacheError, match="not a plain folder"):
        private_cache_dir("kernels")


def test_default_cache_is_per_user_not_tmp(monkeypatch, tmp_path):
    from lightlab.io.cache import cache_root

    monkeypatch.delenv("LIGHTLAB_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "lightlab"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_root() == Path.home() / ".cache" / "lightlab"


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to create a file owned by another user")
def test_cache_file_of_another_user_is_refused(tmp_path):
    path = tmp_path / "lib.so"
    path.write_bytes(b"x")
    os.chmod(path, 0o600)
    check_private_file(path)
    os.chown(path, 65534, 65534)
    with pytest.raises(UnsafeCacheError, match="belongs to another user"):
        check_private_file(path)


_PLANT = r"""
#include <stdio.h>
__attribute__((constructor)) static void planted(void) {
    FILE *f = fopen(getenv("PLANT_MARKER"), "w"); if (f) { fputs("ran", f); fclose(f); }
}
void lightlab_simam_forward(void) {}
"""

_LOAD_KERNEL = """
import torch
from lightlab.models.kernels import simam_forward, kernel_status
x = torch.randn(1, 2, 4, 4)
print(simam_forward(x, 1e-4) is not None)
print(kernel_status())
"""


def _run_kernel_load(env: dict) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _LOAD_KERNEL], env=env, capture_output=True, text=True, timeout=300)


def test_planted_kernel_is_never_loaded(tmp_path):
    """A library planted under the kernel's cached name (or a damaged build) does not match the
    SHA-256 recorded at build time, so it is rebuilt, and its constructor never runs."""
    pytest.importorskip("torch")
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler: the fused kernel is not built at all")
    env = dict(os.environ, LIGHTLAB_CACHE=str(tmp_path / "cache"), PLANT_MARKER=str(tmp_path / "ran"),
               PYTHONPATH=str(ROOT))
    env.pop("LIGHTLAB_FUSED_SIMAM", None)
    first = _run_kernel_load(env)
    assert first.stdout.split()[0] == "True", first.stderr
    built = sorted((tmp_path / "cache" / "kernels").glob("simam-*.so"))
    assert len(built) == 1 and built[0].with_name(built[0].name + ".sha256").is_file()
    src = tmp_path / "plant.c"
    src.write_text(_PLANT)
    subprocess.run([cc, "-shared", "-fPIC", str(src), "-o", str(built[0])], check=True)
    again = _run_kernel_load(env)
    assert again.stdout.split()[0] == "True", again.stderr
    assert not (tmp_path / "ran").exists()


def test_kernel_in_unsafe_cache_falls_back_to_eager_with_a_warning(tmp_path):
    pytest.importorskip("torch")
    cache = tmp_path / "cache"
    cache.mkdir()
    os.chmod(cache, 0o777)
    env = dict(os.environ, LIGHTLAB_CACHE=str(cache), PYTHONPATH=str(ROOT))
    env.pop("LIGHTLAB_FUSED_SIMAM", None)
    run = _run_kernel_load(env)
    assert run.stdout.split()[0] == "False" and "written by other users" in run.stdout + run.stderr
    assert not (cache / "kernels").exists()


# ---------------------------------------------------------------------------- --overwrite
def _plan(tmp_path, **changes):
    return plan_from_file(write_recipe(tmp_path, tiny_recipe(**changes)))


def _fake_dataset(root: Path, plan_hash: str) -> None:
    (root / STATE_DIR).mkdir(parents=True)
    (root / STATE_DIR / "state.json").write_text(json.dumps({"plan_hash": plan_hash}))
    (root / "test_L3" / "000000" / "rgb").mkdir(parents=True)
    (root / "test_L3" / "000000" / "rgb" / "000000.png").write_bytes(b"png")
    (root / "camera.json").write_text("{}")
    (root / "models").mkdir()


def test_overwrite_clears_only_a_folder_lightlab_wrote(tmp_path):
    plan = _plan(tmp_path)
    out = tmp_path / "ds"
    _fake_dataset(out, "another-recipe")
    assert foreign_entries(out) == []
    _prepare_root(plan, out, overwrite=True)
    assert not (out / "test_L3").exists() and (out / STATE_DIR / "state.json").is_file()


def test_overwrite_refuses_a_dataset_folder_holding_foreign_files(tmp_path):
    plan = _plan(tmp_path)
    out = tmp_path / "ds"
    _fake_dataset(out, "another-recipe")
    (out / "my_notes.txt").write_text("mine")
    (out / "test_L3" / "results").mkdir()
    assert foreign_entries(out) == ["my_notes.txt", "test_L3"]
    with pytest.raises(LightlabError, match="did not write: my_notes.txt, test_L3"):
        _prepare_root(plan, out, overwrite=True)
    assert (out / "my_notes.txt").read_text() == "mine" and (out / "test_L3" / "000000").is_dir()


def test_overwrite_never_clears_a_folder_that_is_not_lightlabs(tmp_path, capsys):
    out = tmp_path / "project"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    recipe = write_recipe(tmp_path, tiny_recipe())
    assert main(["render", str(recipe), "--out", str(out), "--overwrite", "--quiet"]) == 2
    assert (out / "thesis.tex").read_text() == "years of work"
    assert "not a lightlab dataset folder" in capsys.readouterr().err


def test_overwrite_never_clears_the_recipes_folder_or_the_working_directory(tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    recipe = write_recipe(work, tiny_recipe())
    (work / STATE_DIR).mkdir()
    (work / STATE_DIR / "state.json").write_text(json.dumps({"plan_hash": "another-recipe"}))
    monkeypatch.chdir(work)
    assert main(["render", "recipe.yaml", "--out", ".", "--overwrite", "--quiet"]) == 2
    assert recipe.is_file() and "will not clear" in capsys.readouterr().err
    sub = work / "sub"
    sub.mkdir()
    monkeypatch.chdir(sub)
    with pytest.raises(LightlabError, match="working directory"):
        _prepare_root(plan_from_file(recipe), work, overwrite=True)
    assert recipe.is_file()


# ---------------------------------------------------------------------------- recipe paths
def test_recipe_path_outside_its_folder_is_refused_with_its_yaml_path(tmp_path, capsys):
    recipe = tiny_recipe(**{"lighting.groups.key": {"type": "projector", "pattern": "../../etc/passwd.png",
                                                    "distance_m": 1.0, "elevation_deg": 40, "fov_deg": 25}})
    path = write_recipe(tmp_path, recipe)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "lighting.groups.key.lights[0].pattern (line" in err and "outside the recipe's folder" in err
    assert "--allow-external-paths" in err


def test_external_path_is_read_only_with_the_flag(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    import trimesh

    trimesh.creation.box(extents=(50, 40, 30)).export(elsewhere / "box.ply")
    recipe_dir = tmp_path / "recipes"
    recipe_dir.mkdir()
    recipe = tiny_recipe(objects=[{"mesh": str(elsewhere / "box.ply"), "unit": "mm"}])
    path = write_recipe(recipe_dir, recipe)
    with pytest.raises(LightlabError, match="outside the recipe's folder"):
        plan_from_file(path)
    assert len(plan_from_file(path, allow_external_paths=True).models) == 1


def test_links_out_of_the_recipe_folder_are_followed_before_the_check(tmp_path):
    (tmp_path / "secret.png").write_bytes(b"x")
    base = tmp_path / "recipes"
    base.mkdir()
    (base / "innocent.png").symlink_to(tmp_path / "secret.png")
    with pytest.raises(ExternalPathError):
        resolve_recipe_file(base, "innocent.png")
    assert resolve_recipe_file(base, "innocent.png", allow_external=True) == base / "innocent.png"
    assert resolve_recipe_file(base, "sub/../a.png") == base / "sub/../a.png"


def test_shipped_recipes_stay_inside_the_allowed_folders():
    """custom_mesh.yaml names ../scenes/...: lightlab's built-in scenes/ is a trusted root."""
    for recipe in ("custom_mesh.yaml", "light_sweep.yaml"):
        plan_from_file(ROOT / "recipes" / recipe)


def test_truncated_state_file_is_a_located_error(tmp_path, capsys):
    out = tmp_path / "ds"
    (out / STATE_DIR).mkdir(parents=True)
    (out / STATE_DIR / "state.json").write_text('{"plan_hash": "ab')
    recipe = write_recipe(tmp_path, tiny_recipe())
    assert main(["render", str(recipe), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "state.json" in err and "not valid JSON" in err and "Traceback" not in err
    assert np.array_equal(sorted(p.name for p in out.iterdir()), [STATE_DIR])


# ---------------------------------------------------------------------------- hostile recipes
_BOMB = """name: bomb
a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]
b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]
c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]
d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]
e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]
f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]
g: &g [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]
h: &h [*g, *g, *g, *g, *g, *g, *g, *g, *g, *g]
i: &i [*h, *h, *h, *h, *h, *h, *h, *h, *h, *h]
"""


def _check_fails(path: Path, capsys, *needles: str) -> str:
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(path) in err
    for needle in needles:
        assert needle in err, err
    return err


def test_alias_bomb_is_refused_before_it_expands(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(_BOMB)
    _check_fails(path, capsys, "too many nodes")
    study = tmp_path / "study.yaml"
    study.write_text(_BOMB)
    assert main(["study", str(study), "--out", str(tmp_path / "out")]) == 2
    assert "too many nodes" in capsys.readouterr().err


def test_duplicate_key_is_refused_with_both_lines(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe())
    path.write_text(path.read_text() + "seed: 4\n")
    _check_fails(path, capsys, "key `seed` is given twice (lines 2 and")


def test_non_utf8_recipe_names_the_line(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe())
    path.write_bytes(path.read_bytes().replace(b"name: tiny", b"name: t\xffny"))
    _check_fails(path, capsys, "not UTF-8", "line 1")


@pytest.mark.parametrize("key, value", [("lighting.groups.ambient.yaw_deg", [0, float("inf")]),
                                        ("lighting.groups.key.cct_k", float("nan")),
                                        ("camera.views.distance_m", [0.4, float("nan")])])
def test_non_finite_numbers_are_refused_where_they_are_typed(tmp_path, capsys, key, value):
    path = write_recipe(tmp_path, tiny_recipe(**{key: value}))
    _check_fails(path, capsys, key.rsplit(".", 1)[-1])


def test_limit_must_be_positive(tmp_path, capsys):
    recipe = write_recipe(tmp_path, tiny_recipe())
    for bad in ("0", "-1"):
        with pytest.raises(SystemExit) as stop:
            main(["render", str(recipe), "--out", str(tmp_path / "o"), "--limit", bad])
        assert stop.value.code == 2
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("code, text, remedy", [("ENOSPC", "No space left on device", "free disk space"),
                                                ("EROFS", "Read-only file system", "a writable output folder")])
def test_full_or_read_only_disk_is_exit_2_with_the_file_named(tmp_path, monkeypatch, capsys, code, text, remedy):
    import errno

    real_replace = os.replace

    def failing(src, dst):
        if str(dst).endswith("state.json"):
            raise OSError(getattr(errno, code), text, str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    recipe = write_recipe(tmp_path, tiny_recipe())
    assert main(["render", str(recipe), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert text in err and "state.json" in err and remedy in err and "Traceback" not in err
    assert not (tmp_path / "o" / STATE_DIR / "state.json").exists()


def _envmap_recipe(tmp_path: Path, pixels: np.ndarray | None, raw: bytes | None = None) -> Path:
    from lightlab.io.atomic import write_exr_float32

    exr = tmp_path / "map.exr"
    if raw is not None:
        exr.write_bytes(raw)
    else:
        write_exr_float32(exr, pixels)
    return write_recipe(tmp_path, tiny_recipe(**{"lighting.groups.ambient": {"type": "envmap", "file": "map.exr"}}))


@pytest.mark.parametrize("case, needle", [("nan", "NaN or infinite"), ("negative", "negative radiance"),
                                          ("black", "all pixels are zero"), ("garbage", "cannot be read"),
                                          ("empty", "cannot be read")])
def test_damaged_envmap_fails_while_planning(tmp_path, capsys, case, needle):
    good = np.full((8, 16, 3), 2.0, np.float32)
    pixels = {"nan": np.where(np.arange(16) == 3, np.nan, good[..., 0])[..., None].repeat(3, 2).astype(np.float32),
              "negative": good * -1, "black": good * 0}.get(case)
    raw = {"garbage": b"not an exr" * 50, "empty": b""}.get(case)
    path = _envmap_recipe(tmp_path, pixels, raw)
    out = tmp_path / "o"
    assert main(["render", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "lighting.groups.ambient.lights[0].file (line" in err and needle in err, err
    assert not out.exists()


def test_depth_scale_that_clips_every_object_pixel_is_refused(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe(**{"output.depth_scale": 0.001}))
    _check_fails(path, capsys, "output.depth_scale (line", "depth_scale >= ")


def test_errors_in_command_line_overrides_point_at_the_command_line(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe())
    assert main(["check", str(path), "--set", "camera.fov_dg=40"]) == 2
    assert "camera.fov_dg (set on the command line): unknown key `fov_dg`; did you mean `fov_deg`?" in \
        capsys.readouterr().err
    assert main(["check", str(path), "--set", "render.variant=llvm_rgb"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "render.variant" in err and "unknown Mitsuba variant" in err


def test_empty_split_and_bad_view_ranges_are_located(tmp_path, capsys):
    path = write_recipe(tmp_path, tiny_recipe(**{"splits.test.scenes": 0}))
    _check_fails(path, capsys, "splits.test.scenes (line")
    path = write_recipe(tmp_path, tiny_recipe(**{"camera.views.distance_m": [-0.5, 0.4]}))
    _check_fails(path, capsys, "camera.views.distance_m (line", "min > 0")
    path = write_recipe(tmp_path, tiny_recipe(**{"lighting.groups.key.distance_m": -1}))
    _check_fails(path, capsys, "lighting.groups.key.distance_m (line", "lengths must be > 0 m")


# ---------------------------------------------------------------------------- hostile results files
@pytest.fixture(scope="module")
def small_bop(tmp_path_factory):
    from lightlab.testing.eval_data import write_synthetic_dataset

    return write_synthetic_dataset(tmp_path_factory.mktemp("bop") / "synth", np.random.default_rng(0),
                                   levels=(("L1", 10.0), ("L3", 1000.0)), n_scenes=2, n_images=2, width=64, height=48)


def _gt_csv(ds_root: Path, out: Path, split: str = "test_L3") -> Path:
    from lightlab.bop.reader import BopDataset
    from lightlab.eval.gt_results import results_from_gt

    return results_from_gt(BopDataset(ds_root), split, out, "gt")


def _eval_fails(ds_root: Path, csv: Path, out: Path, capsys, *needles: str) -> None:
    assert main(["eval", "--dataset", str(ds_root), "--results", str(csv), "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(csv.name) in err, err
    for needle in needles:
        assert needle in err, err
    assert not (out / "robustness.json").exists()


def test_results_naming_another_dataset_are_refused(small_bop, tmp_path, capsys):
    good = _gt_csv(small_bop, tmp_path)
    other = tmp_path / good.name.replace("_synth-", "_lmo-")
    other.write_text(good.read_text())
    _eval_fails(small_bop, other, tmp_path / "rep", capsys, "names another dataset", "found:    lmo")


@pytest.mark.parametrize("content", ["", "scene_id,im_id,obj_id,score,R,t,time\n"])
def test_empty_or_header_only_results_are_refused(small_bop, tmp_path, capsys, content):
    csv = tmp_path / _gt_csv(small_bop, tmp_path).name
    csv.write_text(content)
    _eval_fails(small_bop, csv, tmp_path / "rep", capsys, "no estimates")


def test_non_utf8_results_name_the_line(small_bop, tmp_path, capsys):
    csv = _gt_csv(small_bop, tmp_path)
    lines = csv.read_bytes().split(b"\n")
    lines[2] = lines[2].replace(b",", b"\xff,", 1)
    csv.write_bytes(b"\n".join(lines))
    _eval_fails(small_bop, csv, tmp_path / "rep", capsys, "not UTF-8", "line 3")


def test_eval_out_that_is_a_file_is_exit_2(small_bop, tmp_path, capsys):
    csv = _gt_csv(small_bop, tmp_path)
    (tmp_path / "rep").write_text("a file")
    assert main(["eval", "--dataset", str(small_bop), "--results", str(csv), "--out", str(tmp_path / "rep"),
                 "--no-plots"]) == 2
    assert "Traceback" not in capsys.readouterr().err

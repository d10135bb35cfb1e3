"""End to end: a tiny recipe rendered for real (64x48, 4 spp) into a BOP dataset.

Checks the dataset validates, ground truth is geometrically consistent with the
depth, levels are paired and photometrically right, and runs are deterministic
whatever the workers, shards or interruptions.
"""

from __future__ import annotations

import filecmp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lightlab.io.atomic import read_exr, read_json, read_png
from tests.helpers_recipe import tiny_recipe, write_recipe

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]


def _render(recipe_path, out, *extra) -> None:
    from lightlab.cli import main

    assert main(["render", str(recipe_path), "--out", str(out), "--quiet", *extra]) == 0


def _tree_files(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_file() and not rel.startswith(".lightlab") and rel != "lightlab_run.json":
            out[rel] = p.read_bytes()
    return out


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    base = tmp_path_factory.mktemp("tiny")
    recipe = write_recipe(base, tiny_recipe(**{"output.write_exr": True}))
    out = base / "ds"
    _render(recipe, out)
    return recipe, out


def test_layout_and_validation(tiny):
    from lightlab.bop.validate import validate_dataset

    _, out = tiny
    for name in ("camera.json", "lightlab_info.json", "test_targets_bop19.json", "models/models_info.json",
                 "models_eval/models_info.json", "models/obj_000001.ply", "models/obj_000002.ply"):
        assert (out / name).is_file(), name
    assert sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")) == \
        ["models", "models_eval", "test_L1", "test_L3", "test_L5"]
    problems = validate_dataset(out)
    assert problems == [], "\n".join(p.format() for p in problems)


def test_levels_share_geometry_and_light_record_is_keyed_like_gt(tiny):
    _, out = tiny
    for scene in ("000000", "000001"):
        ref = out / "test_L3" / scene
        for level in ("test_L1", "test_L5"):
            d = out / level / scene
            for f in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
                assert filecmp.cmp(ref / f, d / f, shallow=False), (level, f)
            assert filecmp.cmp(ref / "depth" / "000000.png", d / "depth" / "000000.png", shallow=False)
        gt = read_json(ref / "scene_gt.json")
        light = read_json(ref / "scene_light.json")
        assert set(gt) == set(light)
        rec = light["0"]
        assert rec["level"] == "L3" and rec["target_illuminance_lux"] == 1000.0
        assert abs(rec["achieved_error_ev"]) <= 0.1
        assert rec["exposure"]["mode"] == "fixed"
        for key in ("groups", "sensor", "stats", "render"):
            assert key in rec


def test_depth_backprojects_onto_model_surface(tiny):
    """Depth inside each visible mask, back-projected with K and the inverse GT
    pose, lands on the object's surface (catches axis flips, mm/m, half pixels)."""
    import trimesh
    from scipy.spatial import cKDTree

    _, out = tiny
    scene = out / "test_L3" / "000000"
    cam = read_json(scene / "scene_camera.json")
    gts = read_json(scene / "scene_gt.json")
    n_checked = 0
    for im_id, objs in gts.items():
        K = np.array(cam[im_id]["cam_K"]).reshape(3, 3)
        depth_mm = read_png(scene / "depth" / f"{int(im_id):06d}.png").astype(float) * cam[im_id]["depth_scale"]
        for gt_id, g in enumerate(objs):
            mask = read_png(scene / "mask_visib" / f"{int(im_id):06d}_{gt_id:06d}.png") > 0
            if mask.sum() < 5:
                continue
            v, u = np.nonzero(mask)
            z = depth_mm[v, u]
            pts_c = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], axis=1)
            R = np.array(g["cam_R_m2c"]).reshape(3, 3)
            t = np.array(g["cam_t_m2c"])
            pts_m = (pts_c - t) @ R  # R^T (p - t)
            mesh = trimesh.load(out / "models" / f"obj_{g['obj_id']:06d}.ply", process=False)
            surface, _ = trimesh.sample.sample_surface_even(mesh, 40000, seed=1)
            dist, _ = cKDTree(surface).query(pts_m)
            # depth is quantised to 0.1 mm; pixel-centre sampling is exact
            assert np.median(dist) < 1.0, (im_id, gt_id, np.median(dist))
            assert np.percentile(dist, 90) < 3.0
            n_checked += 1
    assert n_checked >= 2


def test_linear_radiance_scales_with_level(tiny):
    _, out = tiny
    a = read_exr(out / "test_L1" / "000000" / "hdr" / "000000.exr").astype(np.float64)
    c = read_exr(out / "test_L5" / "000000" / "hdr" / "000000.exr").astype(np.float64)
    mask = read_png(out / "test_L1" / "000000" / "mask_visib" / "000000_000000.png") > 0
    ratio = c[mask].mean() / a[mask].mean()
    assert ratio == pytest.approx(10000.0, rel=1e-3)


def test_fixed_exposure_clips_bright_and_darkens_dark(tiny):
    _, out = tiny
    stats = {lv: read_json(out / f"test_{lv}" / "000000" / "scene_light.json")["0"]["stats"]
             for lv in ("L1", "L3", "L5")}
    assert stats["L5"]["clip_frac"] > stats["L3"]["clip_frac"]
    assert stats["L1"]["dark_frac"] > stats["L3"]["dark_frac"]


def test_deterministic_across_workers(tiny, tmp_path):
    recipe, out = tiny
    other = tmp_path / "w2"
    _render(recipe, other, "--workers", "2")
    a, b = _tree_files(out), _tree_files(other)
    assert a.keys() == b.keys()
    diff = [k for k in a if a[k] != b[k]]
    assert diff == []


def test_shards_merge_into_the_same_dataset(tiny, tmp_path):
    from lightlab.cli import main

    recipe, out = tiny
    _render(recipe, tmp_path / "s0", "--shard", "0/2")
    _render(recipe, tmp_path / "s1", "--shard", "1/2")
    assert not (tmp_path / "s0" / "test_targets_bop19.json").exists()  # not finalised alone
    assert main(["merge", str(recipe), str(tmp_path / "s0"), str(tmp_path / "s1"),
                 "--out", str(tmp_path / "merged")]) == 0
    a, b = _tree_files(out), _tree_files(tmp_path / "merged")
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []


def test_kill_and_resume_gives_identical_dataset(tiny, tmp_path):
    recipe, out = tiny
    target = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lightlab", "render", str(recipe), "--out", str(target), "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    # kill as soon as the first images exist, before the run can finish
    while time.time() < deadline and proc.poll() is None:
        if list(target.glob("test_L*/*/rgb/*.png")):
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (target / "lightlab_info.json").exists() or proc.returncode == 0
    _render(recipe, target)
    a, b = _tree_files(out), _tree_files(target)
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []
    assert not list(target.rglob("*.lightlab-tmp"))


def test_resume_renders_a_damaged_finished_scene_again(tiny, tmp_path, capsys):
    """A finished scene whose files changed since (a truncated PNG, a removed mask) is not
    "already done": its done marker records sizes and hashes, so it is rendered again."""
    import shutil

    recipe, out = tiny
    copy = tmp_path / "damaged"
    shutil.copytree(out, copy)
    png = sorted(copy.glob("test_L1/000000/rgb/*.png"))[0]
    png.write_bytes(png.read_bytes()[:100])
    sorted(copy.glob("test_L3/000001/mask/*.png"))[0].unlink()
    _render(recipe, copy)
    err = capsys.readouterr().err
    assert "test/000000" in err and "test/000001" in err and "rendering it again" in err
    a, b = _tree_files(out), _tree_files(copy)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
    _render(recipe, copy)  # now intact: nothing is rendered again
    assert "rendering it again" not in capsys.readouterr().err


def test_validate_full_finds_damaged_images_and_manifest_changes(tiny, tmp_path):
    import shutil

    from lightlab.bop.validate import validate_dataset

    _, out = tiny
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    assert validate_dataset(copy, full=True) == []
    png = sorted(copy.glob("test_L5/000001/rgb/*.png"))[0]
    png.write_bytes(png.read_bytes()[:200])
    (copy / "camera.json").write_text((copy / "camera.json").read_text().replace("}", ' }'))
    messages = [p.format() for p in validate_dataset(copy, full=True)]
    assert any("does not decode" in m and png.name in m for m in messages), messages
    assert any("differs from the SHA-256 in the manifest" in m and "camera.json" in m for m in messages)
    assert any("differs from the SHA-256 in the manifest" in m and png.name in m for m in messages)


def test_two_runs_into_one_folder_split_the_work(tiny, tmp_path):
    """Started together, two renders of one recipe into one folder lock scenes, so no scene
    is rendered twice, and the dataset is the same as one plain run's."""
    recipe, out = tiny
    target = tmp_path / "shared"
    cmd = [sys.executable, "-m", "lightlab", "render", str(recipe), "--out", str(target), "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()[-2000:]
    runs = read_json(target / "lightlab_run.json")["runs"]
    assert len(runs) == 2 and sum(r["rendered_units"] for r in runs) == 2
    a, b = _tree_files(out), _tree_files(target)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []


def test_camera_conditions_from_one_render_equal_separate_runs(tmp_path):
    """auto, fixed and a noise-free condition developed from the same group renders: each
    condition's splits are the same bytes as a run of that condition alone, and all share the
    ground truth (scene_gt, scene_camera, masks, depth)."""
    conds = ["auto", "fixed", {"name": "clean", "exposure": "auto", "noise": False}]
    base = {"splits.test.scenes": 1, "splits.test.images_per_scene": 2}
    multi = tmp_path / "multi"
    _render(write_recipe(tmp_path, tiny_recipe(**base, **{"camera.conditions": conds}), "multi.yaml"), multi)
    for cond in conds:
        name = cond if isinstance(cond, str) else cond["name"]
        alone = tmp_path / f"alone{name}"
        _render(write_recipe(tmp_path, tiny_recipe(**base, **{"camera.conditions": [cond]}), f"{name}.yaml"), alone)
        for level in ("L1", "L3", "L5"):
            a = _tree_files(alone / f"test_{level}")
            b = _tree_files(multi / f"test_{level}{name}")
            assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == [], (name, level)
    for level in ("L1", "L3", "L5"):
        for f in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
            ref = (multi / f"test_{level}auto" / "000000" / f).read_bytes()
            assert all((multi / f"test_{level}{c}" / "000000" / f).read_bytes() == ref for c in ("fixed", "clean"))
    rec = read_json(multi / "test_L5fixed" / "000000" / "scene_light.json")["0"]
    assert rec["condition"] == {"name": "fixed", "exposure_mode": "fixed", "noise": True}
    assert read_json(multi / "test_L5auto" / "000000" / "scene_light.json")["0"]["stats"]["clip_frac"] < \
        rec["stats"]["clip_frac"]  # at L5 the fixed camera clips far more than the auto one
    assert read_json(multi / "test_targets_bop19.json")  # targets from the reference level's first condition
    from lightlab.bop.validate import validate_dataset
    assert validate_dataset(multi) == []
    # the evaluator treats condition x level: one report per condition, curves along its levels
    from lightlab.bop.reader import BopDataset
    from lightlab.cli import main
    from lightlab.eval.gt_results import results_from_gt

    ds = BopDataset(multi)
    csvs = [str(results_from_gt(ds, f"test_{lv}{c}", tmp_path / "res", "gt")) for lv in ("L1", "L3", "L5")
            for c in ("auto", "fixed")]
    assert main(["eval", "--dataset", str(multi), "--results", *csvs, "--out", str(tmp_path / "rep"),
                 "--n-boot", "100", "--no-plots"]) == 0
    for c in ("auto", "fixed"):
        rep = read_json(tmp_path / "rep" / c / "robustness.json")
        assert rep["condition"] == c and [r["level"] for r in rep["levels"]] == ["L1", "L3", "L5"]
        assert rep["methods"]["gt"]["levels"]["L5"]["metrics"]["add_0.1d"]["value"] == 1.0
    index = (tmp_path / "rep" / "report.md").read_text()
    assert "`auto` ([report](auto/report.md))" in index and "`fixed`" in index and "`clean`" not in index


def test_killed_render_resumes_after_its_finished_views(tmp_path):
    """A kill in the middle of a scene keeps its finished views: the rerun renders only the
    rest (it says how many it kept), and the dataset equals a plain run's byte for byte."""
    import re as re_mod

    recipe = write_recipe(tmp_path, tiny_recipe(**{"splits.test.scenes": 1, "splits.test.images_per_scene": 4}))
    plain = tmp_path / "plain"
    _render(recipe, plain)
    target = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lightlab", "render", str(recipe), "--out", str(target), "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    views = target / ".lightlab" / "views" / "test_000000"
    while time.time() < deadline and proc.poll() is None:
        if len(list(views.glob("*.json"))) >= 1:
            break
        time.sleep(0.01)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    if proc.returncode == 0:
        pytest.skip("the render finished before it could be killed")
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    kept = re_mod.search(r"test/000000: (\d) of 4 views were already written", run.stderr)
    assert kept and int(kept.group(1)) >= 1, run.stderr[-2000:]
    a, b = _tree_files(plain), _tree_files(target)
    assert a.keys() == b.keys() and [k for k in a if a[k] != b[k]] == []
    assert not views.exists()  # the done marker took over


def test_rerun_with_other_recipe_refuses(tiny, tmp_path, capsys):
    from lightlab.cli import main

    _, out = tiny
    other = write_recipe(tmp_path, tiny_recipe(seed=99))
    assert main(["render", str(other), "--out", str(out), "--quiet"]) == 2
    assert "different recipe" in capsys.readouterr().err


def test_auto_exposure_tracks_the_level(tmp_path):
    """Auto exposure meters each image: EV100 follows the level (13.3 stops from L1 to L5)
    and the bright level no longer clips the way fixed exposure does."""
    recipe = write_recipe(tmp_path, tiny_recipe(**{"camera.exposure": {"mode": "auto"},
                                                   "splits.test.scenes": 1}))
    out = tmp_path / "auto"
    _render(recipe, out)
    rec = {lv: read_json(out / f"test_{lv}" / "000000" / "scene_light.json")["0"] for lv in ("L1", "L3", "L5")}
    assert all(r["exposure"]["mode"] == "auto" for r in rec.values())
    ev = {lv: r["exposure"]["ev100"] for lv, r in rec.items()}
    assert ev["L5"] - ev["L1"] == pytest.approx(np.log2(1e4), abs=0.5)
    assert rec["L1"]["exposure"]["iso"] > rec["L5"]["exposure"]["iso"]
    assert rec["L5"]["stats"]["clip_frac"] < 0.5


def test_absolute_mode_single_split_with_distractor(tmp_path):
    """`levels: null`: lights at their stated strengths, one plain `test` split, the achieved
    illuminance still measured and recorded; distractors render but are not annotated."""
    from lightlab.bop.validate import validate_dataset

    r = tiny_recipe(**{"lighting.levels": None, "camera.exposure": {"mode": "auto"},
                       "splits.test.scenes": 1, "lighting.groups.key.intensity_cd": 200.0,
                       "lighting.groups.ambient.scale": 0.5})
    r["distractors"] = [{"builtin": "figurine"}]
    out = tmp_path / "abs"
    _render(write_recipe(tmp_path, r), out)
    assert (out / "test" / "000000" / "scene_gt.json").is_file()
    assert not (out / "test_L3").exists()
    rec = read_json(out / "test" / "000000" / "scene_light.json")["0"]
    assert rec["level"] is None and rec["achieved_illuminance_lux"] > 0
    assert len(read_json(out / "test" / "000000" / "scene_gt.json")["0"]) == 2
    assert validate_dataset(out) == []

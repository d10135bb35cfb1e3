"""Training determinism, loss decrease, prediction CSV and CLI/study validation on a tiny
synthetic BOP dataset (XS width, 64 px images)."""

from pathlib import Path

import numpy as np
import pytest
import torch

from lightlab.errors import RecipeError
from lightlab.testing.toy_pose_data import write_toy_dataset
from lightlab.models.train import TrainConfig, load_checkpoint, predict, save_checkpoint, train


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    return write_toy_dataset(root / "ds", np.random.default_rng(0), n_train=16, n_test=4)


def _cfg(ds, **kw):
    base = dict(width="XS", steps=3, batch=2, det_px=64, img_px=64, n_points=128, n_sel_refs=6, n_det_refs=3)
    base.update(kw)
    return TrainConfig(str(ds), **base)


def _same(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("family", ["rgb", "rgbd"])
def test_training_deterministic(toy, family):
    a = train(_cfg(toy, family=family, attention="eca", seed=3))
    b = train(_cfg(toy, family=family, attention="eca", seed=3))
    c = train(_cfg(toy, family=family, attention="eca", seed=4))
    assert _same(a["state_dict"], b["state_dict"]) and a["losses"] == b["losses"]
    assert not _same(a["state_dict"], c["state_dict"])


def test_variants_share_initial_weights_and_batches(toy):
    """Same seed: baseline and SimAM see the same first batch and start from the same weights,
    so their first losses differ only through the attention module."""
    n = train(_cfg(toy, family="rgbd", attention="none", seed=1, steps=1, lr=1e-12))
    s = train(_cfg(toy, family="rgbd", attention="simam", seed=1, steps=1, lr=1e-12))
    e = train(_cfg(toy, family="rgbd", attention="eca", seed=1, steps=1, lr=1e-12))
    for k, v in n["state_dict"].items():
        if "running_" in k or "num_batches" in k:  # BN statistics see the attention's output
            continue
        assert torch.allclose(v.float(), s["state_dict"][k].float(), atol=1e-9), k
        assert torch.allclose(v.float(), e["state_dict"][k].float(), atol=1e-9), k


def test_rgb_batch_reference_subsets(toy):
    """Each RGB step encodes a subset of the references; the selector targets (nearest view,
    in-plane angle) are taken inside that subset, and the encoders return one map per index."""
    from lightlab.models.data import load_frames, load_objects
    from lightlab.bop.reader import BopDataset
    from lightlab.models.rgb import RGBPoseModel, build_references
    from lightlab.models.train import rgb_batch

    ds = BopDataset(toy)
    frames, objects = load_frames(ds, "train_L3"), load_objects(ds)
    torch.manual_seed(0)
    model = RGBPoseModel("XS", det_px=64)
    model.refs = build_references(frames, objects, n_sel=6, n_det=3)
    items = {oid: [(fi, g) for fi, f in enumerate(frames) for g in f.gts if g["obj_id"] == oid]
             for oid in model.refs}
    b = rgb_batch(model, frames, objects, items, np.random.default_rng(0), 3, det_refs=2, sel_refs=4)
    refs = model.refs[b["obj_id"]]
    assert len(b["det_idx"]) == 2 and len(b["sel_idx"]) == 4
    assert set(b["det_idx"]) <= set(range(refs["n_det"])) and len(set(b["sel_idx"])) == 4
    assert b["view_cos"].shape == (3, 4) and int(b["nearest"].max()) < 4
    assert torch.equal(b["nearest"], b["view_cos"].argmax(1))
    kernels, sel = model.encode_refs(b["obj_id"], b["det_idx"], b["sel_idx"])
    assert all(k.shape[0] == 2 for k in kernels) and sel.shape[0] == 4
    full_k, full_s = model.encode_refs(b["obj_id"])
    assert full_s.shape[0] == 6 and full_k[0].shape[0] == 3
    model.eval()
    with torch.no_grad():
        sub = model.encode_refs(b["obj_id"], b["det_idx"], b["sel_idx"])[1]
        full = model.encode_refs(b["obj_id"])[1]
    assert torch.allclose(sub, full[torch.as_tensor(b["sel_idx"])], atol=1e-5)


@pytest.mark.slow
def test_loss_decreases(toy):
    ck = train(_cfg(toy, family="rgbd", attention="none", seed=0, steps=20, batch=4, lr=2e-3))
    first, last = np.mean(ck["losses"][:4]), np.mean(ck["losses"][-4:])
    assert last < 0.8 * first, (first, last)


@pytest.mark.slow
def test_rgb_loss_decreases(toy):
    ck = train(_cfg(toy, family="rgb", attention="none", seed=0, steps=20, batch=4, lr=2e-3))
    first, last = np.mean(ck["losses"][:4]), np.mean(ck["losses"][-4:])
    assert last < first, (first, last)


@pytest.mark.parametrize("family", ["rgb", "rgbd"])
def test_predict_writes_bop19_csv(toy, tmp_path, family):
    ck = train(_cfg(toy, family=family, attention="simam", seed=0, steps=2))
    path = tmp_path / "m.pt"
    save_checkpoint(ck, path)
    model, back = load_checkpoint(path)
    assert _same(model.state_dict(), ck["state_dict"]) and back["versions"]["torch"] == torch.__version__
    out = tmp_path / f"x{family}_lightlab-test-L2.csv"
    s = predict(path, toy, "test_L2", out)
    lines = out.read_text().strip().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert len(lines) == 5 and s["n_estimates"] == 4
    for ln in lines[1:]:
        sid, im, oid, score, R, t, tm = ln.split(",")
        R = np.array([float(v) for v in R.split()]).reshape(3, 3)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) == pytest.approx(1, abs=1e-6)
        assert len(t.split()) == 3 and float(tm) > 0 and int(oid) == 1
    # rgb: SimAM after each of the 4 backbone convs; rgbd: the 5 point-branch and fused slots
    assert len(s["gates"]) == (4 if family == "rgb" else 5) and all(0.62 <= g["mean"] < 1 for g in s["gates"])


def test_study_schema_errors(tmp_path):
    from lightlab.models.study_spec import load_study

    p = tmp_path / "s.yaml"
    p.write_text("name: a\ndataset: {dir: nowhere}\nvariants:\n  - {family: rgb, attention: eca}\nseeds: [0]\n")
    with pytest.raises(RecipeError) as ei:
        load_study(p)
    assert "none" in str(ei.value) and str(p) in str(ei.value)
    p.write_text("name: a\ndataset: {dir: .}\nvariants:\n  - {family: rgb, attention: cbam}\nseeds: [0]\n"
                 "training: {steps: 0}\n")
    with pytest.raises(RecipeError) as ei:
        load_study(p)
    msg = str(ei.value)
    assert "variants[0].attention" in msg and "training.steps" in msg
    p.write_text("name: a\ndataset: {dir: .}\nvariants:\n  - {family: rgb, attention: none}\n"
                 "  - {family: rgbd, attention: none}\nseeds: [0]\ntraining: {steps: {rgb: 5}}\n")
    with pytest.raises(RecipeError) as ei:
        load_study(p)
    assert "rgbd" in str(ei.value) and "training.steps" in str(ei.value)
    p.write_text("name: a\ndataset: {dir: .}\nvariants:\n  - {family: rgb, attention: none}\n"
                 "  - {family: rgbd, attention: none}\nseeds: [0]\ntraining: {steps: {rgb: 5, rgbd: 7}}\n")
    from lightlab.models.study_spec import family_steps
    spec = load_study(p)
    assert family_steps(spec.training, "rgb") == 5 and family_steps(spec.training, "rgbd") == 7
    p.write_text("name: a\ndataset: {dir: missing}\nvariants:\n  - {family: rgb, attention: none}\nseeds: [0]\n")
    with pytest.raises(RecipeError) as ei:
        load_study(p)
    assert "dataset.dir" in str(ei.value)


def test_cli_study_bad_file_exits_2(tmp_path, capsys):
    from lightlab.cli import main

    p = tmp_path / "s.yaml"
    p.write_text("name: a\ndataset: {recipe: x.yaml, dir: y}\nvariants: []\nseeds: [0]\n")
    assert main(["study", str(p), "--out", str(tmp_path / "o")]) == 2


@pytest.mark.slow
def test_study_end_to_end_and_resume(toy, tmp_path):
    import json

    from lightlab.errors import LightlabError
    from lightlab.models.study import run_study

    study = tmp_path / "study.yaml"  # the toy dataset lives outside the study's folder: allowed explicitly
    study.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgbd, attention: none}}\n"
                     "  - {family: rgbd, attention: simam}\nseeds: [0, 1]\n"
                     "training: {width: XS, steps: 2, batch: 2, img_px: 64, n_points: 64}\n"
                     "eval: {n_boot: 100}\ncost: {runs: 50}\n")
    out = tmp_path / "out"
    res = run_study(study, out, log=lambda m: None, allow_external_paths=True)
    assert (out / "study_report.md").is_file() and (out / "study_curves.png").is_file()
    agg = res["aggregate"]["rgbd-simam"]["levels"]["L1"]
    assert "diff_vs_baseline" in agg and len(agg["per_seed"]) == 2
    assert res["timing"]["costs"]["rgbd-none"]["params"] == res["timing"]["costs"]["rgbd-simam"]["params"]
    # the crossed seed x scene bootstrap, the pre-registered comparisons (default: the dataset's
    # reference level, drops to the darkest and brightest) and the detection diagnostic
    pre = res["preregistered"]
    assert [c["contrast"] for c in pre["comparisons"]] == ["L3", "L3->L1", "L3->L5"]
    assert pre["comparisons"][0]["power"]["n_seeds"] == 2
    assert set(res["detection"]["rgbd-none"]) == {"L1", "L2", "L3", "L4", "L5"}
    report = (out / "study_report.md").read_text()
    assert "## Pre-registered comparisons" in report and "## Power" in report and "## Stage diagnostics" in report
    mtime = (out / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns
    from lightlab.models.train import read_checkpoint
    rel = read_checkpoint(out / "units" / "rgbdnones0" / "model.pt")["config"]["dataset"]
    assert not Path(rel).is_absolute() and (out / "units" / "rgbdnones0" / rel).resolve() == Path(toy).resolve()
    before = (out / "study.json").read_bytes()
    assert b"wall_s" not in before and b"latency_ms" not in before  # timings live in study_timing.json
    assert "latency_ms_total" in json.loads((out / "study_timing.json").read_text())["costs"]["rgbd-none"]
    logs = []
    run_study(study, out, log=logs.append, allow_external_paths=True)  # resumes: nothing is retrained
    assert (out / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns == mtime
    assert any("resumed" in m for m in logs)
    assert (out / "study.json").read_bytes() == before  # a resumed study writes the same study.json
    assert json.loads(before)["primary_metric"] == "add_0.1d"
    # a result folder without checkpoints (what gets committed) is re-scored to the same study.json
    import shutil
    kept = tmp_path / "kept"
    shutil.copytree(out, kept, ignore=shutil.ignore_patterns("*.pt"))
    (kept / "study.json").unlink()
    logs = []  # --ray has nothing to schedule when nothing is trained: it says so and scores here
    run_study(study, kept, log=logs.append, allow_external_paths=True, score_only=True, ray=True)
    assert (kept / "study.json").read_bytes() == before
    assert any(m.startswith("--ray: nothing to schedule with --score-only") for m in logs)
    shutil.rmtree(kept / "results")
    with pytest.raises(LightlabError, match="missing"):
        run_study(study, kept, log=lambda m: None, allow_external_paths=True, score_only=True)


@pytest.mark.slow
def test_parallel_study_logs_per_unit_and_prints_status(toy, tmp_path):
    """Two worker processes: each unit's output lands in logs/<unit>.log, and the study prints
    one status line per finished unit (done / running / waiting, ETA), not the workers' lines."""
    from lightlab.models.study import run_study

    study = tmp_path / "study.yaml"
    study.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgbd, attention: none}}\n"
                     "seeds: [0, 1, 2]\ntraining: {width: XS, steps: 2, batch: 2, img_px: 64, n_points: 64, "
                     "workers: 2}\neval: {n_boot: 100}\ncost: {runs: 50}\n")
    logs = []
    run_study(study, tmp_path / "out", log=logs.append, allow_external_paths=True)
    for s in range(3):
        text = (tmp_path / "out" / "logs" / f"rgbdnones{s}.log").read_text()
        assert "=== unit started at epoch" in text and "training step 2/2" in text and "predicted test_L5" in text
    status = [m for m in logs if m.startswith("units ")]
    assert status and status[-1].startswith("units 3/3 done, 0 running, 0 waiting")
    assert not any(m.startswith("[") and "training step" in m for m in logs)  # worker lines stay in the logs


def test_study_preregistered_level_must_exist(toy, tmp_path):
    from lightlab.errors import LightlabError
    from lightlab.models.study import run_study

    study = tmp_path / "study.yaml"
    study.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgbd, attention: none}}\n"
                     "seeds: [0]\ntraining: {width: XS, steps: 2, batch: 2, img_px: 64, n_points: 64}\n"
                     "eval: {preregistered: {reference_level: L3, drops_to: [L9]}}\n")
    with pytest.raises(LightlabError) as ei:
        run_study(study, tmp_path / "out", log=lambda m: None, allow_external_paths=True)
    msg = str(ei.value)
    assert "eval.preregistered.drops_to[0]" in msg and "L1, L2, L3, L4, L5" in msg and str(study) in msg
    assert not (tmp_path / "out" / "units" / "rgbdnones0").exists()  # refused before training


@pytest.mark.slow
def test_study_adds_a_refiner_to_finished_units(toy, tmp_path):
    """Turning on training.refiner_steps resumes: RGB units keep their detector/selector
    (base.pt), get a refiner, and only their predictions are redone."""
    import json

    from lightlab.errors import LightlabError
    from lightlab.models.study import run_study
    from lightlab.io.atomic import file_sha256

    def recipe(extra):
        p = tmp_path / "study.yaml"
        p.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgb, attention: none}}\n"
                     "  - {family: rgbd, attention: none}\nseeds: [0]\n"
                     "training: {width: XS, steps: 2, batch: 2, det_px: 64, n_sel_refs: 6, n_det_refs: 3, "
                     f"img_px: 64, n_points: 64, workers: 1{extra}}}\neval: {{n_boot: 100}}\ncost: {{runs: 50}}\n")
        return p

    out = tmp_path / "out"
    run_study(recipe(""), out, log=lambda m: None, allow_external_paths=True)
    rgb = out / "units" / "rgbnones0"
    before = file_sha256(rgb / "model.pt")
    rgbd_csv = next((out / "results").glob("rgbdnones0_*L1.csv"))
    rgbd_mtime = rgbd_csv.stat().st_mtime_ns
    logs = []
    res = run_study(recipe(", refiner_steps: 2, refine_iters: 1"), out, log=logs.append, allow_external_paths=True)
    assert any("refiner" in m and "rgbnones0" in m for m in logs)
    assert file_sha256(rgb / "base.pt") == before != file_sha256(rgb / "model.pt")
    done = json.loads((rgb / "done.json").read_text())
    assert done["refiner_steps"] == 2 and done["refine_iters"] == 1 and done["refiner_train_time_s"] > 0
    side = json.loads(next((out / "results").glob("rgbnones0_*L1.csv.gates.json")).read_text())
    assert side["checkpoint_sha256"] == file_sha256(rgb / "model.pt")
    assert rgbd_csv.stat().st_mtime_ns == rgbd_mtime  # the RGB-D unit was not touched
    assert "refiner" in res["timing"]["costs"]["rgb-none"]["stages"]
    logs = []
    run_study(recipe(", refiner_steps: 2, refine_iters: 1"), out, log=logs.append, allow_external_paths=True)
    assert sum("resumed" in m for m in logs) == 2
    run_study(recipe(""), out, log=lambda m: None, allow_external_paths=True)  # and back: the unrefined checkpoint returns
    assert file_sha256(rgb / "model.pt") == before
    bad = recipe("")
    bad.write_text(bad.read_text().replace("steps: 2,", "steps: 3,"))
    with pytest.raises(LightlabError, match="other settings"):
        run_study(bad, out, log=lambda m: None, allow_external_paths=True)
    bad.write_text(recipe("").read_text().replace("n_points: 64", "n_points: 96"))
    with pytest.raises(LightlabError, match="other settings") as ei:  # any model setting, not only steps
        run_study(bad, out, log=lambda m: None, allow_external_paths=True)
    assert "training.n_points" in str(ei.value) and "n_points 96" in str(ei.value)


def test_cli_train_and_predict(toy, tmp_path, capsys):
    from lightlab.cli import main

    ck = tmp_path / "c.pt"
    assert main(["train", "--dataset", str(toy), "--model", "rgbd", "--attention", "simam", "--seed", "2",
                 "--out", str(ck), "--width", "XS", "--steps", "2", "--batch", "2"]) == 0
    out = tmp_path / "simamXS_lightlab-test-L1.csv"
    assert main(["predict", "--checkpoint", str(ck), "--dataset", str(toy), "--split", "test_L1",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "step 2/2" in text and "4 estimates" in text
    rows = out.read_text().strip().splitlines()[1:]
    times = {ln.split(",")[1]: ln.split(",")[-1] for ln in rows}
    assert len(times) == 4
    assert main(["predict", "--checkpoint", str(tmp_path / "missing.pt"), "--dataset", str(toy),
                 "--out", str(out)]) == 2


@pytest.mark.slow
def test_study_quick_recipe_renders_and_runs(tmp_path):
    """recipes/study_quick.yaml end to end with the real render pipeline (~1.5 min)."""
    from pathlib import Path

    pytest.importorskip("mitsuba")
    from lightlab.models.study import run_study

    recipe = Path(__file__).resolve().parents[1] / "recipes" / "study_quick.yaml"
    res = run_study(recipe, tmp_path / "sq", log=lambda m: None)
    assert [r["level"] for r in res["levels"]] == ["L1", "L2", "L3", "L4", "L5"]
    assert len(res["units"]) == 12 and (tmp_path / "sq" / "study_report.md").is_file()
    # the quick study refines its RGB poses: the refiner is trained, timed and stated in the report
    assert "refiner" in res["timing"]["costs"]["rgb-none"]["stages"]
    report = (tmp_path / "sq" / "study_report.md").read_text()
    assert "refined by Refiner-Lite (4 training steps)" in report
    # the recipe's stress condition: the same units on the same test poses under auto exposure,
    # scored alike, and the clipped object pixels of both camera conditions
    auto = res["stress"]["auto"]
    assert set(auto["aggregate"]) == set(res["aggregate"]) and auto["dataset"] == "stress/auto"
    assert auto["aggregate"]["rgbd-eca"]["levels"]["L3"]["diff_vs_baseline"] is not None
    assert set(res["data"]) == {"main", "auto"} and set(res["data"]["auto"]) == {f"test_L{i}" for i in range(1, 6)}
    assert (tmp_path / "sq" / "results-auto" / "rgbdnones0_lightlab-test-L5.csv").is_file()
    assert "## Stress condition `auto` (secondary)" in report and "## Camera conditions" in report


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on machines without CUDA")
def test_cuda_without_gpu_is_a_clear_error(toy, tmp_path, capsys):
    from lightlab.cli import main

    rc = main(["train", "--dataset", str(toy), "--model", "rgbd", "--device", "cuda", "--out", str(tmp_path / "m.pt")])
    err = capsys.readouterr().err
    assert rc == 2 and "--device" in err and "CUDA" in err
    assert not (tmp_path / "m.pt").exists()


def test_setup_determinism_cuda_settings(monkeypatch):
    """CUDA runs get cuBLAS's deterministic workspace and warn-only determinism (grid_sample and
    bilinear interpolate have no deterministic CUDA backward); CPU runs stay strict."""
    from lightlab.models.train import setup_determinism

    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    try:
        setup_determinism(0, torch.get_num_threads(), "cuda")
        import os
        assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.is_deterministic_algorithms_warn_only_enabled()
    finally:
        setup_determinism(0, torch.get_num_threads(), "cpu")
    assert torch.are_deterministic_algorithms_enabled() and not torch.is_deterministic_algorithms_warn_only_enabled()


def test_study_typo_gets_line_and_suggestion(tmp_path):
    """A misspelt study key is reported like a misspelt recipe key: YAML path, line, the nearest
    valid key and the list of valid keys."""
    from lightlab.models.study_spec import load_study

    p = tmp_path / "s.yaml"
    p.write_text("name: a\ndataset: {dir: .}\nvariants:\n  - {family: rgb, attention: none}\nseeds: [0]\n"
                 "eval:\n  primary_metirc: add_0.1d\n")
    with pytest.raises(RecipeError) as ei:
        load_study(p)
    msg = str(ei.value)
    assert "eval.primary_metirc (line 7)" in msg and "did you mean `primary_metric`" in msg and str(p) in msg


def test_train_cli_defaults_are_trainconfig_defaults():
    """`lightlab train` shows its defaults in --help; they must be TrainConfig's own."""
    import argparse
    import dataclasses

    from lightlab.models import cli as models_cli

    parser = argparse.ArgumentParser()
    models_cli.register(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(["train", "--dataset", "d", "--model", "rgb", "--out", "x.pt"])
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    for name in ("attention", "seed", "width", "steps", "batch", "lr", "threads", "device", "split",
                 "refiner_steps", "refine_iters", "point_conv", "rgbd_backbone"):
        assert getattr(args, name) == defaults[name], name

"""`study --ray`: each study unit a Ray task on a real local Ray instance, with a study.json and
results CSVs byte-identical to a plain local run; the resource request of a unit as a pure
function; a unit that fails inside lightlab is reported with its node and error (exit code 2)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lightlab.models.study import _status_line, unit_resources
from lightlab.models.train import TrainConfig
from lightlab.testing.toy_pose_data import write_toy_dataset

ROOT = Path(__file__).resolve().parents[1]
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="study --ray needs the optional extra lightlab[ray] (ray is not importable)")


def test_unit_resources_map_threads_to_cpus_and_cuda_to_one_gpu():
    cfg = TrainConfig("ds", threads=1)
    assert unit_resources(cfg) == {"num_cpus": 1, "num_gpus": 0}
    assert unit_resources(replace(cfg, threads=4)) == {"num_cpus": 4, "num_gpus": 0}
    assert unit_resources(replace(cfg, threads=2, device="cuda")) == {"num_cpus": 2, "num_gpus": 1}
    assert unit_resources(replace(cfg, device="cuda:1")) == {"num_cpus": 1, "num_gpus": 1}


def test_ray_status_line_counts_started_and_failed_units(tmp_path):
    cfg = TrainConfig("ds", family="rgbd")
    todo = [(n, cfg) for n in ("a", "b", "c", "d")]
    (tmp_path / "b.log").write_text("=== unit started at epoch 1.0 (x)\n12:00:00 [b] training step 1/2 loss 1.0\n")
    (tmp_path / "c.log").write_text("an old log of a unit that has not started in this run\n")
    line = _status_line(todo, {"a": 10.0}, {n: "rgbd" for n, _ in todo}, tmp_path, 2, 30.0, started={"b"},
                        failed={"d"})
    assert line.startswith("units 1/4 done, 1 running, 1 waiting, 1 failed, elapsed 0:30, ETA ")
    assert "| b: [b] training step 1/2" in line


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toyray") / "ds", np.random.default_rng(0), n_train=16, n_test=4)


def _study(tmp_path: Path, toy: Path, extra: str = "", name: str = "study.yaml") -> Path:
    study = tmp_path / name  # the toy dataset lies outside the study's folder: allowed explicitly
    study.write_text(f"name: t\ndataset: {{dir: {toy}}}\nvariants:\n  - {{family: rgbd, attention: none}}\n"
                     "  - {family: rgbd, attention: simam}\nseeds: [0, 1]\n"
                     f"training: {{width: XS, steps: 2, batch: 2, img_px: 64, n_points: 64{extra}}}\n"
                     "eval: {n_boot: 100}\ncost: {runs: 50}\n")
    return study


def _hashes(out: Path) -> dict:
    """SHA-256 of study.json and of every results file, less what is measured, so two plain local
    runs differ there too: a CSV's BOP ``time`` column (seconds per image) and a gates record's
    ``checkpoint_sha256`` (the checkpoint holds its measured ``train_time_s``)."""
    got = {"study.json": hashlib.sha256((out / "study.json").read_bytes()).hexdigest()}
    for p in sorted((out / "results").glob("*")):
        if p.suffix == ".csv":
            text = "\n".join(ln.rsplit(",", 1)[0] for ln in p.read_text().splitlines())
        else:
            rec = json.loads(p.read_text())
            rec.pop("checkpoint_sha256")
            text = json.dumps(rec, sort_keys=True)
        got[p.relative_to(out).as_posix()] = hashlib.sha256(text.encode()).hexdigest()
    return got


def _same_models(a: Path, b: Path) -> bool:
    import torch

    from lightlab.models.train import read_checkpoint

    ca, cb = read_checkpoint(a), read_checkpoint(b)
    return (ca["losses"] == cb["losses"] and ca["state_dict"].keys() == cb["state_dict"].keys()
            and all(torch.equal(ca["state_dict"][k], cb["state_dict"][k]) for k in ca["state_dict"]))


@pytest.fixture
def ray_env(monkeypatch):
    # Ray's workers must import this checkout's lightlab, whatever is pip-installed
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")


@needs_ray
@pytest.mark.slow
def test_study_on_a_local_ray_instance_is_byte_identical_to_a_plain_run(toy, tmp_path, ray_env, capsys):
    """Four units (2 variants x 2 seeds) as Ray tasks; then a unit that fails inside lightlab
    (its dataset split is missing) is named with its node and error, and not retried."""
    import ray

    from lightlab.cli import main
    from lightlab.models.study import run_study

    study = _study(tmp_path, toy)
    plain = tmp_path / "plain"
    run_study(study, plain, log=lambda m: None, allow_external_paths=True)
    via_ray = tmp_path / "viaray"
    assert main(["study", str(study), "--out", str(via_ray), "--allow-external-paths", "--ray"]) == 0
    assert not ray.is_initialized()  # the local instance was stopped
    out = capsys.readouterr().out
    assert "training 4 units as Ray tasks (1 CPU each)" in out
    assert "units 4/4 done, 0 running, 0 waiting, 0 failed" in out
    assert (via_ray / "study.json").read_bytes() == (plain / "study.json").read_bytes()
    ref = _hashes(plain)
    assert len(ref) == 1 + 4 * 5 * 2 and _hashes(via_ray) == ref  # study.json + 5 levels x (CSV, gates) per unit
    for name in ("rgbdnones0", "rgbdnones1", "rgbdsimams0", "rgbdsimams1"):
        assert _same_models(plain / "units" / name / "model.pt", via_ray / "units" / name / "model.pt"), name
    assert not list((via_ray / ".lightlab" / "ray").glob("*.json"))  # no unit left a running record
    for s in (0, 1):
        assert "training step 2/2" in (via_ray / "logs" / f"rgbdnones{s}.log").read_text()

    # a driver killed after its units finished resumes with the same command: nothing is retrained
    mtime = (via_ray / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns
    (via_ray / "study.json").unlink()
    assert main(["study", str(study), "--out", str(via_ray), "--allow-external-paths", "--ray"]) == 0
    assert "[rgbdnones0] trained and predicted (resumed)" in capsys.readouterr().out
    assert (via_ray / "units" / "rgbdnones0" / "model.pt").stat().st_mtime_ns == mtime
    assert (via_ray / "study.json").read_bytes() == (plain / "study.json").read_bytes()

    # lightlab's own error in a unit (no such training split): each unit named with its node and
    # error, not retried, exit code 2
    bad = _study(tmp_path, toy, ", split: train_L9", name="bad.yaml")
    assert main(["study", str(bad), "--out", str(tmp_path / "bad"), "--allow-external-paths", "--ray"]) == 2
    err = capsys.readouterr()
    text = err.out + err.err
    assert "lightlab: rgbdnones0 failed on node " in text and "training split not found" in text
    assert "4 of 4 study units failed on Ray" in text and "expected: train_L9" in text
    assert "failed on Ray, e.g. rgbdnones0 on node" in text or "failed on Ray, e.g. rgbd" in text


def test_ray_option_values_mean_what_the_cli_and_the_api_say():
    from lightlab.errors import LightlabError
    from lightlab.pipeline.cluster import ray_address

    assert ray_address(None) == (False, None) and ray_address(False) == (False, None)
    assert ray_address(True) == (True, None) and ray_address("local") == (True, None)  # a local instance
    assert ray_address("10.0.0.1:6379") == (True, "10.0.0.1:6379") and ray_address("auto") == (True, "auto")
    with pytest.raises(LightlabError, match="HOST:PORT"):
        ray_address(6379)


def test_api_render_refuses_workers_with_ray(tmp_path):
    import lightlab
    from lightlab.errors import LightlabError

    with pytest.raises(LightlabError, match="workers and ray exclude each other"):
        lightlab.render(ROOT / "recipes" / "quickstart.yaml", tmp_path / "qs", workers=2, ray=True)

"""tools/compare_bop_toolkit.py without bop_toolkit: argument checks, and the run-time shim that
registers a lightlab dataset, exercised against a stand-in ``bop_toolkit_lib`` package."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "compare_bop_toolkit.py"


def _tool():
    spec = importlib.util.spec_from_file_location("compare_bop_toolkit", TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_missing_bop_toolkit_dir_exits_2(tmp_path, capsys):
    rc = _tool().main(["--bop-toolkit", str(tmp_path / "nope"), "--dataset", str(tmp_path),
                       "--results", str(tmp_path / "x_lightlab-test-L1.csv")])
    assert rc == 2
    assert "not a bop_toolkit checkout" in capsys.readouterr().err


def test_bad_results_name_exits_2(tmp_path, capsys):
    bop = tmp_path / "bop"
    (bop / "scripts").mkdir(parents=True)
    (bop / "scripts" / "eval_bop19_pose.py").write_text("")
    (bop / "bop_toolkit_lib").mkdir()
    (bop / "bop_toolkit_lib" / "misc.py").write_text("def get_eval_calc_errors_script_name(a, b, c): pass\n")
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "camera.json").write_text("{}")
    bad = tmp_path / "not-a-bop-name.csv"
    bad.write_text("")
    assert _tool().main(["--bop-toolkit", str(bop), "--dataset", str(ds), "--results", str(bad)]) == 2
    assert "METHOD_DATASET-SPLIT" in capsys.readouterr().err


def test_parse_name():
    t = _tool()
    assert t._parse_name(Path("gt_lightlab-test-L3.csv")) == ("gt", "lightlab", "test_L3")
    assert t._parse_name(Path("m1_ds-test.csv")) == ("m1", "ds", "test")
    assert t._parse_name(Path("a_b_c-test.csv")) is None


def test_shim_registers_dataset(tmp_path):
    """The sitecustomize written for bop_toolkit's processes: the lightlab dataset's split and
    model parameters come from its files, other names go to the originals, and the VSD delta
    is added to the calling script's table when misc is asked for the error script."""
    t = _tool()
    lib = tmp_path / "fake" / "bop_toolkit_lib"
    lib.mkdir(parents=True)
    (lib / "__init__.py").write_text("")
    (lib / "dataset_params.py").write_text(textwrap.dedent("""
        def get_split_params(datasets_path, dataset_name, split, split_type=None):
            return {"orig": dataset_name}
        def get_model_params(datasets_path, dataset_name, model_type=None):
            return {"orig": dataset_name}
    """))
    (lib / "misc.py").write_text(textwrap.dedent("""
        def get_eval_calc_errors_script_name(use_gpu, error_type, dataset):
            return "eval_calc_errors.py", False
    """))
    data = tmp_path / "datasets" / "mini"
    (data / "test_L2" / "000003").mkdir(parents=True)
    (data / "test_L2" / "000001").mkdir()
    (data / "models_eval").mkdir()
    (data / "camera.json").write_text(json.dumps({"width": 256, "height": 192}))
    (data / "models_eval" / "models_info.json").write_text(json.dumps(
        {"1": {"diameter": 10.0}, "2": {"diameter": 5.0, "symmetries_discrete": [[1] * 16]}}))
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "sitecustomize.py").write_text(t._SITECUSTOMIZE)
    probe = textwrap.dedent("""
        import json
        p = {"errors": [{"type": "vsd", "vsd_deltas": {"lm": 15}}, {"type": "mssd"}]}
        from bop_toolkit_lib import dataset_params as dp, misc
        sp = dp.get_split_params(%r, "mini", "test", "L2")
        mp = dp.get_model_params(%r, "mini", "eval")
        other = dp.get_split_params(%r, "lm", "test")
        misc.get_eval_calc_errors_script_name(False, "vsd", "mini")
        print(json.dumps({"sp": {k: sp[k] for k in ("scene_ids", "im_size", "split_path", "depth_tpath")},
                          "mp": mp, "other": other, "deltas": p["errors"][0]["vsd_deltas"]}))
    """ % ((str(tmp_path / "datasets"),) * 3))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(shim), str(tmp_path / "fake")]),
               LIGHTLAB_BOP_DATASET="mini", LIGHTLAB_BOP_VSD_DELTA="15")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    split_path = str(data / "test_L2")
    assert got["sp"]["scene_ids"] == [1, 3]
    assert got["sp"]["im_size"] == [256, 192]
    assert got["sp"]["split_path"] == split_path
    assert got["sp"]["depth_tpath"] == os.path.join(split_path, "{scene_id:06d}", "depth", "{im_id:06d}.png")
    assert got["mp"]["obj_ids"] == [1, 2] and got["mp"]["symmetric_obj_ids"] == [2]
    assert got["mp"]["model_tpath"] == os.path.join(str(data / "models_eval"), "obj_{obj_id:06d}.ply")
    assert got["other"] == {"orig": "lm"}
    assert got["deltas"] == {"lm": 15, "mini": 15.0}


def test_without_make_synthetic_the_three_inputs_are_required(capsys):
    assert _tool().main(["--dataset", "x"]) == 2
    err = capsys.readouterr().err
    assert "--bop-toolkit" in err and "--results" in err and "--make-synthetic" in err


def test_make_synthetic_writes_the_readme_comparison_inputs(tmp_path, capsys):
    """The README's 640 x 480 case: a dataset with depth images and three parseable results files
    (GT, small and large perturbations, 10 % of the large one dropped)."""
    from lightlab.bop.reader import BopDataset
    from lightlab.bop.results import read_results_csv

    assert _tool().main(["--make-synthetic", str(tmp_path)]) == 0
    assert "compare: python tools/compare_bop_toolkit.py --bop-toolkit DIR" in capsys.readouterr().out
    ds = BopDataset(tmp_path / "synth")
    assert ds.read_depth_mm("test_L2", 0, 0).shape == (480, 640)
    n = {m: len(read_results_csv(tmp_path / "results" / f"{m}_synth-test-L2.csv").scene_id)
         for m in ("gt", "pertS", "pertL")}
    assert n["gt"] == n["pertS"] > 0 and 0.75 * n["gt"] < n["pertL"] < n["gt"]  # each estimate dropped with p 0.1


def test_files_condition_of_a_dataset_with_several():
    """A dataset rendered with auto and fixed exposure (the quickstart's): the files' split
    folders give the condition; files of two conditions, or of none, are refused by name."""
    import pytest

    t = _tool()
    auto = [Path("gt_quickstart-test-L3auto.csv"), Path("p_quickstart-test-L1auto.csv")]
    assert t.files_condition(["auto", "fixed"], auto) == "auto"
    assert t.files_condition([], [Path("gt_lightlab-test-L3.csv")]) is None
    with pytest.raises(ValueError, match="p_quickstart-test-L1fixed.csv"):
        t.files_condition(["auto", "fixed"], auto[:1] + [Path("p_quickstart-test-L1fixed.csv")])
    with pytest.raises(ValueError, match="one of the dataset's camera conditions"):
        t.files_condition(["auto", "fixed"], [Path("gt_quickstart-test-L3.csv")])


def test_a_bad_results_file_exits_2_with_its_line(tmp_path, capsys):
    """lightlab's own refusal of a malformed results file reaches the user as a message and
    exit 2, not a traceback; the --work folder's links are re-pointed, foreign files refused."""
    bop = tmp_path / "bop"
    (bop / "scripts").mkdir(parents=True)
    (bop / "scripts" / "eval_bop19_pose.py").write_text("")
    (bop / "bop_toolkit_lib").mkdir()
    (bop / "bop_toolkit_lib" / "misc.py").write_text("def get_eval_calc_errors_script_name(a, b, c): pass\n")
    t = _tool()
    ds = tmp_path / "ds"
    (ds / "test_L3").mkdir(parents=True)
    (ds / "camera.json").write_text(json.dumps({"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24}))
    bad = tmp_path / "gt_ds-test-L3.csv"
    bad.write_text("scene_id,im_id,obj_id,score,R,t,time\n0,0,1,1.0,1 0 0,0 0 0,1\n")
    assert t.main(["--bop-toolkit", str(bop), "--dataset", str(ds), "--results", str(bad),
                   "--work", str(tmp_path / "w")]) == 2
    assert "compare_bop_toolkit:" in capsys.readouterr().err
    (tmp_path / "w").mkdir(exist_ok=True)
    link = tmp_path / "w" / "x"
    t._link(link, ds)
    t._link(link, bad)  # re-pointed
    assert link.resolve() == bad.resolve()
    (tmp_path / "w" / "own.txt").write_text("mine")
    import pytest
    with pytest.raises(FileExistsError):
        t._link(tmp_path / "w" / "own.txt", ds)
    assert (tmp_path / "w" / "own.txt").read_text() == "mine"

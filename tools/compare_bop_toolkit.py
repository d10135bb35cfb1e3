#!/usr/bin/env python
"""Score the same BOP19 results files with bop_toolkit and with lightlab, side by side.

    python tools/compare_bop_toolkit.py --bop-toolkit DIR --dataset DATASET \
        --results METHOD_NAME-test-L3.csv [...] [--work DIR] [--python PY] [--json OUT]
    python tools/compare_bop_toolkit.py --make-synthetic OUT     # the README's 640 x 480 case

``--make-synthetic OUT`` writes the README's 640 x 480 comparison data and exits: the synthetic
dataset of ``tools/bench_eval.py``'s VSD part (``lightlab.testing.eval_data``, seed 1, 4 scenes x
8 images, a box twice per image, a cylinder with a continuous symmetry and a sphere, depth ray
cast from GT) in ``OUT/synth`` and three results files from its GT in ``OUT/results`` (GT, GT +
2 deg / 3 mm, GT + 8 deg / 10 mm with 10 % dropped); then it prints the command that compares
them. It needs Mitsuba (the depth images), not bop_toolkit.

``DIR`` is a checkout of bop_toolkit (the folder holding ``bop_toolkit_lib/`` and
``scripts/``), installed or not; its Python needs its requirements (vispy, PyOpenGL, imageio,
pypng, pytz, scipy; for headless VSD an EGL driver, e.g. Mesa: this script sets
``EGL_PLATFORM=surfaceless``). ``DATASET`` is a lightlab BOP dataset folder; the results file
names give the dataset name (``METHOD_NAME-test-Lx.csv``, one name for all files).

What it runs:

- **bop_toolkit**: ``scripts/eval_bop19_pose.py`` as a subprocess, unmodified, with the vispy
  renderer and ``--num_workers 1`` (its per-estimate loop), on all files in one call. bop_toolkit
  hard-codes its datasets, so the lightlab dataset is registered at run time, without editing
  the checkout: a ``sitecustomize.py`` written into a temp folder (first on ``PYTHONPATH`` of
  bop_toolkit's processes) wraps ``dataset_params.get_split_params`` / ``get_model_params`` to
  describe the dataset from its own files (``camera.json``, ``models_eval/models_info.json``,
  the split's scene folders), and adds the dataset to ``eval_bop19_pose.py``'s VSD delta table
  (15 mm, as for every BOP RGB-D dataset) when that script asks ``misc`` for the error script's
  name. The wrapper is lightlab's; no bop_toolkit code is copied. (The alternative, by hand: add
  the dataset to ``dataset_params.py`` and ``"NAME": 15`` to ``vsd_deltas`` in
  ``eval_bop19_pose.py``.)
- **lightlab**: ``lightlab.eval`` on the same files and dataset, with VSD, on the same machine
  right after.

It prints, per file, AR_VSD / AR_MSSD / AR_MSPD / AR of both and their differences, the
per-pair error differences (bop_toolkit's ``errors_*.json`` against lightlab's pair errors:
MSSD in mm, MSPD in px x 640 / width, e_vsd per tau), and the VSD timings: bop_toolkit's
``eval_calc_errors.py`` own "Calculation of errors for N estimates took Xs" for VSD against
lightlab's VSD time (ray casts and e_vsd) on the same pairs. ``--json`` writes all of it.

Exit codes: 0 done; 2 bad input, with its message (a missing bop_toolkit folder, a file name that
does not parse, a results file or dataset that lightlab refuses, a --work folder holding other
files); 1 a bop_toolkit failure.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install

VSD_DELTA_MM = 15.0

# Written into the temp folder at run time; imported by every Python process that bop_toolkit's
# scripts start (PYTHONPATH), before the script itself.
_SITECUSTOMIZE = r'''
"""lightlab compare_bop_toolkit: registers one lightlab dataset with bop_toolkit at run time."""
import json, os

_NAME = os.environ["LIGHTLAB_BOP_DATASET"]
_DELTA = float(os.environ.get("LIGHTLAB_BOP_VSD_DELTA", "15"))


def _install():
    from os.path import join
    from bop_toolkit_lib import dataset_params as dp, misc

    orig_split, orig_model = dp.get_split_params, dp.get_model_params

    def get_model_params(datasets_path, dataset_name, model_type=None):
        if dataset_name != _NAME:
            return orig_model(datasets_path, dataset_name, model_type)
        folder = "models" + ("_" + model_type if model_type else "")
        models_path = join(datasets_path, dataset_name, folder)
        with open(join(models_path, "models_info.json")) as f:
            info = {int(k): v for k, v in json.load(f).items()}
        return {
            "obj_ids": sorted(info),
            "symmetric_obj_ids": sorted(o for o, i in info.items()
                                        if i.get("symmetries_discrete") or i.get("symmetries_continuous")),
            "model_tpath": join(models_path, "obj_{obj_id:06d}.ply"),
            "models_info_path": join(models_path, "models_info.json"),
        }

    def get_split_params(datasets_path, dataset_name, split, split_type=None):
        if dataset_name != _NAME:
            return orig_split(datasets_path, dataset_name, split, split_type)
        base = join(datasets_path, dataset_name)
        split_path = join(base, split + ("_" + split_type if split_type else ""))
        with open(join(base, "camera.json")) as f:
            cam = json.load(f)
        scene_ids = sorted(int(d) for d in os.listdir(split_path)
                           if d.isdigit() and os.path.isdir(join(split_path, d)))
        sc = join(split_path, "{scene_id:06d}")
        return {
            "name": dataset_name, "split": split, "split_type": split_type, "base_path": base,
            "depth_range": None, "azimuth_range": None, "elev_range": None,
            "im_modalities": ["rgb", "depth"], "eval_sensor": None, "eval_modality": None,
            "scene_ids": scene_ids, "im_size": (int(cam["width"]), int(cam["height"])),
            "split_path": split_path,
            "supported_error_types": ["ad", "add", "adi", "vsd", "mssd", "mspd", "cus", "proj"],
            "gray_tpath": join(sc, "gray", "{im_id:06d}.png"),
            "rgb_tpath": join(sc, "rgb", "{im_id:06d}.png"),
            "depth_tpath": join(sc, "depth", "{im_id:06d}.png"),
            "scene_camera_tpath": join(sc, "scene_camera.json"),
            "scene_gt_tpath": join(sc, "scene_gt.json"),
            "scene_gt_info_tpath": join(sc, "scene_gt_info.json"),
            "scene_gt_coco_tpath": join(sc, "scene_gt_coco.json"),
            "mask_tpath": join(sc, "mask", "{im_id:06d}_{gt_id:06d}.png"),
            "mask_visib_tpath": join(sc, "mask_visib", "{im_id:06d}_{gt_id:06d}.png"),
        }

    dp.get_split_params, dp.get_model_params = get_split_params, get_model_params

    # eval_bop19_pose.py keeps its VSD deltas in a literal table of the BOP datasets and looks the
    # dataset up in it; it asks misc for the error script's name just before, with the table
    # already built: add the dataset there.
    orig_script_name = getattr(misc, "get_eval_calc_errors_script_name", None)
    if orig_script_name is not None:
        def get_eval_calc_errors_script_name(use_gpu, error_type, dataset):
            import sys
            p = getattr(sys.modules.get("__main__"), "p", None)
            if isinstance(p, dict):
                for err in p.get("errors", []):
                    if isinstance(err, dict) and isinstance(err.get("vsd_deltas"), dict):
                        err["vsd_deltas"].setdefault(_NAME, _DELTA)
            return orig_script_name(use_gpu, error_type, dataset)
        misc.get_eval_calc_errors_script_name = get_eval_calc_errors_script_name


try:
    _install()
except ImportError:
    pass
'''

_BOP_TIME = re.compile(r"Calculation of errors for (\d+) estimates took ([0-9.eE+-]+)s")


def _fail(msg: str, code: int = 2) -> int:
    print(f"compare_bop_toolkit: {msg}", file=sys.stderr)
    return code


def _parse_name(path: Path):
    """(method, dataset, split folder) of METHOD_DATASET-SPLIT[-TYPE].csv, or None: lightlab's
    results-name parser, narrowed to ASCII letters and digits and no run id, the names that
    bop_toolkit's scripts take apart the same way (the dataset name also goes into paths and
    the environment of its processes)."""
    from lightlab.bop.results import parse_results_name
    from lightlab.errors import ResultsFileError

    try:
        n = parse_results_name(path.name)
    except ResultsFileError:
        return None
    parts = [n.method, n.dataset, n.split] + ([n.split_type] if n.split_type else [])
    if n.run_id is not None or not path.name.endswith(".csv") or \
            not all(x.isascii() and x.isalnum() for x in parts):
        return None
    return n.method, n.dataset, n.split + (f"_{n.split_type}" if n.split_type else "")


def _load_avg(path="/proc/loadavg") -> str:
    try:
        return " ".join(Path(path).read_text().split()[:3])
    except OSError:
        return "n/a"


# ------------------------------------------------------------------------------------ bop_toolkit
def _link(path: Path, target: Path) -> None:
    """``path`` -> ``target`` as a symlink; a link left by an earlier run into the same
    ``--work`` folder is re-pointed, anything else already there is refused (never deleted)."""
    if path.is_symlink():
        if path.resolve() == target:
            return
        path.unlink()
    elif path.exists():
        raise FileExistsError(f"{path} exists and is not a link this script made; choose another --work folder")
    path.symlink_to(target, target_is_directory=target.is_dir())


def bop_env(bop_dir: Path, dataset_dir: Path, name: str, files: list[Path], work: Path,
            python: str) -> tuple[dict, Path]:
    """Lay out ``work`` (datasets/NAME -> the dataset, results/ -> the files, eval/, shim/) and
    return the environment and the ``python`` wrapper that bop_toolkit's processes run with."""
    for sub in ("datasets", "results", "eval", "shim"):
        (work / sub).mkdir(parents=True, exist_ok=True)
    _link(work / "datasets" / name, dataset_dir.resolve())
    for f in files:
        _link(work / "results" / f.name, f.resolve())
    (work / "shim" / "sitecustomize.py").write_text(_SITECUSTOMIZE)
    # bop_toolkit's scripts start "python" from PATH: a wrapper (not a symlink, which would lose
    # a virtual environment's site-packages) that runs the chosen interpreter.
    py_link = work / "shim" / "python"
    py_link.write_text(f'#!/bin/sh\nexec {shlex.quote(shutil.which(python) or python)} "$@"\n')
    py_link.chmod(0o755)
    env = dict(os.environ)
    env.update({
        "PYTHONPATH": os.pathsep.join([str(work / "shim"), str(bop_dir)] +
                                      ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])),
        "PATH": str(work / "shim") + os.pathsep + env.get("PATH", ""),
        "BOP_PATH": str(work / "datasets"), "BOP_RESULTS_PATH": str(work / "results"),
        "BOP_EVAL_PATH": str(work / "eval"), "EGL_PLATFORM": env.get("EGL_PLATFORM", "surfaceless"),
        "LIGHTLAB_BOP_DATASET": name, "LIGHTLAB_BOP_VSD_DELTA": str(VSD_DELTA_MM),
    })
    return env, py_link


def run_bop_toolkit(bop_dir: Path, env: dict, py_link: Path, files: list[Path], work: Path) -> dict:
    """Run eval_bop19_pose.py on ``files``; return its scores, errors and timings per file."""
    cmd = [str(py_link), str(bop_dir / "scripts" / "eval_bop19_pose.py"), "--renderer_type=vispy",
           "--result_filenames=" + ",".join(f.name for f in files), f"--results_path={work / 'results'}",
           f"--eval_path={work / 'eval'}", "--num_workers=1"]
    log_path = work / "bop_toolkit.log"
    load0 = _load_avg()
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        rc = subprocess.call(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    text = log_path.read_text(errors="replace")
    if rc != 0:
        raise RuntimeError(f"eval_bop19_pose.py failed (exit {rc}); log: {log_path}\n" + text[-3000:])
    # eval_calc_errors.py's own timings, in call order: per file vsd, mssd, mspd.
    times = [(int(n), float(s)) for n, s in _BOP_TIME.findall(text)]
    out = {"wall_s": wall, "load_before": load0, "load_after": _load_avg(), "log": str(log_path), "files": {}}
    for i, f in enumerate(files):
        rname = f.name[:-4]
        scores = json.loads((work / "eval" / rname / "scores_bop19.json").read_text())
        t = times[3 * i: 3 * i + 3] if len(times) >= 3 * (i + 1) else []
        out["files"][f.name] = {
            "ar_vsd": scores["bop19_average_recall_vsd"], "ar_mssd": scores["bop19_average_recall_mssd"],
            "ar_mspd": scores["bop19_average_recall_mspd"], "ar": scores["bop19_average_recall"],
            "vsd_errors_s": t[0][1] if t else None, "vsd_estimates": t[0][0] if t else None,
            "errors": _bop_errors(work / "eval" / rname),
        }
    return out


def time_bop_vsd(bop_dir: Path, env: dict, py_link: Path, name: str, files: list[Path],
                 work: Path) -> tuple[float, int, float]:
    """One more run of bop_toolkit's ``eval_calc_errors.py`` for VSD alone on ``files`` (the
    arguments ``eval_bop19_pose.py`` passes it), into a scratch eval folder. Returns its own
    reported seconds and estimates (summed over files) and the process's wall time."""
    taus = ",".join(str(t) for t in np.arange(0.05, 0.51, 0.05))
    cmd = [str(py_link), str(bop_dir / "scripts" / "eval_calc_errors.py"), "--n_top=-1", "--error_type=vsd",
           "--result_filenames=" + ",".join(f.name for f in files), "--renderer_type=vispy",
           f"--results_path={work / 'results'}", f"--eval_path={work / 'eval_timing'}",
           "--targets_filename=test_targets_bop19.json", "--max_sym_disc_step=0.01", "--skip_missing=1",
           "--num_workers=1", f"--vsd_deltas={name}:{VSD_DELTA_MM}", f"--vsd_taus={taus}",
           "--vsd_normalized_by_diameter=True"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError("eval_calc_errors.py (VSD) failed:\n" + proc.stdout[-3000:])
    times = [(int(n), float(x)) for n, x in _BOP_TIME.findall(proc.stdout)]
    return sum(x for _, x in times), sum(n for n, _ in times), wall


def files_condition(conditions: list[str], files: list[Path]) -> str | None:
    """The camera condition the results files are of (their split folders, e.g. ``test_L3auto``
    -> ``auto``) in a dataset rendered with several (``conditions``); None for a dataset of one.
    A ValueError names the files when they mix conditions or name none of them."""
    from lightlab.eval.api import split_condition

    if not conditions:
        return None
    found = {split_condition(_parse_name(f)[2].partition("_")[2], conditions)[1] for f in files}
    if len(found) != 1 or None in found:
        raise ValueError("the results files must all be of one of the dataset's camera conditions "
                         f"({', '.join(conditions)}; split folders test_<level><condition>), found "
                         + ", ".join(f"{f.name}" for f in files))
    return found.pop()


def _levels(ds, files: list[Path]) -> list[dict]:
    from lightlab.eval.api import dataset_conditions, level_table

    return level_table(ds, files_condition(dataset_conditions(ds), files))[0]


def _lightlab_inputs(dataset_dir: Path, files: list[Path]) -> tuple:
    """The dataset, ``{method: {split: Results}}`` of ``files`` and the evaluator's model data."""
    from lightlab.bop.reader import BopDataset
    from lightlab.eval.api import MAX_SYM_DISC_STEP, parse_results
    from lightlab.eval.matching import ModelData

    ds = BopDataset(dataset_dir)
    by_method = parse_results(ds, [str(f) for f in files], None, [r["split"] for r in _levels(ds, files)])
    models = {o: ModelData.from_dataset(ds, o, info, MAX_SYM_DISC_STEP) for o, info in ds.models_info("eval").items()}
    return ds, by_method, models


def time_lightlab_vsd(dataset_dir: Path, files: list[Path]) -> tuple[float, int]:
    """lightlab's VSD alone (a fresh scorer: set-up, ray casts, e_vsd) on the candidate pairs of
    ``files``: (seconds, pairs)."""
    from lightlab.eval import vsd as V
    from lightlab.eval.matching import candidate_pairs, split_units

    ds, by_method, models = _lightlab_inputs(dataset_dir, files)
    diam = {o: md.diameter_mm for o, md in models.items()}
    work = []
    for f in files:
        method, _, split = _parse_name(f)
        res = by_method[method][split]
        units = split_units(ds, split)
        _, _, pe, pu = candidate_pairs(units, res)
        work.append((split, units, res, pe, pu))
    t0 = time.perf_counter()
    scorer = V.VsdScorer(ds, diam)
    n = 0
    for split, units, res, pe, pu in work:
        scorer.pair_errors(split, units, res, pe, pu)
        n += len(pe)
    return time.perf_counter() - t0, n


def _bop_errors(folder: Path) -> dict:
    """{(scene, im, obj, est_id, gt_id): {"mssd": mm, "mspd": px, "vsd": [e per tau]}} from
    bop_toolkit's errors_*.json (est_id: index among the file's rows of that scene, image, object)."""
    out: dict = {}

    def read(sub: Path, fn):
        for p in sorted(sub.glob("errors_*.json")):
            for e in json.loads(p.read_text()):
                for g, v in e["errors"].items():
                    fn(out.setdefault((int(e["scene_id"]), int(e["im_id"]), int(e["obj_id"]), int(e["est_id"]),
                                       int(g)), {}), v[0])

    for kind in ("mssd", "mspd"):
        sub = folder / f"error={kind}_ntop=-1"
        if sub.is_dir():
            read(sub, lambda d, v, k=kind: d.__setitem__(k, float(v)))
    taus = sorted(folder.glob("error=vsd_ntop=-1_delta=*_tau=*"), key=lambda p: float(p.name.split("tau=")[1]))
    for sub in taus:
        read(sub, lambda d, v: d.setdefault("vsd", []).append(float(v)))
    return out


# ------------------------------------------------------------------------------------ lightlab
def run_lightlab(dataset_dir: Path, files: list[Path]) -> dict:
    """lightlab's AR_VSD / AR_MSSD / AR_MSPD / AR and pair errors per file (VSD timed)."""
    from lightlab.eval import matching as MT
    from lightlab.eval import vsd as V
    from lightlab.eval.api import unit_values
    from lightlab.eval.matching import candidate_pairs, evaluate_split, split_units

    ds, by_method, models = _lightlab_inputs(dataset_dir, files)
    load0 = _load_avg()
    t_init = time.perf_counter()
    scorer = V.VsdScorer(ds, {o: md.diameter_mm for o, md in models.items()})
    init_s = time.perf_counter() - t_init
    captured: list = []
    orig = scorer.pair_errors

    def pair_errors(split, units, results, pair_e, pair_u):
        t0 = time.perf_counter()
        out = orig(split, units, results, pair_e, pair_u)
        captured.append((time.perf_counter() - t0, len(pair_e), out))
        return out

    scorer.pair_errors = pair_errors
    out: dict = {"load_before": load0, "vsd_init_s": init_s, "files": {}}
    units_cache: dict = {}
    for f in files:
        method, _, split = _parse_name(f)
        res = by_method[method][split]
        units = units_cache.setdefault(split, split_units(ds, split))
        t0 = time.perf_counter()
        se = evaluate_split(ds, split, res, models, units, vsd=scorer)
        total_s = time.perf_counter() - t0
        vsd_s, n_pairs, pair_vsd = captured.pop()
        vals = unit_values(se)
        # Pair errors keyed as bop_toolkit's: est_id = index among the rows of that (scene, im, obj).
        _, _, pair_e, pair_u = candidate_pairs(units, res)
        rank, seen = {}, {}
        for i in range(len(res.score)):
            key = (int(res.scene_id[i]), int(res.im_id[i]), int(res.obj_id[i]))
            rank[i] = seen.get(key, 0)
            seen[key] = rank[i] + 1
        pe = MT.pair_errors(models, units["obj_id"][pair_u], res.R[pair_e], res.t_mm[pair_e], units["R"][pair_u],
                            units["t"][pair_u], units["K"][pair_u], units["width"][pair_u])
        errors = {}
        for p, (e, u) in enumerate(zip(pair_e, pair_u)):
            key = (int(units["scene_id"][u]), int(units["im_id"][u]), int(units["obj_id"][u]), rank[int(e)],
                   int(units["gt_id"][u]))
            errors[key] = {"mssd": float(pe["mssd"][p]), "mspd": float(pe["mspd"][p]),
                           "vsd": [float(x) for x in pair_vsd[p]]}
        out["files"][f.name] = {
            "ar_vsd": float(np.mean(vals["vsd_ar"])), "ar_mssd": float(np.mean(vals["mssd_ar"])),
            "ar_mspd": float(np.mean(vals["mspd_ar"])), "ar": float(np.mean(vals["ar"])),
            "vsd_s": vsd_s, "vsd_pairs": n_pairs, "split_s": total_s, "errors": errors,
            "width": float(units["width"][0]) if len(units["width"]) else None,
        }
    out["load_after"] = _load_avg()
    return out


# ------------------------------------------------------------------------------------ compare
def compare_errors(bop: dict, ll: dict, width: float | None) -> dict:
    """Max |difference| of MSSD (mm) and MSPD (px x 640/width) over the pairs both have, and the
    e_vsd differences (per pair, max over tau)."""
    common = sorted(set(bop) & set(ll))
    res = {"pairs_bop": len(bop), "pairs_lightlab": len(ll), "pairs_common": len(common)}
    f = 640.0 / width if width else 1.0
    for kind, scale in (("mssd", 1.0), ("mspd", f)):
        d = [abs(bop[k][kind] * scale - ll[k][kind]) for k in common
             if kind in bop[k] and np.isfinite(bop[k][kind]) and np.isfinite(ll[k][kind])]
        inf_b = sum(1 for k in common if kind in bop[k] and not np.isfinite(bop[k][kind]))
        res[kind] = {"max_abs_diff": max(d) if d else None, "n": len(d), "bop_inf": inf_b}
    dv = np.array([np.max(np.abs(np.asarray(bop[k]["vsd"]) - np.asarray(ll[k]["vsd"]))) for k in common
                   if len(bop[k].get("vsd", [])) == len(ll[k]["vsd"])])
    if dv.size:
        res["vsd"] = {"n": int(dv.size), "max_abs_diff": float(dv.max()), "mean_abs_diff": float(dv.mean()),
                      "n_equal": int(np.sum(dv == 0)), "n_diff_gt_0.01": int(np.sum(dv > 0.01)),
                      "n_diff_gt_0.05": int(np.sum(dv > 0.05))}
    return res


def make_synthetic(out: Path) -> tuple[Path, list[Path]]:
    """The README's 640 x 480 comparison data (module docstring): returns (dataset root, results
    files). Deterministic: one generator seeded 1 draws the scenes, then the three files."""
    from lightlab.bop.reader import BopDataset
    from lightlab.eval.gt_results import results_from_gt
    from lightlab.testing.depth_data import write_depth_images
    from lightlab.testing.eval_data import DEFAULT_LEVELS, write_synthetic_dataset

    rng = np.random.default_rng(1)
    root = write_synthetic_dataset(out / "synth", rng, levels=DEFAULT_LEVELS[1:2], n_scenes=4, n_images=8,
                                   objects=("box", "cylinder", "sphere"), duplicate_obj=1, detail=4)
    write_depth_images(root)
    ds = BopDataset(root)
    split = f"test_{DEFAULT_LEVELS[1][0]}"
    res = out / "results"
    res.mkdir(parents=True, exist_ok=True)
    files = [results_from_gt(ds, split, res, "gt", rng),
             results_from_gt(ds, split, res, "pertS", rng, rot_noise_deg=2.0, trans_noise_mm=3.0),
             results_from_gt(ds, split, res, "pertL", rng, rot_noise_deg=8.0, trans_noise_mm=10.0, drop_frac=0.1)]
    return Path(root), [Path(f) for f in files]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--make-synthetic", metavar="OUT", default=None,
                    help="write the README's 640 x 480 comparison dataset and results files to OUT, print the "
                         "command that compares them, and exit (no bop_toolkit needed)")
    ap.add_argument("--bop-toolkit", help="bop_toolkit checkout (holds bop_toolkit_lib/, scripts/)")
    ap.add_argument("--dataset", help="lightlab BOP dataset folder")
    ap.add_argument("--results", nargs="+", help="BOP19 results CSVs, METHOD_NAME-test-Lx.csv")
    ap.add_argument("--work", default=None, help="folder for bop_toolkit's inputs and outputs (default: a temp dir)")
    ap.add_argument("--python", default=sys.executable, help="Python that runs bop_toolkit (default: this one)")
    ap.add_argument("--json", default=None, help="write the full comparison here")
    ap.add_argument("--timing-repeats", type=int, default=0,
                    help="afterwards, time VSD alone this many more times, bop_toolkit's eval_calc_errors.py "
                         "and lightlab's scorer alternately on all files (default 0)")
    ap.add_argument("--timing-only", action="store_true", help="skip the comparison; only the timing repeats")
    a = ap.parse_args(argv)
    from lightlab.errors import LightlabError
    try:
        return _run(a)
    except (LightlabError, FileExistsError) as exc:
        return _fail(str(exc))


def _run(a: argparse.Namespace) -> int:
    if a.make_synthetic:
        root, files = make_synthetic(Path(a.make_synthetic))
        print(f"dataset: {root}\nresults: " + " ".join(map(str, files)) +
              f"\ncompare: python tools/compare_bop_toolkit.py --bop-toolkit DIR --dataset {root} --results " +
              " ".join(map(str, files)))
        return 0
    missing = [flag for flag, v in (("--bop-toolkit", a.bop_toolkit), ("--dataset", a.dataset),
                                    ("--results", a.results)) if not v]
    if missing:
        return _fail("missing " + ", ".join(missing) + " (or give --make-synthetic OUT alone)")
    bop_dir = Path(a.bop_toolkit)
    if not (bop_dir / "scripts" / "eval_bop19_pose.py").is_file() or not (bop_dir / "bop_toolkit_lib").is_dir():
        return _fail(f"not a bop_toolkit checkout: {bop_dir} (expected scripts/eval_bop19_pose.py and "
                     "bop_toolkit_lib/)")
    misc_py = bop_dir / "bop_toolkit_lib" / "misc.py"
    if "def get_eval_calc_errors_script_name" not in misc_py.read_text(errors="replace"):
        return _fail("this bop_toolkit has no misc.get_eval_calc_errors_script_name, through which the "
                     "dataset's VSD delta is registered: add the dataset to dataset_params.py and "
                     f'"NAME": {VSD_DELTA_MM:g} to vsd_deltas in scripts/eval_bop19_pose.py by hand')
    dataset_dir = Path(a.dataset)
    if not (dataset_dir / "camera.json").is_file():
        return _fail(f"not a lightlab BOP dataset (no camera.json): {dataset_dir}")
    files = [Path(f) for f in a.results]
    names = set()
    for f in files:
        parsed = _parse_name(f)
        if parsed is None or not f.is_file():
            return _fail(f"results file missing or not named METHOD_DATASET-SPLIT[-TYPE].csv: {f}")
        names.add(parsed[1])
    if len(names) != 1:
        return _fail(f"results files name several datasets: {sorted(names)}")
    name = names.pop()
    try:  # lightlab reads every file first, so bad input stops before bop_toolkit's long run
        _lightlab_inputs(dataset_dir, files)
    except ValueError as exc:
        return _fail(str(exc))

    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="lightlab_bop_"))
    print(f"bop_toolkit: {bop_dir.resolve()}\ndataset: {dataset_dir.resolve()} (as {name!r})\nwork: {work}")
    env, py_link = bop_env(bop_dir, dataset_dir, name, files, work, a.python)
    report = {"bop_toolkit": str(bop_dir.resolve()), "dataset": str(dataset_dir.resolve()), "files": {},
              "timing": {}}
    if not a.timing_only:
        try:
            bop = run_bop_toolkit(bop_dir, env, py_link, files, work)
        except (RuntimeError, OSError, KeyError, ValueError) as exc:
            return _fail(f"bop_toolkit run failed: {exc}", 1)
        ll = run_lightlab(dataset_dir, files)
        _print_comparison(report, files, bop, ll)
    reps = []
    for r in range(a.timing_repeats):
        l0 = _load_avg()
        try:
            b_s, b_n, b_wall = time_bop_vsd(bop_dir, env, py_link, name, files, work)
        except (RuntimeError, OSError) as exc:
            return _fail(f"bop_toolkit VSD timing failed: {exc}", 1)
        l_s, l_n = time_lightlab_vsd(dataset_dir, files)
        reps.append({"bop_vsd_errors_s": b_s, "bop_estimates": b_n, "bop_process_wall_s": b_wall,
                     "lightlab_vsd_s": l_s, "lightlab_pairs": l_n, "load_before": l0, "load_after": _load_avg()})
        print(f"VSD timing repeat {r + 1}: bop_toolkit {b_s:.2f} s ({1000 * b_s / max(b_n, 1):.2f} ms per estimate, "
              f"process wall {b_wall:.1f} s); lightlab {l_s:.2f} s ({1000 * l_s / max(l_n, 1):.2f} ms per pair); "
              f"ratio {b_s / l_s:.2f}x; load {l0} -> {reps[-1]['load_after']}")
    report["timing"]["repeats"] = reps
    if a.json:
        from lightlab.io.atomic import atomic_write_text
        atomic_write_text(a.json, json.dumps(report, indent=1, default=float))
    return 0


def _print_comparison(report: dict, files: list[Path], bop: dict, ll: dict) -> None:
    """Print the side-by-side table and fill ``report``'s per-file rows and first-run timings."""
    hdr = f"{'file':<34} {'metric':<8} {'bop_toolkit':>12} {'lightlab':>12} {'diff':>10}"
    print("\n" + hdr + "\n" + "-" * len(hdr))
    for f in files:
        b, l = bop["files"][f.name], ll["files"][f.name]
        row = {"errors": compare_errors(b["errors"], l["errors"], l["width"])}
        for m in ("ar_vsd", "ar_mssd", "ar_mspd", "ar"):
            row[m] = {"bop_toolkit": b[m], "lightlab": l[m], "diff": l[m] - b[m]}
            print(f"{f.name:<34} {m:<8} {b[m]:>12.6f} {l[m]:>12.6f} {l[m] - b[m]:>+10.2e}")
        e = row["errors"]
        print(f"{'':<34} pairs: bop {e['pairs_bop']}, lightlab {e['pairs_lightlab']}, common {e['pairs_common']}; "
              f"max |d| MSSD {e['mssd']['max_abs_diff']} mm, MSPD {e['mspd']['max_abs_diff']} px"
              + (f"; e_vsd max |d| {e['vsd']['max_abs_diff']:.4f}, mean {e['vsd']['mean_abs_diff']:.5f}, "
                 f"{e['vsd']['n_diff_gt_0.01']} pairs > 0.01" if "vsd" in e else ""))
        row["timing"] = {"bop_vsd_errors_s": b["vsd_errors_s"], "bop_vsd_estimates": b["vsd_estimates"],
                         "lightlab_vsd_s": l["vsd_s"], "lightlab_vsd_pairs": l["vsd_pairs"]}
        report["files"][f.name] = row
    bt = sum(r["timing"]["bop_vsd_errors_s"] or 0.0 for r in report["files"].values())
    be = sum(r["timing"]["bop_vsd_estimates"] or 0 for r in report["files"].values())
    lt = sum(r["timing"]["lightlab_vsd_s"] for r in report["files"].values()) + ll["vsd_init_s"]
    lp = sum(r["timing"]["lightlab_vsd_pairs"] for r in report["files"].values())
    report["timing"].update({"bop_vsd_errors_s": bt, "bop_vsd_estimates": be, "bop_eval_bop19_pose_wall_s": bop["wall_s"],
                        "lightlab_vsd_s_incl_init": lt, "lightlab_vsd_init_s": ll["vsd_init_s"],
                        "lightlab_vsd_pairs": lp,
                        "load": {"bop_before": bop["load_before"], "bop_after": bop["load_after"],
                                 "lightlab_before": ll["load_before"], "lightlab_after": ll["load_after"]}})
    print(f"\nVSD error computation: bop_toolkit eval_calc_errors {bt:.1f} s for {be} estimates "
          f"({1000 * bt / max(be, 1):.1f} ms each); lightlab {lt:.1f} s for {lp} pairs incl. {ll['vsd_init_s']:.1f} s "
          f"set-up ({1000 * lt / max(lp, 1):.1f} ms each); ratio {bt / lt if lt else float('nan'):.1f}x")
    print(f"bop_toolkit eval_bop19_pose.py wall (VSD + MSSD + MSPD, 120 scoring runs per file): {bop['wall_s']:.1f} s")
    print(f"load average (1/5/15 min): bop_toolkit {bop['load_before']} -> {bop['load_after']}; "
          f"lightlab {ll['load_before']} -> {ll['load_after']}")


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python
"""Benchmark the evaluator: 50 000 estimates over 5 levels, and per-estimate metric costs.

Builds a synthetic dataset in a temp folder (3 objects of ~1.5-2.6k vertices: a box, a
cylinder with a continuous symmetry, an ellipsoid), writes perturbed results from GT,
then times :func:`lightlab.eval.api.evaluate` and each metric on its own.

    python tools/bench_eval.py [--estimates 50000] [--levels 5] [--n-boot 2000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import sys
from pathlib import Path as _P

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(_P(__file__).resolve().parents[1]))  # run from a checkout without install

from lightlab.bop.reader import BopDataset
from lightlab.eval import metrics as M
from lightlab.eval.api import evaluate
from lightlab.eval.gt_results import results_from_gt
from lightlab.eval.matching import ModelData
from lightlab.eval.report import plot_curves, plot_per_object
from lightlab.testing.eval_data import DEFAULT_LEVELS, write_synthetic_dataset


def per_metric_costs(models: dict[int, ModelData], n: int, rng: np.random.Generator) -> None:
    K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
    for obj, md in models.items():
        R_g = Rotation.from_rotvec(rng.normal(size=(n, 3))).as_matrix()
        R_e = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.05).as_matrix() @ R_g
        t_g = np.tile([0.0, 0.0, 800.0], (n, 1))
        t_e = t_g + rng.normal(size=(n, 3)) * 5
        Kb = np.broadcast_to(K, (n, 3, 3))
        fns = {
            "add": lambda: M.add_mm(R_e, t_e, R_g, t_g, md.pts_mm),
            "adds": lambda: M.adds_mm(R_e, t_e, R_g, t_g, md.pts_mm, md.tree),
            "prj": lambda: M.prj_px(R_e, t_e, R_g, t_g, md.pts_mm, Kb),
            "re+te": lambda: (M.re_deg(R_e, R_g), M.te_mm(t_e, t_g)),
            "mssd": lambda: M.mssd_mm(R_e, t_e, R_g, t_g, md.hull_mm, md.S_R, md.S_t, pts_are_hull=True),
            "mspd": lambda: M.mspd_px(R_e, t_e, R_g, t_g, md.pts_mm, Kb, md.S_R, md.S_t),
        }
        cells = []
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            cells.append(f"{name} {1e6 * (time.perf_counter() - t0) / n:.1f}")
        print(f"obj {obj}: {len(md.pts_mm)} pts, {len(md.hull_mm)} hull pts, {len(md.S_R)} symmetries; "
              f"us/estimate: " + ", ".join(cells))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--estimates", type=int, default=50_000)
    p.add_argument("--levels", type=int, default=5)
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--per-metric-n", type=int, default=500)
    a = p.parse_args(argv)
    rng = np.random.default_rng(0)
    levels = DEFAULT_LEVELS[: a.levels]
    per_level = a.estimates // len(levels)
    n_scenes = 20
    n_images = int(np.ceil(per_level / 3 / n_scenes))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        root = write_synthetic_dataset(tmp / "bench", rng, levels=levels, n_scenes=n_scenes, n_images=n_images,
                                       objects=("box", "cylinder", "sphere"), detail=4)
        ds = BopDataset(root)
        files = [results_from_gt(ds, f"test_{name}", tmp / "res", "bench", rng, rot_noise_deg=2.0 + li,
                                 trans_noise_mm=5.0, drop_frac=0.05) for li, (name, _) in enumerate(levels)]
        n_rows = sum(sum(1 for _ in open(f)) - 1 for f in files)
        print(f"setup: {time.perf_counter() - t0:.1f} s ({n_rows} estimates, {len(levels)} levels, "
              f"{n_scenes} scenes x {n_images} images x 3 objects per level)")
        models = {o: ModelData.from_dataset(ds, o, i) for o, i in ds.models_info().items()}
        per_metric_costs(models, a.per_metric_n, rng)
        t0 = time.perf_counter()
        rep = evaluate(root, [str(f) for f in files], tmp / "report", n_boot=a.n_boot, plots=False)
        dt = time.perf_counter() - t0
        print(f"evaluate (n_boot={a.n_boot}, no plots): {dt:.1f} s = {1e3 * dt / n_rows:.2f} ms/estimate")
        t0 = time.perf_counter()
        plot_curves(rep, tmp / "report")
        plot_per_object(rep, tmp / "report")
        print(f"plots: {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

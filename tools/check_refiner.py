#!/usr/bin/env python
"""Validate Refiner-Lite on a dataset: train it on a trained RGB checkpoint's frozen backbone
(or use the checkpoint's own refiner), then refine perturbed ground-truth poses (the training
perturbation: up to 15 deg, distance x 2^U(-0.3, 0.3), 2 px) on every test level and print the
median rotation (deg) and translation (mm) errors before and after.

    python tools/check_refiner.py out/study/units/rgbnones0/model.pt --dataset out/study/dataset --steps 600
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="an RGB checkpoint written by 'lightlab train' or a study unit")
    ap.add_argument("--dataset", default=None, help="BOP dataset (default: the checkpoint's training dataset)")
    ap.add_argument("--steps", type=int, default=600, help="refiner training steps if the checkpoint has none")
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--images", type=int, default=60, help="test images per level")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)

    import numpy as np

    from lightlab.bop.reader import BopDataset
    from lightlab.models.data import load_frames, load_objects
    from lightlab.models.refiner import perturb_pose, refine_pose
    from lightlab.models.train import (TrainConfig, load_checkpoint, refine_model, rgb_training_items,
                                       setup_determinism)

    setup_determinism(a.seed, a.threads)
    model, ck = load_checkpoint(a.checkpoint)
    if ck["config"]["family"] != "rgb":
        ap.error("the refiner belongs to the rgb family; this checkpoint is " + ck["config"]["family"])
    ds = BopDataset(a.dataset or ck["config"]["dataset"])
    objects = load_objects(ds)
    if model.refiner is None:
        cfg = TrainConfig(**{**ck["config"], "refiner_steps": a.steps, "threads": a.threads})
        frames = load_frames(ds, ck["train_split"])
        items = rgb_training_items(frames, model.refs)
        t0 = time.perf_counter()
        losses = refine_model(model, cfg, frames, objects, items)  # as a study unit's refiner stage
        k = max(1, len(losses) // 20)
        print(f"refiner trained: {a.steps} steps in {time.perf_counter() - t0:.0f} s, loss "
              f"{np.mean(losses[:k]):.3f} -> {np.mean(losses[-k:]):.3f}")
    model.eval()

    def errors(R, t, g):
        c = np.clip((np.trace(R.T @ g["R"]) - 1) / 2, -1, 1)
        return np.degrees(np.arccos(c)), float(np.linalg.norm(np.ravel(t) - np.ravel(g["t"])))

    for split in sorted(s for s in ds.splits() if s.startswith("test")):
        rng = np.random.default_rng(a.seed + 7)  # the same perturbations at every level
        before, after = [], []
        for f in load_frames(ds, split)[: a.images]:
            img = f.rgb()
            for g in f.gts:
                if g["visib_fract"] < 0.3 or g["obj_id"] not in model.refs:
                    continue
                obj = objects[g["obj_id"]]
                R0, t0 = perturb_pose(g["R"], g["t"], obj.centre_mm, f.K, obj.diameter_mm, model.sel_px, rng)
                before.append(errors(R0, t0, g))
                after.append(errors(*refine_pose(model, img, f.K, obj, R0, t0, a.iters), g))
        b, r = np.array(before), np.array(after)
        print(f"{split}: {len(b)} targets; median rotation error {np.median(b[:, 0]):.1f} -> {np.median(r[:, 0]):.1f} deg, "
              f"translation {np.median(b[:, 1]):.1f} -> {np.median(r[:, 1]):.1f} mm ({a.iters} iterations)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

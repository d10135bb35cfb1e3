"""Does a pose model learn rotation? Train one unit and measure it on its training images and on
test splits, in one process (issue 12's feasibility rule: check that each head learns on a
handful of images before any long run, then measure generalisation at L3).

    python3 tools/check_rotation.py DATASET --family rgbd --steps 300 [--train-images 8]
        [--attention none] [--eval train,test_L3] [--max-targets 200] [--json OUT.json]
        [--save CKPT]

Training goes through ``lightlab.models.train.train`` (deterministic: seed, 1 thread by
default); evaluation calls the same estimators ``lightlab predict`` uses and scores them with
``lightlab.eval.metrics``: median rotation error (deg), ADD(-S)-0.1d (ADD-S where models_info
declares a symmetry; BOP diameter), rotation accuracy at 15 / 30 deg, median translation
error (mm). RGB adds the selector's top-1 viewpoint accuracy on ground-truth crops. "train"
evaluates the images the unit trained on (the first ``--train-images`` of the training split).
Run it under ``nice -n 15``; every number it prints comes with its wall time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lightlab.bop.reader import BopDataset
from lightlab.models.data import load_frames
from lightlab.models.diagnostics import evaluate_frames, selector_top1
from lightlab.models.train import TrainConfig, _model_from_checkpoint, resolve_train_split, save_checkpoint, train


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--family", choices=["rgb", "rgbd"], default="rgbd")
    ap.add_argument("--attention", default="none", choices=["none", "eca", "simam"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--width", default="S", choices=["XS", "S", "M"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--train-images", type=int, default=0, help="train on the first N images only (0: all)")
    ap.add_argument("--eval", default="train,test_L3", help="comma-separated: train and/or split names")
    ap.add_argument("--max-targets", type=int, default=200)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="any other TrainConfig field (int/float/str), e.g. crop_px=80")
    ap.add_argument("--rgbd-passes", type=int, default=2, help="RGB-D: crops per estimate (1: localiser anchor only)")
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--save", help="also save the checkpoint here")
    ap.add_argument("--load", help="evaluate this checkpoint instead of training")
    args = ap.parse_args(argv)

    extra = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        for cast in (int, float, str):
            try:
                extra[k] = cast(v)
                break
            except ValueError:
                continue
    if args.load:
        from lightlab.models.train import read_checkpoint
        ckpt = read_checkpoint(args.load)
    else:
        cfg = TrainConfig(args.dataset, family=args.family, attention=args.attention, seed=args.seed,
                          width=args.width, steps=args.steps, batch=args.batch, lr=args.lr, threads=args.threads,
                          train_images=args.train_images, **extra)
        t0 = time.perf_counter()
        every = max(1, args.steps // 10)

        def progress(step, loss):
            if (step + 1) % every == 0:
                print(f"step {step + 1}/{args.steps} loss {loss:.4f} {time.perf_counter() - t0:.0f} s", flush=True)

        ckpt = train(cfg, progress)
        if args.save:
            save_checkpoint(ckpt, args.save)
    torch.set_num_threads(args.threads)
    model, _ = _model_from_checkpoint(ckpt)
    cfg = ckpt["config"]
    ds = BopDataset(args.dataset)
    res = {"config": cfg, "train_time_s": ckpt["train_time_s"], "s_per_step": ckpt["train_time_s"] / cfg["steps"],
           "loss_first10": float(np.mean(ckpt["losses"][:10])), "loss_last10": float(np.mean(ckpt["losses"][-10:])),
           "eval": {}}
    print(f"trained {cfg['steps']} steps in {ckpt['train_time_s']:.0f} s ({res['s_per_step']:.3f} s/step), "
          f"loss {res['loss_first10']:.3f} -> {res['loss_last10']:.3f}", flush=True)
    for name in args.eval.split(","):
        if name == "train":
            frames = load_frames(ds, resolve_train_split(ds, cfg["split"]))
            if cfg.get("train_images"):
                frames = frames[: cfg["train_images"]]
        else:
            frames = load_frames(ds, name)
        r = evaluate_frames(model, ckpt, ds, frames, args.max_targets, rgbd_passes=args.rgbd_passes)
        if cfg["family"] == "rgb":
            r["selector"] = selector_top1(model, ckpt, frames, args.max_targets)
        res["eval"][name] = r
        sel = (f"  selector top-1 {100 * r['selector']['top1']:.1f} % (chance {100 * r['selector']['chance']:.1f} %); "
               f"GT crops: re {r['selector']['re_oracle_median_deg']:.1f} (GT-nearest ref, true angle) / "
               f"{r['selector']['re_nearest_median_deg']:.1f} (predicted angle) / "
               f"{r['selector']['re_chosen_median_deg']:.1f} deg (chosen ref), in-plane error "
               f"{r['selector']['inplane_err_median_deg']:.1f} deg" if "selector" in r else "")
        print(f"[{name}] n {r['n']}  median re {r['re_median_deg']:.1f} deg  ADD(-S)-0.1d {100 * r['adds_0.1d']:.1f} %  "
              f"re<15 {100 * r['re_acc_15deg']:.1f} %  re<30 {100 * r['re_acc_30deg']:.1f} %  "
              f"median te {r['te_median_mm']:.1f} mm{sel}  ({r['eval_wall_s']:.0f} s)", flush=True)
        for oid, o in r["per_object"].items():
            print(f"    obj {oid}: n {o['n']}  median re {o['re_median_deg']:.1f}  ADD(-S)-0.1d {100 * o['adds_0.1d']:.1f} %"
                  f"  median te {o['te_median_mm']:.1f} mm", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())

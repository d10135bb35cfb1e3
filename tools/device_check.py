#!/usr/bin/env python
"""The GPU check, prepared to run in one short call on a lent device machine (and runnable on
CPU to test the script itself). Prints one line per check and writes ``--json``.

1. Mitsuba: render a 2-view, 5-level slice of recipes/quickstart.yaml with ``--variant`` (e.g.
   cuda_ad_rgb) and with llvm_ad_rgb; compare the ground truth (masks and depth must be
   identical: they come from ray casts) and the mean absolute RGB difference (Monte Carlo noise
   only: the two backends use different random streams), plus wall times.
2. torch: train both model families for ``--steps`` on ``--device`` on a toy dataset, twice:
   seconds per step, whether the two runs give identical weights (CPU must; CUDA is seeded but
   not bit-identical, see ``setup_determinism``), and whether the loss went down.

    python tools/device_check.py --variant cuda_ad_rgb --device cuda --json $OUT/device.json
    python tools/device_check.py --variant llvm_ad_rgb --device cpu      # the script's own test
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing


def _render(variant: str, out: Path, spp: int) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lightlab", "render", str(ROOT / "recipes" / "quickstart.yaml"),
                    "--out", str(out), "--variant", variant, "--spp", str(spp), "--limit", "2", "--quiet"],
                   check=True)
    return time.perf_counter() - t0


def check_render(variant: str, spp: int, work: Path) -> dict:
    import numpy as np

    from lightlab.io.atomic import read_png

    times = {v: _render(v, work / v, spp) for v in dict.fromkeys([variant, "llvm_ad_rgb"])}
    a, b = work / variant, work / "llvm_ad_rgb"
    res = {"variant": variant, "render_s": times, "gt_identical": True, "rgb_mean_abs_diff": 0.0, "images": 0}
    diffs = []
    for f in sorted(a.rglob("*.png")):
        g = b / f.relative_to(a)
        x, y = read_png(f).astype(np.float64), read_png(g).astype(np.float64)
        if f.parent.name.startswith(("mask", "depth")):
            res["gt_identical"] &= bool(np.array_equal(x, y))
        elif f.parent.name == "rgb":
            diffs.append(np.abs(x - y).mean() / (65535.0 if x.max() > 255 else 255.0))
    res["images"] = len(diffs)
    res["rgb_mean_abs_diff"] = float(np.mean(diffs)) if diffs else float("nan")
    return res


def check_training(device: str, steps: int, work: Path) -> list[dict]:
    import numpy as np
    import torch

    from lightlab.testing.toy_pose_data import write_toy_dataset
    from lightlab.models.train import TrainConfig, train

    ds = write_toy_dataset(work / "toy", np.random.default_rng(0), n_train=16, n_test=4)
    out = []
    for family in ("rgb", "rgbd"):
        cfg = dict(dataset=str(ds), family=family, attention="simam", seed=0, width="S", steps=steps, batch=4,
                   det_px=64, img_px=64, n_points=256, n_sel_refs=8, n_det_refs=4, device=device)
        t0 = time.perf_counter()
        a = train(TrainConfig(**cfg))
        dt = time.perf_counter() - t0
        b = train(TrainConfig(**cfg))
        same = all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
        k = max(1, steps // 5)
        out.append({"family": family, "device": device, "s_per_step": dt / steps, "identical_weights": same,
                    "loss_first": float(np.mean(a["losses"][:k])), "loss_last": float(np.mean(a["losses"][-k:]))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="cuda_ad_rgb", help="Mitsuba variant to compare with llvm_ad_rgb")
    ap.add_argument("--device", default="cuda", choices=["cpu", "cuda"], help="torch device for the training check")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    a = ap.parse_args(argv)
    res: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        try:
            res["render"] = check_render(a.variant, a.spp, work)
            r = res["render"]
            print(f"render {a.variant} vs llvm_ad_rgb: {r['images']} images, GT identical {r['gt_identical']}, "
                  f"mean |RGB diff| {r['rgb_mean_abs_diff']:.4f}, wall {r['render_s']}", flush=True)
        except Exception as exc:  # report and go on: the training check is independent
            res["render"] = {"error": repr(exc)}
            print(f"render check failed: {exc!r}", flush=True)
        try:
            res["training"] = check_training(a.device, a.steps, work)
            for t in res["training"]:
                print(f"train {t['family']} on {t['device']}: {t['s_per_step']:.3f} s/step, identical weights "
                      f"{t['identical_weights']}, loss {t['loss_first']:.3f} -> {t['loss_last']:.3f}", flush=True)
        except Exception as exc:
            res["training"] = {"error": repr(exc)}
            print(f"training check failed: {exc!r}", flush=True)
    if a.json:
        from lightlab.io.atomic import atomic_write_text
        atomic_write_text(a.json, json.dumps(res, indent=2, default=str))
    ok = "error" not in res["render"] and "error" not in res["training"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

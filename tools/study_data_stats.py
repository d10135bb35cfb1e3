"""Does a rendered study dataset carry pose? Object size in pixels and clipped object pixels.

    python3 tools/study_data_stats.py DATASET [--json OUT.json]

Per split (every ``train_L*`` / ``test_L*`` folder present) and object:
- apparent size: the projected diameter of the object's bounding sphere (f' D / |c|, px), and
  the longer side of the visible-mask bounding box (px), as medians and 5th percentiles;
- clipped fraction: the share of ``mask_visib`` pixels with any RGB channel at the PNG's
  maximum value (255 or 65535), pooled over all images of the split, and the median per image.

The issue's data targets (issue 12, item 2): every object >= 64 px across, <= 5 % of the
visible object pixels clipped at the reference level L3.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lightlab.bop.reader import BopDataset
from lightlab.io.atomic import read_png
from lightlab.models.data import apparent_size_px, load_frames, load_objects


def split_stats(ds: BopDataset, split: str, objects: dict) -> dict:
    """Size and clipping statistics of one split, per object id."""
    per_obj: dict[int, dict[str, list]] = {}
    for f in load_frames(ds, split):
        rgb = read_png(f.rgb_path)
        top = 65535 if rgb.dtype == np.uint16 else 255
        clipped_px = (rgb[..., :3] >= top).any(-1)
        for g in f.gts:
            rec = per_obj.setdefault(g["obj_id"], {"sphere_px": [], "bbox_px": [], "clip_px": [], "visib_px": [],
                                                   "clip_frac_img": []})
            obj = objects[g["obj_id"]]
            c_cam = g["R"] @ obj.centre_mm + g["t"]
            rec["sphere_px"].append(apparent_size_px(f.K, c_cam, obj.diameter_mm))
            mask = read_png(ds.mask_path(split, f.scene_id, f.im_id, g["gt_id"], True)) > 0
            n = int(mask.sum())
            if n == 0:
                continue
            ys, xs = np.nonzero(mask)
            rec["bbox_px"].append(max(np.ptp(xs) + 1, np.ptp(ys) + 1))
            n_clip = int((clipped_px & mask).sum())
            rec["clip_px"].append(n_clip)
            rec["visib_px"].append(n)
            rec["clip_frac_img"].append(n_clip / n)
    out = {}
    for oid, r in sorted(per_obj.items()):
        out[int(oid)] = {
            "n_instances": len(r["sphere_px"]),
            "sphere_px_median": float(np.median(r["sphere_px"])), "sphere_px_p5": float(np.percentile(r["sphere_px"], 5)),
            "bbox_px_median": float(np.median(r["bbox_px"])) if r["bbox_px"] else 0.0,
            "bbox_px_p5": float(np.percentile(r["bbox_px"], 5)) if r["bbox_px"] else 0.0,
            "visib_px_median": float(np.median(r["visib_px"])) if r["visib_px"] else 0.0,
            "clipped_frac_pooled": float(np.sum(r["clip_px"]) / max(1, np.sum(r["visib_px"]))),
            "clipped_frac_median_img": float(np.median(r["clip_frac_img"])) if r["clip_frac_img"] else 0.0,
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--json", help="also write the statistics here")
    args = ap.parse_args(argv)
    ds = BopDataset(args.dataset)
    objects = load_objects(ds)
    res = {}
    for split in sorted(s for s in ds.splits() if s.startswith(("train_L", "test_L"))):
        res[split] = split_stats(ds, split, objects)
        for oid, s in res[split].items():
            print(f"{split:9s} obj {oid}: n {s['n_instances']:4d}  sphere {s['sphere_px_median']:6.1f} px "
                  f"(p5 {s['sphere_px_p5']:5.1f})  mask bbox {s['bbox_px_median']:6.1f} px (p5 {s['bbox_px_p5']:5.1f})  "
                  f"visible {s['visib_px_median']:6.0f} px  clipped {100 * s['clipped_frac_pooled']:5.1f} % pooled, "
                  f"{100 * s['clipped_frac_median_img']:5.1f} % median image")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

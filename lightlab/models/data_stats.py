"""Does a rendered dataset carry pose? Object size in pixels, and clipped and dark object pixels.

Per split and object (:func:`split_stats`):
- apparent size: the projected diameter of the object's bounding sphere (f' D / |c|, px), and
  the longer side of the visible-mask bounding box (px), as medians and 5th percentiles;
- clipped fraction: the share of ``mask_visib`` pixels with any RGB channel at the PNG's
  maximum value (255 or 65535), pooled over all images of the split, and the median per image;
- brightness: the median over the visible object pixels of their largest channel, as a
  fraction of full scale (a fixed exposure at a dark level pushes it towards 0).

Used by ``lightlab study`` (clipped object pixels per level and camera condition) and by
``tools/study_data_stats.py``.
"""

from __future__ import annotations

import numpy as np

from lightlab.bop.reader import BopDataset
from lightlab.io.atomic import read_png
from lightlab.models.data import apparent_size_px, load_frames


def split_stats(ds: BopDataset, split: str, objects: dict) -> dict:
    """Size, clipping and brightness statistics of one split, per object id (``objects`` from
    :func:`lightlab.models.data.load_objects`); sizes in px, fractions in [0, 1]."""
    per_obj: dict[int, dict[str, list]] = {}
    for f in load_frames(ds, split):
        rgb = read_png(f.rgb_path)
        top = 65535 if rgb.dtype == np.uint16 else 255
        clipped_px = (rgb[..., :3] >= top).any(-1)
        value = rgb[..., :3].max(-1) / float(top)
        for g in f.gts:
            rec = per_obj.setdefault(g["obj_id"], {"sphere_px": [], "bbox_px": [], "clip_px": [], "visib_px": [],
                                                   "clip_frac_img": [], "value": []})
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
            rec["value"].append(value[mask])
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
            "value_median": float(np.median(np.concatenate(r["value"]))) if r["value"] else 0.0,
        }
    return out

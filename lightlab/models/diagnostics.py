"""Rotation diagnostics of a trained unit, in one process: per-target pose errors through the
same estimators ``lightlab predict`` uses, scored with ``lightlab.eval.metrics`` (median
rotation error in deg, ADD(-S)-0.1d with the BOP diameter, rotation accuracy at 15 / 30 deg,
median translation error in mm), and the RGB selector's top-1 viewpoint accuracy on
ground-truth crops (``evaluation.md`` section 5's stage diagnostic). Used by
``tools/check_rotation.py`` and the overfit tests.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from lightlab.bop.reader import BopDataset
from lightlab.eval.metrics import ad_mm, is_symmetric, re_deg
from lightlab.models.data import object_crop, sample_crop
from lightlab.models.geometry import view_direction
from lightlab.models.rgb import estimate_rgb
from lightlab.models.rgbd_data import estimate_rgbd
from lightlab.models.train import objects_from_meta


def evaluate_frames(model, ckpt: dict, ds: BopDataset, frames, max_targets: int, min_visib: float = 0.1,
                    rgbd_passes: int = 2) -> dict:
    """Per-target errors of the unit on ``frames`` (targets with visib_fract >= ``min_visib``,
    at most ``max_targets``, in frame order) and their summary. ``rgbd_passes``: crops per
    RGB-D estimate (see :func:`lightlab.models.rgbd_data.estimate_rgbd`)."""
    objects = objects_from_meta(ckpt["objects"])
    cls_of = {int(k): v for k, v in ckpt["cls_of"].items()}
    info = ds.models_info("eval")
    pts = {oid: ds.model_mesh_mm(oid, "eval")[0] for oid in objects}
    rows, cache = [], {}
    t0 = time.perf_counter()
    for f in frames:
        gts = [g for g in f.gts if g["visib_fract"] >= min_visib and g["obj_id"] in objects]
        if not gts:
            continue
        if ckpt["config"]["family"] == "rgb":
            ests = {oid: (R, t) for oid in {g["obj_id"] for g in gts} if oid in model.refs
                    for R, t, _ in [estimate_rgb(model, f, objects[oid], cache)]}
        else:
            ests = {oid: (R, t) for oid, R, t, _ in estimate_rgbd(model, f, objects, cls_of, [g["obj_id"] for g in gts],
                                                                     rgbd_passes)}
        for g in gts:
            oid = g["obj_id"]
            if oid not in ests:
                rows.append({"obj_id": oid, "re_deg": 180.0, "ad_rel": np.inf, "te_mm": np.inf})
                continue
            R, t = ests[oid]
            ad = float(ad_mm(R, t, g["R"], g["t"], pts[oid], is_symmetric(info[oid]))[0])
            rows.append({"obj_id": oid, "re_deg": float(re_deg(R, g["R"])[0]),
                         "ad_rel": ad / objects[oid].diameter_mm, "te_mm": float(np.linalg.norm(t - g["t"]))})
        if len(rows) >= max_targets:
            break
    return summarise(rows) | {"eval_wall_s": time.perf_counter() - t0}


def summarise(rows: list[dict]) -> dict:
    """Median re, ADD(-S)-0.1d, rotation accuracy at 15/30 deg and median te, overall and per object."""
    def one(rs):
        re = np.array([r["re_deg"] for r in rs])
        ad = np.array([r["ad_rel"] for r in rs])
        te = np.array([r["te_mm"] for r in rs])
        return {"n": len(rs), "re_median_deg": float(np.median(re)), "adds_0.1d": float(np.mean(ad < 0.1)),
                "re_acc_15deg": float(np.mean(re < 15)), "re_acc_30deg": float(np.mean(re < 30)),
                "te_median_mm": float(np.median(te))}
    out = one(rows) if rows else {"n": 0}
    out["per_object"] = {int(o): one([r for r in rows if r["obj_id"] == o]) for o in sorted({r["obj_id"] for r in rows})}
    return out


def selector_top1(model, ckpt: dict, frames, max_targets: int) -> dict:
    """RGB: top-1 viewpoint accuracy of the selector on ground-truth crops (the reference with
    the largest view cosine is the right answer) and the median angle between the chosen and
    the query view."""
    objects = objects_from_meta(ckpt["objects"])
    hits, angles = [], []
    cache = {}
    with torch.no_grad():
        for f in frames:
            for g in f.gts:
                oid = g["obj_id"]
                if oid not in model.refs or g["visib_fract"] < 0.3:
                    continue
                rec = model.refs[oid]
                if oid not in cache:
                    cache[oid] = model.encode_refs(oid)
                obj = objects[oid]
                spec = object_crop(f.K, g["R"], g["t"], obj.centre_mm, obj.diameter_mm, model.sel_px)
                crop = sample_crop(f.rgb(), spec)[None]
                sel = model.select(crop, cache[oid][1], torch.from_numpy(rec["dirs"]).float(), oid)
                qdir = view_direction(g["R"], g["t"])
                cosv = rec["dirs"] @ qdir
                r = int(torch.argmax(sel["logit"][0]))
                hits.append(r == int(np.argmax(cosv)))
                angles.append(float(np.degrees(np.arccos(np.clip(cosv[r], -1, 1)))))
            if len(hits) >= max_targets:
                break
    return {"n": len(hits), "top1": float(np.mean(hits)) if hits else float("nan"),
            "chosen_view_angle_median_deg": float(np.median(angles)) if angles else float("nan"),
            "chance": 1.0 / max(1, len(next(iter(model.refs.values()))["dirs"]))}

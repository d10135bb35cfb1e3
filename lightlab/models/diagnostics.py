"""Rotation diagnostics of a trained unit, in one process: per-target pose errors through the
same estimators ``lightlab predict`` uses, scored with ``lightlab.eval.metrics`` (median
rotation error in deg, ADD(-S)-0.1d with the BOP diameter, rotation accuracy at 15 / 30 deg,
median translation error in mm), and the RGB selector's top-1 viewpoint accuracy on
ground-truth crops (``evaluation.md`` section 5's stage diagnostic). Used by
``tools/check_rotation.py`` and the overfit tests.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from lightlab.bop.reader import BopDataset
from lightlab.eval.metrics import ad_mm, is_symmetric, re_deg
from lightlab.models.data import object_crop, sample_crop
from lightlab.models.geometry import compose_pose, inplane_angle, look_at_rotation, pixel_ray, view_direction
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


def gt_crop_rotation_errors(K: np.ndarray, R_gt: np.ndarray, t_gt_mm: np.ndarray, centre_mm: np.ndarray,
                            ref: dict, nearest: int, chosen: int, angle_nearest_rad: float,
                            angle_chosen_rad: float) -> dict:
    """Where an RGB rotation error comes from, for one ground-truth crop (all in degrees):
    ``re_oracle`` composes the GT-nearest reference with the true in-plane angle (the
    reference spacing's floor), ``re_nearest`` with the predicted angle (adds the in-plane
    head's error), ``re_chosen`` the selector's chosen reference with its predicted angle
    (adds the view selection's error; the detector's is left out). ``inplane_err`` is the
    predicted in-plane angle's error at the GT-nearest reference. Poses compose with
    :func:`compose_pose` at the projected object centre, as the estimator does."""
    c_cam = R_gt @ centre_mm + t_gt_mm
    p_px = (K @ c_cam)[:2] / c_cam[2]
    angle_gt = inplane_angle(look_at_rotation(pixel_ray(K, p_px)) @ R_gt, ref["R_la"][nearest])

    def re_of(r: int, angle: float) -> float:
        R, _ = compose_pose(K, p_px, 1.0, angle, ref["R_la"][r], ref["d_mm"][r], ref["f_px"][r], centre_mm)
        return float(re_deg(R, R_gt)[0])

    wrapped = (angle_nearest_rad - angle_gt + np.pi) % (2 * np.pi) - np.pi
    return {"re_oracle": re_of(nearest, angle_gt), "re_nearest": re_of(nearest, angle_nearest_rad),
            "re_chosen": re_of(chosen, angle_chosen_rad), "inplane_err": float(np.degrees(abs(wrapped)))}


def selector_top1(model, ckpt: dict, frames, max_targets: int) -> dict:
    """RGB: top-1 viewpoint accuracy of the selector on ground-truth crops (the reference with
    the largest view cosine is the right answer), the median angle between the chosen and
    the query view, and the medians of :func:`gt_crop_rotation_errors` (deg), which split a
    ground-truth crop's rotation error into reference spacing, in-plane angle and view choice."""
    objects = objects_from_meta(ckpt["objects"])
    hits, angles, parts = [], [], []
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
                nearest = int(np.argmax(cosv))
                hits.append(r == nearest)
                angles.append(float(np.degrees(np.arccos(np.clip(cosv[r], -1, 1)))))
                cs = sel["cossin"][0].cpu().numpy()
                parts.append(gt_crop_rotation_errors(f.K, g["R"], g["t"], obj.centre_mm, rec, nearest, r,
                                                     math.atan2(cs[nearest, 1], cs[nearest, 0]),
                                                     math.atan2(cs[r, 1], cs[r, 0])))
            if len(hits) >= max_targets:
                break
    out = {"n": len(hits), "top1": float(np.mean(hits)) if hits else float("nan"),
           "chosen_view_angle_median_deg": float(np.median(angles)) if angles else float("nan"),
           "chance": 1.0 / max(1, len(next(iter(model.refs.values()))["dirs"]))}
    for k in ("re_oracle", "re_nearest", "re_chosen", "inplane_err"):
        out[f"{k}_median_deg"] = float(np.median([p[k] for p in parts])) if parts else float("nan")
    return out

"""The 2D localisation stage of any pose method, seen through its 6D estimates.

For each ground-truth target, the estimate of the same object in the same image (greedy by
score, each estimate used once, nearest projected centre first) is projected with the
image's K: the error of its projected box centre (px) and the IoU of the axis-aligned boxes
of the model's points projected at the estimated and at the ground-truth pose. A pose whose
rotation is wrong but whose detection is right keeps a high IoU; a missed target scores IoU 0
and an infinite centre error. This is ``evaluation.md``'s detection diagnostic, computed for
every method from its BOP results, so it needs no access to the model.
"""

from __future__ import annotations

import numpy as np

from lightlab.bop.results import Results

#: model points projected per box; a fixed stride keeps the box deterministic
MAX_BOX_POINTS = 500


def box_points(pts_mm: np.ndarray) -> np.ndarray:
    """At most :data:`MAX_BOX_POINTS` of a model's points (mm), every k-th in file order."""
    step = max(1, int(np.ceil(len(pts_mm) / MAX_BOX_POINTS)))
    return np.asarray(pts_mm[::step], dtype=np.float64)


def projected_box(pts_mm: np.ndarray, R: np.ndarray, t_mm: np.ndarray, K: np.ndarray) -> np.ndarray | None:
    """``[x0, y0, x1, y1]`` (px) of the model points at pose (R, t); ``None`` when a point lies
    at or behind the camera plane (the box is undefined)."""
    cam = pts_mm @ np.asarray(R, float).T + np.asarray(t_mm, float).reshape(1, 3)
    if np.any(cam[:, 2] <= 1e-6):
        return None
    uv = cam[:, :2] / cam[:, 2:3] * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])
    return np.concatenate([uv.min(axis=0), uv.max(axis=0)])


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two ``[x0, y0, x1, y1]`` boxes."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def detection_errors(units: dict, results: Results, pts_mm: dict[int, np.ndarray]) -> dict[str, np.ndarray]:
    """Per ground-truth unit (:func:`lightlab.eval.matching.split_units` order): ``centre_px``
    (projected box centre error, px; inf when missed) and ``box_iou`` (0 when missed).
    ``pts_mm``: model points per obj_id (e.g. :func:`box_points` of the eval models)."""
    n = len(units["scene_id"])
    centre = np.full(n, np.inf)
    iou = np.zeros(n)
    gt_boxes = [projected_box(pts_mm[int(units["obj_id"][u])], units["R"][u], units["t"][u], units["K"][u])
                for u in range(n)]
    by_key: dict[tuple, list[int]] = {}
    for u in range(n):
        by_key.setdefault((int(units["scene_id"][u]), int(units["im_id"][u]), int(units["obj_id"][u])), []).append(u)
    order = np.argsort(-np.asarray(results.score, float), kind="stable")
    taken: set[int] = set()
    for e in order:
        key = (int(results.scene_id[e]), int(results.im_id[e]), int(results.obj_id[e]))
        free = [u for u in by_key.get(key, []) if u not in taken and gt_boxes[u] is not None]
        if not free:
            continue
        box = projected_box(pts_mm[key[2]], results.R[e], results.t_mm[e], units["K"][free[0]])
        if box is None:
            continue
        c = (box[:2] + box[2:]) / 2.0
        dists = [float(np.linalg.norm(c - (gt_boxes[u][:2] + gt_boxes[u][2:]) / 2.0)) for u in free]
        u = free[int(np.argmin(dists))]
        taken.add(u)
        centre[u] = min(dists)
        iou[u] = box_iou(box, gt_boxes[u])
    return {"centre_px": centre, "box_iou": iou}

"""``scene_gt_info`` fields, masks, test targets and COCO annotations (pure numpy).

Everything follows ``bop-format.md`` sections 4, 6 and 8, i.e. the conventions of
bop_toolkit's ``calc_gt_info`` / ``calc_gt_coco`` / ``enumerate_test_targets``:

- visibility is decided on *distance* images (length along the ray, mm), using the
  *quantised* scene depth (what the PNG holds), with tolerance ``delta_mm``
  (``bop19`` mode: pixels without scene depth count as visible);
- ``px_count_all`` and ``bbox_obj`` come from the object's silhouette on a 3x canvas
  (3W x 3H, principal point shifted by (W, H)), so the truncated part counts;
- boxes are ``[xmin, ymin, xmax - xmin, ymax - ymin]`` (no +1), and both boxes are
  ``[-1, -1, -1, -1]`` when nothing is visible; COCO boxes are one pixel wider.

Pixel convention: OpenCV (integer coordinates are pixel centres).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

UINT16_MAX = 65535
NO_BOX = [-1, -1, -1, -1]
MIN_VISIB_FRACT = 0.1  # bop19 targets and COCO "ignore" threshold


def _ray_length_factor(shape: tuple[int, int], K: np.ndarray) -> np.ndarray:
    """Per-pixel ratio distance / Z for a pinhole camera (pixel centres at integers)."""
    h, w = shape
    K = np.asarray(K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xs = (np.arange(w, dtype=np.float64) - cx) / fx
    ys = (np.arange(h, dtype=np.float64) - cy) / fy
    return np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)


def dist_from_depth(depth_mm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Convert a Z-depth image (mm, 0 = none) to distance along the pixel ray (mm).

    ``dist = depth * sqrt(((u - cx)/fx)^2 + ((v - cy)/fy)^2 + 1)`` with ``K`` (3, 3) in px.
    Zero stays zero.
    """
    depth_mm = np.asarray(depth_mm, dtype=np.float64)
    return depth_mm * _ray_length_factor(depth_mm.shape, K)


def depth_from_dist(dist_mm: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Inverse of :func:`dist_from_depth`: ray distance (mm) -> Z-depth (mm)."""
    dist_mm = np.asarray(dist_mm, dtype=np.float64)
    return dist_mm / _ray_length_factor(dist_mm.shape, K)


def quantize_depth(depth_mm: np.ndarray, depth_scale: float) -> tuple[np.ndarray, int]:
    """Z-depth in mm -> BOP depth PNG values ``round(depth / depth_scale)`` as uint16.

    Values above 65 535 are *clipped* (bop_toolkit's ``save_depth`` wraps them), and
    the number of clipped pixels is returned. Non-finite or non-positive depth gives 0
    ("no measurement"). Returns ``(uint16 image, n_clipped)``.
    """
    if not depth_scale > 0:
        raise ValueError(f"depth_scale must be > 0 (mm per PNG unit), got {depth_scale}")
    d = np.asarray(depth_mm, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    q = np.zeros(d.shape, dtype=np.float64)
    q[valid] = np.round(d[valid] / depth_scale)
    over = q > UINT16_MAX
    n_clipped = int(np.count_nonzero(over))
    q[over] = UINT16_MAX
    return q.astype(np.uint16), n_clipped


def bbox_from_points(xs: np.ndarray, ys: np.ndarray) -> list[int]:
    """BOP box ``[xmin, ymin, xmax - xmin, ymax - ymin]`` (no +1) of pixel coordinates."""
    if len(xs) == 0:
        return list(NO_BOX)
    x0, y0 = int(np.min(xs)), int(np.min(ys))
    return [x0, y0, int(np.max(xs)) - x0, int(np.max(ys)) - y0]


def bbox_from_mask(mask: np.ndarray) -> list[int]:
    """BOP box (no +1) of a boolean mask; ``[-1]*4`` when empty."""
    ys, xs = np.nonzero(mask)
    return bbox_from_points(xs, ys)


def coco_bbox_from_mask(mask: np.ndarray) -> list[int]:
    """COCO box ``[xmin, ymin, xmax - xmin + 1, ymax - ymin + 1]`` of a boolean mask
    (``[0, 0, 0, 0]`` when empty)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [0, 0, 0, 0]
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1]


def visib_mask_bop19(dist_scene_mm: np.ndarray, dist_gt_mm: np.ndarray, delta_mm: float) -> np.ndarray:
    """bop19 visibility: ``((dist_gt - dist_scene <= delta) | (dist_scene == 0)) & (dist_gt > 0)``.

    The difference is taken in float32, as bop_toolkit does, so ties fall the same way.
    """
    d_diff = dist_gt_mm.astype(np.float32) - dist_scene_mm.astype(np.float32)
    return ((d_diff <= np.float32(delta_mm)) | (dist_scene_mm == 0)) & (dist_gt_mm > 0)


def compute_gt_info(scene_depth_png_uint16: np.ndarray, depth_scale: float, K: np.ndarray,
                    object_dist_3x: Sequence[np.ndarray], delta_mm: float,
                    ) -> tuple[list[dict], list[np.ndarray], list[np.ndarray]]:
    """``scene_gt_info`` entries and masks for one image (``bop-format.md`` section 4).

    - ``scene_depth_png_uint16``: the depth PNG values (H, W); mm = value * ``depth_scale``.
    - ``K``: (3, 3) intrinsics of the W x H image (px).
    - ``object_dist_3x``: per GT instance (gt_id order) the distance image (mm along the
      ray, 0 = no hit) of the object rendered alone on the 3x canvas (3H, 3W) whose
      principal point is ``(cx + W, cy + H)``; its centre crop ``[H:2H, W:2W]`` is the image.
    - ``delta_mm``: visibility tolerance (mm).

    Returns ``(infos, masks, masks_visib)``: dicts with ``bbox_obj``, ``bbox_visib``,
    ``px_count_all``, ``px_count_valid``, ``px_count_visib`` (Python ints) and
    ``visib_fract`` (float); amodal in-image masks and visible masks, bool (H, W).
    """
    depth_png = np.asarray(scene_depth_png_uint16)
    if depth_png.ndim != 2:
        raise ValueError(f"scene depth must be (H, W), got {depth_png.shape}")
    h, w = depth_png.shape
    dist_scene = dist_from_depth(depth_png.astype(np.float64) * float(depth_scale), K)
    infos, masks, masks_visib = [], [], []
    for i, dist3 in enumerate(object_dist_3x):
        dist3 = np.asarray(dist3)
        if dist3.shape != (3 * h, 3 * w):
            raise ValueError(f"object {i}: 3x-canvas distance image must be {(3 * h, 3 * w)}, "
                             f"got {dist3.shape}")
        sil_3x = dist3 > 0
        dist_gt = dist3[h:2 * h, w:2 * w].astype(np.float64)
        mask = dist_gt > 0
        visib = visib_mask_bop19(dist_scene, dist_gt, delta_mm)
        px_all = int(np.count_nonzero(sil_3x))
        px_valid = int(np.count_nonzero(dist_scene[mask] > 0))
        px_visib = int(np.count_nonzero(visib))
        visib_fract = float(px_visib / px_all) if px_all > 0 else 0.0
        if px_visib > 0:
            ys, xs = np.nonzero(sil_3x)
            bbox_obj = bbox_from_points(xs - w, ys - h)
            bbox_visib = bbox_from_mask(visib)
        else:
            bbox_obj, bbox_visib = list(NO_BOX), list(NO_BOX)
        infos.append({
            "bbox_obj": bbox_obj,
            "bbox_visib": bbox_visib,
            "px_count_all": px_all,
            "px_count_valid": px_valid,
            "px_count_visib": px_visib,
            "visib_fract": visib_fract,
        })
        masks.append(mask)
        masks_visib.append(visib)
    return infos, masks, masks_visib


# ---------------------------------------------------------------------- test targets
def image_targets(obj_ids: Sequence[int], infos: Sequence[Mapping], *,
                  min_visib_fract: float = MIN_VISIB_FRACT) -> list[tuple[int, int]]:
    """``[(obj_id, inst_count), ...]`` sorted by obj_id for one image: instances with
    ``visib_fract >= min_visib_fract`` counted per object; objects with none are left out."""
    if len(obj_ids) != len(infos):
        raise ValueError(f"{len(obj_ids)} GT instances but {len(infos)} gt_info entries")
    counts: dict[int, int] = {}
    for obj_id, info in zip(obj_ids, infos):
        if float(info["visib_fract"]) >= min_visib_fract:
            counts[int(obj_id)] = counts.get(int(obj_id), 0) + 1
    return sorted(counts.items())


def enumerate_test_targets(scene_gt: Mapping[int, Mapping[int, Sequence[Mapping]]],
                           scene_gt_info: Mapping[int, Mapping[int, Sequence[Mapping]]], *,
                           min_visib_fract: float = MIN_VISIB_FRACT) -> list[dict]:
    """bop19 targets: ``[{scene_id, im_id, obj_id, inst_count}, ...]``.

    ``scene_gt`` / ``scene_gt_info`` map ``scene_id -> im_id -> list`` (gt_id order); each
    gt entry needs ``obj_id``. Sorted by scene_id, im_id, obj_id.
    """
    out = []
    for scene_id in sorted(scene_gt):
        gts, infos = scene_gt[scene_id], scene_gt_info[scene_id]
        for im_id in sorted(gts, key=int):
            obj_ids = [int(g["obj_id"]) for g in gts[im_id]]
            for obj_id, n in image_targets(obj_ids, infos[im_id], min_visib_fract=min_visib_fract):
                out.append({"im_id": int(im_id), "inst_count": int(n), "obj_id": obj_id,
                            "scene_id": int(scene_id)})
    return out


def enumerate_test_targets_bop24(targets_bop19: Iterable[Mapping]) -> list[dict]:
    """bop24 targets (``[{scene_id, im_id}, ...]``): every image that has at least one
    bop19 target, sorted, without duplicates."""
    pairs = sorted({(int(t["scene_id"]), int(t["im_id"])) for t in targets_bop19})
    return [{"im_id": im, "scene_id": sc} for sc, im in pairs]


# ---------------------------------------------------------------------- COCO
def mask_to_rle(mask: np.ndarray) -> dict:
    """Uncompressed COCO RLE of a boolean mask: run lengths over the column-major
    (Fortran) flattening, starting with a run of zeros (possibly 0);
    ``{"counts": [...], "size": [H, W]}``."""
    mask = np.asarray(mask, dtype=bool)
    flat = mask.ravel(order="F").astype(np.int8)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0] == 1:
        counts = [0] + counts
    return {"counts": [int(c) for c in counts], "size": [int(mask.shape[0]), int(mask.shape[1])]}


def rle_to_mask(rle: Mapping) -> np.ndarray:
    """Decode an uncompressed COCO RLE (see :func:`mask_to_rle`) to a bool (H, W) mask."""
    h, w = (int(v) for v in rle["size"])
    vals = np.zeros(len(rle["counts"]), dtype=bool)
    vals[1::2] = True
    flat = np.repeat(vals, np.asarray(rle["counts"], dtype=np.int64))
    return flat.reshape((w, h)).T.copy()


def coco_image_annotations(im_id: int, obj_ids: Sequence[int], infos: Sequence[Mapping],
                           masks: Sequence[np.ndarray], masks_visib: Sequence[np.ndarray],
                           first_ann_id: int) -> list[dict]:
    """COCO annotations of one image (``calc_gt_coco`` conventions, amodal bbox).

    ``segmentation`` is the RLE of ``mask_visib``; ``bbox`` is the +1-wide box of the
    amodal ``mask``; ``area`` the visible pixel count; ``ignore`` is
    ``visib_fract < 0.1``. Instances with no visible pixel get no annotation.
    Annotation ids run from ``first_ann_id``.
    """
    anns, ann_id = [], int(first_ann_id)
    for obj_id, info, mask, mask_visib in zip(obj_ids, infos, masks, masks_visib):
        area = int(np.count_nonzero(mask_visib))
        if area == 0:
            continue
        anns.append({
            "area": area,
            "bbox": coco_bbox_from_mask(mask),
            "category_id": int(obj_id),
            "id": ann_id,
            "ignore": bool(float(info["visib_fract"]) < MIN_VISIB_FRACT),
            "image_id": int(im_id),
            "iscrowd": 0,
            "segmentation": mask_to_rle(mask_visib),
            "width": int(mask_visib.shape[1]),
            "height": int(mask_visib.shape[0]),
        })
        ann_id += 1
    return anns


def coco_annotations(images: Sequence[Mapping], annotations: Sequence[Mapping],
                     obj_ids: Iterable[int], *, description: str = "lightlab") -> dict:
    """The ``scene_gt_coco.json`` document.

    ``images``: ``{id, file_name, width, height}`` with ``file_name`` relative to the
    JSON file (``rgb/000000.png``); ``annotations`` from :func:`coco_image_annotations`;
    ``obj_ids``: the category ids (BOP object ids).
    """
    categories = [{"id": int(o), "name": str(int(o)), "supercategory": description}
                  for o in sorted({int(o) for o in obj_ids})]
    return {
        "annotations": list(annotations),
        "categories": categories,
        "images": list(images),
        "info": {"description": description},
        "licenses": [],
    }

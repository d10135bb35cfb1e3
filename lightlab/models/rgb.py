"""RGB family in Gen6D's structure: Detector-Lite + Selector-Lite + pose composition.

Differences from Gen6D (``models.md`` sections 1 and 5), on purpose so that it trains from
scratch on 2 CPU cores:

- One VGGLite (stages 1-3, stride 8) is *trained* and shared by both heads (Gen6D: a frozen
  ImageNet VGG11-BN, 512-channel maps at 1/8..1/32). No pretrained weights exist here.
- Seen-object setting: references are the training split's own images (rendered at L3),
  chosen per object by farthest-point sampling of the view direction in the object frame.
- Reference crops are axis-aligned square crops around the projected centre (diameter spans
  95 %), not homography look-at warps; their pose is taken in the look-at frame
  R_look(n) R. For objects far off the principal axis this is an approximation.
- Detector: query frame resized to ``det_px`` wide; 16 references at 3 sizes
  ``ref_det_px`` x 2^{-0.5,0,0.5} (rounded to multiples of 8) are correlation kernels over the
  L2-normalised 1/8 map (mean cosine), conv3d 3 -> 32 -> 32, max over references, three
  2-conv heads (score, log2 scale, offset). Gen6D's balanced BCE, L2 losses and decoding.
- Selector: 64 px query crop vs 32 references (64 px): product of normalised 1/8 maps ->
  1x1 conv (C -> 64) + IN + ReLU -> 3x3 stride-2 conv -> mean; plus the mean cosine and a
  viewpoint MLP (3 -> 64 -> 64; absolute object-frame view direction, no random azimuth
  origin: the objects are seen in training); one residual 4-head self-attention layer;
  per reference a logit and (cos, sin) of the in-plane angle (full +/-180 deg range).
  Its view loss is a softmax cross-entropy over the references (the GT-nearest is the class;
  ``selector_loss(kind="ce")``, default) instead of Gen6D's BCE on min-max normalised cosines,
  which left it at chance (issue 12: 3.8 % top-1 of 32). The training crops are not rotated
  in-plane by default (``sel_rot_deg`` 0), and ``selector_pretrain_steps`` train the selector
  alone before the joint steps. Measured on the study data (tools/check_rotation.py, 600
  selector-only steps x 8): correlation + CE reached 41 % train / 21 % test top-1 over 32
  references, the seen-object :class:`ViewClassifierHead` (``selector="classifier"``) 23 % /
  11 %, so the correlation selector stays the default and the classifier is an option.
- Training encodes a random subset of the references each step (8 of the 16 detector and 16
  of the 32 selector references by default; the selector's targets are taken inside the
  subset), as Gen6D samples references while training; inference uses all of them.
- Refiner-Lite (``lightlab.models.refiner``) is optional (``refiner_steps`` > 0): trained after
  the detector and selector on perturbed GT poses with the backbone frozen, applied
  ``refine_iters`` times to the composed pose. Without it the output is the initial pose of
  models.md section 1's composition.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lightlab.models.backbone import VGGLite
from lightlab.models.data import (OBJ_SPAN, CropSpec, Frame, ObjectInfo, effective_focal_px, frame_spec, object_crop,
                                  sample_crop)
from lightlab.models.geometry import (compose_pose, decode_detection, farthest_point_sampling, reference_lookat,
                                      view_direction)
from lightlab.models.refiner import RefinerHead, refine_pose

REF_SCALES_LOG2 = (-0.5, 0.0, 0.5)


def _l2n(x: torch.Tensor, dim: int = 1) -> torch.Tensor:
    return x / (x.norm(dim=dim, keepdim=True) + 1e-6)


class DetectorHead(nn.Module):
    def __init__(self, n_scales: int = 3, hidden: int = 32):
        super().__init__()
        self.vol = nn.Sequential(nn.Conv3d(n_scales, hidden, 1), nn.ReLU(), nn.Conv3d(hidden, hidden, 1), nn.ReLU())

        def head(out):
            return nn.Sequential(nn.Conv2d(hidden, hidden, 3, padding=1), nn.ReLU(), nn.Conv2d(hidden, out, 3, padding=1))
        self.score, self.scale, self.offset = head(1), head(1), head(2)

    def forward(self, q8: torch.Tensor, kernels: list[torch.Tensor]) -> dict:
        """q8 (B, C, h, w); kernels: per scale (R, C, k, k). Returns score/scale logits (B,h,w)
        and offset (B, 2, h, w) in cells."""
        qn = _l2n(q8)
        h, w = qn.shape[2:]
        vols = []
        for k in kernels:
            kn = _l2n(k) / (k.shape[2] * k.shape[3])
            c = F.conv2d(qn, kn, padding=k.shape[2] // 2)[:, :, :h, :w]
            vols.append(c)
        v = torch.stack(vols, 1)  # (B, S, R, h, w)
        f = self.vol(v).max(dim=2).values
        return {"score": self.score(f)[:, 0], "log2_scale": self.scale(f)[:, 0], "offset": self.offset(f)}


class SelectorHead(nn.Module):
    def __init__(self, channels: int, dim: int = 64):
        super().__init__()
        self.proj = nn.Sequential(nn.Conv2d(channels, dim, 1), nn.InstanceNorm2d(dim), nn.ReLU(),
                                  nn.Conv2d(dim, dim, 3, stride=2, padding=1), nn.ReLU())
        self.vp = nn.Sequential(nn.Linear(3, dim), nn.ReLU(), nn.Linear(dim, dim))
        self.cos_lift = nn.Linear(dim + 1, dim)
        self.attn = nn.MultiheadAttention(dim, 4, batch_first=True)
        self.norm = nn.LayerNorm(dim)
        self.out = nn.Linear(dim, 3)

    def forward(self, q8: torch.Tensor, r8: torch.Tensor, ref_dirs: torch.Tensor) -> dict:
        """q8 (B, C, s, s); r8 (R, C, s, s); ref_dirs (R, 3). Returns logits (B, R) and
        cos/sin (B, R, 2) of the in-plane angle."""
        B, R = q8.shape[0], r8.shape[0]
        qn, rn = _l2n(q8), _l2n(r8)
        prod = qn[:, None] * rn[None]  # (B, R, C, s, s)
        mean_cos = prod.sum(2).mean(dim=(2, 3))  # (B, R)
        f = self.proj(prod.flatten(0, 1)).mean(dim=(2, 3)).view(B, R, -1)
        f = self.cos_lift(torch.cat([f, mean_cos[..., None]], -1)) + self.vp(ref_dirs)[None]
        a, _ = self.attn(f, f, f, need_weights=False)
        f = self.norm(f + a)
        o = self.out(f)
        return {"logit": o[..., 0], "cossin": o[..., 1:3]}


class ViewClassifierHead(nn.Module):
    """Seen-object selector (issue 12's alternative to correlation): the query crop's 1/8 map
    -> conv3x3 stride 2 + BN + ReLU -> FC 256, conditioned on the object (an embedding added
    before the last ReLU); each reference is a viewpoint embedding of its object-frame view
    direction (MLP 3 -> 128 -> 256). Logit = <query, view> / sqrt(256): a cross-entropy over
    the object's reference viewpoints that is smooth over the view sphere, so any reference
    subset can be scored. The in-plane angle's (cos, sin) per reference comes from an MLP on
    [query, view]."""

    def __init__(self, channels: int, n_objects: int, map_px: int = 8, dim: int = 256):
        super().__init__()
        half = (map_px + 1) // 2
        self.enc = nn.Sequential(nn.Conv2d(channels, 128, 3, stride=2, padding=1), nn.BatchNorm2d(128), nn.ReLU(),
                                 nn.Flatten(), nn.Linear(128 * half * half, dim))
        self.obj_embed = nn.Embedding(max(1, n_objects), dim)
        self.vp = nn.Sequential(nn.Linear(3, 128), nn.ReLU(), nn.Linear(128, dim))
        self.ang = nn.Sequential(nn.Linear(2 * dim, 128), nn.ReLU(), nn.Linear(128, 2))
        self.dim = dim

    def forward(self, q8: torch.Tensor, obj_index: torch.Tensor, ref_dirs: torch.Tensor) -> dict:
        """q8 (B, C, s, s); obj_index (B,) long; ref_dirs (R, 3). Returns logits (B, R) and
        cos/sin (B, R, 2) of the in-plane angle."""
        g = torch.relu(self.enc(q8) + self.obj_embed(obj_index))
        e = self.vp(ref_dirs)
        B, R = g.shape[0], e.shape[0]
        logit = g @ e.T / math.sqrt(self.dim)
        pair = torch.cat([g[:, None].expand(B, R, self.dim), e[None].expand(B, R, self.dim)], -1)
        return {"logit": logit, "cossin": self.ang(pair)}


SELECTOR_KINDS = ("correlation", "classifier")


class RGBPoseModel(nn.Module):
    """Backbone + detector + selector; references are set as ``model.refs`` (see
    :func:`build_references`). ``selector`` is ``correlation`` (Gen6D's reference matching)
    or ``classifier`` (:class:`ViewClassifierHead`, seen objects only)."""

    def __init__(self, width: str = "S", attention: str = "none", placement: str = "post",
                 det_px: int = 128, ref_det_px: int = 32, sel_px: int = 64, refiner: bool = False,
                 refiner_refs: int = 4, refine_iters: int = 3, selector: str = "correlation", n_objects: int = 1):
        super().__init__()
        if selector not in SELECTOR_KINDS:
            raise ValueError(f"selector must be one of {SELECTOR_KINDS}, got {selector!r}")
        self.backbone = VGGLite(width, attention, placement)
        self.detector = DetectorHead(len(REF_SCALES_LOG2))
        self.selector_kind = selector
        self.selector = (SelectorHead(self.backbone.channels[2]) if selector == "correlation" else
                         ViewClassifierHead(self.backbone.channels[2], n_objects, map_px=sel_px // 8))
        # built last, so the shared layers above start identical with or without it
        self.det_px, self.ref_det_px, self.sel_px = det_px, ref_det_px, sel_px
        self.refiner: RefinerHead | None = None
        self.refiner_refs, self.refine_iters = refiner_refs, refine_iters
        if refiner:
            self.attach_refiner()
        self.refs: dict[int, dict] = {}  # obj_id -> reference record (numpy + tensors)

    def attach_refiner(self) -> RefinerHead:
        """Add a freshly initialised Refiner-Lite head (from the global torch RNG)."""
        self.refiner = RefinerHead(self.backbone.channels[2], map_px=self.sel_px // 8)
        return self.refiner

    # -- references -------------------------------------------------------------
    def ref_sizes(self) -> list[int]:
        return [max(8, int(round(self.ref_det_px * 2**s / 8)) * 8) for s in REF_SCALES_LOG2]

    def encode_refs(self, obj_id: int, det_idx=None, sel_idx=None) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Detector kernels per scale and selector maps. By default the first ``n_det`` refs
        (detector) and all refs (selector); training passes index subsets (``det_idx`` within
        the first ``n_det``, ``sel_idx`` within all) to encode fewer references per step."""
        rec = self.refs[obj_id]
        imgs = rec["images"].to(self.device())  # (R, 3, sel_px, sel_px) in [0, 1]
        det_imgs = imgs[: rec["n_det"]] if det_idx is None else imgs[torch.as_tensor(det_idx)]
        sel_imgs = imgs if sel_idx is None else imgs[torch.as_tensor(sel_idx)]
        kernels = []
        for s in self.ref_sizes():
            small = F.interpolate(det_imgs, size=(s, s), mode="bilinear", align_corners=False, antialias=True)
            kernels.append(self.backbone(small)[2])
        # the classifier selector never looks at reference images: skip encoding them
        sel = self.backbone(sel_imgs)[2] if self.selector_kind == "correlation" else sel_imgs[:, :0]
        return kernels, sel

    def device(self) -> torch.device:
        return next(self.parameters()).device

    # -- forward helpers ----------------------------------------------------------
    def detect(self, q_img: torch.Tensor, kernels: list[torch.Tensor]) -> dict:
        return self.detector(self.backbone(q_img)[2], kernels)

    def select(self, crop: torch.Tensor, sel_maps: torch.Tensor, ref_dirs: torch.Tensor, obj_id: int | None = None) -> dict:
        """Selector logits over the references and their in-plane (cos, sin); ``obj_id`` is
        needed by the classifier selector (its object embedding)."""
        q8 = self.backbone(crop)[2]
        if self.selector_kind == "correlation":
            return self.selector(q8, sel_maps, ref_dirs)
        index = sorted(self.refs).index(obj_id) if obj_id in self.refs else 0
        return self.selector(q8, torch.full((len(crop),), index, dtype=torch.long, device=q8.device), ref_dirs)


def build_references(frames: list[Frame], objects: dict[int, ObjectInfo], n_sel: int = 32,
                     n_det: int = 16, sel_px: int = 64, min_visib: float = 0.5) -> dict[int, dict]:
    """Per object: ``n_sel`` reference crops chosen by FPS of the view direction (camera
    position in the object frame), with their look-at rotations, distances and crop focals.
    The detector uses the first ``n_det`` (themselves an FPS subset)."""
    out = {}
    for oid, obj in objects.items():
        cands = []
        for fi, f in enumerate(frames):
            for g in f.gts:
                if g["obj_id"] == oid and g["visib_fract"] >= min_visib:
                    cands.append((fi, g))
        if not cands:
            cands = [(fi, g) for fi, f in enumerate(frames) for g in f.gts if g["obj_id"] == oid]
        if not cands:
            continue
        dirs = np.array([view_direction(g["R"], g["t"]) for _, g in cands])
        idx = farthest_point_sampling(dirs, n_sel, 0)
        imgs, R_la, d_r, f_r, vdirs = [], [], [], [], []
        for i in idx:
            fi, g = cands[i]
            f = frames[fi]
            c_cam = g["R"] @ obj.centre_mm + g["t"]
            spec = object_crop(f.K, g["R"], g["t"], obj.centre_mm, obj.diameter_mm, sel_px)
            imgs.append(sample_crop(f.rgb(), spec))
            Rl, d = reference_lookat(f.K, g["R"], c_cam)
            R_la.append(Rl)
            d_r.append(d)
            f_r.append(effective_focal_px(f.K, c_cam) * spec.scale())  # keeps the composition exact
            vdirs.append(dirs[i])
        out[oid] = {"images": torch.stack(imgs), "R_la": np.array(R_la), "d_mm": np.array(d_r),
                    "f_px": np.array(f_r), "dirs": np.array(vdirs), "n_det": min(n_det, len(idx))}
    return out


# ---------------------------------------------------------------------------- losses
def detector_targets(centres_det_px: np.ndarray, log2_scales: np.ndarray, h: int, w: int,
                     stride: int = 8) -> dict:
    """Score (B, h, w) positives within 1.0 cell; offset/scale regression mask within 1.5."""
    cell = (centres_det_px + 0.5) / stride - 0.5  # (B, 2) in (x, y) cells
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    dx = cell[:, 0, None, None] - jj[None]
    dy = cell[:, 1, None, None] - ii[None]
    dist = np.sqrt(dx**2 + dy**2)
    return {"pos": torch.from_numpy(dist <= 1.0), "reg": torch.from_numpy(dist <= 1.5),
            "offset": torch.from_numpy(np.stack([dx, dy], 1).astype(np.float32)),
            "log2_scale": torch.from_numpy(np.broadcast_to(log2_scales[:, None, None], dist.shape).astype(np.float32))}


def detector_loss(out: dict, tgt: dict) -> torch.Tensor:
    pos = tgt["pos"].float()
    neg = 1 - pos
    bce = F.binary_cross_entropy_with_logits(out["score"], pos, reduction="none")
    l_cls = 0.5 * ((bce * pos).sum() / pos.sum().clamp(min=1) + (bce * neg).sum() / neg.sum().clamp(min=1))
    reg = tgt["reg"].float()
    nreg = reg.sum().clamp(min=1)
    l_s = ((out["log2_scale"] - tgt["log2_scale"]) ** 2 * reg).sum() / nreg
    l_o = (((out["offset"] - tgt["offset"]) ** 2).sum(1) * reg).sum() / nreg
    return l_cls + l_s + l_o


SELECTOR_LOSSES = ("ce", "bce")


def selector_loss(out: dict, view_cos: torch.Tensor, nearest: torch.Tensor, angle: torch.Tensor,
                  kind: str = "ce") -> torch.Tensor:
    """View term + L2 on (cos, sin) at the GT-nearest reference. View term ``ce``: softmax
    cross-entropy over the references with the nearest one as the class (issue 12: Gen6D's
    ``bce`` against the per-query min-max normalised view cosine gave the selector no signal
    that singles out one reference, and it stayed at chance)."""
    if kind == "ce":
        l_view = F.cross_entropy(out["logit"], nearest)
    else:
        lo = view_cos.min(1, keepdim=True).values
        hi = view_cos.max(1, keepdim=True).values
        tgt = (view_cos - lo) / (hi - lo).clamp(min=1e-6)
        l_view = F.binary_cross_entropy_with_logits(out["logit"], tgt)
    cs = out["cossin"][torch.arange(len(nearest)), nearest]
    l_ang = ((cs - torch.stack([torch.cos(angle), torch.sin(angle)], 1)) ** 2).sum(1).mean()
    return l_view + l_ang


# ---------------------------------------------------------------------------- inference
@torch.no_grad()
def estimate_rgb(model: RGBPoseModel, frame: Frame, obj: ObjectInfo, cache: dict,
                 timer=None) -> tuple[np.ndarray, np.ndarray, float]:
    """Detect -> select -> compose for one object in one frame. Returns (R, t mm, score).
    ``cache`` holds the encoded references per object (reference maps are cached)."""
    if obj.obj_id not in cache:
        cache[obj.obj_id] = model.encode_refs(obj.obj_id)
    kernels, sel_maps = cache[obj.obj_id]
    rec = model.refs[obj.obj_id]
    img = frame.rgb()
    H, W = img.shape[:2]
    spec = frame_spec(H, W, model.det_px)
    dev = model.device()
    q = sample_crop(img, spec)[None].to(dev)
    det = model.detect(q, kernels)
    p_det, scale_det, peak = decode_detection(torch.sigmoid(det["score"][0]).cpu().numpy(),
                                              det["log2_scale"][0].cpu().numpy(), det["offset"][0].cpu().numpy())
    p_full = spec.from_crop(p_det)[0]
    size_full = scale_det * OBJ_SPAN * model.ref_det_px / spec.scale()
    cspec = CropSpec((float(p_full[0]), float(p_full[1])), size_full / OBJ_SPAN, (model.sel_px, model.sel_px))
    crop = sample_crop(img, cspec)[None].to(dev)
    sel = model.select(crop, sel_maps, torch.from_numpy(rec["dirs"]).float().to(dev), obj.obj_id)
    r = int(torch.argmax(sel["logit"][0]))
    cs = sel["cossin"][0, r].cpu().numpy()
    angle = math.atan2(float(cs[1]), float(cs[0]))
    scale_r2q = size_full / (OBJ_SPAN * model.sel_px)  # reference crops hold the object at 95 %
    R, t = compose_pose(frame.K, p_full, scale_r2q, angle, rec["R_la"][r], rec["d_mm"][r],
                        rec["f_px"][r], obj.centre_mm)
    if model.refiner is not None and model.refine_iters > 0 and np.isfinite(t).all() and t[2] > 0:
        R, t = refine_pose(model, img, frame.K, obj, R, t, model.refine_iters)
    score = float(peak * torch.sigmoid(sel["logit"][0, r]))
    return R, t, score

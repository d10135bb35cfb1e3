"""PVN-Lite: RGB-D keypoint voting in PVN3D's structure, small enough for 2 CPU cores.

Two stages, both in one network (``models.md`` sections 4 and 5.2; issue 12 item 4):

1. **Localiser** (segment first). The whole frame, resized to ``img_px`` wide, goes through the
   RGB backbone (VGGLite; CondenseNet-Lite as an option, below); a 2-conv head on its 1/8 map
   gives per-cell class logits (one class per object + background, trained against the per-cell
   class fractions of the visible masks). An object's anchor is the probability-weighted centroid of its cells, its depth
   the median depth of those cells' pixels.
2. **Per-point pose network on an object crop.** A square crop around the anchor, its side
   ``CROP_CONTEXT`` x the object's apparent diameter at the anchor depth (known from the
   diameter: depth fixes the scale), resampled to ``crop_px``; ``n_points`` valid-depth pixels
   of the crop within one diameter of the anchor point.
   - RGB branch: VGGLite (no attention here: seed 001 puts SimAM in the point branch and on the
     fused features, not in its CondenseNet) 1/4 map + upsampled 1/8 map -> 1x1 conv to 128 d,
     gathered at the points' pixels (bilinear).
   - Point branch (PointNet-style shared MLP with local context): per point (xyz - anchor) / D,
     rgb and the depth normal (PVN3D's 9 inputs) -> 64 -> two local-max layers (each point's
     k nearest neighbours in 3D, ``out_i = BN(max_j U f_j + V f_i)``, i.e. an EdgeConv on
     [f_j - f_i, f_i] with the max taken before the ReLU, which is equivalent and cheap)
     -> 64 -> 128, an attention slot after each layer.
   - Fusion per point: [rgb 128, point 128] -> 256 [+A], max-pooled global 256 concatenated
     -> 256 -> 128 [+A]; heads: segmentation (objects + background), 8 FPS keypoint offsets and
     the centre offset, all in units of the object's diameter D (PVN3D: offset = point - keypoint).
   - Attention slot A in {none, eca, simam} on per-point features (B, C, N) treated as a
     (B, C, N, 1) map: SimAM's statistics run over the N points, ECA's mean too.
3. **Voting and fit.** The object's points (segmentation argmax), votes = point - offset,
   clustered per keypoint by a robust mean (mean-shift from the coordinate-wise median with a
   Gaussian kernel of bandwidth 0.1 D: one start instead of PVN3D's N, so O(N) per step), centre
   first and its inliers filter the keypoint votes, then a Kabsch fit of the 8 keypoints + centre
   with the reflection fix.

Seed 001's options (issue 12 item 4; off by default, the study recipe does not use them):

- ``point_conv="odconv"`` (``TrainConfig.point_conv``): the point branch's per-point convs
  (``point_in`` and both local-max layers' U and V) are :class:`~lightlab.models.odconv.ODConv1d`
  -- K = 4 candidate kernels mixed and modulated per cloud by attentions from the mean over
  its points (kernel, output-filter and input-channel axes; the spatial axis is trivial for a
  1x1 point conv); BN, ReLU and the fusion MLPs are unchanged.
- ``backbone="condensenet"`` (``TrainConfig.rgbd_backbone``): the RGB backbone (localiser and
  crop features) is :class:`~lightlab.models.condensenet.CondenseNetLite` -- dense blocks with
  learned group 1x1 convs (G = 4, condense factor 4) condensed over the first half of training
  (:meth:`PVNLite.condense_step`, called by the training loop), VGGLite's channel counts.

Differences from the paper: PointNet/EdgeConv-style layers instead of PointNet++ (so ODConv's
kernel size is 1, not a neighbourhood kernel), no pretrained weights (everything from scratch),
no group-lasso regulariser and no test-time index-select conversion of CondenseNet (the masked
dense conv computes the same function).

Loss: 2.0 x focal (gamma 2) on the points' classes + 1.0 x L1 keypoint offsets + 1.0 x L1
centre offsets (masked to the crop object's points, / (count + 1e-3)) + 1.0 x the localiser's
cross-entropy.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lightlab.models.attention import make_attention
from lightlab.models.backbone import VGGLite
from lightlab.models.condensenet import CondenseNetLite
from lightlab.models.odconv import ODConv1d
from lightlab.models.geometry import kabsch, offsets_to_votes

POINT_FEATURES = 9  # xyz (normalised), rgb, camera-frame normal
CROP_CONTEXT = 1.5  # crop side / the object's apparent diameter
POINT_RADIUS_D = 1.0  # points farther than this x D from the anchor are not sampled
LOCAL_K = 16  # neighbours of the local-max layers
LOCALISER_STRIDE = 8  # the localiser's cells are the backbone's 1/8 map
POINT_CONVS = ("mlp", "odconv")  # the point branch's per-point convs: static 1x1 or ODConv (seed 001)
RGBD_BACKBONES = ("vgg", "condensenet")  # the RGB backbone: VGGLite or CondenseNet-Lite (seed 001)


def backproject(K: np.ndarray, uv: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) with Z depth (N,) mm -> camera points (N, 3) mm."""
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * depth_mm
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * depth_mm
    return np.stack([x, y, depth_mm], 1)


class PointAttention(nn.Module):
    """An attention slot on per-point features (B, C, N): the module sees a (B, C, N, 1) map,
    so SimAM's mean/variance and ECA's channel means run over the N points."""

    def __init__(self, kind: str, channels: int, init_seed: int):
        super().__init__()
        self.attn = make_attention(kind, channels, init_seed=init_seed)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if isinstance(self.attn, nn.Identity):
            return x
        return self.attn(x.unsqueeze(-1).contiguous()).squeeze(-1)


def knn_indices(xyz: torch.Tensor, k: int) -> torch.Tensor:
    """(B, N, k) indices of each point's k nearest points (itself included); xyz (B, N, 3)."""
    d2 = torch.cdist(xyz, xyz)
    return d2.topk(min(k, xyz.shape[1]), dim=2, largest=False).indices


def make_point_conv(kind: str, cin: int, cout: int, bias: bool = True) -> nn.Module:
    """A per-point 1x1 conv (B, cin, N) -> (B, cout, N): ``mlp`` a static ``nn.Conv1d``,
    ``odconv`` an :class:`~lightlab.models.odconv.ODConv1d` (K = 4 input-dependent kernels)."""
    if kind == "mlp":
        return nn.Conv1d(cin, cout, 1, bias=bias)
    if kind == "odconv":
        return ODConv1d(cin, cout, bias=bias)
    raise ValueError(f"unknown point conv {kind!r}; expected one of {POINT_CONVS}")


class LocalMax(nn.Module):
    """EdgeConv-style local layer: out_i = ReLU(BN(max_{j in kNN(i)} U f_j + V f_i)).
    Equals max_j ReLU(BN(W [f_j - f_i, f_i])) for a positive BN scale, at the cost of two 1x1
    convs and a gather (no (N, k, C) edge tensor through a conv). With ``conv="odconv"`` U and V
    are ODConv1d layers (their kernels depend on the cloud; the equivalence holds per cloud)."""

    def __init__(self, cin: int, cout: int, conv: str = "mlp"):
        super().__init__()
        self.u = make_point_conv(conv, cin, cout, bias=False)
        self.v = make_point_conv(conv, cin, cout)
        self.bn = nn.BatchNorm1d(cout)

    def forward(self, f: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """f (B, C, N), idx (B, N, k) -> (B, cout, N)."""
        u = self.u(f)  # (B, cout, N)
        B, C, N = u.shape
        k = idx.shape[2]
        gathered = torch.gather(u, 2, idx.reshape(B, 1, N * k).expand(B, C, N * k)).view(B, C, N, k)
        return torch.relu(self.bn(gathered.max(dim=3).values + self.v(f)))


def _mlp(cin: int, cout: int, conv: str = "mlp") -> nn.Sequential:
    return nn.Sequential(make_point_conv(conv, cin, cout), nn.BatchNorm1d(cout), nn.ReLU())


class PVNLite(nn.Module):
    """Localiser + per-point RGB-D network; see the module docstring."""

    def __init__(self, n_objects: int, width: str = "S", attention: str = "none",
                 placement: str = "post", n_keypoints: int = 8, img_px: int = 128, n_points: int = 512,
                 crop_px: int = 64, point_conv: str = "mlp", backbone: str = "vgg"):
        super().__init__()
        if point_conv not in POINT_CONVS:
            raise ValueError(f"unknown point conv {point_conv!r}; expected one of {POINT_CONVS}")
        if backbone not in RGBD_BACKBONES:
            raise ValueError(f"unknown RGB-D backbone {backbone!r}; expected one of {RGBD_BACKBONES}")
        # shared layers first, attention last and from its own seeds (attention.ECA), so the
        # three variants start with identical shared weights (for every backbone / point conv)
        self.backbone = VGGLite(width, "none", placement) if backbone == "vgg" else CondenseNetLite(width)
        self.backbone_kind, self.point_conv = backbone, point_conv
        c1, c4, c8 = self.backbone.channels
        self.localiser = nn.Sequential(nn.Conv2d(c8, 64, 3, padding=1), nn.ReLU(), nn.Conv2d(64, n_objects + 1, 1))
        self.rgb_lift = nn.Sequential(nn.Conv2d(c4 + c8, 128, 1), nn.ReLU())
        # seed 001's ODConv sits in the point branch only: the per-point geometry convs; the
        # fusion MLPs stay static
        self.point_in = _mlp(POINT_FEATURES, 64, point_conv)
        self.local1 = LocalMax(64, 64, point_conv)
        self.local2 = LocalMax(64, 128, point_conv)
        self.fuse_local = _mlp(256, 256)
        self.fuse_global = _mlp(256, 256)
        self.fuse_out = nn.Sequential(_mlp(512, 256), _mlp(256, 128))
        self.n_classes = n_objects + 1
        self.n_kp = n_keypoints
        self.seg = nn.Conv1d(128, self.n_classes, 1)
        self.kp = nn.Conv1d(128, 3 * n_keypoints, 1)
        self.ctr = nn.Conv1d(128, 3, 1)
        self.img_px, self.n_points, self.crop_px = img_px, n_points, crop_px
        self.attention = attention
        base = int(torch.initial_seed()) % (2**31)
        slots = {"attn_point_in": 64, "attn_local1": 64, "attn_local2": 128, "attn_fuse_local": 256,
                 "attn_fuse_out": 128}
        for i, (name, ch) in enumerate(slots.items()):
            setattr(self, name, PointAttention(attention, ch, base * 16 + 8 + i))

    def condense_step(self, step: int, total_steps: int) -> None:
        """Training hook, called before every step: CondenseNet-Lite's learned group convs
        reach the condensation stage due at ``step`` of ``total_steps``; a no-op for VGGLite."""
        if isinstance(self.backbone, CondenseNetLite):
            self.backbone.condense_step(step, total_steps)

    def localise(self, frame_rgb: torch.Tensor) -> torch.Tensor:
        """frame_rgb (B, 3, h, w) in [0, 1] -> per-cell class logits (B, n_classes, h/8, w/8)."""
        return self.localiser(self.backbone(frame_rgb)[2])

    def forward(self, rgb: torch.Tensor, uv_norm: torch.Tensor, pts: torch.Tensor) -> dict:
        """rgb (B, 3, crop_px, crop_px) crop in [0, 1]; uv_norm (B, N, 2) the points' crop pixels
        in grid_sample coordinates; pts (B, N, 9): (xyz - anchor) / D, rgb, normal. Returns seg
        logits (B, n_classes, N), keypoint offsets (B, N, n_kp, 3) and centre offsets (B, N, 3),
        in units of D."""
        _, f4, f8 = self.backbone(rgb)
        f8u = F.interpolate(f8, size=f4.shape[2:], mode="bilinear", align_corners=False)
        fmap = self.rgb_lift(torch.cat([f4, f8u], 1))
        frgb = F.grid_sample(fmap, uv_norm[:, :, None, :], mode="bilinear", align_corners=False)[..., 0]
        idx = knn_indices(pts[..., :3], LOCAL_K)
        p = self.attn_point_in(self.point_in(pts.transpose(1, 2)))
        p = self.attn_local1(self.local1(p, idx))
        p = self.attn_local2(self.local2(p, idx))
        local = self.attn_fuse_local(self.fuse_local(torch.cat([frgb, p], 1)))  # (B, 256, N)
        g = self.fuse_global(local).max(dim=2, keepdim=True).values.expand(-1, -1, local.shape[2])
        h = self.attn_fuse_out(self.fuse_out(torch.cat([local, g], 1)))
        B, N = h.shape[0], h.shape[2]
        return {"seg": self.seg(h), "kp": self.kp(h).transpose(1, 2).reshape(B, N, self.n_kp, 3),
                "ctr": self.ctr(h).transpose(1, 2)}


def focal_loss(logits: torch.Tensor, labels: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    logp = F.log_softmax(logits, 1)
    lp = logp.gather(1, labels[:, None]).squeeze(1)
    return (-(1 - lp.exp()) ** gamma * lp).mean()


def pvn_loss(out: dict, labels: torch.Tensor, kp_off: torch.Tensor, ctr_off: torch.Tensor,
             offset_mask: torch.Tensor | None = None) -> torch.Tensor:
    """2.0 focal + 1.0 L1 keypoints + 1.0 L1 centre; the L1 terms are masked to
    ``offset_mask`` (default: every object point) and divided by (count + 1e-3)."""
    m = (labels > 0).float() if offset_mask is None else offset_mask.float()
    cnt = m.sum() + 1e-3
    l_kp = ((out["kp"] - kp_off).abs().sum(-1).mean(-1) * m).sum() / cnt
    l_ct = ((out["ctr"] - ctr_off).abs().sum(-1) * m).sum() / cnt
    return 2.0 * focal_loss(out["seg"], labels) + l_kp + l_ct


def localiser_loss(logits: torch.Tensor, class_fractions: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of per-cell logits (B, C, h, w) against soft targets: the fraction of
    each cell's pixels that belong to each class (B, C, h, w), averaged over cells."""
    return -(class_fractions * F.log_softmax(logits, 1)).sum(1).mean()


def robust_mean(votes: np.ndarray, bandwidth: float, n_iter: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Mode of votes (N, 3): mean-shift from the coordinate-wise median with a Gaussian kernel
    (``bandwidth``, same unit as the votes). Returns (mode (3,), inliers within one bandwidth)."""
    v = np.asarray(votes, np.float64)
    x = np.median(v, 0)
    for _ in range(n_iter):
        w = np.exp(-0.5 * ((v - x) ** 2).sum(1) / bandwidth**2)
        if w.sum() < 1e-12:
            break
        x = (w[:, None] * v).sum(0) / w.sum()
    return x, np.linalg.norm(v - x, axis=1) < bandwidth


def vote_pose(points_mm: np.ndarray, kp_off_mm: np.ndarray, ctr_off_mm: np.ndarray,
              model_kp_mm: np.ndarray, model_ctr_mm: np.ndarray, diameter_mm: float,
              max_iter: int = 10) -> tuple[np.ndarray, np.ndarray, int]:
    """Vote and fit: points (N, 3) of one object, offsets (N, K, 3) and (N, 3), all mm.
    Returns (R, t mm, number of centre inliers)."""
    bw = 0.1 * diameter_mm
    ctr, inl = robust_mean(offsets_to_votes(points_mm, ctr_off_mm), bw, max_iter)
    if inl.sum() < 3:
        inl = np.ones(len(points_mm), bool)
    votes = offsets_to_votes(points_mm[inl], kp_off_mm[inl])  # (M, K, 3)
    kps = [robust_mean(votes[:, k], bw, max_iter)[0] for k in range(votes.shape[1])]
    dst = np.vstack([np.array(kps), ctr[None]])
    src = np.vstack([model_kp_mm, model_ctr_mm[None]])
    R, t = kabsch(src, dst)
    return R, t, int(inl.sum())


def anchor_from_cells(prob: np.ndarray, cls: int) -> tuple[np.ndarray, np.ndarray]:
    """The localiser's anchor of class ``cls``: the probability-weighted centroid (x, y) in
    cells of the cells whose argmax is ``cls`` (the most probable cell when there are none),
    and the boolean cell mask used. prob (C, h, w)."""
    cells = prob.argmax(0) == cls
    if not cells.any():
        cells = np.zeros_like(cells)
        cells[np.unravel_index(int(np.argmax(prob[cls])), cells.shape)] = True
    ii, jj = np.nonzero(cells)
    w = prob[cls][ii, jj]
    if w.sum() <= 0:  # a class the localiser gives no probability anywhere: the cells' plain mean
        w = np.ones_like(w)
    return np.array([(w * jj).sum() / w.sum(), (w * ii).sum() / w.sum()]), cells

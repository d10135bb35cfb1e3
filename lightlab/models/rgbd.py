"""PVN-Lite: RGB-D keypoint voting in PVN3D's structure, small enough for 2 CPU cores.

Differences from PVN3D (``models.md`` sections 4 and 5.2):
- RGB branch: VGGLite (1/4 map + upsampled 1/8 map -> 1x1 conv to 128 d) instead of
  PSPNet/ResNet-34; attention none|eca|simam lives only here.
- Point branch: a shared MLP 9 -> 64 -> 128 on (xyz, rgb, normal) (PointNet; PVN3D's point
  input is the same 9 channels), no PointNet++, no compiled ops. xyz are camera-frame points
  minus the median point, divided by the largest object diameter; normals come from the depth
  map by central differences.
- Input: the whole frame resized to ``img_px`` wide (K adjusted), N valid-depth points with a
  per-image seed (training: half object, half background). Segmentation has one class per
  object plus background, so one network serves every object of the dataset.
- Voting: Gaussian mean-shift with bandwidth 0.1 x diameter (not 0.08 m), centre first, its
  inliers filter the keypoint votes, then a Kabsch fit of 8 FPS keypoints + centre with the
  reflection fix.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lightlab.models.backbone import VGGLite
from lightlab.models.geometry import kabsch, mean_shift, offsets_to_votes


def backproject(K: np.ndarray, uv: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) with Z depth (N,) mm -> camera points (N, 3) mm."""
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * depth_mm
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * depth_mm
    return np.stack([x, y, depth_mm], 1)


POINT_FEATURES = 9  # xyz (normalised), rgb, camera-frame normal


class PVNLite(nn.Module):
    def __init__(self, n_objects: int, width: str = "S", attention: str = "none",
                 placement: str = "post", n_keypoints: int = 8, img_px: int = 128, n_points: int = 512):
        super().__init__()
        self.backbone = VGGLite(width, attention, placement)
        _, c4, c8 = self.backbone.channels
        self.rgb_lift = nn.Conv2d(c4 + c8, 128, 1)
        self.point_mlp = nn.Sequential(nn.Conv1d(POINT_FEATURES, 64, 1), nn.ReLU(), nn.Conv1d(64, 128, 1), nn.ReLU())
        self.glob = nn.Sequential(nn.Conv1d(256, 256, 1), nn.ReLU())
        self.fuse = nn.Sequential(nn.Conv1d(512, 256, 1), nn.ReLU(), nn.Conv1d(256, 128, 1), nn.ReLU())
        self.n_classes = n_objects + 1
        self.n_kp = n_keypoints
        self.seg = nn.Conv1d(128, self.n_classes, 1)
        self.kp = nn.Conv1d(128, 3 * n_keypoints, 1)
        self.ctr = nn.Conv1d(128, 3, 1)
        self.img_px, self.n_points = img_px, n_points

    def forward(self, rgb: torch.Tensor, uv_norm: torch.Tensor, pts: torch.Tensor) -> dict:
        """rgb (B, 3, h, w) in [0, 1]; uv_norm (B, N, 2) point pixels in grid_sample coords;
        pts (B, N, 9) normalised xyz, rgb, normal. Returns seg logits (B, K+1, N), keypoint offsets
        (B, N, n_kp, 3) and centre offsets (B, N, 3), in normalised units."""
        _, f4, f8 = self.backbone(rgb)
        f8u = F.interpolate(f8, size=f4.shape[2:], mode="bilinear", align_corners=False)
        fmap = self.rgb_lift(torch.cat([f4, f8u], 1))
        frgb = F.grid_sample(fmap, uv_norm[:, :, None, :], mode="bilinear", align_corners=False)[..., 0]
        fpt = self.point_mlp(pts.transpose(1, 2))
        local = torch.cat([frgb, fpt], 1)  # (B, 256, N)
        g = self.glob(local).max(dim=2, keepdim=True).values.expand(-1, -1, local.shape[2])
        h = self.fuse(torch.cat([local, g], 1))
        B, N = h.shape[0], h.shape[2]
        return {"seg": self.seg(h), "kp": self.kp(h).transpose(1, 2).reshape(B, N, self.n_kp, 3),
                "ctr": self.ctr(h).transpose(1, 2)}


def focal_loss(logits: torch.Tensor, labels: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    logp = F.log_softmax(logits, 1)
    lp = logp.gather(1, labels[:, None]).squeeze(1)
    return (-(1 - lp.exp()) ** gamma * lp).mean()


def pvn_loss(out: dict, labels: torch.Tensor, kp_off: torch.Tensor, ctr_off: torch.Tensor) -> torch.Tensor:
    """2.0 focal + 1.0 L1 keypoints + 1.0 L1 centre, L1 masked to object points / (count + 1e-3)."""
    m = (labels > 0).float()
    cnt = m.sum() + 1e-3
    l_kp = ((out["kp"] - kp_off).abs().sum(-1).mean(-1) * m).sum() / cnt
    l_ct = ((out["ctr"] - ctr_off).abs().sum(-1) * m).sum() / cnt
    return 2.0 * focal_loss(out["seg"], labels) + l_kp + l_ct


def vote_pose(points_mm: np.ndarray, kp_off_mm: np.ndarray, ctr_off_mm: np.ndarray,
              model_kp_mm: np.ndarray, model_ctr_mm: np.ndarray, diameter_mm: float,
              max_iter: int = 50) -> tuple[np.ndarray, np.ndarray, int]:
    """Vote and fit: points (N, 3) of one object, offsets (N, K, 3) and (N, 3), all mm.
    Returns (R, t mm, number of centre inliers)."""
    bw = 0.1 * diameter_mm
    ctr, inl = mean_shift(offsets_to_votes(points_mm, ctr_off_mm), bw, max_iter)
    if inl.sum() < 3:
        inl = np.ones(len(points_mm), bool)
    votes = offsets_to_votes(points_mm[inl], kp_off_mm[inl])  # (M, K, 3)
    kps = [mean_shift(votes[:, k], bw, max_iter)[0] for k in range(votes.shape[1])]
    dst = np.vstack([np.array(kps), ctr[None]])
    src = np.vstack([model_kp_mm, model_ctr_mm[None]])
    R, t = kabsch(src, dst)
    return R, t, int(inl.sum())

"""Refiner-Lite: Gen6D's third stage (models.md section 5.2), sized for CPUs.

Given a pose estimate, the query is cropped at the estimate (a 64 px crop centred on the
projected object centre, the diameter spanning 95 %), the K nearest references (by the view
direction in the object frame) are rotated in-plane to the estimate, and a small network
reads [query, mean of refs, variance of refs] (3C at 1/8) -> conv3x3 128 (IN, ReLU) -> conv3x3
stride 2 (IN, ReLU) -> FC 2048 -> 256 -> a rotation update (quaternion), a 2D offset of the
centre (in 1/8 cells of the crop) and a log2 scale. Test time applies it ``iters`` times.

Differences from Gen6D, on purpose: no 3D feature volume (a 2D stack of the aligned maps);
the backbone is the model's shared VGGLite, frozen while the refiner trains (Gen6D: its own
frozen VGG); the loss is an 8^3 grid loss on the rotation update plus L2 on offset and scale
(Gen6D: one grid loss on the whole similarity transform).

Pose update, exactly invertible (``refine_targets`` / ``apply_update`` round-trip): with the
object centre X = R c + t, its look-at frame L(X) and the crop-frame rotation L(X) R, an update
(dR, delta, s) gives the centre pixel p' = p + delta (crop px -> frame px), the distance
|X'| = |X| 2^-s along the ray of p', and R' = L(X')^T dR L(X) R.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation
import torch.nn.functional as F
from torch import nn

from lightlab.models.data import CropSpec, object_crop as estimate_crop, sample_crop
from lightlab.models.geometry import inplane_angle, look_at_rotation, pixel_ray, view_direction

CELL_PX = 8.0  # offsets are regressed in 1/8-map cells of the crop


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z), normalised here -> (..., 3, 3) rotations."""
    q = q / q.norm(dim=-1, keepdim=True).clamp(min=1e-8)
    w, x, y, z = q.unbind(-1)
    return torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(q.shape[:-1] + (3, 3))


def refine_targets(K: np.ndarray, R: np.ndarray, t_mm: np.ndarray, R_gt: np.ndarray, t_gt_mm: np.ndarray,
                   centre_mm: np.ndarray, spec: CropSpec) -> tuple[np.ndarray, np.ndarray, float]:
    """The update (dR (3, 3), delta (2,) crop px, log2 scale) that takes the estimate (R, t) to
    the ground truth; ``spec`` is the estimate's crop."""
    X, X_gt = R @ centre_mm + t_mm, R_gt @ centre_mm + t_gt_mm
    dR = (look_at_rotation(X_gt) @ R_gt) @ (look_at_rotation(X) @ R).T
    p, p_gt = (K @ X)[:2] / X[2], (K @ X_gt)[:2] / X_gt[2]
    delta = spec.to_crop(p_gt)[0] - spec.to_crop(p)[0]
    return dR, delta, float(np.log2(np.linalg.norm(X) / np.linalg.norm(X_gt)))


def apply_update(K: np.ndarray, R: np.ndarray, t_mm: np.ndarray, centre_mm: np.ndarray, spec: CropSpec,
                 dR: np.ndarray, delta_crop_px: np.ndarray, log2_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Apply an update (see the module docstring); returns the new (R, t mm)."""
    X = R @ centre_mm + t_mm
    p = (K @ X)[:2] / X[2]
    p_new = spec.from_crop(spec.to_crop(p) + np.asarray(delta_crop_px)[None])[0]
    n = pixel_ray(K, p_new)
    X_new = np.linalg.norm(X) * 2.0 ** (-log2_scale) * n / np.linalg.norm(n)
    R_new = look_at_rotation(X_new).T @ dR @ look_at_rotation(X) @ R
    return R_new, X_new - R_new @ centre_mm


def nearest_references(rec: dict, R: np.ndarray, t_mm: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` references whose object-frame view direction is nearest."""
    return np.argsort(-(rec["dirs"] @ view_direction(R, t_mm)), kind="stable")[:k]


def aligned_references(rec: dict, idx: np.ndarray, R: np.ndarray, t_mm: np.ndarray,
                       centre_mm: np.ndarray) -> torch.Tensor:
    """Reference crops ``idx`` rotated in-plane so that each matches the estimate's crop frame
    (a crop with CropSpec angle a has crop frame rot_z(-a) L R)."""
    X = R @ centre_mm + t_mm
    R_la = look_at_rotation(X) @ R
    imgs = rec["images"][torch.as_tensor(idx)]
    ang = torch.tensor([-inplane_angle(R_la, rec["R_la"][i]) for i in idx], dtype=torch.float32)
    c, s = torch.cos(ang), torch.sin(ang)
    z = torch.zeros_like(c)
    theta = torch.stack([torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1)], 1)
    grid = F.affine_grid(theta, list(imgs.shape), align_corners=False)
    return F.grid_sample(imgs, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class RefinerHead(nn.Module):
    """[query, ref mean, ref variance] maps (3C, 8, 8) -> (quaternion w-first, offset, log2 scale)."""

    def __init__(self, channels: int, hidden: int = 128, map_px: int = 8):
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(3 * channels, hidden, 3, padding=1), nn.InstanceNorm2d(hidden), nn.ReLU(),
                                  nn.Conv2d(hidden, hidden, 3, stride=2, padding=1), nn.InstanceNorm2d(hidden), nn.ReLU())
        side = (map_px + 1) // 2
        self.fc = nn.Sequential(nn.Linear(hidden * side * side, 256), nn.ReLU(), nn.Linear(256, 7))

    def forward(self, q8: torch.Tensor, r8: torch.Tensor) -> dict:
        """q8 (B, C, s, s); r8 (B, K, C, s, s). Returns rotation (B, 3, 3), offset (B, 2) in
        cells and log2 scale (B,); zero network output is the identity update."""
        x = torch.cat([q8, r8.mean(1), r8.var(1, unbiased=False)], 1)
        o = self.fc(self.conv(x).flatten(1))
        quat = o[:, :4] + torch.tensor([1.0, 0.0, 0.0, 0.0], device=o.device)
        return {"R": quat_to_matrix(quat), "offset": o[:, 4:6], "log2_scale": o[:, 6]}


_GRID = torch.stack(torch.meshgrid(*[torch.linspace(-1, 1, 8)] * 3, indexing="ij"), -1).reshape(-1, 3)


def refiner_loss(out: dict, dR_gt: torch.Tensor, offset_gt_cells: torch.Tensor, log2_gt: torch.Tensor) -> torch.Tensor:
    """8^3 grid loss on the rotation update (points in the unit cube) + L2 on offset and scale."""
    g = _GRID.to(dR_gt.device)
    d = torch.einsum("bij,nj->bni", out["R"] - dR_gt, g)
    return (d**2).sum(-1).mean() + ((out["offset"] - offset_gt_cells) ** 2).sum(1).mean() + \
        ((out["log2_scale"] - log2_gt) ** 2).mean()


def perturb_pose(R: np.ndarray, t_mm: np.ndarray, centre_mm: np.ndarray, K: np.ndarray, diameter_mm: float,
                 crop_px: int, rng: np.random.Generator, rot_deg: float = 15.0, log2_scale: float = 0.3,
                 offset_px: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """A training start pose near the GT: rotation up to ``rot_deg`` about a random axis, the
    distance scaled by 2^U(-0.3, 0.3), the centre shifted by N(0, 2 px) at ``crop_px``."""
    spec = estimate_crop(K, R, t_mm, centre_mm, diameter_mm, crop_px)
    axis = rng.normal(size=3)
    dR = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(rng.uniform(0, rot_deg))).as_matrix()
    delta = rng.normal(0, offset_px, 2)
    return apply_update(K, R, t_mm, centre_mm, spec, dR, delta, float(rng.uniform(-log2_scale, log2_scale)))


def refine_inputs(model, img: np.ndarray, K: np.ndarray, rec: dict, R: np.ndarray, t_mm: np.ndarray,
                  centre_mm: np.ndarray, diameter_mm: float) -> tuple[CropSpec, torch.Tensor, torch.Tensor]:
    """The estimate's query crop spec, the crop (3, s, s) and its aligned references (K, 3, s, s)."""
    spec = estimate_crop(K, R, t_mm, centre_mm, diameter_mm, model.sel_px)
    idx = nearest_references(rec, R, t_mm, model.refiner_refs)
    return spec, sample_crop(img, spec), aligned_references(rec, idx, R, t_mm, centre_mm)


@torch.no_grad()
def refine_pose(model, img: np.ndarray, K: np.ndarray, obj, R: np.ndarray, t_mm: np.ndarray,
                iters: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """``iters`` Refiner-Lite updates of (R, t mm) for one object in one (H, W, 3) image."""
    rec = model.refs[obj.obj_id]
    dev = model.device()
    for _ in range(iters):
        spec, crop, refs = refine_inputs(model, img, K, rec, R, t_mm, obj.centre_mm, obj.diameter_mm)
        q8 = model.backbone(crop[None].to(dev))[2]
        r8 = model.backbone(refs.to(dev))[2][None]
        out = model.refiner(q8, r8)
        R, t_mm = apply_update(K, R, t_mm, obj.centre_mm, spec, out["R"][0].double().cpu().numpy(),
                               out["offset"][0].double().cpu().numpy() * CELL_PX, float(out["log2_scale"][0]))
    return R, t_mm

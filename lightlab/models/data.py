"""Frames, objects and crops read from a lightlab/BOP dataset for training and prediction.

Everything is held in memory (lightlab study datasets are small). Images are float32 RGB in
[0, 1]; depth in mm; K in px; poses model -> camera with t in mm. Crops are sampled with
``grid_sample`` (bilinear for colour, nearest for depth and labels) so that scale/shift/
rotation augmentation and look-at-free square crops share one code path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from lightlab.bop.reader import BopDataset
from lightlab.errors import DatasetError
from lightlab.io.atomic import read_png
from lightlab.lighting.photometry import luminance_nit
from lightlab.models.geometry import farthest_point_sampling

OBJ_SPAN = 0.95  # the object's diameter spans 95 % of a crop (Gen6D's look-at crops)


@dataclass
class ObjectInfo:
    obj_id: int
    diameter_mm: float
    centre_mm: np.ndarray  # bbox centre in the model frame
    keypoints_mm: np.ndarray  # (8, 3) FPS on the eval mesh vertices


@dataclass
class Frame:
    split: str
    scene_id: int
    im_id: int
    K: np.ndarray
    gts: list[dict]  # obj_id, R, t (mm), gt_id, visib_fract
    rgb_path: str
    depth_path: str | None
    depth_scale: float
    _rgb: np.ndarray | None = field(default=None, repr=False)
    _depth: np.ndarray | None = field(default=None, repr=False)
    _normals: np.ndarray | None = field(default=None, repr=False)

    def rgb(self) -> np.ndarray:
        """(H, W, 3) float32 in [0, 1]."""
        if self._rgb is None:
            im = read_png(self.rgb_path)
            if im.ndim == 2:
                im = np.repeat(im[..., None], 3, axis=2)
            scale = 65535.0 if im.dtype == np.uint16 else 255.0
            self._rgb = (im[..., :3].astype(np.float32) / scale)
        return self._rgb

    def depth_mm(self) -> np.ndarray:
        if self._depth is None:
            if self.depth_path is None:
                raise DatasetError("depth image is missing", file=self.rgb_path,
                                   expected="a depth PNG beside the RGB", found="none")
            self._depth = read_png(self.depth_path).astype(np.float32) * self.depth_scale
        return self._depth

    def normals(self) -> np.ndarray:
        """(H, W, 3) camera-frame unit surface normals from the depth map (see
        :func:`depth_normals`), cached."""
        if self._normals is None:
            self._normals = depth_normals(self.K, self.depth_mm())
        return self._normals


def depth_normals(K: np.ndarray, depth_mm: np.ndarray, max_jump: float = 0.05) -> np.ndarray:
    """Camera-frame unit normals (H, W, 3) of a Z-depth map (mm) by central differences of the
    back-projected points, oriented towards the camera. Zero where a neighbour has no depth or
    the depth jumps by more than ``max_jump`` x depth (an occlusion edge, not a surface).
    PVN3D feeds such normals to its point branch together with xyz and rgb."""
    H, W = depth_mm.shape
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    z = depth_mm.astype(np.float32)
    P = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], -1)
    Pp = np.pad(P, ((1, 1), (1, 1), (0, 0)), mode="edge")
    zp = np.pad(z, 1, mode="edge")
    du = Pp[1:-1, 2:] - Pp[1:-1, :-2]
    dv = Pp[2:, 1:-1] - Pp[:-2, 1:-1]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    neigh = np.stack([zp[1:-1, 2:], zp[1:-1, :-2], zp[2:, 1:-1], zp[:-2, 1:-1]], -1)
    ok = (z > 0) & (neigh > 0).all(-1) & (np.abs(neigh - z[..., None]).max(-1) <= max_jump * np.maximum(z, 1e-6))
    ok &= norm[..., 0] > 0
    n = np.where(ok[..., None], n / np.maximum(norm, 1e-12), 0.0)
    flip = (n * P).sum(-1) > 0  # towards the camera (the viewing ray is +P)
    n[flip] *= -1
    return n.astype(np.float32)


def load_objects(ds: BopDataset, n_keypoints: int = 8) -> dict[int, ObjectInfo]:
    """Object diameters (BOP: max vertex distance), bbox centres and FPS keypoints."""
    try:
        info = ds.models_info("eval")
        mtype = "eval"
    except DatasetError:
        info, mtype = ds.models_info(None), None
    out = {}
    for oid, rec in sorted(info.items()):
        verts, _ = ds.model_mesh_mm(oid, mtype)
        lo = np.array([rec.get("min_x", verts[:, 0].min()), rec.get("min_y", verts[:, 1].min()),
                       rec.get("min_z", verts[:, 2].min())], np.float64)
        size = np.array([rec.get("size_x", np.ptp(verts[:, 0])), rec.get("size_y", np.ptp(verts[:, 1])),
                         rec.get("size_z", np.ptp(verts[:, 2]))], np.float64)
        centre = lo + size / 2
        # start FPS at the vertex farthest from the centre: deterministic and spread out
        start = int(np.argmax(np.linalg.norm(verts - centre, axis=1)))
        kp = verts[farthest_point_sampling(verts, n_keypoints, start)]
        out[int(oid)] = ObjectInfo(int(oid), float(rec["diameter"]), centre, kp)
    return out


def load_frames(ds: BopDataset, split: str, targets_only: bool = False) -> list[Frame]:
    """Every image of ``split`` with its GT (visib_fract from scene_gt_info when present)."""
    frames = []
    for sid in ds.scene_ids(split):
        cams = ds.scene_camera(split, sid)
        gts = ds.scene_gt(split, sid)
        try:
            infos = ds.scene_gt_info(split, sid)
        except DatasetError:
            infos = {}
        for im_id in sorted(cams):
            lst = []
            for gt_id, g in enumerate(gts.get(im_id, [])):
                vf = 1.0
                if im_id in infos and gt_id < len(infos[im_id]):
                    vf = float(infos[im_id][gt_id].get("visib_fract", 1.0))
                lst.append({"obj_id": g["obj_id"], "R": g["cam_R_m2c"], "t": g["cam_t_m2c"],
                            "gt_id": gt_id, "visib_fract": vf})
            dpath = ds.image_path(split, sid, im_id, "depth")
            frames.append(Frame(split, sid, im_id, cams[im_id]["cam_K"], lst,
                                str(ds.image_path(split, sid, im_id, "rgb")),
                                str(dpath) if dpath.is_file() else None, cams[im_id]["depth_scale"]))
    if not frames:
        raise DatasetError("split has no images", file=str(ds.root / split),
                           expected="at least one image", found="none")
    return frames


def visib_mask(ds: BopDataset, f: Frame, gt_id: int) -> np.ndarray:
    """Visible mask of one GT instance (bool, H x W)."""
    return read_png(ds.mask_path(f.split, f.scene_id, f.im_id, gt_id, True)) > 0


def effective_focal_px(K: np.ndarray, c_cam_mm: np.ndarray) -> float:
    """f' = sqrt(f^2 + |p - c|^2): the focal length along the ray to the projected point p."""
    c = np.asarray(c_cam_mm, np.float64)
    p = (K @ c)[:2] / c[2]
    f = 0.5 * (K[0, 0] + K[1, 1])
    return float(np.sqrt(f**2 + np.sum((p - K[:2, 2]) ** 2)))


def apparent_size_px(K: np.ndarray, c_cam_mm: np.ndarray, diameter_mm: float) -> float:
    """Apparent diameter f' D / |c| of the object's bounding sphere, px (the size that
    Gen6D's composition inverts exactly)."""
    return float(effective_focal_px(K, c_cam_mm) * diameter_mm / np.linalg.norm(c_cam_mm))


def object_crop(K: np.ndarray, R: np.ndarray, t_mm: np.ndarray, centre_mm: np.ndarray, diameter_mm: float,
                crop_px: int) -> CropSpec:
    """Unrotated square ``crop_px`` crop at the projected object centre of the pose (R, t mm),
    the diameter spanning ``OBJ_SPAN`` of it (Gen6D's look-at crops, axis-aligned here)."""
    c_cam = R @ centre_mm + t_mm
    p = (K @ c_cam)[:2] / c_cam[2]
    return CropSpec((float(p[0]), float(p[1])), apparent_size_px(K, c_cam, diameter_mm) / OBJ_SPAN, (crop_px, crop_px))


def colour_gains(rng: np.random.Generator, sigma: float = 0.05) -> np.ndarray:
    """Per-channel gains with luminance-weighted mean 1: colour jitter that leaves the light
    level (luminance) unchanged, as training regime (i) requires."""
    g = np.exp(rng.normal(0.0, sigma, 3))
    return (g / float(luminance_nit(g))).astype(np.float32)


# ---------------------------------------------------------------------------- crops
@dataclass(frozen=True)
class CropSpec:
    """Output pixel u maps to input x = centre + Rot(angle) diag(side_w/2, side_h/2) u_n,
    u_n in [-1, 1] (align_corners=False); side_h = side_w * out_h / out_w."""

    centre_xy: tuple[float, float]
    side_w_px: float
    out_hw: tuple[int, int]
    angle_rad: float = 0.0

    def to_crop(self, xy: np.ndarray) -> np.ndarray:
        """Input px (N, 2) -> crop px."""
        h, w = self.out_hw
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        d = np.atleast_2d(xy) - np.asarray(self.centre_xy)
        r = d @ np.array([[c, -s], [s, c]])  # Rot(-a) applied to row vectors
        side_h = self.side_w_px * h / w
        un = np.stack([r[:, 0] / (self.side_w_px / 2), r[:, 1] / (side_h / 2)], 1)
        return (un + 1) * np.array([w, h]) / 2 - 0.5

    def from_crop(self, uv: np.ndarray) -> np.ndarray:
        """Crop px (N, 2) -> input px (inverse of :meth:`to_crop`)."""
        h, w = self.out_hw
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        side_h = self.side_w_px * h / w
        un = (np.atleast_2d(uv) + 0.5) * 2 / np.array([w, h]) - 1
        d = un * np.array([self.side_w_px / 2, side_h / 2])
        return d @ np.array([[c, s], [-s, c]]) + np.asarray(self.centre_xy)

    def scale(self) -> float:
        """Output px per input px."""
        return self.out_hw[1] / self.side_w_px

    def K_crop(self, K: np.ndarray) -> np.ndarray:
        """Intrinsics of the (unrotated) crop."""
        assert self.angle_rad == 0.0, "a rotated crop has no pinhole K"
        s = self.scale()
        h, w = self.out_hw
        A = np.array([[s, 0, (w - 1) / 2 - s * self.centre_xy[0]],
                      [0, s, (h - 1) / 2 - s * self.centre_xy[1]], [0, 0, 1.0]])
        return A @ K


def sample_crop(img_hwc: np.ndarray, spec: CropSpec, mode: str = "bilinear") -> torch.Tensor:
    """Sample a (C, h, w) crop of an (H, W, C) or (H, W) array; outside -> 0."""
    arr = img_hwc if img_hwc.ndim == 3 else img_hwc[..., None]
    H, W = arr.shape[:2]
    h, w = spec.out_hw
    c, s = np.cos(spec.angle_rad), np.sin(spec.angle_rad)
    sw, sh = spec.side_w_px, spec.side_w_px * h / w
    cx, cy = spec.centre_xy
    theta = torch.tensor([[[sw / W * c, -sh / W * s, (2 * cx + 1) / W - 1],
                           [sw / H * s, sh / H * c, (2 * cy + 1) / H - 1]]], dtype=torch.float32)
    grid = F.affine_grid(theta, (1, arr.shape[2], h, w), align_corners=False)
    src = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32)).permute(2, 0, 1)[None]
    return F.grid_sample(src, grid, mode=mode, padding_mode="zeros", align_corners=False)[0]


def frame_spec(H: int, W: int, out_w: int, rng: np.random.Generator | None = None,
               scale_log2: float = 0.25, shift_frac: float = 0.1, rot_deg: float = 0.0,
               multiple: int = 8) -> CropSpec:
    """The whole frame resized to width ``out_w`` (height a multiple of ``multiple``), with
    optional scale/shift/rotation jitter drawn from ``rng``."""
    out_h = max(multiple, int(round(out_w * H / W / multiple)) * multiple)
    side = float(W)
    cx, cy, a = (W - 1) / 2, (H - 1) / 2, 0.0
    if rng is not None:
        side *= 2.0 ** rng.uniform(-scale_log2, scale_log2)
        cx += rng.uniform(-shift_frac, shift_frac) * W
        cy += rng.uniform(-shift_frac, shift_frac) * H
        a = np.deg2rad(rng.uniform(-rot_deg, rot_deg)) if rot_deg > 0 else 0.0
    return CropSpec((cx, cy), side, (out_h, out_w), a)

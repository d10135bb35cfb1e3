"""One counter and one timer for every variant: parameters, MACs (conv + linear, forward
hooks) plus elementwise attention FLOPs, and median CPU latency per stage at batch 1.

Latency: ``torch.set_num_threads(threads)``, ``warmup`` untimed runs, then the median of
``runs`` (>= 50) timed runs with ``time.perf_counter``; reference features are cached, as at
inference.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from lightlab.models.attention import ECA, SimAM
from lightlab.models.backbone import count_parameters
from lightlab.models.condensenet import LearnedGroupConv
from lightlab.models.geometry import compose_pose
from lightlab.models.rgb import RGBPoseModel
from lightlab.models.odconv import ODConv1d
from lightlab.models.rgbd import POINT_CONVS, POINT_FEATURES, RGBD_BACKBONES, PVNLite, vote_pose

SIMAM_FLOPS_PER_ACT = 8  # models.md: ~8 elementwise FLOPs per activation
ECA_FLOPS_PER_ACT = 2  # one pooled read (add) + one multiply per activation
# RGB-D options a variant may name (its third element): TrainConfig field -> allowed values
RGBD_OPTIONS = {"point_conv": POINT_CONVS, "rgbd_backbone": RGBD_BACKBONES}


class MacCounter:
    """Counts MACs of Conv1d/2d/3d and Linear modules and attention FLOPs during forwards.

    ODConv1d: its Linear layers count themselves, plus :meth:`ODConv1d.macs` (kernel mixture,
    modulation, per-point product). LearnedGroupConv: the connections its mask keeps (the
    condensed cost; the masked dense conv that runs here computes the same function)."""

    def __init__(self, model: nn.Module):
        self.macs = 0
        self.attn_flops = 0
        self.handles = [m.register_forward_hook(self._hook) for m in model.modules()]

    def _hook(self, m, inp, out):
        if isinstance(m, (nn.Conv1d, nn.Conv2d, nn.Conv3d)):
            k = int(np.prod(m.kernel_size))
            self.macs += out.numel() * (m.in_channels // m.groups) * k
        elif isinstance(m, ODConv1d):
            self.macs += m.macs(inp[0])
        elif isinstance(m, LearnedGroupConv):
            self.macs += (out.numel() // m.out_channels) * int(m.mask.sum())
        elif isinstance(m, nn.Linear):
            self.macs += (out.numel() // m.out_features) * m.in_features * m.out_features
        elif isinstance(m, nn.MultiheadAttention):
            x = inp[0]
            L, d = x.shape[-2], x.shape[-1]
            n = x.numel() // (L * d)
            self.macs += n * (4 * L * d * d + 2 * L * L * d)  # q/k/v/out projections + scores
        elif isinstance(m, SimAM):
            self.attn_flops += SIMAM_FLOPS_PER_ACT * out.numel()
        elif isinstance(m, ECA):
            self.attn_flops += ECA_FLOPS_PER_ACT * out.numel()

    def close(self):
        for h in self.handles:
            h.remove()


def _count(model: nn.Module, fn) -> tuple[int, int]:
    c = MacCounter(model)
    with torch.no_grad():
        fn()
    c.close()
    return c.macs, c.attn_flops


def rgb_stages(model: RGBPoseModel, frame_hw: tuple[int, int], n_refs: int = 32, n_det: int = 16,
               seed: int = 0) -> dict:
    """Stage callables at batch 1: detector (query backbone + correlation heads), selector
    (crop backbone + head), composition. References (random content, the shape of real ones)
    are encoded once, as they are cached at inference."""
    model.eval()
    g = torch.Generator().manual_seed(seed)
    model.refs = {1: {"images": torch.rand(n_refs, 3, model.sel_px, model.sel_px, generator=g), "n_det": n_det,
                      "dirs": np.eye(3)[np.arange(n_refs) % 3], "R_la": np.tile(np.eye(3), (n_refs, 1, 1)),
                      "d_mm": np.full(n_refs, 400.0), "f_px": np.full(n_refs, 100.0)}}
    with torch.no_grad():
        kernels, sel_maps = model.encode_refs(1)
    h = max(8, int(round(model.det_px * frame_hw[0] / frame_hw[1] / 8)) * 8)
    q = torch.rand(1, 3, h, model.det_px, generator=g)
    crop = torch.rand(1, 3, model.sel_px, model.sel_px, generator=g)
    dirs = torch.from_numpy(model.refs[1]["dirs"]).float()
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    stages = {"detector": (lambda: model.detect(q, kernels), True),
              "selector": (lambda: model.select(crop, sel_maps, dirs), True),
              "composition": (lambda: compose_pose(K, np.array([300.0, 200.0]), 1.1, 0.3, np.eye(3), 400.0, 100.0), False)}
    if model.refiner is not None:  # refine_iters x (query crop + K aligned references -> backbone -> head)
        refs = torch.rand(model.refiner_refs, 3, model.sel_px, model.sel_px, generator=g)

        def refine():
            for _ in range(model.refine_iters):
                model.refiner(model.backbone(crop)[2], model.backbone(refs)[2][None])
        stages["refiner"] = (refine, True)
    return stages


def rgbd_stages(model: PVNLite, frame_hw: tuple[int, int], seed: int = 0) -> dict:
    """Stage callables at batch 1: the localiser on the whole frame (``img_px`` wide), the
    per-point network on one object crop (``crop_px``, ``n_points``) and voting (robust means
    + Kabsch for one object with a quarter of the points on it)."""
    model.eval()
    g = torch.Generator().manual_seed(seed)
    h = max(8, int(round(model.img_px * frame_hw[0] / frame_hw[1] / 8)) * 8)
    frame = torch.rand(1, 3, h, model.img_px, generator=g)
    crop = torch.rand(1, 3, model.crop_px, model.crop_px, generator=g)
    N = model.n_points
    uvn = torch.rand(1, N, 2, generator=g) * 2 - 1
    pts = torch.rand(1, N, POINT_FEATURES, generator=g)
    rng = np.random.default_rng(seed)
    n_obj = N // 4
    P = rng.normal(0, 20, (n_obj, 3)) + [0, 0, 400]
    kp_model = rng.normal(0, 30, (model.n_kp, 3))
    kp_off = P[:, None] - kp_model[None] - [0, 0, 400] + rng.normal(0, 2, (n_obj, model.n_kp, 3))
    ct_off = P - [0, 0, 400] + rng.normal(0, 2, (n_obj, 3))
    return {"localiser": (lambda: model.localise(frame), True),
            "network": (lambda: model(crop, uvn, pts), True),
            "voting": (lambda: vote_pose(P, kp_off, ct_off, kp_model, np.zeros(3), 100.0), False)}


def variant_key(family: str, attention: str, options: dict | None = None) -> str:
    """Cost-table key of a variant: ``family-attention``, then ``+value`` per RGB-D option given
    (e.g. ``rgbd-none+odconv``), in :data:`RGBD_OPTIONS` order."""
    options = options or {}
    return f"{family}-{attention}" + "".join(f"+{options[k]}" for k in RGBD_OPTIONS if k in options)


def _variant_options(variant: tuple, point_conv: str, rgbd_backbone: str) -> dict:
    """The RGB-D options of a (family, attention[, options]) variant; unknown names or values are
    a ValueError naming the choices."""
    family = variant[0]
    own = dict(variant[2]) if len(variant) > 2 else {}
    for k, v in own.items():
        if k not in RGBD_OPTIONS or v not in RGBD_OPTIONS[k]:
            raise ValueError(f"variant option {k}={v!r}: expected one of "
                             + "; ".join(f"{n} in {c}" for n, c in RGBD_OPTIONS.items()))
        if family != "rgbd":
            raise ValueError(f"variant option {k} applies to the rgbd family, not {family!r}")
    return {"point_conv": own.get("point_conv", point_conv), "rgbd_backbone": own.get("rgbd_backbone", rgbd_backbone),
            "own": own}


@torch.no_grad()
def measure_variants(variants: list[tuple], width: str = "S", frame_hw=(240, 320), runs: int = 50,
                     threads: int = 1, det_px: int = 128, img_px: int = 128, n_points: int = 512,
                     n_objects: int = 1, seed: int = 0, warmup: int = 5, refiner: bool = False,
                     refiner_refs: int = 4, refine_iters: int = 3, crop_px: int = 64, point_conv: str = "mlp",
                     rgbd_backbone: str = "vgg") -> dict:
    """Parameters, MACs and per-stage median latency of every (family, attention) variant.

    A variant may carry a third element, a dict of RGB-D options (``point_conv``,
    ``rgbd_backbone``) overriding the keyword defaults for that variant; it is keyed by
    :func:`variant_key` (``rgbd-none+odconv``). CondenseNet-Lite is measured condensed (every
    learned group conv at its last stage, as after training): MACs count the kept connections,
    latency is that of the masked dense convs (no index-select conversion).

    Timing is interleaved (run i of every variant and stage before run i + 1), so that load
    drift on a shared machine hits all variants alike."""
    torch.set_num_threads(int(threads))
    built = {}
    for variant in variants:
        fam, att = variant[0], variant[1]
        opts = _variant_options(variant, point_conv, rgbd_backbone)
        torch.manual_seed(seed)
        if fam == "rgb":
            m = RGBPoseModel(width, att, det_px=det_px, refiner=refiner, refiner_refs=refiner_refs,
                             refine_iters=refine_iters)
            st = rgb_stages(m, frame_hw, seed=seed)
        else:
            m = PVNLite(n_objects, width, att, img_px=img_px, n_points=n_points, crop_px=crop_px,
                        point_conv=opts["point_conv"], backbone=opts["rgbd_backbone"])
            m.condense_step(1, 1)  # the trained structure: every condensation stage applied
            st = rgbd_stages(m, frame_hw, seed=seed)
        key = (fam, att, variant_key(fam, att, opts["own"]))
        if key in built:
            raise ValueError(f"variant {key[2]} is listed twice")
        built[key] = (m, st)
    times = {(v, s): [] for v, (_, st) in built.items() for s in st}
    for i in range(warmup + runs):
        for v, (_, st) in built.items():
            for s, (fn, _) in st.items():
                t0 = time.perf_counter()
                fn()
                if i >= warmup:
                    times[(v, s)].append(time.perf_counter() - t0)
    out = {}
    for v, (m, st) in built.items():
        res = {"params": count_parameters(m), "stages": {}}
        for s, (fn, is_net) in st.items():
            macs, af = _count(m, fn) if is_net else (0, 0)
            res["stages"][s] = {"macs": macs, "attn_flops": af, "latency_ms": float(np.median(times[(v, s)]) * 1e3)}
        res["macs_total"] = sum(x["macs"] for x in res["stages"].values())
        res["attn_flops_total"] = sum(x["attn_flops"] for x in res["stages"].values())
        res["latency_ms_total"] = sum(x["latency_ms"] for x in res["stages"].values())
        res.update({"family": v[0], "attention": v[1], "width": width, "threads": threads, "runs": runs})
        if v[0] == "rgbd":
            res.update(point_conv=m.point_conv, rgbd_backbone=m.backbone_kind)
        out[v[2]] = res
    return out


def measure_variant(family: str, attention: str, **kw) -> dict:
    """:func:`measure_variants` for one variant (RGB-D options as keywords)."""
    return next(iter(measure_variants([(family, attention)], **kw).values()))

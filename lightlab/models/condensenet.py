"""CondenseNet-Lite: seed 001's RGB backbone (CondenseNet, Huang et al., CVPR 2018) at VGGLite's
interface, an option of PVN-Lite (``TrainConfig.rgbd_backbone = "condensenet"``).

Structure (w = width; channel counts equal VGGLite's, so the heads on top are unchanged):

- stem: conv 3x3 stride 2 (3 -> s), at 1/2 of the input;
- three dense blocks at 1/2, 1/4 and 1/8, joined by 2x2 average pools (CondenseNet's
  transitions have no 1x1 compression conv); block b has ``n_b`` layers of growth rate k_b, with
  the growth rate increasing with depth (CondenseNet's IGR). Each dense layer is
  BN-ReLU-**learned group conv 1x1** (cin -> 4k, G = 4 groups, condense factor C = 4) ->
  BN-ReLU-group conv 3x3 (4k -> k, G groups) -> concatenated to its input;
- outputs: each block's concatenated features through BN-ReLU (like DenseNet's final norm),
  at strides 2 / 4 / 8, with ``channels`` = s + n_1 k_1, + n_2 k_2, + n_3 k_3.

Widths (s; k_1, k_2, k_3; n = 2, 4, 4): XS (8; 4, 4, 8) -> (16, 32, 64), S (16; 8, 8, 16) ->
(32, 64, 128), M (32; 16, 16, 32) -> (64, 128, 256).

Learned group convolution (:class:`LearnedGroupConv`): a dense 1x1 weight (cout, cin) and a 0/1
mask buffer of the same shape, applied in every forward, so masked weights contribute nothing
and receive zero gradient. Output filter o belongs to group o mod G (CondenseNet's interleaving:
the following 3x3 group conv's contiguous channel chunks then see every group, which is the
shuffle CondenseNet needs). Condensation runs over the first half of training: at stage s of
C - 1 (reached at step s * steps / (2 (C - 1))) every group drops the cin / C of its remaining
input channels with the smallest L1 norm summed over the group's filters (ties: lower channel
index dropped first), so after the last stage each group reads exactly cin / C inputs.

Differences from the paper, stated: no group-lasso regulariser during the condensing stages,
no pretrained weights (trained from scratch like VGGLite), and no test-time conversion to an
index-select + group conv: the masked dense 1x1 conv computes the same function, so latency is
that of the dense conv; the cost table counts the condensed MACs (mask non-zeros).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from lightlab.models.backbone import IMAGENET_MEAN, IMAGENET_STD

LGC_GROUPS = 4  # G: filter groups of the learned 1x1 conv and groups of the 3x3 conv
CONDENSE_FACTOR = 4  # C: each group keeps cin / C input channels after condensation
BOTTLENECK = 4  # the 1x1 conv widens to BOTTLENECK x growth rate
# width -> (stem channels, growth rate per block, layers per block)
CONDENSE_WIDTHS = {"XS": (8, (4, 4, 8), (2, 4, 4)), "S": (16, (8, 8, 16), (2, 4, 4)),
                   "M": (32, (16, 16, 32), (2, 4, 4))}


def condense_stage(step: int, total_steps: int, condense_factor: int = CONDENSE_FACTOR) -> int:
    """Condensation stage (0 .. C - 1) due at training ``step`` of ``total_steps``: stage s from
    step s * total_steps / (2 (C - 1)) on, so every stage is reached in the first half."""
    if total_steps < 1:
        raise ValueError(f"total_steps must be >= 1, got {total_steps}")
    last = condense_factor - 1
    return min(last, (2 * last * int(step)) // int(total_steps))


class LearnedGroupConv(nn.Module):
    """1x1 conv (B, cin, H, W) -> (B, cout, H, W) whose G filter groups learn which cin / C
    input channels they read (see the module docstring). Buffers: ``mask`` (cout, cin) float
    0/1 and ``stage`` (the condensation stages applied), both saved in checkpoints."""

    def __init__(self, cin: int, cout: int, groups: int = LGC_GROUPS, condense_factor: int = CONDENSE_FACTOR):
        super().__init__()
        if cin % condense_factor or cout % groups:
            raise ValueError(f"LearnedGroupConv needs cin % C == 0 and cout % G == 0, got cin {cin}, cout {cout}, "
                             f"G {groups}, C {condense_factor}")
        self.in_channels, self.out_channels = int(cin), int(cout)
        self.groups, self.condense_factor = int(groups), int(condense_factor)
        self.weight = nn.Parameter(torch.empty(cout, cin))
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))  # nn.Conv2d's default
        self.register_buffer("mask", torch.ones(cout, cin))
        self.register_buffer("stage", torch.zeros((), dtype=torch.long))

    def masked_weight(self) -> torch.Tensor:
        """The weight actually applied (cout, cin): zero where the mask dropped a connection."""
        return self.weight * self.mask

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.conv2d(x, self.masked_weight()[:, :, None, None])

    def kept_inputs(self) -> list[torch.Tensor]:
        """Per filter group g (filters g, g + G, ...): the sorted input channels it still reads."""
        return [torch.nonzero(self.mask[g], as_tuple=False).flatten() for g in range(self.groups)]

    @torch.no_grad()
    def condense_to(self, stage: int) -> None:
        """Apply the condensation stages up to ``stage`` (0 .. C - 1) not applied yet; each
        drops cin / C more input channels per group (smallest L1 norm of the masked weights)."""
        stage = min(int(stage), self.condense_factor - 1)
        drop = self.in_channels // self.condense_factor
        while int(self.stage) < stage:
            w = self.masked_weight().abs()
            for g in range(self.groups):
                rows = slice(g, None, self.groups)
                norms = w[rows].sum(0).double()
                norms[self.mask[g] == 0] = math.inf  # already dropped: not candidates again
                order = torch.sort(norms, stable=True).indices  # stable: ties drop the lower index first
                self.mask[rows, order[:drop]] = 0.0
            self.weight.mul_(self.mask)  # the parameter itself is zeroed too, not only its use
            self.stage += 1


class DenseLayer(nn.Module):
    """BN-ReLU-LGC 1x1 (cin -> 4k) -> BN-ReLU-group conv 3x3 (4k -> k); returns [x, new] (cin + k)."""

    def __init__(self, cin: int, growth: int):
        super().__init__()
        mid = BOTTLENECK * growth
        self.bn1 = nn.BatchNorm2d(cin)
        self.conv1 = LearnedGroupConv(cin, mid)
        self.bn2 = nn.BatchNorm2d(mid)
        self.conv2 = nn.Conv2d(mid, growth, 3, padding=1, groups=LGC_GROUPS, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv1(torch.relu(self.bn1(x)))
        y = self.conv2(torch.relu(self.bn2(y)))
        return torch.cat([x, y], 1)


class CondenseNetLite(nn.Module):
    """Returns ``(f2, f4, f8)`` feature maps (strides 2, 4, 8) with ``self.channels`` equal to
    VGGLite's at the same width. Input: RGB in [0, 1] (ImageNet normalisation inside)."""

    def __init__(self, width: str = "S"):
        super().__init__()
        if width not in CONDENSE_WIDTHS:
            raise ValueError(f"width must be one of {sorted(CONDENSE_WIDTHS)}, got {width!r}")
        stem, growths, layers = CONDENSE_WIDTHS[width]
        self.width = width
        self.stem = nn.Conv2d(3, stem, 3, stride=2, padding=1, bias=False)
        c = stem
        blocks, taps, channels = [], [], []
        for growth, n in zip(growths, layers):
            block = []
            for _ in range(n):
                block.append(DenseLayer(c, growth))
                c += growth
            blocks.append(nn.Sequential(*block))
            taps.append(nn.Sequential(nn.BatchNorm2d(c), nn.ReLU()))
            channels.append(c)
        self.blocks, self.taps = nn.ModuleList(blocks), nn.ModuleList(taps)
        self.channels = tuple(channels)
        self.pool = nn.AvgPool2d(2)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def learned_group_convs(self) -> list[LearnedGroupConv]:
        return [m for m in self.modules() if isinstance(m, LearnedGroupConv)]

    def condense_step(self, step: int, total_steps: int) -> None:
        """Bring every learned group conv to the condensation stage due at ``step``."""
        stage = condense_stage(step, total_steps)
        for m in self.learned_group_convs():
            m.condense_to(stage)

    def forward(self, rgb01: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.stem((rgb01 - self.mean) / self.std)
        outs = []
        for i, (block, tap) in enumerate(zip(self.blocks, self.taps)):
            if i > 0:
                x = self.pool(x)
            x = block(x)
            outs.append(tap(x))
        return outs[0], outs[1], outs[2]

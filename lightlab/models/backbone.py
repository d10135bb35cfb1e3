"""VGGLite: VGG11 stages 1-3 (stride 8) with an attention slot after every conv.

Layers (w = width multiplier): conv(3->64w)[+A], pool, conv(64w->128w)[+A], pool,
conv(128w->256w)[+A], conv(256w->256w)[+A], pool. Each conv is 3x3 (bias, as VGG11-BN) + BN +
ReLU. Outputs are the maps after the three pools: 1/2, 1/4 and 1/8 of the input.

Placement ``post`` puts A after the ReLU (default); ``pre-bn`` puts it between conv and BN
(SimAM's official spot). BN stays BN for every variant (models.md 5.1).

Input: RGB in [0, 1]; ImageNet mean/std normalisation happens inside :meth:`forward`.
"""

from __future__ import annotations

import torch
from torch import nn

from lightlab.models.attention import make_attention

WIDTHS = {"XS": (16, 32, 64), "S": (32, 64, 128), "M": (64, 128, 256)}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ConvUnit(nn.Module):
    def __init__(self, cin: int, cout: int, attention: str, placement: str, eca_seed: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, padding=1, bias=True)
        self.bn = nn.BatchNorm2d(cout)
        self.placement = placement
        self.cout = cout
        self.attn: nn.Module = nn.Identity()
        self._attention = attention
        self._eca_seed = eca_seed

    def build_attention(self) -> None:
        self.attn = make_attention(self._attention, self.cout, init_seed=self._eca_seed)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        if self.placement == "pre-bn":
            return torch.relu(self.bn(self.attn(x)))
        return self.attn(torch.relu(self.bn(x)))


class VGGLite(nn.Module):
    """Returns ``(f2, f4, f8)`` feature maps with ``self.channels`` = (64w, 128w, 256w)."""

    def __init__(self, width: str = "S", attention: str = "none", placement: str = "post"):
        super().__init__()
        if width not in WIDTHS:
            raise ValueError(f"width must be one of {sorted(WIDTHS)}, got {width!r}")
        if placement not in ("post", "pre-bn"):
            raise ValueError(f"placement must be 'post' or 'pre-bn', got {placement!r}")
        c1, c2, c3 = WIDTHS[width]
        self.channels = (c1, c2, c3)
        self.width, self.attention, self.placement = width, attention, placement
        base = int(torch.initial_seed()) % (2**31)
        # All shared conv/BN layers are created first; attention afterwards and without
        # touching the global RNG (see attention.ECA), so variants share initial weights.
        self.u1 = ConvUnit(3, c1, attention, placement, base * 16 + 1)
        self.u2 = ConvUnit(c1, c2, attention, placement, base * 16 + 2)
        self.u3 = ConvUnit(c2, c3, attention, placement, base * 16 + 3)
        self.u4 = ConvUnit(c3, c3, attention, placement, base * 16 + 4)
        for u in (self.u1, self.u2, self.u3, self.u4):
            u.build_attention()
        self.pool = nn.MaxPool2d(2)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, rgb01: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = (rgb01 - self.mean) / self.std
        f2 = self.pool(self.u1(x))
        f4 = self.pool(self.u2(f2))
        f8 = self.pool(self.u4(self.u3(f4)))
        return f2, f4, f8


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)

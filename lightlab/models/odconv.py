"""ODConv for per-point features: omni-dimensional dynamic convolution (Li, Zhou, Yao, ICLR 2022)
as a 1x1 convolution over the N points of a cloud, seed 001's point-branch convolution.

ODConv replaces a static kernel W by a per-sample mixture of K candidate kernels W_1..W_K,
modulated along every axis of the kernel space; for a 1x1 kernel (cout, cin):

    W_eff(x)[o, i] = a_f(x)[o] * a_c(x)[i] * sum_k a_k(x)[k] * W_k[o, i]

with four attentions computed from one squeeze of the input: a global mean over the points
(ODConv's global average pool) -> FC (cin -> hidden, ``hidden = max(cin * reduction, 16)``) -> ReLU
-> four heads:

- kernel attention a_k: softmax over the K candidates of logits / ``temperature``;
- output-filter attention a_f: sigmoid, one value per output channel (cout);
- input-channel attention a_c: sigmoid, one value per input channel (cin);
- spatial attention a_s: one value per kernel position. A 1x1 point convolution has a single
  position, where a sigmoid gate would only rescale what a_f already scales, so this axis is
  trivial here and is not built (``models.md``: kernel size 1 instead of PointNet++'s ball
  neighbourhoods).

Differences from the official ODConv code, on purpose: no BatchNorm in the attention branch
(training batches here can be of 1 or 2 crops, where batch statistics of a (B, hidden) vector are
noise), a fixed temperature (the official code exposes an annealing hook that its ImageNet
recipes do not need), and each candidate kernel is initialised like ``nn.Conv1d``'s default so
that the static and dynamic point branches start at comparable scales.

All weights come from the global torch RNG in construction order, like every other shared layer.
"""

from __future__ import annotations

import math

import torch
from torch import nn

ODCONV_KERNELS = 4  # K candidate kernels (ODConv's ablation: K = 4 is its best trade-off)
ODCONV_REDUCTION = 0.25  # attention hidden width / cin
ODCONV_MIN_HIDDEN = 16


class ODConv1d(nn.Module):
    """Omni-dimensional dynamic 1x1 convolution over points: (B, cin, N) -> (B, cout, N).

    Parameters: K kernels (K, cout, cin), an optional static bias (cout,), the squeeze FC
    (cin -> hidden, with bias) and three heads (hidden -> K, cout, cin; with biases)."""

    def __init__(self, cin: int, cout: int, bias: bool = True, kernels: int = ODCONV_KERNELS,
                 reduction: float = ODCONV_REDUCTION, min_hidden: int = ODCONV_MIN_HIDDEN, temperature: float = 1.0):
        super().__init__()
        if kernels < 1 or temperature <= 0:
            raise ValueError(f"ODConv1d needs kernels >= 1 and temperature > 0, got {kernels}, {temperature}")
        self.in_channels, self.out_channels, self.kernels = int(cin), int(cout), int(kernels)
        self.temperature = float(temperature)
        self.weight = nn.Parameter(torch.empty(kernels, cout, cin))
        bound = 1.0 / math.sqrt(cin)  # nn.Conv1d's default bound (kaiming_uniform a=sqrt(5), fan_in = cin)
        with torch.no_grad():
            for k in range(kernels):
                nn.init.kaiming_uniform_(self.weight[k], a=math.sqrt(5))
        self.bias = nn.Parameter(torch.empty(cout).uniform_(-bound, bound)) if bias else None
        hidden = max(int(cin * reduction), int(min_hidden))
        self.squeeze = nn.Linear(cin, hidden)
        self.kernel_head = nn.Linear(hidden, kernels)
        self.filter_head = nn.Linear(hidden, cout)
        self.channel_head = nn.Linear(hidden, cin)

    def attentions(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (B, cin, N) -> kernel (B, K) summing to 1, filter (B, cout) and channel (B, cin)
        attentions in (0, 1), all from the mean over the N points."""
        h = torch.relu(self.squeeze(x.mean(dim=2)))
        kernel = torch.softmax(self.kernel_head(h) / self.temperature, dim=1)
        return kernel, torch.sigmoid(self.filter_head(h)), torch.sigmoid(self.channel_head(h))

    def effective_kernel(self, x: torch.Tensor) -> torch.Tensor:
        """The per-sample kernel W_eff(x) (B, cout, cin) this input is convolved with."""
        kernel, filt, chan = self.attentions(x)
        mixed = torch.einsum("bk,koi->boi", kernel, self.weight)
        return mixed * filt[:, :, None] * chan[:, None, :]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.bmm(self.effective_kernel(x), x)  # (B, cout, N)
        return y if self.bias is None else y + self.bias[None, :, None]

    def macs(self, x: torch.Tensor) -> int:
        """Multiply-accumulates of one forward on x (B, cin, N) outside the nn.Linear layers
        (which the MAC counter sees on their own): the kernel mixture (K per kernel entry), the
        two modulations and the per-point product."""
        B, cin, N = x.shape
        entries = self.out_channels * cin
        return B * (self.kernels * entries + 2 * entries + N * entries)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernels={self.kernels}, "
                f"temperature={self.temperature}, bias={self.bias is not None}")

"""Attention modules compared by lightlab: ECA (channel) and SimAM (parameter-free).

Definitions follow ``models.md`` sections 2 and 3 exactly:

- ECA: y_c = mean_{H,W} x_c; z = Conv1d(1, 1, k, no bias, zero padding (k-1)/2) over the
  channel axis; out = x * sigmoid(z). k from C by the implementation rule
  t = int(|(log2 C + b) / gamma|), k = t if t is odd else t + 1 (gamma 2, b 1).
- SimAM: per sample and channel, n = HW - 1, mu = mean(x), d = (x - mu)^2,
  v = sum(d) / n, E_inv = d / (4 (v + lambda)) + 0.5, out = x * sigmoid(E_inv); lambda 1e-4.

Both keep the statistics (mean, std) of their last gate in ``last_gate_stats`` so that the
caller can log them per light level.

Initialisation parity: ECA's Conv1d is initialised from its *own* generator (seeded from
``torch.initial_seed()`` and the module index) and the global RNG state is restored after
construction, so a model with ECA consumes exactly the same global random numbers as the
baseline and every shared layer starts identical.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lightlab.models.kernels import simam_forward

ATTENTION_KINDS = ("none", "eca", "simam")


def eca_kernel_size(channels: int, gamma: float = 2.0, b: float = 1.0) -> int:
    """ECA kernel size from the channel count by the official int/+1 rule (odd, >= 1)."""
    if channels < 1:
        raise ValueError(f"channels must be >= 1, got {channels}")
    t = int(abs((math.log2(channels) + b) / gamma))
    k = t if t % 2 == 1 else t + 1
    return max(k, 1)


_RECORDING = {"on": False}


class recording_gates:
    """Context manager: while active, ECA/SimAM modules keep the mean/std of their last
    gate. Off by default, because for SimAM (a full-size gate) the two extra reductions
    cost as much as the attention itself and would distort latency and training time."""

    def __enter__(self):
        self._prev = _RECORDING["on"]
        _RECORDING["on"] = True
        return self

    def __exit__(self, *exc):
        _RECORDING["on"] = self._prev
        return False


class _GateStats:
    """Mixin: remember mean/std of the most recent gate (detached floats) while
    :class:`recording_gates` is active."""

    last_gate_stats: dict | None = None

    def _record(self, gate: torch.Tensor) -> None:
        if not _RECORDING["on"]:
            return
        with torch.no_grad():
            g = gate.detach().float()
            self.last_gate_stats = {"mean": float(g.mean()), "std": float(g.std(unbiased=False))}


class ECA(nn.Module, _GateStats):
    """Efficient channel attention. Parameters: exactly ``k`` (one shared Conv1d, no bias)."""

    def __init__(self, channels: int, k: int | None = None, *, init_seed: int | None = None):
        super().__init__()
        self.channels = int(channels)
        self.k = int(k) if k is not None else eca_kernel_size(channels)
        if self.k < 1 or self.k % 2 == 0:
            raise ValueError(f"ECA kernel size must be odd and >= 1, got {self.k}")
        state = torch.get_rng_state()
        self.conv = nn.Conv1d(1, 1, self.k, padding=(self.k - 1) // 2, bias=False)
        torch.set_rng_state(state)  # construction must not shift the shared RNG stream
        gen = torch.Generator().manual_seed(int(init_seed if init_seed is not None else 0))
        bound = 1.0 / math.sqrt(self.k)  # PyTorch's default Conv1d bound (kaiming a=sqrt(5))
        with torch.no_grad():
            self.conv.weight.copy_(torch.empty_like(self.conv.weight).uniform_(-bound, bound, generator=gen))
        self.last_gate_stats = None

    def gate(self, x: torch.Tensor) -> torch.Tensor:
        """The (B, C, 1, 1) gate sigmoid(conv1d(channel means))."""
        y = x.mean(dim=(2, 3))  # (B, C)
        z = self.conv(y.unsqueeze(1)).squeeze(1)  # (B, C)
        return torch.sigmoid(z)[:, :, None, None]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = self.gate(x)
        self._record(g)
        return x * g


class SimAM(nn.Module, _GateStats):
    """Parameter-free energy attention (lambda default 1e-4; n = HW - 1)."""

    def __init__(self, channels: int | None = None, lam: float = 1e-4):
        super().__init__()
        self.lam = float(lam)
        self.last_gate_stats = None

    def gate(self, x: torch.Tensor) -> torch.Tensor:
        """sigmoid(E_inv), same shape as x."""
        n = x.shape[2] * x.shape[3] - 1
        mu = x.mean(dim=(2, 3), keepdim=True)
        d = (x - mu).square()
        v = d.sum(dim=(2, 3), keepdim=True) / max(n, 1)
        # multiply by a per-channel reciprocal instead of dividing the full-size tensor
        e_inv = d * (0.25 / (v + self.lam)) + 0.5
        return torch.sigmoid(e_inv)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not torch.is_grad_enabled():
            recording = _RECORDING["on"]
            fused = simam_forward(x, self.lam, gate_stats=recording)
            if fused is not None:
                if recording:
                    fused, self.last_gate_stats = fused
                return fused
            if not recording:
                return self._forward_inplace(x)
        g = self.gate(x)
        self._record(g)
        return x * g

    def _forward_inplace(self, x: torch.Tensor) -> torch.Tensor:
        """The same formula with one temporary, for inference (no autograd graph to keep):
        SimAM is memory-bound on CPU, so passes over the activation are what it costs."""
        n = x.shape[2] * x.shape[3] - 1
        g = x - x.mean(dim=(2, 3), keepdim=True)
        g.square_()
        scale = 0.25 / (g.sum(dim=(2, 3), keepdim=True) / max(n, 1) + self.lam)
        return g.mul_(scale).add_(0.5).sigmoid_().mul_(x)


def make_attention(kind: str, channels: int, **kw) -> nn.Module:
    """``none`` -> Identity, ``eca`` -> :class:`ECA` (kw: k, init_seed), ``simam`` ->
    :class:`SimAM` (kw: lam)."""
    if kind == "none":
        return nn.Identity()
    if kind == "eca":
        return ECA(channels, k=kw.get("k"), init_seed=kw.get("init_seed"))
    if kind == "simam":
        return SimAM(channels, lam=kw.get("lam", 1e-4))
    raise ValueError(f"unknown attention kind {kind!r}; expected one of {ATTENTION_KINDS}")


def gate_stats(model: nn.Module) -> list[dict]:
    """Last gate statistics of every ECA/SimAM module in ``model`` (module order)."""
    out = []
    for name, m in model.named_modules():
        if isinstance(m, (ECA, SimAM)) and m.last_gate_stats is not None:
            out.append({"module": name, "kind": type(m).__name__.lower(), **m.last_gate_stats})
    return out

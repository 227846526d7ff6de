"""Causal dilated CNN encoder of T-Loss / TS-Rep (REFERENCE.md §1), exact on padded batches.

Inputs are right-zero-padded batches x (B, T, C) with lengths (B,). Convolutions are causal
(left padding only), so outputs at valid steps never see the padding, and the global max pool
runs over valid steps only: a series' representation inside a padded batch equals its
representation alone. A convolution whose dilation reaches past the padded length T sees
only padding through every tap but the newest, so it is computed exactly as a 1x1 convolution
with the newest tap's weights.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.nn.utils.parametrizations import weight_norm


class CausalConv1d(nn.Module):
    """Weight-normalised causal Conv1d on (B, C_in, T) -> (B, C_out, T)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__()
        self.conv = weight_norm(nn.Conv1d(in_channels, out_channels, kernel_size, dilation=dilation))
        self.kernel_size = kernel_size
        self.dilation = dilation

    def forward(self, x: Tensor) -> Tensor:
        reach = (self.kernel_size - 1) * self.dilation
        weight = self.conv.weight  # (C_out, C_in, k), recomputed from the weight-norm parameters
        if self.dilation >= x.shape[-1]:
            # Every tap but the newest reads left padding: exactly a 1x1 convolution.
            return F.conv1d(x, weight[:, :, -1:], self.conv.bias)
        return F.conv1d(F.pad(x, (reach, 0)), weight, self.conv.bias, dilation=self.dilation)


class CausalBlock(nn.Module):
    """Two causal convs with LeakyReLU, plus a residual (1x1 conv when channels change)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int,
                 negative_slope: float):
        super().__init__()
        self.conv1 = CausalConv1d(in_channels, out_channels, kernel_size, dilation)
        self.conv2 = CausalConv1d(out_channels, out_channels, kernel_size, dilation)
        self.negative_slope = negative_slope
        self.residual = (nn.Conv1d(in_channels, out_channels, 1)
                         if in_channels != out_channels else nn.Identity())

    def forward(self, x: Tensor) -> Tensor:
        h = F.leaky_relu(self.conv1(x), self.negative_slope)
        h = F.leaky_relu(self.conv2(h), self.negative_slope)
        return h + self.residual(x)


def masked_max_pool(h: Tensor, lengths: Tensor) -> Tensor:
    """Max over valid steps: h (B, C, T), lengths (B,) -> (B, C)."""
    steps = torch.arange(h.shape[-1], device=h.device)
    pad = steps[None, :] >= lengths[:, None]  # (B, T)
    return h.masked_fill(pad[:, None, :], float("-inf")).amax(dim=-1)


class CausalCNNEncoder(nn.Module):
    """T-Loss encoder: depth causal blocks (dilations 1..2^(depth-1)), one block to
    `reduced_size` at dilation 2^depth, max pool over valid steps, Linear to `out_dim`.

    forward: x (B, T, C) right-zero-padded, lengths (B,) -> (B, out_dim).
    """

    def __init__(self, in_channels: int, channels: int, depth: int, reduced_size: int,
                 out_dim: int, kernel_size: int, negative_slope: float):
        super().__init__()
        blocks = []
        for i in range(depth):
            blocks.append(CausalBlock(in_channels if i == 0 else channels, channels,
                                      kernel_size, 2**i, negative_slope))
        blocks.append(CausalBlock(channels if depth else in_channels, reduced_size,
                                  kernel_size, 2**depth, negative_slope))
        self.network = nn.Sequential(*blocks)
        self.linear = nn.Linear(reduced_size, out_dim)
        self.in_channels = in_channels
        self.out_dim = out_dim

    def features(self, x: Tensor) -> Tensor:
        """Per-step features: x (B, T, C) -> (B, reduced_size, T)."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"encoder expects input (B, T, {self.in_channels}); got {tuple(x.shape)}"
            )
        # The encoder's own dtype (float64 under trainer.precision=64-true); no copy otherwise.
        return self.network(x.transpose(1, 2).to(self.linear.weight.dtype))

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        return self.linear(masked_max_pool(self.features(x), lengths))

    def per_timestep(self, x: Tensor) -> Tensor:
        """Representation of every prefix: x (B, T, C) -> (B, T, out_dim).

        Step t holds the representation of the series cut at t (running max, causal).
        """
        h = torch.cummax(self.features(x), dim=-1).values
        return self.linear(h.transpose(1, 2))

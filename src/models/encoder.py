"""Causal dilated CNN encoder of T-Loss / TS-Rep (REFERENCE.md §1), exact on padded batches.

Inputs are right-zero-padded batches x (B, T, C) with lengths (B,). Convolutions are causal
(left padding only), so outputs at valid steps never see the padding, and the global max pool
runs over valid steps only: a series' representation inside a padded batch equals its
representation alone. A convolution whose dilation reaches past the padded length T sees
only padding through every tap but the newest, so it is computed exactly as a 1x1 convolution
with the newest tap's weights; more generally, the taps that reach before the start at every
step (`live_taps`) are dropped, which changes no value and saves their FLOPs.

Layout: inside `features` the activations are (B, C, 1, T) tensors in channels-last memory
(B, T, C), the input's own layout, and every convolution is a (1, k) conv2d on them. The
values are those of conv1d on (B, C, T); on CPU oneDNN's channels-last kernels run the
convolution forward + backward 1.3-1.7x faster than its conv1d ones (docs/performance.md).
The modules also accept plain (B, C, T) tensors (conv1d), which export.py uses.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.nn.utils.parametrizations import weight_norm


def conv_any(x: Tensor, weight: Tensor, bias: Tensor | None, dilation: int = 1,
             padding: int = 0) -> Tensor:
    """conv1d of x (B, C_in, T) with weight (C_out, C_in, k), or the same as a (1, k) conv2d
    when x is (B, C_in, 1, T) -> (B, C_out, [1,] T). `padding`: zeros on both sides of T."""
    if x.ndim == 4:
        return F.conv2d(x, weight.unsqueeze(2), bias, padding=(0, padding),
                        dilation=(1, dilation))
    return F.conv1d(x, weight, bias, padding=padding, dilation=dilation)


def live_taps(kernel_size: int, dilation: int, length: int) -> int:
    """How many of a causal convolution's taps can read a valid step of a (padded) length:
    tap j of k reads x[t - (k - 1 - j) * dilation], which is left padding for every t < length
    once (k - 1 - j) * dilation >= length. The newest taps are the live ones."""
    return min(kernel_size, (length - 1) // dilation + 1)


class CausalConv1d(nn.Module):
    """Weight-normalised causal Conv1d on (B, C_in, [1,] T) -> (B, C_out, [1,] T)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__()
        self.conv = weight_norm(nn.Conv1d(in_channels, out_channels, kernel_size, dilation=dilation))
        self.kernel_size = kernel_size
        self.dilation = dilation

    def forward(self, x: Tensor) -> Tensor:
        weight = self.conv.weight  # (C_out, C_in, k), recomputed from the weight-norm parameters
        taps = live_taps(self.kernel_size, self.dilation, x.shape[-1])
        if taps == 1:
            # Every tap but the newest reads left padding: exactly a 1x1 convolution.
            return conv_any(x, weight[:, :, -1:], self.conv.bias)
        if taps < self.kernel_size:
            # The oldest taps read left padding at every step: drop them (exact).
            weight = weight[:, :, self.kernel_size - taps:]
        return conv_any(F.pad(x, ((taps - 1) * self.dilation, 0)), weight, self.conv.bias,
                        self.dilation)


class Projection(nn.Conv1d):
    """The residual's 1x1 Conv1d, on (B, C_in, [1,] T) -> (B, C_out, [1,] T)."""

    def forward(self, x: Tensor) -> Tensor:
        return conv_any(x, self.weight, self.bias)


class CausalBlock(nn.Module):
    """Two causal convs with LeakyReLU, plus a residual (1x1 conv when channels change)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int,
                 negative_slope: float):
        super().__init__()
        self.conv1 = CausalConv1d(in_channels, out_channels, kernel_size, dilation)
        self.conv2 = CausalConv1d(out_channels, out_channels, kernel_size, dilation)
        self.negative_slope = negative_slope
        self.residual = (Projection(in_channels, out_channels, 1)
                         if in_channels != out_channels else nn.Identity())

    def forward(self, x: Tensor) -> Tensor:
        # In place: a convolution's output is not saved for its backward (its input is), and
        # LeakyReLU's backward reads only its result. The same values, one activation-sized
        # allocation and pass fewer per convolution (docs/performance.md, `leaky=`).
        h = F.leaky_relu(self.conv1(x), self.negative_slope, inplace=True)
        h = F.leaky_relu(self.conv2(h), self.negative_slope, inplace=True)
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
        x = x.to(self.linear.weight.dtype)
        # (B, C, 1, T) in channels-last memory: a view of a contiguous (B, T, C) input.
        h = x.transpose(1, 2).unsqueeze(2).contiguous(memory_format=torch.channels_last)
        return self.network(h).squeeze(2)

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        return self.linear(masked_max_pool(self.features(x), lengths))

    def per_timestep(self, x: Tensor, lengths: Tensor | None = None) -> Tensor:
        """Representation of every prefix: x (B, T, C) -> (B, T, out_dim).

        Step t holds the representation of the series cut at t (running max, causal), so the
        lengths (B,) are not needed (accepted for the PerStepEncoder contract).
        """
        h = torch.cummax(self.features(x), dim=-1).values
        return self.linear(h.transpose(1, 2))

"""TS2Vec encoder (Yue et al. 2022, REFERENCE.md §3), exact on padded batches.

Linear(C, hidden) -> (training) timestamp mask on the latent -> `depth` residual blocks of
"same"-padded dilated convolutions (GELU before each conv, dilations 1 .. 2^(depth-1), hidden
channels) -> a final block to `out_dim` at dilation 2^depth (1x1 projector on its residual) ->
dropout. One representation per step; the instance representation is their max over the valid
steps (the reference pools over the padded steps too).

Inputs are right-zero-padded x (B, T, C) with lengths (B,). The input of every convolution is
zeroed past each series' length, which is exactly what a series alone sees through the
convolution's own zero padding: the outputs at valid steps do not depend on the padding. A
convolution whose dilation reaches past the padded length T reads only padding through every
tap but the centre one, so it is computed exactly as a 1x1 convolution with that tap.

Like the causal CNN (src/models/encoder.py), the blocks run (1, k) conv2d on (B, C, 1, T)
channels-last activations (faster on CPU, same values) and also accept (B, C, T).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from src.models.encoder import Projection, conv_any, masked_max_pool


class SamePadConv(nn.Module):
    """Conv1d with "same" output length (odd receptive field):
    (B, C_in, [1,] T) -> (B, C_out, [1,] T)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int):
        super().__init__()
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd for 'same' padding; got {kernel_size}")
        self.padding = (kernel_size - 1) * dilation // 2
        self.conv = nn.Conv1d(in_channels, out_channels, kernel_size, dilation=dilation)
        self.dilation = dilation

    def forward(self, x: Tensor) -> Tensor:
        if self.dilation >= x.shape[-1]:
            centre = self.conv.kernel_size[0] // 2
            return conv_any(x, self.conv.weight[:, :, centre:centre + 1], self.conv.bias)
        return conv_any(x, self.conv.weight, self.conv.bias, self.dilation, self.padding)


class ConvBlock(nn.Module):
    """GELU -> conv -> GELU -> conv, plus a residual (1x1 projector when channels change or in
    the final block). Each conv input is zeroed at padded steps: valid (B, 1, [1,] T) float."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, dilation: int,
                 final: bool):
        super().__init__()
        self.conv1 = SamePadConv(in_channels, out_channels, kernel_size, dilation)
        self.conv2 = SamePadConv(out_channels, out_channels, kernel_size, dilation)
        self.projector = (Projection(in_channels, out_channels, 1)
                          if in_channels != out_channels or final else None)

    def forward(self, x: Tensor, valid: Tensor) -> Tensor:
        residual = x if self.projector is None else self.projector(x)
        h = self.conv1(F.gelu(x) * valid)
        h = self.conv2(F.gelu(h) * valid)
        return h + residual


class TS2VecEncoder(nn.Module):
    """TS2Vec's dilated CNN. forward: x (B, T, C), lengths (B,) -> (B, out_dim), the max over
    valid steps of `per_timestep` without timestamp masking."""

    def __init__(self, in_channels: int, hidden_dim: int, depth: int, out_dim: int,
                 kernel_size: int, dropout: float):
        super().__init__()
        self.input_fc = nn.Linear(in_channels, hidden_dim)
        blocks = [ConvBlock(hidden_dim, hidden_dim, kernel_size, 2**i, final=False)
                  for i in range(depth)]
        blocks.append(ConvBlock(hidden_dim, out_dim, kernel_size, 2**depth, final=True))
        self.blocks = nn.ModuleList(blocks)
        self.repr_dropout = nn.Dropout(dropout)
        self.in_channels = in_channels
        self.out_dim = out_dim

    def per_timestep(self, x: Tensor, lengths: Tensor, keep: Tensor | None = None) -> Tensor:
        """Per-step representations: x (B, T, C), lengths (B,) -> (B, T, out_dim); values at
        padded steps are meaningless. keep (B, T) bool: timestamp mask, latent steps with
        keep False are zeroed (TS2Vec's training-time masking)."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"encoder expects input (B, T, {self.in_channels}); got {tuple(x.shape)}")
        valid = torch.arange(x.shape[1], device=x.device)[None, :] < lengths[:, None]  # (B, T)
        h = self.input_fc(x)  # (B, T, hidden)
        m = valid if keep is None else valid & keep
        # (B, hidden, 1, T) in channels-last memory (B, T, hidden): a view, no copy
        h = (h * m[..., None]).transpose(1, 2).unsqueeze(2)
        h = h.contiguous(memory_format=torch.channels_last)
        v = valid[:, None, None, :].to(h.dtype)
        for block in self.blocks:
            h = block(h, v)
        return self.repr_dropout(h.squeeze(2)).transpose(1, 2)

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        return masked_max_pool(self.per_timestep(x, lengths).transpose(1, 2), lengths)

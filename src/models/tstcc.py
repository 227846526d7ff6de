"""TS-TCC's encoder and temporal-contrasting module (Eldele et al. 2021, REFERENCE.md §3), for
any series length and exact on padded batches.

Encoder: three blocks Conv1d(k, stride, padding k // 2, no bias) -> BatchNorm -> ReLU ->
MaxPool(2, stride 2, padding 1), channels 32, 64, out_dim, dropout after the first block.
Each block maps a valid length l to conv: (l + 2 (k // 2) - k) // stride + 1, then pool:
that // 2 + 1, so every series keeps >= 1 feature step whatever its length (the reference's
hard-coded `features_len` ties it to one input length). Conv inputs are zeroed past each
series' valid length, and ReLU outputs past it before the pool (ReLU outputs are >= 0, so a
zero never wins a pooling window that holds a valid step): the features at valid steps equal
those of the series alone. BatchNorm's batch statistics use the valid steps only. The instance
representation is the max of the last block's features over their valid steps.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from src.models.encoder import masked_max_pool


def _valid(lengths: Tensor, t: int) -> Tensor:
    """(B, t) bool, True at steps < lengths."""
    return torch.arange(t, device=lengths.device)[None, :] < lengths[:, None]


class MaskedBatchNorm1d(nn.BatchNorm1d):
    """BatchNorm1d whose training statistics run over the valid steps only.

    x (B, C, T), valid (B, T) bool -> (B, C, T). Eval mode uses the running statistics, as
    nn.BatchNorm1d; on a batch without padding training mode equals nn.BatchNorm1d too.
    """

    def forward(self, x: Tensor, valid: Tensor) -> Tensor:  # type: ignore[override]
        if not self.training:
            return super().forward(x)
        m = valid[:, None, :].to(x.dtype)
        n = m.sum()
        mean = (x * m).sum((0, 2)) / n
        var = ((x - mean[None, :, None]) ** 2 * m).sum((0, 2)) / n
        with torch.no_grad():
            self.running_mean.lerp_(mean, self.momentum)
            self.running_var.lerp_(var * n / (n - 1).clamp(min=1), self.momentum)
            self.num_batches_tracked += 1
        x_hat = (x - mean[None, :, None]) * torch.rsqrt(var[None, :, None] + self.eps)
        return x_hat * self.weight[None, :, None] + self.bias[None, :, None]


class ConvBlock(nn.Module):
    """Conv -> masked BatchNorm -> ReLU -> MaxPool(2, 2, padding 1) [-> dropout]."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int,
                 dropout: float):
        super().__init__()
        self.conv = nn.Conv1d(in_channels, out_channels, kernel_size, stride=stride,
                              padding=kernel_size // 2, bias=False)
        self.bn = MaskedBatchNorm1d(out_channels)
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    def conv_length(self, lengths: Tensor) -> Tensor:
        k, s, p = self.conv.kernel_size[0], self.conv.stride[0], self.conv.padding[0]
        return (lengths + 2 * p - k) // s + 1

    def forward(self, h: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
        """h (B, C_in, T), lengths (B,) -> (B, C_out, T'), lengths (B,) after the block."""
        h = self.conv(h * _valid(lengths, h.shape[-1])[:, None, :].to(h.dtype))
        lengths = self.conv_length(lengths)
        valid = _valid(lengths, h.shape[-1])
        h = F.relu(self.bn(h, valid)) * valid[:, None, :].to(h.dtype)
        h = F.max_pool1d(h, kernel_size=2, stride=2, padding=1)
        return self.dropout(h), lengths // 2 + 1


class TSTCCEncoder(nn.Module):
    """TS-TCC's 3-block CNN. forward: x (B, T, C), lengths (B,) -> (B, out_dim)."""

    def __init__(self, in_channels: int, out_dim: int, kernel_size: int, stride: int,
                 dropout: float, hidden_channels: tuple[int, int] = (32, 64)):
        super().__init__()
        c1, c2 = hidden_channels
        self.blocks = nn.ModuleList([
            ConvBlock(in_channels, c1, kernel_size, stride, dropout),
            ConvBlock(c1, c2, kernel_size, 1, 0.0),
            ConvBlock(c2, out_dim, kernel_size, 1, 0.0),
        ])
        self.in_channels = in_channels
        self.out_dim = out_dim

    def features(self, x: Tensor, lengths: Tensor) -> tuple[Tensor, Tensor]:
        """Feature sequence (B, out_dim, T') and its valid lengths (B,); values past a series'
        length are meaningless."""
        if x.ndim != 3 or x.shape[-1] != self.in_channels:
            raise ValueError(
                f"encoder expects input (B, T, {self.in_channels}); got {tuple(x.shape)}")
        h = x.transpose(1, 2)
        for block in self.blocks:
            h, lengths = block(h, lengths)
        return h, lengths

    def forward(self, x: Tensor, lengths: Tensor) -> Tensor:
        return masked_max_pool(*self.features(x, lengths))


class _Attention(nn.Module):
    """Multi-head self-attention as TS-TCC's (scale dim^-0.5), keys masked by `valid`."""

    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.scale = dim ** -0.5
        self.to_qkv = nn.Linear(dim, dim * 3, bias=False)
        self.to_out = nn.Sequential(nn.Linear(dim, dim), nn.Dropout(dropout))

    def forward(self, x: Tensor, valid: Tensor) -> Tensor:
        b, n, d = x.shape
        q, k, v = (t.reshape(b, n, self.heads, d // self.heads).transpose(1, 2)
                   for t in self.to_qkv(x).chunk(3, dim=-1))  # (B, heads, n, d_head)
        dots = (q @ k.transpose(-1, -2)) * self.scale
        dots = dots.masked_fill(~valid[:, None, None, :], float("-inf"))
        out = (dots.softmax(dim=-1) @ v).transpose(1, 2).reshape(b, n, d)
        return self.to_out(out)


class SeqTransformer(nn.Module):
    """TS-TCC's context transformer: Linear(channels, dim), a learned context token in front,
    `depth` pre-norm layers (attention, ReLU MLP of width mlp_dim), no positional encoding.

    forward: seq (B, n, channels), lengths (B,) valid steps of each -> context (B, dim).
    """

    def __init__(self, channels: int, dim: int, depth: int, heads: int, mlp_dim: int,
                 dropout: float):
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} is not a multiple of heads {heads}")
        self.embed = nn.Linear(channels, dim)
        self.c_token = nn.Parameter(torch.randn(1, 1, dim))
        self.layers = nn.ModuleList()
        for _ in range(depth):
            self.layers.append(nn.ModuleList([
                nn.LayerNorm(dim), _Attention(dim, heads, dropout),
                nn.LayerNorm(dim), nn.Sequential(nn.Linear(dim, mlp_dim), nn.ReLU(),
                                                 nn.Dropout(dropout), nn.Linear(mlp_dim, dim),
                                                 nn.Dropout(dropout)),
            ]))

    def forward(self, seq: Tensor, lengths: Tensor) -> Tensor:
        x = self.embed(seq)
        x = torch.cat([self.c_token.expand(x.shape[0], -1, -1), x], dim=1)
        valid = _valid(lengths + 1, x.shape[1])  # the context token is always valid
        for norm1, attn, norm2, mlp in self.layers:
            x = x + attn(norm1(x), valid)
            x = x + mlp(norm2(x))
        return x[:, 0]


class TemporalContrast(nn.Module):
    """TS-TCC's cross-view prediction: the context of one view's features up to step t
    predicts the other view's features at t + 1 .. t + k (k <= `timesteps`), one Linear per
    horizon; a projection head maps the context for the contextual contrast."""

    def __init__(self, channels: int, hidden_dim: int, timesteps: int, depth: int, heads: int,
                 mlp_dim: int, dropout: float):
        super().__init__()
        self.timesteps = timesteps
        self.transformer = SeqTransformer(channels, hidden_dim, depth, heads, mlp_dim, dropout)
        self.predictors = nn.ModuleList([nn.Linear(hidden_dim, channels)
                                         for _ in range(timesteps)])
        self.projection_head = nn.Sequential(
            nn.Linear(hidden_dim, channels // 2), nn.BatchNorm1d(channels // 2),
            nn.ReLU(inplace=True), nn.Linear(channels // 2, channels // 4))

    def forward(self, z_from: Tensor, z_to: Tensor, t: Tensor, k: int
                ) -> tuple[Tensor, Tensor, Tensor]:
        """z_from, z_to (B, C, T') features of the two views; t (B,) the last step each context
        sees (t + k within each series' valid length), k <= timesteps horizons.

        Returns predictions (k, B, C), their targets z_to[:, :, t + 1 .. t + k] (k, B, C) and
        the projected context (B, C // 4).
        """
        if not 1 <= k <= self.timesteps:
            raise ValueError(f"need 1 <= k <= {self.timesteps}; got {k}")
        n = int(t.max()) + 1
        context = self.transformer(z_from[:, :, :n].transpose(1, 2), t + 1)
        rows = torch.arange(z_to.shape[0], device=z_to.device)
        targets = torch.stack([z_to[rows, :, t + i] for i in range(1, k + 1)])
        preds = torch.stack([self.predictors[i](context) for i in range(k)])
        return preds, targets, self.projection_head(context)
